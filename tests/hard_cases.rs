//! Hard cases stay numerically stable: reflectance near and at 1, tiny and huge scales, surfaces
//! touching or nearly touching, degenerate triangles.

mod common;

use bake::{bake_in_memory, Baked, Settings};
use common::{mean_irradiance, Mat, SceneBuilder};
use glam::Vec3;
use std::f64::consts::PI;

fn settings(budget: u32, hemicube: u32) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = budget;
    s.hemicube_resolution = hemicube;
    s
}

fn all_finite(b: &Baked) -> bool {
    b.solution.irradiance.iter().chain(&b.solution.radiosity).all(|v| v.is_finite())
        && b.lightmaps.iter().all(|l| l.texels.iter().flatten().all(|x| x.is_finite()))
}

fn furnace(rho: f32) -> (Baked, f64) {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat { albedo: [rho; 3], emission: [1.0; 3], strength: 2.0 });
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 2);
    let path = sb.write(dir.path(), "furnace.gltf");
    let b = bake_in_memory(&path, &settings(1536, 16)).unwrap();
    let expected = PI * 2.0 / (1.0 - rho.min(1.0) as f64);
    let worst = b
        .solution
        .irradiance
        .iter()
        .flat_map(|h| h.to_array())
        .map(|c| (c as f64 - expected).abs() / expected)
        .fold(0.0, f64::max);
    (b, worst)
}

#[test]
fn white_furnace_at_rho_0_99_is_within_a_tenth_of_a_percent_in_few_sweeps() {
    let (b, worst) = furnace(0.99);
    eprintln!("rho 0.99: worst {worst:.2e}, {} sweeps", b.solution.sweeps);
    assert!(b.solution.converged && worst < 1e-3, "worst {worst}");
    // The plain iteration would need ln(1e-4)/ln(0.99) ≈ 900 sweeps.
    assert!(b.solution.sweeps < 100, "{} sweeps", b.solution.sweeps);
}

#[test]
fn white_furnace_at_rho_0_999_is_within_a_tenth_of_a_percent_in_few_sweeps() {
    let (b, worst) = furnace(0.999);
    eprintln!(
        "rho 0.999: worst {worst:.2e}, {} sweeps, {:?} {:?}",
        b.solution.sweeps, b.solution.note, b.report.solver
    );
    assert!(b.solution.converged && worst < 1e-3, "worst {worst}");
    assert!(b.solution.sweeps < 100, "{} sweeps (plain iteration ≈ 9200)", b.solution.sweeps);
}

#[test]
fn closed_scene_with_reflectance_one_stops_finite_and_unconverged_with_a_warning() {
    let (b, _) = furnace(1.0);
    assert!(!b.solution.converged);
    assert!(all_finite(&b));
    assert!(b.solution.sweeps < 1000, "stops early: {} sweeps", b.solution.sweeps);
    assert!(b.report.warnings.iter().any(|w| w.contains("no finite solution")), "{:?}", b.report.warnings);
    assert!(!b.report.solver.converged);
}

#[test]
fn reflectance_above_one_is_clamped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let light = sb.material(Mat::emitter(1.0, 0.0));
    let hot = sb.material(Mat::diffuse(1.5));
    sb.quad([Vec3::new(0., 0., 1.), Vec3::new(0., 1., 1.), Vec3::new(1., 1., 1.), Vec3::new(1., 0., 1.)], light, 1);
    sb.quad([Vec3::new(0., 0., 0.), Vec3::new(1., 0., 0.), Vec3::new(1., 1., 0.), Vec3::new(0., 1., 0.)], hot, 1);
    let path = sb.write(dir.path(), "hot.gltf");
    let b = bake_in_memory(&path, &settings(512, 8)).unwrap();
    assert!(
        b.report.warnings.iter().any(|w| w.contains("above 1") && w.contains("clamped")),
        "{:?}",
        b.report.warnings
    );
    assert!(b.texels.elements.iter().all(|e| e.albedo.max_element() <= 1.0));
}

/// A lit room (box with a ceiling light and a grey block on the floor) scaled by `s`.
fn room(s: f32) -> std::path::PathBuf {
    let dir = tempfile::tempdir().unwrap().keep();
    let mut sb = SceneBuilder::default();
    let wall = sb.material(Mat::diffuse(0.6));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    let block = sb.material(Mat::diffuse(0.3));
    sb.cube(Vec3::ZERO, Vec3::splat(s), wall, true, 2);
    let (a, b) = (0.4 * s, 0.6 * s);
    let y = 0.999 * s;
    sb.quad([Vec3::new(a, y, a), Vec3::new(b, y, a), Vec3::new(b, y, b), Vec3::new(a, y, b)], light, 1);
    sb.cube(Vec3::new(0.2 * s, 0.0, 0.2 * s), Vec3::new(0.4 * s, 0.3 * s, 0.4 * s), block, false, 1);
    sb.write(&dir, "room.gltf")
}

#[test]
fn the_same_room_at_scale_0_001_1_and_1000_gets_the_same_irradiance_within_one_percent() {
    let bakes: Vec<Baked> =
        [0.001f32, 1.0, 1000.0].iter().map(|&s| bake_in_memory(&room(s), &settings(2048, 16)).unwrap()).collect();
    for m in 0..3 {
        eprintln!(
            "material {m}: mean H {:?}, emitted {:?}",
            bakes.iter().map(|b| mean_irradiance(b, m)).collect::<Vec<_>>(),
            bakes
                .iter()
                .map(|b| (
                    b.report.escaped_fraction,
                    b.report.energy.absorbed_back_faces[0] / b.report.energy.emitted[0]
                ))
                .collect::<Vec<_>>()
        );
        let reference = mean_irradiance(&bakes[1], m);
        for b in [&bakes[0], &bakes[2]] {
            let h = mean_irradiance(b, m);
            assert!((h - reference).abs() < 0.01 * reference, "material {m}: {h} vs {reference} at scale 1");
        }
    }
    // The texel budget is relative: the same number of texels at every scale.
    assert_eq!(bakes[0].texels.elements.len(), bakes[1].texels.elements.len());
    assert_eq!(bakes[2].texels.elements.len(), bakes[1].texels.elements.len());
}

#[test]
fn receiver_a_ten_thousandth_from_an_emitter_stays_finite_and_balanced() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let light = sb.material(Mat::emitter(1.0, 0.0));
    let grey = sb.material(Mat::diffuse(0.5));
    // Emitter at z = 1e-4 facing down onto a receiver at z = 0 facing up.
    sb.quad(
        [Vec3::new(0., 0., 1e-4), Vec3::new(0., 1., 1e-4), Vec3::new(1., 1., 1e-4), Vec3::new(1., 0., 1e-4)],
        light,
        1,
    );
    sb.quad([Vec3::new(0., 0., 0.), Vec3::new(1., 0., 0.), Vec3::new(1., 1., 0.), Vec3::new(0., 1., 0.)], grey, 1);
    let path = sb.write(dir.path(), "contact.gltf");
    let b = bake_in_memory(&path, &settings(1024, 16)).unwrap();
    assert!(all_finite(&b));
    // Right under the emitter the receiver sees almost nothing else: H ≈ π·L (1 + ρ·…) bounded by
    // the closed-gap value πL/(1 − ρ·ρ_emitter) = πL.
    let centre = b
        .texels
        .elements
        .iter()
        .enumerate()
        .filter(|(_, e)| e.albedo.x > 0.0 && (e.position.x - 0.5).abs() < 0.2 && (e.position.y - 0.5).abs() < 0.2)
        .map(|(i, _)| b.solution.irradiance[i].x as f64)
        .collect::<Vec<_>>();
    assert!(!centre.is_empty());
    for h in centre {
        assert!((h - PI).abs() < 0.02 * PI, "H = {h} under a touching emitter (πL = {PI})");
    }
    assert!(b.report.energy.balance_error < 0.01, "{:?}", b.report.energy);
}

/// Two sealed rooms x ∈ [0, 1] and [1.01, 2.01] share a 1 cm wall; floor and ceiling are single
/// quads running under and over it; only the first room has a light.
fn two_rooms() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.7));
    let light = sb.material(Mat::emitter(20.0, 0.0));
    let v = Vec3::new;
    let (x1, x2, w) = (2.01f32, 1.0f32, 0.01f32);
    // Floor (up) and ceiling (down), both spanning the two rooms.
    sb.quad([v(0., 0., 0.), v(0., 0., 1.), v(x1, 0., 1.), v(x1, 0., 0.)], white, 8);
    sb.quad([v(0., 1., 0.), v(x1, 1., 0.), v(x1, 1., 1.), v(0., 1., 1.)], white, 8);
    // Outer walls, facing in.
    sb.quad([v(0., 0., 0.), v(0., 1., 0.), v(0., 1., 1.), v(0., 0., 1.)], white, 4);
    sb.quad([v(x1, 0., 0.), v(x1, 0., 1.), v(x1, 1., 1.), v(x1, 1., 0.)], white, 4);
    sb.quad([v(0., 0., 0.), v(x1, 0., 0.), v(x1, 1., 0.), v(0., 1., 0.)], white, 8);
    sb.quad([v(0., 0., 1.), v(0., 1., 1.), v(x1, 1., 1.), v(x1, 0., 1.)], white, 8);
    // The shared wall: a thin box from floor to ceiling.
    sb.cube(v(x2, 0., 0.), v(x2 + w, 1., 1.), white, false, 4);
    // The light, just under the ceiling of room 1.
    sb.quad([v(0.3, 0.99, 0.3), v(0.7, 0.99, 0.3), v(0.7, 0.99, 0.7), v(0.3, 0.99, 0.7)], light, 1);
    let p = sb.write(dir.path(), "rooms.gltf");
    (dir, p)
}

#[test]
fn light_does_not_leak_through_a_one_centimetre_wall_into_the_dark_room() {
    let (_dir, path) = two_rooms();
    let b = bake_in_memory(&path, &settings(16384, 16)).unwrap();
    let (mut lit, mut n_lit, mut worst_dark) = (0.0f64, 0usize, 0.0f64);
    let mut worst_at = Vec3::ZERO;
    for (i, e) in b.texels.elements.iter().enumerate() {
        let h = b.solution.irradiance[i].x as f64;
        if e.position.x < 1.0 - 1e-4 {
            lit += h;
            n_lit += 1;
        } else if e.position.x > 1.01 + 1e-4 && h > worst_dark {
            worst_dark = h;
            worst_at = e.position;
        }
    }
    let mean_lit = lit / n_lit as f64;
    if std::env::var_os("BAKE_DEBUG_LEAK").is_some() {
        let (i, _) = b.texels.elements.iter().enumerate().find(|(_, e)| e.position == worst_at).unwrap();
        for (p, w) in b.rows.row(i).into_iter().flatten() {
            let p = p as usize;
            let els = &b.texels.patch_elements[b.texels.patch_start[p] as usize..b.texels.patch_start[p + 1] as usize];
            let bsum: f32 = els.iter().map(|&e| b.solution.radiosity[e as usize].x).sum();
            if bsum > 0.5 {
                eprintln!(
                    "  patch {p} w {} B {:?} at {:?}",
                    w,
                    els.iter().map(|&e| b.solution.radiosity[e as usize].x).collect::<Vec<_>>(),
                    els.iter().map(|&e| b.texels.elements[e as usize].position).collect::<Vec<_>>()
                );
            }
        }
    }
    eprintln!("lit room mean H {mean_lit}, darkest room's brightest texel {worst_dark} at {worst_at:?}");
    assert!(
        worst_dark < 0.01 * mean_lit,
        "dark room texel at {worst_at:?} has H {worst_dark} ({:.2} % of the lit mean)",
        100.0 * worst_dark / mean_lit
    );
}

#[test]
fn touching_overlapping_and_degenerate_geometry_bakes_finite_balanced_and_without_black_contact_lines() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.6));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    let v = Vec3::new;
    // A closed room; the floor is a big quad with two small ones beside it (T-junctions).
    sb.cube(v(0., 0., 0.), v(2., 1., 1.), white, true, 1);
    sb.quad([v(0.2, 1e-6, 0.2), v(0.2, 1e-6, 0.8), v(0.8, 1e-6, 0.8), v(0.8, 1e-6, 0.2)], white, 3);
    sb.quad([v(0.8, 1e-6, 0.2), v(0.8, 1e-6, 0.5), v(1.1, 1e-6, 0.5), v(1.1, 1e-6, 0.2)], white, 1);
    sb.quad([v(0.8, 1e-6, 0.5), v(0.8, 1e-6, 0.8), v(1.1, 1e-6, 0.8), v(1.1, 1e-6, 0.5)], white, 1);
    // A coplanar duplicate of one tile, and an exact duplicate of the room's back wall.
    sb.quad([v(0.8, 1e-6, 0.2), v(0.8, 1e-6, 0.5), v(1.1, 1e-6, 0.5), v(1.1, 1e-6, 0.2)], white, 1);
    sb.quad([v(0., 0., 1.), v(0., 1., 1.), v(2., 1., 1.), v(2., 0., 1.)], white, 1);
    // A wall standing on the floor (touching along an edge), facing -x.
    sb.quad([v(1.5, 0., 0.2), v(1.5, 0., 0.8), v(1.5, 0.6, 0.8), v(1.5, 0.6, 0.2)], white, 2);
    // Needle and zero-area triangles.
    sb.triangle([v(0.3, 0.3, 0.5), v(0.9, 0.3, 0.5), v(0.6, 0.300001, 0.5)], white);
    sb.triangle([v(0.3, 0.4, 0.5), v(0.3, 0.4, 0.5), v(0.6, 0.4, 0.5)], white);
    sb.triangle([v(0.3, 0.5, 0.5), v(0.6, 0.5, 0.5), v(0.9, 0.5, 0.5)], white);
    sb.quad([v(0.8, 0.99, 0.3), v(1.2, 0.99, 0.3), v(1.2, 0.99, 0.7), v(0.8, 0.99, 0.7)], light, 1);
    let path = sb.write(dir.path(), "messy.gltf");
    let b = bake_in_memory(&path, &settings(8192, 16)).unwrap();
    assert!(all_finite(&b));
    assert!(b.report.energy.balance_error < 0.01, "{:?}", b.report.energy);
    // Floor texels right in front of the standing wall (x ∈ [1.4, 1.5)) against those a little
    // farther (x ∈ [1.2, 1.3)): darker from the wall's occlusion, never black.
    let floor = |lo: f32, hi: f32| {
        let v: Vec<f32> = b
            .texels
            .elements
            .iter()
            .enumerate()
            .filter(|(_, e)| {
                e.position.y == 0.0
                    && e.face_normal.y > 0.9
                    && e.position.x >= lo
                    && e.position.x < hi
                    && (e.position.z - 0.5).abs() < 0.25
            })
            .map(|(i, _)| b.solution.irradiance[i].x)
            .collect();
        assert!(!v.is_empty());
        (v.iter().copied().fold(f32::INFINITY, f32::min), v.iter().sum::<f32>() / v.len() as f32)
    };
    let (near_min, _) = floor(1.4, 1.5);
    let (_, far_mean) = floor(1.2, 1.3);
    eprintln!("floor at the wall: min {near_min}; a little farther: mean {far_mean}");
    assert!(near_min > 0.3 * far_mean, "black line along the wall's base: {near_min} vs {far_mean}");
}

#[test]
fn floor_texels_under_a_standing_block_are_filled_from_their_valid_neighbours() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.6));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    let v = Vec3::new;
    sb.cube(v(0., 0., 0.), v(2., 1., 2.), white, true, 1);
    sb.cube(v(0.6, 0., 0.6), v(1.4, 0.4, 1.4), white, false, 1);
    sb.quad([v(0.8, 0.99, 0.8), v(1.2, 0.99, 0.8), v(1.2, 0.99, 1.2), v(0.8, 0.99, 1.2)], light, 1);
    let path = sb.write(dir.path(), "block.gltf");
    let b = bake_in_memory(&path, &settings(8192, 16)).unwrap();
    let floor: Vec<usize> = (0..b.texels.elements.len())
        .filter(|&i| b.texels.elements[i].position.y == 0.0 && b.texels.elements[i].face_normal.y > 0.9)
        .collect();
    let inside: Vec<usize> = floor.iter().copied().filter(|&i| b.rows.absorbed_unmapped[i] > 0.5).collect();
    assert!(!inside.is_empty(), "the block hides floor texels");
    let visible_mean =
        floor.iter().filter(|&&i| b.rows.absorbed_unmapped[i] < 0.1).map(|&i| b.solution.irradiance[i].x).sum::<f32>()
            / floor.iter().filter(|&&i| b.rows.absorbed_unmapped[i] < 0.1).count() as f32;
    let mut darkest = f32::INFINITY;
    for &i in &inside {
        let e = &b.texels.elements[i];
        let lm = &b.lightmaps[e.atlas as usize];
        let value = lm.texels[(e.y * lm.width + e.x) as usize][0];
        // Their own gather saw only the block's inside; the image holds their neighbours' light.
        assert!(b.solution.irradiance[i].x < 0.5 * visible_mean);
        darkest = darkest.min(value);
    }
    eprintln!("{} texels inside the block; darkest filled {darkest}, visible floor mean {visible_mean}", inside.len());
    assert!(
        darkest > 0.2 * visible_mean,
        "a texel under the block stays dark in the image: {darkest} vs {visible_mean}"
    );
    assert!(
        b.report.notes.iter().any(|w| w.contains("inside geometry"))
            && !b.report.warnings.iter().any(|w| w.contains("inside geometry"))
    );
}

/// Bilinear read of a lightmap at a glTF UV (v down, texel centres at half-integers).
fn bilinear(lm: &bake::lightmap::Lightmap, uv: glam::Vec2) -> f32 {
    let (w, h) = (lm.width as i64, lm.height as i64);
    let (x, y) = (uv.x * w as f32 - 0.5, uv.y * h as f32 - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let at = |xi: i64, yi: i64| lm.texels[(yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)) as usize][0];
    let (x0, y0) = (x0 as i64, y0 as i64);
    (at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx) * (1.0 - fy)
        + (at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx) * fy
}

/// A sphere lit by one square light above it, under a faint sky (so every texel has light); baked
/// once for the tests that read it.
fn lit_sphere() -> &'static Baked {
    static BAKED: std::sync::OnceLock<Baked> = std::sync::OnceLock::new();
    BAKED.get_or_init(bake_lit_sphere)
}

fn bake_lit_sphere() -> Baked {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.5));
    let light = sb.material(Mat::emitter(10.0, 0.0));
    let v = Vec3::new;
    sb.sphere(Vec3::ZERO, 1.0, grey, 48);
    sb.quad([v(-2., 3., -2.), v(-2., 3., 2.), v(2., 3., 2.), v(2., 3., -2.)], light, 1);
    let path = sb.write(dir.path(), "sphere.gltf");
    let mut s = settings(8192, 16);
    s.sky = [0.2; 3];
    bake_in_memory(&path, &s).unwrap()
}

#[test]
fn lightmap_texels_on_both_sides_of_a_uv_seam_agree_on_a_lit_sphere() {
    let b = lit_sphere();
    let inst = b.scene.instances.iter().position(|i| i.material == 0).unwrap();
    let uv = &b.unwrap.uvs[inst];
    let lm = &b.lightmaps[b.unwrap.atlas_of_instance[inst]];
    // Edges by their two instance vertices → (triangle, its two output vertices in that order).
    type Sides = Vec<(usize, u32, u32)>;
    let mut edges: std::collections::HashMap<(u32, u32), Sides> = Default::default();
    for t in 0..uv.indices.len() / 3 {
        for k in 0..3 {
            let (oa, ob) = (uv.indices[3 * t + k], uv.indices[3 * t + (k + 1) % 3]);
            let (va, vb) = (uv.xref[oa as usize], uv.xref[ob as usize]);
            let key = (va.min(vb), va.max(vb));
            let (oa, ob) = if va < vb { (oa, ob) } else { (ob, oa) };
            edges.entry(key).or_default().push((t, oa, ob));
        }
    }
    let peak = b.lightmaps[b.unwrap.atlas_of_instance[inst]].texels.iter().map(|t| t[0]).fold(0.0, f32::max);
    let (mut seams, mut worst, mut diffs) = (0, 0.0f32, Vec::new());
    for sides in edges.values().filter(|s| s.len() == 2) {
        let [(t1, a1, b1), (t2, a2, b2)] = [sides[0], sides[1]];
        if uv.chart[t1] == uv.chart[t2] {
            continue;
        }
        seams += 1;
        for f in [0.25f32, 0.5, 0.75] {
            let p1 = uv.uv[a1 as usize].lerp(uv.uv[b1 as usize], f);
            let p2 = uv.uv[a2 as usize].lerp(uv.uv[b2 as usize], f);
            let (h1, h2) = (bilinear(lm, p1), bilinear(lm, p2));
            let d = (h1 - h2).abs() / peak;
            diffs.push(d);
            worst = worst.max(d);
        }
    }
    diffs.sort_by(f32::total_cmp);
    let median = diffs[diffs.len() / 2];
    eprintln!("{seams} seam edges; |difference| / peak irradiance: median {median:.4}, worst {worst:.4}");
    assert!(seams > 10, "the sphere's atlas has seams");
    assert!(median < 0.005 && worst < 0.03, "median {median}, worst {worst}");
}

#[test]
fn bilinear_filtering_and_mip_level_one_never_read_an_empty_texel() {
    let b = lit_sphere();
    for lm in &b.lightmaps {
        let (w, h) = (lm.width as i64, lm.height as i64);
        // Every covered texel has light here, so an exact zero is a texel nothing wrote.
        assert!(lm.texels.iter().zip(&lm.covered).all(|(t, &c)| !c || t[0] > 0.0));
        // Mip level 1 averages 2×2 blocks, and a bilinear read there touches the neighbouring
        // blocks: every texel within 3 of a covered one is read by some filtered lookup of the chart.
        for y in 0..h {
            for x in 0..w {
                if !lm.covered[(y * w + x) as usize] {
                    continue;
                }
                for dy in -3..=3 {
                    for dx in -3..=3 {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx >= 0 && yy >= 0 && xx < w && yy < h {
                            assert!(
                                lm.texels[(yy * w + xx) as usize][0] > 0.0,
                                "empty texel ({xx}, {yy}) next to ({x}, {y})"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn floor_texels_half_under_bars_sample_and_count_only_their_open_part() {
    // A 2 × 2 m floor under a uniform sky with three bars of 7 × 5 cm lying across it. At 28
    // texels per metre the floor's texel centres lie at x = −1 + k/28: a bar starting a quarter texel
    // past one (1.96 texels wide) leaves the texels under its edges 3/4 and 0.29 open.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.5));
    let bar = sb.material(Mat::diffuse(0.5));
    let v = Vec3::new;
    sb.quad([v(-1., 0., -1.), v(-1., 0., 1.), v(1., 0., 1.), v(1., 0., -1.)], floor, 1);
    let bars = [14.25f32, 29.25, 41.25].map(|k| -1.0 + k / 28.0);
    for &x in &bars {
        sb.cube(v(x, 0., -0.8), v(x + 0.07, 0.05, 0.8), bar, false, 1);
    }
    let path = sb.write(dir.path(), "bars.gltf");
    let mut s = settings(4096, 16);
    s.unwrap.texels_per_unit = Some(28.0);
    s.sky = [1.0; 3];
    // The rasterizer's own handling of texels under a standing object, as a floor gets it whose
    // lightmap UVs are kept or which is not cut: cut along the bars' feet (tests/contacts.rs), the
    // floor under them is a chart of its own and no texel straddles them.
    s.unwrap.contact_cuts = bake::settings::ContactCuts::Off;
    let b = bake_in_memory(&path, &s).unwrap();
    assert!(b.report.energy.balance_error < 0.005, "{:?}", b.report.energy);
    let under = |p: Vec3| p.z.abs() < 0.8 && bars.iter().any(|&x| p.x > x && p.x < x + 0.07);
    let open_mean = mean_irradiance(&b, floor);
    let (mut cut, mut wholly) = (0, 0);
    let mut halved = 0;
    for (i, e) in b.texels.elements.iter().enumerate() {
        let inst = &b.scene.instances[e.instance as usize];
        if inst.material != floor {
            continue;
        }
        // The texel's corners on the floor's plane (one flat chart: one affine map for both
        // triangles).
        let atlas = &b.unwrap.atlases[e.atlas as usize];
        let size = glam::Vec2::new(atlas.width as f32, atlas.height as f32);
        let uv = b.unwrap.uvs[e.instance as usize].corners(e.triangle as usize).map(|c| c * size);
        let p = inst.triangle(e.triangle as usize);
        let world = |q: glam::Vec2| {
            let w = bake::raster::barycentric_unclamped(uv, q).unwrap();
            p[0] * w.x + p[1] * w.y + p[2] * w.z
        };
        // The texel's open share, from 16 × 16 points, and its whole area on the plane.
        let open_share = (0..256)
            .filter(|k| {
                let q = glam::Vec2::new(
                    e.x as f32 + ((k % 16) as f32 + 0.5) / 16.0,
                    e.y as f32 + ((k / 16) as f32 + 0.5) / 16.0,
                );
                !under(world(q))
            })
            .count() as f64
            / 256.0;
        let o = world(glam::Vec2::new(e.x as f32, e.y as f32));
        let texel_area = ((world(glam::Vec2::new(e.x as f32 + 1.0, e.y as f32)) - o)
            .cross(world(glam::Vec2::new(e.x as f32, e.y as f32 + 1.0)) - o)
            .length()) as f64;
        let h = b.solution.irradiance[i].x as f64;
        if open_share == 0.0 {
            wholly += 1;
        } else if (0.25..1.0).contains(&open_share) {
            // Cut by a bar's edge, a quarter or more of it open (the 4 × 4 probe grid then has an
            // open point): it samples its open part, lit by the sky on its open side (a point at
            // a bar's foot keeps a tenth of the floor's mean or more; one inside a bar gathers
            // under 1 %), and counts only that part's area, to the probe grid's 1/8 of a texel
            // per edge.
            cut += 1;
            assert!(!under(e.position), "texel at {:?} ({open_share:.2} open) samples under a bar", e.position);
            assert!(h > 0.1 * open_mean, "cut texel at {:?}: {h} against the floor's mean {open_mean}", e.position);
            if open_share <= 0.75 {
                halved += 1;
            }
            let want = open_share * texel_area;
            assert!(
                (e.area as f64 - want).abs() <= 0.2 * texel_area,
                "texel at {:?}: area {} for an open part of {want}",
                e.position,
                e.area
            );
        }
    }
    assert!(cut >= 50 && wholly > 0, "{cut} cut texels, {wholly} wholly under");
    // Texels cut near their middle are among them: they count well under a texel's area.
    assert!(halved > 0, "no texel cut between a quarter and three quarters open");
}

#[test]
fn ground_seen_past_the_backs_of_walls_keeps_its_own_sky_light() {
    // A 1 × 1 m black floor at the bottom of a 2 m shaft whose four sides are the backs of
    // inward-facing boxes (the outside of a level's shell looks like this): from the floor most of
    // the hemisphere meets back faces, which absorb, and only the opening above lets the sky in.
    // Such a texel is not inside anything: its light is π·L times the opening's form factor, and
    // the lightmap holds that, not a fill from its neighbours.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let grey = sb.material(Mat::diffuse(0.5));
    let v = Vec3::new;
    // The floor runs on under the fourth box, lifted 5 cm, out into the open, where it is lit by
    // the sky over half its hemisphere: a fill from neighbours would bring that light in.
    sb.quad([v(-0.5, 0., -0.5), v(-0.5, 0., 2.5), v(0.5, 0., 2.5), v(0.5, 0., -0.5)], black, 1);
    sb.cube(v(-1.5, 0., -1.5), v(-0.5, 2., 1.5), grey, true, 1);
    sb.cube(v(0.5, 0., -1.5), v(1.5, 2., 1.5), grey, true, 1);
    sb.cube(v(-0.5, 0., -1.5), v(0.5, 2., -0.5), grey, true, 1);
    sb.cube(v(-0.5, 0.05, 0.5), v(0.5, 2., 1.5), grey, true, 1);
    let path = sb.write(dir.path(), "shaft.gltf");
    let mut s = settings(8192, 32);
    s.sky = [1.0; 3];
    let b = bake_in_memory(&path, &s).unwrap();
    let opening = [v(-0.5, 2., -0.5), v(0.5, 2., -0.5), v(0.5, 2., 0.5), v(-0.5, 2., 0.5)];
    let floor: Vec<usize> = (0..b.texels.elements.len())
        .filter(|&i| {
            let e = &b.texels.elements[i];
            // The shaft's far half, which hardly sees out under the lifted box.
            let in_shaft = e.position.x.abs() < 0.5 && e.position.z > -0.5 && e.position.z < 0.0;
            in_shaft && e.position.y == 0.0 && e.face_normal.y > 0.9 && !e.straddles
        })
        .collect();
    assert!(floor.len() > 10, "{} floor texels", floor.len());
    let (mut sum_bake, mut sum_exact, mut worst) = (0.0, 0.0, 0.0f64);
    for &i in &floor {
        let e = &b.texels.elements[i];
        assert!(
            b.rows.absorbed_unmapped[i] > 0.5,
            "texel {i} at {} sees few back faces ({} lost, {} escaped): the scene tests nothing",
            e.position,
            b.rows.absorbed_unmapped[i],
            b.rows.escaped[i]
        );
        let exact = PI * common::point_to_polygon(e.position, Vec3::Y, &opening);
        let lm = &b.lightmaps[e.atlas as usize];
        let written = lm.texels[(e.y * lm.width + e.x) as usize][0] as f64;
        assert_eq!(written, b.solution.irradiance[i].x as f64, "texel {i} at {} holds another's light", e.position);
        sum_bake += written;
        sum_exact += exact;
        worst = worst.max((written - exact).abs() / exact);
    }
    eprintln!(
        "{} floor texels: mean {:.4} against {:.4}, worst {:.1} %",
        floor.len(),
        sum_bake / floor.len() as f64,
        sum_exact / floor.len() as f64,
        100.0 * worst
    );
    assert!((sum_bake / sum_exact - 1.0).abs() < 0.03, "mean {sum_bake} against {sum_exact}");
    assert!(worst < 0.15, "a floor texel is {:.1} % off π·L·F", 100.0 * worst);
}
