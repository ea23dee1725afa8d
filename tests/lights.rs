//! Punctual lights (KHR_lights_punctual) in the extension's photometric units: candela for point
//! and spot lights, lux for directional ones; their light bounces like any other.

mod common;

use bake::{bake_in_memory, Baked, Settings};
use common::{shared_scenes, Mat, SceneBuilder};
use glam::{Quat, Vec3};
use serde_json::json;

fn settings(budget: u32) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = budget;
    s.hemicube_resolution = 16;
    s
}

/// A 4×4 floor at y = 0 (reflectance `rho`) and the given lights, baked.
fn floor_with(rho: f32, lights: &[(serde_json::Value, Vec3, Quat)], budget: u32) -> Baked {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat::diffuse(rho));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], m, 4);
    for (l, t, r) in lights {
        sb.light(l.clone(), *t, *r);
    }
    let path = sb.write(dir.path(), "floor.gltf");
    bake_in_memory(&path, &settings(budget)).unwrap()
}

/// Pointing straight down: the node's −Z turned onto −Y.
fn down() -> Quat {
    Quat::from_rotation_arc(Vec3::NEG_Z, Vec3::NEG_Y)
}

#[test]
fn point_light_of_i_candela_over_a_black_floor_gives_i_cos_over_d_squared_at_every_texel() {
    let (i_cd, light) = (100.0f32, Vec3::new(0.3, 1.5, -0.2));
    let b = floor_with(0.0, &[(json!({"type": "point", "intensity": i_cd}), light, Quat::IDENTITY)], 8192);
    let mut worst = 0.0f32;
    for (k, e) in b.texels.elements.iter().enumerate() {
        let d = light - e.position;
        let want = i_cd * (d.y / d.length()) / d.length_squared();
        let lm = &b.lightmaps[e.atlas as usize];
        for got in [b.solution.irradiance[k].x, lm.texels[(e.y * lm.width + e.x) as usize][0]] {
            worst = worst.max((got - want).abs() / want);
        }
    }
    eprintln!("worst texel {worst:.2e} off I·cosθ/d²");
    assert!(worst < 5e-3, "worst {worst}");
    // The flux onto the floor is I times the solid angle it fills (independent of the texels).
    let omega = |x0: f32, x1: f32, z0: f32, z1: f32, h: f32| {
        // Solid angle of the rectangle [x0,x1]×[z0,z1] seen from height h above the origin.
        let f = |x: f32, z: f32| (x * z / (h * (x * x + z * z + h * h).sqrt())).atan();
        f(x1, z1) - f(x0, z1) - f(x1, z0) + f(x0, z0)
    };
    let want_flux = i_cd * omega(-2.0 - light.x, 2.0 - light.x, -2.0 - light.z, 2.0 - light.z, light.y);
    let flux = b.report.energy.lights[0];
    eprintln!("flux {flux} vs I·Ω {want_flux}");
    assert!((flux - want_flux as f64).abs() < 5e-3 * want_flux as f64);
    // A black floor reflects nothing: no hemicube is cast and no sweep runs.
    assert_eq!(b.report.counters.hemicube_rays, 0);
    assert_eq!(b.report.counters.solver_sweeps, 0);
    assert_eq!(b.report.counters.shadow_rays as usize, b.texels.elements.len());
}

#[test]
fn directional_light_of_e_lux_gives_e_cos_theta_on_an_open_floor() {
    let tilt = 30f32.to_radians();
    let dir = Vec3::new(tilt.sin(), -tilt.cos(), 0.0);
    let r = Quat::from_rotation_arc(Vec3::NEG_Z, dir);
    let b = floor_with(0.0, &[(json!({"type": "directional", "intensity": 1000.0}), Vec3::new(0., 5., 0.), r)], 4096);
    let want = 1000.0 * tilt.cos();
    let worst = b.solution.irradiance.iter().map(|h| (h.x - want).abs() / want).fold(0.0, f32::max);
    assert!(worst < 5e-3, "worst {worst}");
}

#[test]
fn spot_light_cone_edges_land_at_the_inner_and_outer_angles() {
    let (h, inner, outer) = (1.0f32, 0.3f32, 0.5f32);
    let light = Vec3::new(0.0, h, 0.0);
    let spot = json!({"type": "spot", "intensity": 50.0, "spot": {"innerConeAngle": inner, "outerConeAngle": outer}});
    let b = floor_with(0.0, &[(spot, light, down())], 16384);
    let texel = 1.0 / b.unwrap.texels_per_unit;
    let (mut lit_r, mut full_r, mut dark_inside) = (0.0f32, f32::INFINITY, 0.0f32);
    for (k, e) in b.texels.elements.iter().enumerate() {
        let d = light - e.position;
        let full = 50.0 * (d.y / d.length()) / d.length_squared();
        let (got, r) = (b.solution.irradiance[k].x, (e.position.x.powi(2) + e.position.z.powi(2)).sqrt());
        // Follows the spec's falloff everywhere…
        let angle = (d.y / d.length()).acos();
        let want = full * bake::lights::spot_falloff(angle.cos(), inner, outer);
        assert!((got - want).abs() <= 5e-3 * full, "r {r}: {got} vs {want}");
        if got > 0.0 {
            lit_r = lit_r.max(r);
        }
        if got < 0.999 * full {
            full_r = full_r.min(r);
        } else {
            dark_inside = dark_inside.max(r);
        }
    }
    // …so light ends at h·tan(outer) and full intensity at h·tan(inner), to a texel.
    eprintln!("lit to {lit_r} (cone {}), full to {full_r} (cone {}), texel {texel}", h * outer.tan(), h * inner.tan());
    assert!((lit_r - h * outer.tan()).abs() < 1.5 * texel);
    assert!((full_r - h * inner.tan()).abs() < 1.5 * texel);
}

#[test]
fn an_occluder_casts_a_hard_shadow_of_a_point_light() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.0));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 4);
    // A 0.5 × 0.5 blocker at height 1 under a light at height 2: its shadow is the 1 × 1 square.
    sb.quad([v(-0.25, 1., -0.25), v(0.25, 1., -0.25), v(0.25, 1., 0.25), v(-0.25, 1., 0.25)], floor, 1);
    sb.light(json!({"type": "point", "intensity": 10.0}), v(0., 2., 0.), Quat::IDENTITY);
    let path = sb.write(dir.path(), "shadow.gltf");
    let b = bake_in_memory(&path, &settings(16384)).unwrap();
    let texel = 1.0 / b.unwrap.texels_per_unit;
    let (mut inside, mut outside) = (0, 0);
    for (k, e) in b.texels.elements.iter().enumerate().filter(|(_, e)| e.position.y == 0.0) {
        let m = e.position.x.abs().max(e.position.z.abs());
        let got = b.solution.irradiance[k].x;
        if m < 0.5 - texel {
            assert_eq!(got, 0.0, "lit inside the shadow at {:?}", e.position);
            inside += 1;
        } else if m > 0.5 + texel {
            assert!(got > 0.0, "dark outside the shadow at {:?}", e.position);
            outside += 1;
        }
    }
    assert!(inside > 50 && outside > 500, "{inside} {outside}");
}

#[test]
fn punctual_light_bounces_off_a_white_floor_onto_a_wall_and_the_audit_balances() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.8));
    let black = sb.material(Mat::diffuse(0.0));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], white, 4);
    // A wall at x = -2 facing +x, outside the spot's cone.
    sb.quad([v(-2., 0., -2.), v(-2., 2., -2.), v(-2., 2., 2.), v(-2., 0., 2.)], black, 4);
    sb.light(json!({"type": "spot", "intensity": 40.0, "spot": {"outerConeAngle": 0.6}}), v(0.5, 1.5, 0.), down());
    let path = sb.write(dir.path(), "bounce.gltf");
    let b = bake_in_memory(&path, &settings(8192)).unwrap();
    let wall: Vec<usize> = (0..b.texels.elements.len()).filter(|&i| b.texels.elements[i].face_normal.x > 0.9).collect();
    // The spot's cone (0.6 rad about straight down from x = 0.5) never reaches x = -2.
    let direct_on_wall = wall.iter().any(|&i| {
        let e = &b.texels.elements[i];
        let d = (v(0.5, 1.5, 0.) - e.position).normalize();
        d.dot(Vec3::Y) > 0.6f32.cos()
    });
    assert!(!direct_on_wall);
    let wall_mean = wall.iter().map(|&i| b.solution.irradiance[i].x).sum::<f32>() / wall.len() as f32;
    assert!(wall_mean > 0.05, "the floor's bounce lights the wall: {wall_mean}");
    assert!(b.report.counters.bounce_sweeps > 0 && b.report.counters.hemicube_rays > 0);
    eprintln!("wall mean {wall_mean}, balance {:.2e}", b.report.energy.balance_error);
    assert!(b.report.energy.balance_error < 5e-3, "{:?}", b.report.energy);
}

#[test]
fn irradiance_scales_linearly_with_emissive_strength_in_the_khronos_test_scene() {
    // One cube emits at a time: at its own emissiveStrength, then with the extension taken off
    // (strength 1). Every texel's irradiance must scale by the strength.
    let src = shared_scenes().join("khronos_EmissiveStrengthTest_glTF/EmissiveStrengthTest.gltf");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&src).unwrap()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(src.parent().unwrap()).unwrap().flatten() {
        std::fs::copy(f.path(), dir.path().join(f.file_name())).unwrap();
    }
    let mut s = settings(4096);
    s.hemicube_resolution = 12;
    for (name, strength) in [("Cube2", 2.0f32), ("Cube4", 4.0), ("Cube8", 8.0), ("Cube16", 16.0)] {
        let node = doc["nodes"].as_array().unwrap().iter().find(|n| n["name"] == name).unwrap();
        let keep = doc["meshes"][node["mesh"].as_u64().unwrap() as usize]["primitives"][0]["material"].clone();
        let bake_variant = |with_strength: bool| {
            let mut d = doc.clone();
            for (i, m) in d["materials"].as_array_mut().unwrap().iter_mut().enumerate() {
                if json!(i) != keep && m.get("emissiveFactor").is_some() {
                    m["emissiveFactor"] = json!([0.0, 0.0, 0.0]);
                }
                if json!(i) == keep && !with_strength {
                    m.as_object_mut().unwrap().remove("extensions");
                }
            }
            let path = dir.path().join(format!("{name}-{with_strength}.gltf"));
            std::fs::write(&path, serde_json::to_string(&d).unwrap()).unwrap();
            bake_in_memory(&path, &s).unwrap()
        };
        let (strong, unit) = (bake_variant(true), bake_variant(false));
        let peak = unit.solution.irradiance.iter().map(|h| h.z).fold(0.0, f32::max);
        let mut worst = 0.0f32;
        for (a, b) in strong.solution.irradiance.iter().zip(&unit.solution.irradiance) {
            if b.z > 1e-3 * peak {
                worst = worst.max((a.z / b.z - strength).abs() / strength);
            }
        }
        let emitted = strong.report.energy.emitted[2] / unit.report.energy.emitted[2];
        eprintln!("{name}: emitted ×{emitted:.6}, worst texel ratio off by {worst:.2e}");
        assert!((emitted - strength as f64).abs() < 1e-6 * strength as f64);
        assert!(worst < 0.01, "{name}: {worst}");
    }
}

#[test]
fn khronos_lamp_and_bevy_cubes_bake_with_their_lights() {
    for f in ["khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf", "bevy_Cubes/Cubes.glb"] {
        let mut s = settings(4096);
        s.hemicube_resolution = 12;
        let b = bake_in_memory(&shared_scenes().join(f), &s).unwrap();
        assert!(!b.scene.lights.is_empty());
        assert!(b.report.counters.shadow_rays > 0 && b.report.energy.lights.iter().all(|&p| p > 0.0), "{f}");
        assert!(b.report.energy.balance_error < 1e-2, "{f}: {:?}", b.report.energy);
    }
}

#[test]
fn an_alpha_masked_checkerboard_casts_a_shadow_with_holes() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.0));
    let leaf = sb.material(Mat::diffuse(0.0));
    // 4×4 cells of 0.5 m over [-1, 1]²: even cells cut out (alpha 0), odd ones opaque.
    let img =
        image::RgbaImage::from_fn(4, 4, |i, j| image::Rgba([80, 160, 40, if (i + j) % 2 == 0 { 0 } else { 255 }]));
    let mut png = Vec::new();
    image::DynamicImage::ImageRgba8(img)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    sb.mask(leaf, png, 0.5);
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 4);
    sb.quad([v(-1., 1., -1.), v(1., 1., -1.), v(1., 1., 1.), v(-1., 1., 1.)], leaf, 1);
    sb.light(json!({"type": "directional", "intensity": 100.0}), v(0., 5., 0.), down());
    let path = sb.write(dir.path(), "leaf.gltf");
    let b = bake_in_memory(&path, &settings(16384)).unwrap();
    let texel = 1.0 / b.unwrap.texels_per_unit;
    let (mut holes, mut shadowed) = (0, 0);
    for (k, e) in b.texels.elements.iter().enumerate().filter(|(_, e)| e.position.y == 0.0) {
        let (x, z) = (e.position.x, e.position.z);
        let near_edge = |c: f32| ((c + 1.0) / 0.5 - ((c + 1.0) / 0.5).round()).abs() * 0.5 < texel;
        if x.abs() >= 1.0 - texel || z.abs() >= 1.0 - texel || near_edge(x) || near_edge(z) {
            continue;
        }
        let (i, j) = (((x + 1.0) / 0.5) as u32, ((z + 1.0) / 0.5) as u32);
        let got = b.solution.irradiance[k].x;
        if (i + j) % 2 == 0 {
            assert!((got - 100.0).abs() < 0.5, "a cut-out cell shadows ({x}, {z}): {got}");
            holes += 1;
        } else {
            assert_eq!(got, 0.0, "light through an opaque cell at ({x}, {z})");
            shadowed += 1;
        }
    }
    assert!(holes > 100 && shadowed > 100, "{holes} {shadowed}");
    assert!(b.report.counters.alpha_tests > 0 && b.report.plan.mask_materials == 1);
}

/// A 4×4 floor (reflectance 0.5) at y = 0, a 4-wide wall (reflectance 0.8) standing at x = 2
/// facing −x, up to y = 3, and a point light of 100 cd at (0.5, 1.5, 0.2) whose JSON gets `extra`.
fn floor_and_wall(dir: &std::path::Path, extra: serde_json::Value) -> std::path::PathBuf {
    let mut sb = SceneBuilder::default();
    let (floor, wall) = (sb.material(Mat::diffuse(0.5)), sb.material(Mat::diffuse(0.8)));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 4);
    sb.quad([v(2., 0., -2.), v(2., 0., 2.), v(2., 3., 2.), v(2., 3., -2.)], wall, 4);
    let mut light = json!({"type": "point", "intensity": 100.0});
    light.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
    sb.light(light, v(0.5, 1.5, 0.2), Quat::IDENTITY);
    sb.write(dir, "room.gltf")
}

/// The written lightmap's value at element `i`.
fn written(b: &Baked, i: usize) -> Vec3 {
    let e = &b.texels.elements[i];
    let lm = &b.lightmaps[e.atlas as usize];
    Vec3::from(lm.texels[(e.y * lm.width + e.x) as usize])
}

#[test]
fn a_light_baked_indirect_leaves_out_exactly_its_direct_light_and_keeps_its_bounce() {
    let dir = tempfile::tempdir().unwrap();
    let all = bake_in_memory(&floor_and_wall(dir.path(), json!({})), &settings(8192)).unwrap();
    // extras.bake on the light; on its node it would say the same (tested below).
    let indirect = floor_and_wall(dir.path(), json!({"extras": {"bake": "indirect"}}));
    let ind = bake_in_memory(&indirect, &settings(8192)).unwrap();
    assert_eq!(all.texels.elements.len(), ind.texels.elements.len());
    assert_eq!(ind.report.lights[0].bake, bake::settings::LightBake::Indirect);
    assert_eq!(ind.report.lights[0].why, "extras.bake on the light");
    let light = Vec3::new(0.5, 1.5, 0.2);
    let (mut worst, mut floor_texels, mut least_bounce) = (0.0f32, 0, f32::INFINITY);
    for (i, e) in all.texels.elements.iter().enumerate() {
        // Floor texels wholly inside one triangle (a straddling texel's value mixes several).
        if e.face_normal.y < 0.9 || e.straddles {
            continue;
        }
        let d = light - e.position;
        let direct = 100.0 * (d.y / d.length()) / d.length_squared();
        let diff = written(&all, i) - written(&ind, i);
        worst = worst.max((diff - Vec3::splat(direct)).abs().max_element() / direct);
        least_bounce = least_bounce.min(written(&ind, i).x);
        floor_texels += 1;
    }
    eprintln!("{floor_texels} floor texels: all − indirect off I·cosθ/d² by at most {worst:.2e}; the bounce at least {least_bounce}");
    assert!(floor_texels > 1000 && worst < 0.01, "worst {worst}");
    // What the floor keeps is the wall's and its own bounce: above 0 everywhere.
    assert!(least_bounce > 0.0);
    // The surfaces reflect the light's direct light either way: the physics is the same.
    assert_eq!(all.solution.radiosity, ind.solution.radiosity);
    assert!(ind.report.energy.balance_error < 0.01);
}

#[test]
fn a_scene_whose_only_light_is_baked_none_has_nothing_to_bake() {
    let dir = tempfile::tempdir().unwrap();
    // extras.bake on the node wins over the light's own.
    let extra = json!({"extras": {"bake": "all"}, "node_extras": {"bake": "none"}});
    let path = floor_and_wall(dir.path(), extra);
    match bake_in_memory(&path, &settings(1024)) {
        Err(e @ bake::Error::NothingToBake { .. }) => {
            assert_eq!(e.exit_code(), 3);
            assert!(e.to_string().contains("baked \"none\""), "{e}");
        }
        other => panic!("expected nothing to bake, got {:?}", other.map(|b| b.report.lights)),
    }
    // The same through --lights-bake none for a light that says nothing.
    let plain = floor_and_wall(dir.path(), json!({}));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_bake"))
        .arg(&plain)
        .args(["--lights-bake", "none", "--quiet", "--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.path().join("out").exists());
    // Another word is refused, naming the light.
    let bad = floor_and_wall(dir.path(), json!({"extras": {"bake": "sometimes"}}));
    let e = bake_in_memory(&bad, &settings(1024)).err().expect("an unknown bake mode is refused");
    assert_eq!(e.exit_code(), 1);
    assert!(e.to_string().contains("light 0 (node") && e.to_string().contains("sometimes"), "{e}");
}

#[test]
fn the_shadow_mask_is_one_in_the_open_and_zero_in_the_walls_shadow() {
    // A floor, a wall across its middle (x = 0, up to y = 1, z in [-1, 1]) and a light left of it.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let (floor, wall) = (sb.material(Mat::diffuse(0.5)), sb.material(Mat::diffuse(0.5)));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 4);
    sb.quad([v(0., 0., -1.), v(0., 1., -1.), v(0., 1., 1.), v(0., 0., 1.)], wall, 2);
    sb.double_sided(wall);
    let light = v(-1.0, 1.5, 0.0);
    sb.light(json!({"type": "point", "intensity": 50.0, "extras": {"bake": "indirect"}}), light, Quat::IDENTITY);
    let path = sb.write(dir.path(), "shadow.gltf");
    let out = dir.path().join("baked");
    let mut s = settings(8192);
    s.shadowmask = true;
    let report = bake::bake(&path, &out, &s).unwrap();
    assert_eq!(report.lights[0].shadowmask_channel, Some("r"));
    let b = bake_in_memory(&path, &s).unwrap();
    let file = b.report.materials[floor].shadowmask.clone().expect("the floor has a shadow mask");
    let mask = image::open(out.join(&file)).unwrap().to_rgba8();
    // Whether the segment from a floor point to the light crosses the wall, and how far from its
    // edges (in metres along the wall's plane).
    let shadow = |p: Vec3| {
        let t = (0.0 - p.x) / (light.x - p.x);
        let hit = p + (light - p) * t;
        let inside = t > 0.0 && t < 1.0 && hit.y < 1.0 && hit.z.abs() < 1.0;
        let margin = (1.0 - hit.y).min(1.0 - hit.z.abs()).min(hit.y).abs();
        (inside, if t > 0.0 && t < 1.0 { margin } else { f32::INFINITY })
    };
    let (mut open, mut shadowed) = (0, 0);
    for e in b.texels.elements.iter().filter(|e| e.face_normal.y > 0.9 && !e.straddles) {
        let (inside, margin) = shadow(e.position);
        if margin < 0.1 || e.position.x.abs() < 0.1 {
            continue;
        }
        let r = mask.get_pixel(e.x, e.y).0[0];
        if inside {
            assert_eq!(r, 0, "texel at {} is in the wall's shadow", e.position);
            shadowed += 1;
        } else {
            assert_eq!(r, 255, "texel at {} sees the light", e.position);
            open += 1;
        }
    }
    eprintln!("{open} texels in the open, {shadowed} in the shadow");
    assert!(open > 500 && shadowed > 100);
}
