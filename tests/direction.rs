//! Directional lightmaps: the mean direction light arrives from, per texel, beside the irradiance.

mod common;

use bake::direction::Directional;
use bake::{bake_in_memory, Settings};
use common::{Mat, SceneBuilder};
use glam::Vec3;

fn settings(directional: Directional) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 4096;
    s.directional = directional;
    s
}

/// A 0.1 × 0.1 emitter facing down at height 0.5 over a grey 2 × 2 floor; the emitter reflects
/// nothing, so every bit of the floor's light comes from it.
fn plate_under_emitter(dir: &std::path::Path) -> std::path::PathBuf {
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.5));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    sb.quad([Vec3::new(-1., -1., 0.), Vec3::new(1., -1., 0.), Vec3::new(1., 1., 0.), Vec3::new(-1., 1., 0.)], grey, 1);
    let (h, s) = (0.5, 0.05);
    sb.quad([Vec3::new(-s, -s, h), Vec3::new(-s, s, h), Vec3::new(s, s, h), Vec3::new(s, -s, h)], light, 1);
    sb.write(dir, "plate.gltf")
}

/// A grey 2 × 2 plate alone under a uniform sky of radiance 1, and settings that give every
/// material a direction map.
fn plate_under_a_uniform_sky(dir: &std::path::Path) -> (std::path::PathBuf, Settings) {
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.5));
    sb.quad([Vec3::new(-1., -1., 0.), Vec3::new(1., -1., 0.), Vec3::new(1., 1., 0.), Vec3::new(-1., 1., 0.)], grey, 1);
    let mut s = settings(Directional::On);
    s.sky = [1.0; 3];
    (sb.write(dir, "furnace.gltf"), s)
}

/// The floor's texels (material 0): (sample point, d).
fn floor(b: &bake::Baked) -> Vec<(Vec3, Vec3)> {
    b.texels
        .elements
        .iter()
        .zip(&b.direction)
        .filter(|(e, _)| b.scene.instances[e.instance as usize].material == 0)
        .map(|(e, d)| (e.position, *d))
        .collect()
}

#[test]
fn a_plate_under_one_small_emitter_points_at_it_with_full_directionality() {
    let dir = tempfile::tempdir().unwrap();
    let b = bake_in_memory(&plate_under_emitter(dir.path()), &settings(Directional::On)).unwrap();
    let texels = floor(&b);
    assert!(texels.len() > 1000, "{} floor texels", texels.len());
    let centre = Vec3::new(0.0, 0.0, 0.5);
    let (mut worst_angle, mut weakest) = (0.0f32, f32::INFINITY);
    for (p, d) in &texels {
        let to = (centre - *p).normalize();
        worst_angle = worst_angle.max(d.normalize().dot(to).clamp(-1.0, 1.0).acos().to_degrees());
        weakest = weakest.min(d.length());
    }
    // The emitter subtends at most 11° (above the floor's centre), its centre is its light's mean
    // direction seen from anywhere on the floor to within a fraction of that.
    eprintln!("{} floor texels: worst {worst_angle:.3}° off the emitter, |d| ≥ {weakest:.5}", texels.len());
    assert!(worst_angle < 2.0, "a texel's direction is {worst_angle:.2}° off the emitter");
    assert!(weakest > 0.95, "|d| = {weakest:.4} somewhere: the light comes from one small source");
}

#[test]
fn a_plate_under_a_uniform_sky_points_along_its_normal_at_two_thirds() {
    // Light uniform over the hemisphere arrives cosine-weighted: the mean of cos θ·ω over the mean
    // of cos θ is (2/3)·n, not zero (see the direction module's docs).
    let dir = tempfile::tempdir().unwrap();
    let (path, s) = plate_under_a_uniform_sky(dir.path());
    let b = bake_in_memory(&path, &s).unwrap();
    let texels = floor(&b);
    assert!(!texels.is_empty());
    let lengths: Vec<f32> = texels.iter().map(|(_, d)| d.length()).collect();
    eprintln!(
        "|d| from {:.4} to {:.4}",
        lengths.iter().cloned().fold(f32::INFINITY, f32::min),
        lengths.iter().cloned().fold(0.0, f32::max)
    );
    for (p, d) in &texels {
        let angle = d.normalize().dot(Vec3::Z).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(angle < 0.5, "at {p}: d = {d} is {angle:.2}° off the normal");
        assert!((d.length() - 2.0 / 3.0).abs() < 0.01, "at {p}: |d| = {:.4}, not 2/3", d.length());
    }
}

#[test]
fn directions_leave_the_irradiance_lightmaps_and_the_audit_as_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let path = plate_under_emitter(dir.path());
    let run = |mode: Directional, name: &str| {
        let out = dir.path().join(name);
        let report = bake::bake(&path, &out, &settings(mode)).unwrap();
        (common::output_files(&out), report)
    };
    let (with, with_report) = run(Directional::On, "on");
    let (without, without_report) = run(Directional::Off, "off");
    let exr = |files: &std::collections::BTreeMap<std::path::PathBuf, Vec<u8>>| -> Vec<(std::path::PathBuf, Vec<u8>)> {
        files
            .iter()
            .filter(|(p, _)| p.extension().is_some_and(|x| x == "exr") && !p.to_string_lossy().ends_with(".dir.exr"))
            .map(|(p, b)| (p.clone(), b.clone()))
            .collect()
    };
    assert_eq!(exr(&with).len(), 2);
    assert!(exr(&with) == exr(&without), "an irradiance lightmap changed with --directional on");
    let dirs: Vec<_> = with.keys().filter(|p| p.to_string_lossy().ends_with(".dir.exr")).collect();
    assert_eq!(dirs.len(), 2, "a direction map per material: {dirs:?}");
    assert!(!without.keys().any(|p| p.to_string_lossy().ends_with(".dir.exr")));
    let energy = |r: &bake::report::Report| serde_json::to_string(&r.energy).unwrap();
    assert_eq!(energy(&with_report), energy(&without_report));
    for (a, b) in with_report.materials.iter().zip(&without_report.materials) {
        assert_eq!((a.energy, a.texel_sum), (b.energy, b.texel_sum), "{}'s audit", a.name);
    }
}

#[test]
fn auto_bakes_directions_for_normal_mapped_materials_only_and_the_gltf_points_at_them() {
    // The lamp room: three materials with a normalTexture, all of them lit.
    let input = common::shared_scenes().join("khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lamp");
    let mut s = settings(Directional::Auto);
    s.preview = false;
    let report = bake::bake(&input, &out, &s).unwrap();
    let line = report.plan.effects.iter().find(|e| e.name == "directional").unwrap();
    assert!(line.on && line.reason.contains("3 material(s) with a normal map"), "{}", line.reason);
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("LightsPunctualLamp.gltf")).unwrap()).unwrap();
    for (m, r) in report.materials.iter().enumerate().map(|(k, r)| (r.gltf_index.unwrap_or(k), r)) {
        let file = r.direction.as_ref().expect("a direction map for a normal-mapped material");
        assert!(out.join(file).is_file(), "{file}");
        let moz = &doc["materials"][m]["extensions"]["MOZ_lightmap"];
        let tex = moz["extras"]["direction"]["index"].as_u64().unwrap() as usize;
        let image = doc["textures"][tex]["source"].as_u64().unwrap() as usize;
        assert_eq!(doc["images"][image]["uri"].as_str(), Some(file.as_str()));
        assert_eq!(moz["extras"]["direction"]["texCoord"], moz["texCoord"]);
        // The map is (d + 1) / 2 with |d| ≤ 1: every texel within [0, 1], half floats.
        let (_, _, texels) = bake::lightmap::read_exr(&out.join(file)).unwrap();
        assert!(texels.iter().flatten().all(|&x| (-1e-3..=1.0 + 1e-3).contains(&x)));
    }
    assert!(report.counters.direction_rays > 0);
    // Without normal maps, auto bakes none and casts nothing more.
    let plate = plate_under_emitter(dir.path());
    let r = bake::bake(&plate, &dir.path().join("plate"), &settings(Directional::Auto)).unwrap();
    assert!(r.materials.iter().all(|m| m.direction.is_none()));
    assert_eq!(r.counters.direction_rays, 0);
    let line = r.plan.effects.iter().find(|e| e.name == "directional").unwrap();
    assert!(!line.on && line.reason.contains("no material has a normal map"), "{}", line.reason);
}

/// A grey floor under a small emitter off to its −x side, its base colour and normal map one
/// constant texel (`normal`: the tangent-space normal's RGB).
fn normal_mapped_floor(dir: &std::path::Path, normal: [u8; 3]) -> std::path::PathBuf {
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(1.0));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    sb.quad([Vec3::new(-1., -1., 0.), Vec3::new(1., -1., 0.), Vec3::new(1., 1., 0.), Vec3::new(-1., 1., 0.)], floor, 1);
    let (x, h, s) = (-1.5, 0.6, 0.05);
    sb.quad(
        [Vec3::new(x - s, -s, h), Vec3::new(x - s, s, h), Vec3::new(x + s, s, h), Vec3::new(x + s, -s, h)],
        light,
        1,
    );
    let img = image::RgbaImage::from_pixel(4, 4, image::Rgba([normal[0], normal[1], normal[2], 255]));
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    sb.texture(floor, png);
    let mut doc = sb.json();
    doc["materials"][floor]["normalTexture"] = serde_json::json!({"index": 0});
    let path = dir.join(format!("floor-{}-{}-{}.gltf", normal[0], normal[1], normal[2]));
    std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
    path
}

/// The preview's mean luminance.
fn preview_mean(path: &std::path::Path, mode: Directional) -> f64 {
    let s = settings(mode);
    let b = bake_in_memory(path, &s).unwrap();
    let (_, picture) = b.preview(&s);
    picture.pixels.iter().map(|p| bake::preview::luminance(*p) as f64).sum::<f64>() / picture.pixels.len() as f64
}

#[test]
fn the_preview_shades_a_normal_map_with_the_direction_where_it_tilts_away_from_the_light() {
    let dir = tempfile::tempdir().unwrap();
    // Tilted 30° toward +x, away from the emitter at −x: n·d < nᵍ·d, so the floor darkens.
    let tilted = normal_mapped_floor(dir.path(), [191, 128, 238]);
    let (flat_shaded, directional) =
        (preview_mean(&tilted, Directional::Off), preview_mean(&tilted, Directional::Auto));
    eprintln!("tilted away: {flat_shaded:.5} without the direction, {directional:.5} with it");
    assert!(directional < 0.9 * flat_shaded, "{directional} with the direction against {flat_shaded} without");
    // A flat normal map shades as the irradiance alone.
    let flat = normal_mapped_floor(dir.path(), [128, 128, 255]);
    let (a, b) = (preview_mean(&flat, Directional::Off), preview_mean(&flat, Directional::Auto));
    assert!((a - b).abs() < 0.01 * a, "a flat normal map: {a} without, {b} with the direction");
}

/// The direction study's error of `encoding` at each of its tilts.
fn study_errors(b: &bake::Baked, encoding: &str) -> Vec<(f32, f64)> {
    b.direction_study
        .iter()
        .map(|s| (s.tilt_deg, s.encodings.iter().find(|e| e.encoding == encoding).unwrap().luminance))
        .collect()
}

#[test]
fn the_direction_study_finds_one_vector_exact_for_one_source_where_linear_l1_sh_is_not() {
    // Light from one small emitter: a single direction reconstructs any tilted normal; the
    // irradiance alone misses the tilt, and L1 SH's linear evaluation reads a point source at
    // (1 + 2 cos θ)/4 of its cosine (3/4 along the light), the ringing of a truncated expansion.
    let dir = tempfile::tempdir().unwrap();
    let path = normal_mapped_floor(dir.path(), [128, 128, 255]);
    let mut s = settings(Directional::Auto);
    s.direction_study = true;
    let b = bake_in_memory(&path, &s).unwrap();
    assert_eq!(b.direction_study.len(), bake::direction::STUDY_TILTS.len());
    assert!(b.direction_study[0].texels > 1000, "{} texels studied", b.direction_study[0].texels);
    let one = study_errors(&b, "one vector (luminance)");
    let flat = study_errors(&b, "irradiance only");
    let sh = study_errors(&b, "L1 SH per channel");
    eprintln!("one vector {one:?}\nirradiance only {flat:?}\nL1 SH {sh:?}");
    for ((&(tilt, o), &(_, f)), &(_, h)) in one.iter().zip(&flat).zip(&sh) {
        assert!(o < 0.01, "at {tilt}°: one vector off by {:.2} %", 100.0 * o);
        assert!(f > 0.05 && f > 10.0 * o, "at {tilt}°: the irradiance alone off by only {:.2} %", 100.0 * f);
        assert!(h > 0.1, "at {tilt}°: linear L1 SH off by only {:.2} %", 100.0 * h);
    }
}

#[test]
fn the_direction_study_finds_linear_l1_sh_exact_under_a_uniform_sky_and_one_vector_off_by_the_lune() {
    // Uniform light over the surface's hemisphere, seen by a normal tilted α: (1 + cos α)/2 of
    // the flat irradiance (the lune both hemispheres share). L1 SH of a hemisphere evaluates to
    // exactly that; one vector along the normal gives cos α, off by (1 − cos α)/(1 + cos α).
    let dir = tempfile::tempdir().unwrap();
    let (path, mut s) = plate_under_a_uniform_sky(dir.path());
    s.direction_study = true;
    let b = bake_in_memory(&path, &s).unwrap();
    let one = study_errors(&b, "one vector (luminance)");
    let sh = study_errors(&b, "L1 SH per channel");
    eprintln!("one vector {one:?}\nL1 SH {sh:?}");
    for (&(tilt, o), &(_, h)) in one.iter().zip(&sh) {
        let c = (tilt as f64).to_radians().cos();
        let expected = (1.0 - c) / (1.0 + c);
        assert!((o - expected).abs() < 0.005, "at {tilt}°: one vector off by {o:.4}, expected {expected:.4}");
        assert!(h < 0.005, "at {tilt}°: L1 SH off by {h:.4} under a uniform sky");
    }
}
