//! Direct emitter sampling: small emitters gathered by shadow rays to their texels instead of the
//! hemicube, exact against Lambert's formula, occluded by what stands between, chosen only where
//! it is cheap, and energy-conserving through the bounces.

mod common;

use bake::{bake_in_memory, EmitterSampling, Settings};
use common::{point_to_polygon, Mat, SceneBuilder};
use glam::Vec3;
use std::f64::consts::PI;

/// A 0.1 × 0.1 emitter (L = 1) facing down at height 0.5 over a black 2 × 2 floor; with
/// `blocker`, a black 0.3 × 0.3 plate at height 0.25 between them.
fn small_emitter(dir: &std::path::Path, blocker: bool) -> (std::path::PathBuf, Vec<Vec3>) {
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let light = sb.material(Mat::emitter(1.0, 0.0));
    sb.quad([Vec3::new(-1., -1., 0.), Vec3::new(1., -1., 0.), Vec3::new(1., 1., 0.), Vec3::new(-1., 1., 0.)], black, 1);
    let (h, s) = (0.5, 0.05);
    let emitter = vec![Vec3::new(-s, -s, h), Vec3::new(-s, s, h), Vec3::new(s, s, h), Vec3::new(s, -s, h)];
    sb.quad([emitter[0], emitter[1], emitter[2], emitter[3]], light, 1);
    if blocker {
        let b = 0.15;
        let z = 0.25;
        sb.quad([Vec3::new(-b, -b, z), Vec3::new(b, -b, z), Vec3::new(b, b, z), Vec3::new(-b, b, z)], black, 1);
    }
    (sb.write(dir, "lamp.gltf"), emitter)
}

fn settings(sampling: EmitterSampling) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 4096;
    s.hemicube_resolution = 16;
    s.interpolate = 0.0;
    s.emitter_sampling = sampling;
    s
}

/// Per floor texel: (sample point, baked irradiance, π·L·F by Lambert's formula).
fn floor_texels(b: &bake::Baked, emitter: &[Vec3]) -> Vec<(Vec3, f64, f64)> {
    b.texels
        .elements
        .iter()
        .enumerate()
        .filter(|(_, e)| b.scene.instances[e.instance as usize].material == 0 && e.position.z < 0.1)
        .map(|(i, e)| {
            (e.position, b.solution.irradiance[i].x as f64, PI * point_to_polygon(e.position, e.normal, emitter))
        })
        .collect()
}

/// Mean and worst |baked − exact| / exact over the floor texels that get at least 1 % of the
/// brightest one's light.
fn floor_error(b: &bake::Baked, emitter: &[Vec3]) -> (f64, f64) {
    let t = floor_texels(b, emitter);
    let brightest = t.iter().map(|x| x.2).fold(0.0, f64::max);
    let errs: Vec<f64> = t.iter().filter(|x| x.2 >= 0.01 * brightest).map(|x| (x.1 - x.2).abs() / x.2).collect();
    (errs.iter().sum::<f64>() / errs.len() as f64, errs.iter().cloned().fold(0.0, f64::max))
}

#[test]
fn a_small_emitter_sampled_by_shadow_rays_matches_lamberts_formula_where_the_hemicube_aliases() {
    let dir = tempfile::tempdir().unwrap();
    let (path, emitter) = small_emitter(dir.path(), false);
    let sampled = bake_in_memory(&path, &settings(EmitterSampling::Auto)).unwrap();
    let hemicube = bake_in_memory(&path, &settings(EmitterSampling::Off)).unwrap();
    let (mean_s, worst_s) = floor_error(&sampled, &emitter);
    let (mean_h, worst_h) = floor_error(&hemicube, &emitter);
    eprintln!(
        "sampled: mean {:.3} % worst {:.3} %; hemicube 16: mean {:.2} % worst {:.2} %; {}",
        100.0 * mean_s,
        100.0 * worst_s,
        100.0 * mean_h,
        100.0 * worst_h,
        sampled.report.emitters.decision
    );
    assert!(sampled.report.emitters.sampled_texels > 0, "{}", sampled.report.emitters.decision);
    // Lambert's formula over every piece of emitter texel: what remains is the emitter rows'
    // rounding (12 mantissa bits: 2⁻¹³ of each weight, and as much carried from its larger neighbour).
    assert!(worst_s < 1e-3, "sampled emitter: worst floor texel {:.4} % off Lambert's formula", 100.0 * worst_s);
    // The hemicube sees the emitter through a handful of pixels at this resolution.
    assert!(mean_h > 20.0 * mean_s, "the hemicube should alias the small emitter: mean {mean_h} vs {mean_s}");
}

#[test]
fn a_sampled_emitter_casts_a_black_umbra_and_full_light_beyond_the_penumbra() {
    let dir = tempfile::tempdir().unwrap();
    let (path, emitter) = small_emitter(dir.path(), true);
    let b = bake_in_memory(&path, &settings(EmitterSampling::Auto)).unwrap();
    assert!(b.report.emitters.sampled_texels > 0, "{}", b.report.emitters.decision);
    let t = floor_texels(&b, &emitter);
    // Umbra: |x|, |y| < 0.25 sees none of the emitter past the blocker; fully lit beyond 0.35.
    let umbra: Vec<_> = t.iter().filter(|x| x.0.x.abs().max(x.0.y.abs()) < 0.2).collect();
    let lit: Vec<_> = t.iter().filter(|x| x.0.x.abs().max(x.0.y.abs()) > 0.4).collect();
    assert!(umbra.len() > 20 && lit.len() > 100, "{} umbra, {} lit texels", umbra.len(), lit.len());
    let brightest_umbra = umbra.iter().map(|x| x.1).fold(0.0, f64::max);
    assert!(brightest_umbra == 0.0, "a texel in the umbra gathers {brightest_umbra}");
    let worst_lit = lit.iter().map(|x| (x.1 - x.2).abs() / x.2).fold(0.0, f64::max);
    // To the emitter rows' rounding, as in the open case.
    assert!(worst_lit < 1e-3, "fully lit texel {:.4} % off Lambert's formula", 100.0 * worst_lit);
}

#[test]
fn large_emitters_stay_with_the_hemicube_and_off_turns_sampling_off() {
    let dir = tempfile::tempdir().unwrap();
    // A closed emitting box: every texel emits, far more than a hemicube's rays.
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat::emitter(1.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 2);
    let furnace = sb.write(dir.path(), "furnace.gltf");
    let b = bake_in_memory(&furnace, &settings(EmitterSampling::Auto)).unwrap();
    assert_eq!(b.report.emitters.sampled_texels, 0, "{}", b.report.emitters.decision);
    assert_eq!(b.report.counters.emitter_rays, 0);
    assert!(b.report.emitters.decision.contains("through the hemicube"), "{}", b.report.emitters.decision);

    let (lamp, _) = small_emitter(dir.path(), false);
    let on = bake_in_memory(&lamp, &settings(EmitterSampling::Auto)).unwrap();
    let off = bake_in_memory(&lamp, &settings(EmitterSampling::Off)).unwrap();
    assert!(on.report.counters.emitter_rays > 0 && on.report.emitters.sampled_patches > 0);
    assert_eq!(off.report.emitters.sampled_texels, 0);
    assert_eq!(off.report.counters.emitter_rays, 0);
    assert!(off.report.emitters.decision.contains("--emitter-sampling off"), "{}", off.report.emitters.decision);
}

#[test]
fn a_closed_room_lit_by_a_sampled_emitter_absorbs_what_it_emits() {
    // Reflectance 0.5 everywhere: the light's own texels reflect too, and every bounce must carry
    // what the shadow rays brought in.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let wall = sb.material(Mat::diffuse(0.5));
    let light = sb.material(Mat::emitter(10.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::ONE, wall, true, 1);
    let (lo, hi, z) = (0.45, 0.55, 0.98);
    sb.quad([Vec3::new(lo, lo, z), Vec3::new(lo, hi, z), Vec3::new(hi, hi, z), Vec3::new(hi, lo, z)], light, 1);
    let path = sb.write(dir.path(), "room.gltf");
    let mut s = settings(EmitterSampling::Auto);
    s.hemicube_resolution = 32;
    let b = bake_in_memory(&path, &s).unwrap();
    assert!(b.report.emitters.sampled_texels > 0, "{}", b.report.emitters.decision);
    assert!(b.solution.converged);
    eprintln!("balance error {:.3} %", 100.0 * b.report.energy.balance_error);
    assert!(
        b.report.energy.balance_error < 0.01,
        "energy balance off by {:.2} %",
        100.0 * b.report.energy.balance_error
    );
}
