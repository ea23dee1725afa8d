//! Physical facts the bake must reproduce: closed-form answers of radiosity.

mod common;

use bake::{bake_in_memory, Settings};
use common::{mean_irradiance, point_to_polygon, Mat, SceneBuilder};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

fn settings(budget: u32, hemicube: u32) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = budget;
    s.hemicube_resolution = hemicube;
    s
}

fn furnace(rho: f32) {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let l = 2.0f32;
    let m = sb.material(Mat::emitter(l, rho));
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 2);
    let path = sb.write(dir.path(), "furnace.gltf");
    let b = bake_in_memory(&path, &settings(1536, 16)).unwrap();
    let expected = PI * l as f64 / (1.0 - rho as f64);
    let mut worst = 0.0f64;
    for h in &b.solution.irradiance {
        for c in h.to_array() {
            worst = worst.max((c as f64 - expected).abs() / expected);
        }
    }
    eprintln!("furnace rho {rho}: worst {worst:.2e} sweeps {} elements {}", b.solution.sweeps, b.texels.elements.len());
    assert!(b.solution.converged, "solver did not converge: {:?}", b.report.solver);
    assert!(worst < 1e-3, "rho {rho}: worst texel off by {:.4} % (expected H = {expected})", worst * 100.0);
}

#[test]
fn white_furnace_irradiance_is_pi_l_over_one_minus_rho_at_rho_0_5() {
    furnace(0.5);
}

#[test]
fn white_furnace_irradiance_is_pi_l_over_one_minus_rho_at_rho_0_9() {
    furnace(0.9);
}

/// A black receiver (unit square at z = 0, facing +z) under one emitting unit square.
fn plate_scene(perpendicular: bool) -> (tempfile::TempDir, std::path::PathBuf, Vec<Vec3>) {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let light = sb.material(Mat::emitter(1.0, 0.0));
    sb.quad([Vec3::new(0., 0., 0.), Vec3::new(1., 0., 0.), Vec3::new(1., 1., 0.), Vec3::new(0., 1., 0.)], black, 1);
    let emitter = if perpendicular {
        // The plane x = 0, facing +x, sharing the receiver's edge x = 0.
        vec![Vec3::new(0., 0., 0.), Vec3::new(0., 1., 0.), Vec3::new(0., 1., 1.), Vec3::new(0., 0., 1.)]
    } else {
        // z = 1, facing −z.
        vec![Vec3::new(0., 0., 1.), Vec3::new(0., 1., 1.), Vec3::new(1., 1., 1.), Vec3::new(1., 0., 1.)]
    };
    sb.quad([emitter[0], emitter[1], emitter[2], emitter[3]], light, 1);
    let p = sb.write(dir.path(), "plates.gltf");
    (dir, p, emitter)
}

fn check_plates(perpendicular: bool, f_analytic: f64) {
    let (_dir, path, emitter) = plate_scene(perpendicular);
    let b = bake_in_memory(&path, &settings(2048, 64)).unwrap();
    // Material 0 is the receiver.
    let mean = mean_irradiance(&b, 0);
    let expected = PI * f_analytic;
    assert!((mean - expected).abs() / expected < 5e-3, "mean H {mean} vs πLF = {expected}");
    // Each texel against Lambert's formula at its sample point.
    let mut worst = 0.0f64;
    for (i, e) in b.texels.elements.iter().enumerate() {
        if b.scene.instances[e.instance as usize].material != 0 {
            continue;
        }
        let f = point_to_polygon(e.position, e.face_normal, &emitter);
        let err = (b.solution.irradiance[i].x as f64 - PI * f).abs() / (PI * f_analytic);
        worst = worst.max(err);
    }
    eprintln!(
        "plates perp={perpendicular}: mean {mean} expected {expected} worst {worst:.4} elements {}",
        b.texels.elements.len()
    );
    // Stated per-texel tolerance at hemicube resolution 64: 3 % of the mean irradiance.
    assert!(worst < 0.03, "worst texel deviates {:.2} % of the mean from Lambert's formula", worst * 100.0);
}

#[test]
fn parallel_unit_squares_at_distance_one_exchange_form_factor_0_199825() {
    check_plates(false, 0.199825);
}

#[test]
fn perpendicular_unit_squares_sharing_an_edge_exchange_form_factor_0_200044() {
    check_plates(true, 0.200044);
}

#[test]
fn lambert_contour_formula_reproduces_the_unit_disc_like_limit() {
    // Sanity of the reference itself: a huge square right above a point gives F → 1.
    let big =
        [Vec3::new(-1e4, -1e4, 1.0), Vec3::new(1e4, -1e4, 1.0), Vec3::new(1e4, 1e4, 1.0), Vec3::new(-1e4, 1e4, 1.0)];
    let f = point_to_polygon(Vec3::ZERO, Vec3::Z, &big);
    assert!((f - 1.0).abs() < 1e-3, "{f}");
}

#[test]
fn open_plate_under_a_uniform_sky_receives_pi_times_the_sky_radiance() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.5));
    sb.quad([Vec3::new(0., 0., 0.), Vec3::new(1., 0., 0.), Vec3::new(1., 1., 0.), Vec3::new(0., 1., 0.)], grey, 1);
    let path = sb.write(dir.path(), "plate.gltf");
    let mut s = settings(256, 8);
    s.sky = [0.5, 1.0, 2.0];
    let b = bake_in_memory(&path, &s).unwrap();
    for h in &b.solution.irradiance {
        for (c, l) in h.to_array().iter().zip(s.sky) {
            assert!((*c as f64 - PI * l as f64).abs() < 1e-5 * PI * l as f64, "{h:?}");
        }
    }
    // Everything that arrives is absorbed or leaves again: the audit balances.
    assert!(b.report.energy.balance_error < 1e-5, "{:?}", b.report.energy);
}

#[test]
fn closed_box_sees_none_of_the_sky() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat::emitter(1.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 1);
    let path = sb.write(dir.path(), "box.gltf");
    let mut s = settings(384, 8);
    let dark = bake_in_memory(&path, &s).unwrap();
    s.sky = [100.0; 3];
    let sky = bake_in_memory(&path, &s).unwrap();
    assert_eq!(dark.solution.irradiance, sky.solution.irradiance);
    assert_eq!(sky.report.energy.sky, [0.0; 3]);
}

/// Writes an equirectangular sky whose radiance depends on the direction's height y = cos θ.
fn write_sky(path: &std::path::Path, radiance: impl Fn(f32) -> [f32; 3]) {
    let (w, h) = (256u32, 128u32);
    let texels = (0..w * h)
        .map(|i| {
            let theta = ((i / w) as f32 + 0.5) / h as f32 * std::f32::consts::PI;
            radiance(theta.cos())
        })
        .collect();
    let lm = bake::lightmap::Lightmap { width: w, height: h, texels, covered: vec![true; (w * h) as usize] };
    bake::lightmap::write_exr(&lm, path).unwrap();
}

/// An upward and a downward facing unit plate, a metre apart, in open space.
fn plates_up_and_down(dir: &std::path::Path) -> std::path::PathBuf {
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.5));
    let v = Vec3::new;
    sb.quad([v(0., 0., 0.), v(0., 0., 1.), v(1., 0., 1.), v(1., 0., 0.)], grey, 1);
    sb.quad([v(0., -1., 0.), v(1., -1., 0.), v(1., -1., 1.), v(0., -1., 1.)], grey, 1);
    sb.write(dir, "plates.gltf")
}

#[test]
fn a_uniform_sky_map_lights_like_the_uniform_sky_of_the_same_radiance() {
    let dir = tempfile::tempdir().unwrap();
    let path = plates_up_and_down(dir.path());
    let exr = dir.path().join("sky.exr");
    write_sky(&exr, |_| [0.5, 1.0, 2.0]);
    let mut s = settings(256, 8);
    s.sky = [0.5, 1.0, 2.0];
    let uniform = bake_in_memory(&path, &s).unwrap();
    s.sky = [0.0; 3];
    s.sky_map = Some(exr);
    let mapped = bake_in_memory(&path, &s).unwrap();
    for (a, b) in mapped.solution.irradiance.iter().zip(&uniform.solution.irradiance) {
        assert!((*a - *b).abs().max_element() <= 1e-5 * b.max_element(), "{a} vs {b}");
    }
    assert!(mapped.report.energy.balance_error < 1e-5);
}

#[test]
fn a_sky_map_bright_above_gives_two_thirds_pi_l_upward_and_nothing_downward() {
    // L(θ) = L0·cos θ above the horizon, black below: an upward plate gets ∫ L0 cos²θ dω = 2π·L0/3.
    let dir = tempfile::tempdir().unwrap();
    let path = plates_up_and_down(dir.path());
    let exr = dir.path().join("sky.exr");
    write_sky(&exr, |y| [3.0 * y.max(0.0); 3]);
    let mut s = settings(256, 16);
    s.sky_map = Some(exr);
    let b = bake_in_memory(&path, &s).unwrap();
    let want = 2.0 * PI * 3.0 / 3.0;
    let (mut up, mut down) = (Vec::new(), Vec::new());
    for (e, h) in b.texels.elements.iter().zip(&b.solution.irradiance) {
        if e.face_normal.y > 0.5 {
            up.push(h.x as f64)
        } else {
            down.push(h.x as f64)
        }
    }
    let worst_up = up.iter().map(|h| (h - want).abs() / want).fold(0.0, f64::max);
    let brightest_down = down.iter().cloned().fold(0.0, f64::max);
    eprintln!("upward plate worst {worst_up:.2e} off 2πL0/3; downward plate at most {brightest_down:.2e}");
    assert!(worst_up < 0.01, "{worst_up}");
    assert!(brightest_down < 1e-3 * want, "{brightest_down}");
}

/// A pane's base colour and transmission factor, and the transmittance they make per channel.
const PANE_BASE: [f32; 3] = [1.0, 0.5, 0.25];
const PANE_FACTOR: f32 = 0.8;

fn pane_tau() -> [f64; 3] {
    PANE_BASE.map(|c| (c * PANE_FACTOR) as f64)
}

/// Material `m` made a pane: KHR_materials_transmission with PANE_FACTOR over PANE_BASE.
fn pane(sb: &mut SceneBuilder) -> usize {
    let m = sb.material(Mat { albedo: PANE_BASE, emission: [0.0; 3], strength: 1.0 });
    sb.transmission(m, PANE_FACTOR);
    m
}

/// A pane over z = 0.5 beyond the unit square on every side, facing +z. Its diagonal is not the
/// square's: rays between two texel grids symmetric about x = y would cross x = y exactly where
/// the two triangles of a pane along it meet, and the ray–triangle test is not watertight there.
fn pane_over_the_unit_square(sb: &mut SceneBuilder, glass: usize) {
    let v = Vec3::new;
    sb.quad([v(-0.93, -1.07, 0.5), v(2.11, -1.07, 0.5), v(2.11, 1.96, 0.5), v(-0.93, 1.96, 0.5)], glass, 1);
}

/// The parallel plates of [`check_plates`] with a pane halfway between them, facing the emitter:
/// everything the receiver sees of the emitter it sees through the pane.
fn check_plates_through_a_pane(sample_emitters: bool) {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let light = sb.material(Mat::emitter(1.0, 0.0));
    let glass = pane(&mut sb);
    let v = Vec3::new;
    sb.quad([v(0., 0., 0.), v(1., 0., 0.), v(1., 1., 0.), v(0., 1., 0.)], black, 1);
    let emitter = [v(0., 0., 1.), v(0., 1., 1.), v(1., 1., 1.), v(1., 0., 1.)];
    sb.quad(emitter, light, 1);
    pane_over_the_unit_square(&mut sb, glass);
    let path = sb.write(dir.path(), "pane.gltf");
    let mut s = settings(4096, 64);
    if !sample_emitters {
        s.emitter_sampling = bake::EmitterSampling::Off;
    }
    let b = bake_in_memory(&path, &s).unwrap();
    let tau = pane_tau();
    let f_analytic = 0.199825;
    let mut worst = 0.0f64;
    let (mut sum, mut area) = (DVec3::ZERO, 0.0);
    for (i, e) in b.texels.elements.iter().enumerate() {
        if b.scene.instances[e.instance as usize].material != 0 {
            continue;
        }
        let h = b.solution.irradiance[i].as_dvec3();
        sum += h * e.area as f64;
        area += e.area as f64;
        let f = point_to_polygon(e.position, e.face_normal, &emitter);
        for (c, t) in h.to_array().iter().zip(tau) {
            worst = worst.max((c - t * PI * f).abs() / (t * PI * f_analytic));
        }
    }
    let mean = sum / area;
    let balance = b.report.energy.balance_error;
    eprintln!(
        "plates through a pane (sampling {sample_emitters}): mean {mean:?}, worst {worst:.4}, balance {balance:.2e}"
    );
    for (c, t) in mean.to_array().iter().zip(tau) {
        let expected = t * PI * f_analytic;
        assert!((c - expected).abs() / expected < 5e-3, "mean H {mean:?} vs τ·πLF = {expected} (τ {t})");
    }
    // The plates' own per-texel tolerance at hemicube resolution 64.
    assert!(worst < 0.03, "worst texel deviates {:.2} % of the mean from τ × Lambert's formula", worst * 100.0);
    let energy = &b.report.energy;
    assert!(energy.balance_error < 5e-3, "the audit does not balance: {energy:?}");
}

#[test]
fn a_pane_between_an_emitter_and_a_wall_passes_transmission_times_base_colour_per_channel() {
    check_plates_through_a_pane(true);
}

#[test]
fn a_pane_between_an_emitter_and_a_wall_passes_its_share_through_the_hemicube_too() {
    check_plates_through_a_pane(false);
}

#[test]
fn a_directional_light_through_a_pane_arrives_dimmed_by_its_transmittance() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let glass = pane(&mut sb);
    let v = Vec3::new;
    sb.quad([v(0., 0., 0.), v(1., 0., 0.), v(1., 1., 0.), v(0., 1., 0.)], black, 1);
    pane_over_the_unit_square(&mut sb, glass);
    // Straight down (lights shine along their node's −Z).
    sb.light(serde_json::json!({"type": "directional", "intensity": 100.0}), v(0., 0., 5.), glam::Quat::IDENTITY);
    let path = sb.write(dir.path(), "sunlit_pane.gltf");
    let b = bake_in_memory(&path, &settings(1024, 16)).unwrap();
    let tau = pane_tau();
    let mut floor = 0;
    for (i, e) in b.texels.elements.iter().enumerate() {
        let h = b.solution.irradiance[i].as_dvec3();
        let expected: [f64; 3] = if b.scene.instances[e.instance as usize].material == 0 {
            floor += 1;
            tau.map(|t| 100.0 * t)
        } else {
            // The pane itself is lit in full from above.
            [100.0; 3]
        };
        for (c, x) in h.to_array().iter().zip(expected) {
            assert!((c - x).abs() <= 1e-5 * x, "texel {i} at {:?}: {h:?}, expected {expected:?}", e.position);
        }
    }
    assert!(floor > 0);
}

#[test]
fn a_floor_inside_a_glass_box_sees_the_sky_through_it_and_the_audit_balances() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let glass = pane(&mut sb);
    let v = Vec3::new;
    sb.quad([v(-0.5, -0.5, 0.1), v(0.5, -0.5, 0.1), v(0.5, 0.5, 0.1), v(-0.5, 0.5, 0.1)], black, 1);
    // Facing out: the floor sees the backs of its faces, the sky their fronts.
    sb.cube(v(-1., -1., 0.), v(1., 1., 1.), glass, false, 1);
    let path = sb.write(dir.path(), "glass_box.gltf");
    let mut s = settings(2048, 16);
    s.sky = [1.0, 2.0, 4.0];
    let b = bake_in_memory(&path, &s).unwrap();
    let tau = pane_tau();
    let mut floor = 0;
    for (i, e) in b.texels.elements.iter().enumerate() {
        if b.scene.instances[e.instance as usize].material != 0 {
            continue;
        }
        floor += 1;
        let h = b.solution.irradiance[i].as_dvec3();
        for ((c, t), l) in h.to_array().iter().zip(tau).zip(s.sky) {
            let expected = PI * l as f64 * t;
            assert!((c - expected).abs() <= 1e-5 * expected, "floor texel {i}: {h:?}, expected π·L·τ");
        }
    }
    assert!(floor > 0);
    // The sky the box passes on is counted again on the floor; the audit takes it off once.
    let energy = &b.report.energy;
    assert!(energy.passed_on.iter().all(|&p| p > 0.0), "{energy:?}");
    assert!(energy.balance_error < 1e-4, "the audit does not balance: {energy:?}");
}

#[test]
fn a_room_divided_by_a_tinted_pane_bakes_balanced_and_the_same_bytes_with_one_or_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let grey = sb.material(Mat::diffuse(0.6));
    let light = sb.material(Mat::emitter(4.0, 0.0));
    let glass = pane(&mut sb);
    let v = Vec3::new;
    sb.cube(v(0., 0., 0.), v(2., 1., 1.), grey, true, 2);
    // A lamp on the ceiling of the half x < 1, and a pane across the room at x = 1.03 facing it.
    sb.quad([v(0.3, 0.3, 0.99), v(0.3, 0.7, 0.99), v(0.7, 0.7, 0.99), v(0.7, 0.3, 0.99)], light, 1);
    sb.quad([v(1.03, 0., 0.), v(1.03, 0., 1.), v(1.03, 1., 1.), v(1.03, 1., 0.)], glass, 1);
    let path = sb.write(dir.path(), "divided_room.gltf");
    let run = |threads: usize| {
        let out = dir.path().join(format!("t{threads}"));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let report = pool.install(|| bake::bake(&path, &out, &settings(4096, 16))).unwrap();
        (out, report)
    };
    let ((a, report), (b, _)) = (run(1), run(2));
    // The hard cases' tolerance (measured: 0.54 %, the same room without the pane 0.55 %, with an
    // opaque one 0.91 %: at this coarse a bake the lamp 1 cm under the ceiling dominates).
    assert!(report.energy.balance_error < 1e-2, "{:?}", report.energy);
    for f in ["divided_room.gltf", "divided_room.bin", "preview.png", "lightmaps/m0.exr", "lightmaps/m2.exr"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs");
    }
    // Behind the pane the walls are lit, and tinted: red passes 0.8, blue 0.2.
    let baked = bake_in_memory(&path, &settings(4096, 16)).unwrap();
    let (mut front, mut behind) = (DVec3::ZERO, DVec3::ZERO);
    for (i, e) in baked.texels.elements.iter().enumerate() {
        if baked.scene.instances[e.instance as usize].material != grey {
            continue;
        }
        let h = baked.solution.irradiance[i].as_dvec3() * e.area as f64;
        if e.position.x > 1.1 {
            behind += h;
        } else if e.position.x < 0.95 {
            front += h;
        }
    }
    let (r, g, bl) = (behind.x / front.x, behind.y / front.y, behind.z / front.z);
    assert!(r > g && g > bl && bl > 0.0, "behind/front per channel {r} {g} {bl}");
}
