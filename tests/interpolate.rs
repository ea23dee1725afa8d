//! Hemicube interpolation: texels between agreeing anchors take their mean instead of casting.

mod common;

use bake::{bake_in_memory, Settings};
use common::fixtures;

/// The medium preset's hemicube at a smaller texel budget.
fn settings(interpolate: f32) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 4096;
    s.hemicube_resolution = bake::Quality::Medium.knobs().hemicube;
    s.interpolate = interpolate;
    s
}

#[test]
fn interpolated_texels_add_no_error_beyond_their_own_hemicubes_and_save_the_rays_they_skip() {
    let path = fixtures().join("cornell_box/CornellBox.glb");
    let exact = bake_in_memory(&path, &settings(0.0)).unwrap();
    let interp = bake_in_memory(&path, &settings(0.1)).unwrap();
    // A finer hemicube as the yardstick. The ceiling light is sampled directly by every texel;
    // what is interpolated is the hemicube's indirect light, whose own 16² quadrature aliases more
    // than the mean of four anchors does. (At hemicube 32 the interpolated texels are the worse,
    // 5.5 against 3.6: there the curve's small cost of `--interpolate` comes from.)
    let mut fine = settings(0.0);
    fine.hemicube_resolution = 128;
    let fine = bake_in_memory(&path, &fine).unwrap();
    let n = exact.texels.elements.len();
    assert_eq!((interp.texels.elements.len(), fine.texels.elements.len()), (n, n));
    let k = interp.rows.interpolated;
    assert!(k > n / 5, "only {k} of {n} texels interpolated");
    assert_eq!(exact.rows.interpolated, 0);
    // Rays are cast only by the texels that are not interpolated.
    assert_eq!(interp.rows.rays, (n - k) as u64 * exact.rows.rays / n as u64);
    let lum = |v: glam::Vec3| (v.x + v.y + v.z) as f64 / 3.0;
    let (mut own, mut interpolated) = (0.0, 0.0);
    for e in (0..n).filter(|&e| interp.rows.anchors[e].is_some()) {
        let f = lum(fine.solution.irradiance[e]);
        own += (lum(exact.solution.irradiance[e]) - f).abs();
        interpolated += (lum(interp.solution.irradiance[e]) - f).abs();
    }
    eprintln!(
        "{k} of {n} interpolated: mean |Δ| from hemicube 128: own hemicube {own:.3}, interpolated {interpolated:.3}"
    );
    assert!(interpolated <= 1.05 * own, "interpolation adds error: {interpolated} against {own}");
    // The energy audit still closes.
    assert!(interp.report.energy.balance_error < 5e-3, "balance {}", interp.report.energy.balance_error);
}

#[test]
fn texels_on_a_shadow_edge_keep_their_own_direct_light() {
    // The Cornell box's tall and short blocks shadow the floor. Interpolation averages only what
    // the anchors' hemicubes gather (the indirect light); each texel's light from the sampled
    // ceiling emitter is its own. So where the exact bake's neighbouring anchors disagree by more
    // than half (a shadow edge), an interpolated texel must still agree with its exact value.
    let path = fixtures().join("cornell_box/CornellBox.glb");
    let exact = bake_in_memory(&path, &settings(0.0)).unwrap();
    let interp = bake_in_memory(&path, &settings(0.1)).unwrap();
    assert!(interp.report.emitters.sampled_texels > 0, "{}", interp.report.emitters.decision);
    let lum = |v: glam::Vec3| (v.x + v.y + v.z) as f64 / 3.0;
    let mean = exact.solution.irradiance.iter().map(|h| lum(*h)).sum::<f64>() / exact.solution.irradiance.len() as f64;
    let (mut edges, mut worst) = (0, 0.0f64);
    for (e, el) in interp.texels.elements.iter().enumerate() {
        if el.x % 2 == 0 && el.y % 2 == 0 {
            continue;
        }
        let Some(set) = interp.rows.anchors[e] else { continue };
        let h = set.map(|a| lum(exact.solution.irradiance[a as usize]));
        let (lo, hi) = (h.iter().cloned().fold(f64::INFINITY, f64::min), h.iter().cloned().fold(0.0, f64::max));
        // A shadow edge: the anchors differ by half and the lit side is not itself dark.
        if hi - lo > 0.5 * hi && hi > 0.2 * mean {
            edges += 1;
            let (x, y) = (lum(interp.solution.irradiance[e]), lum(exact.solution.irradiance[e]));
            worst = worst.max((x - y).abs() / y.max(0.05 * mean));
        }
    }
    eprintln!("{edges} interpolated texels on shadow edges; worst {:.2} % off their exact value", 100.0 * worst);
    assert!(edges > 0, "no interpolated texel on a shadow edge: the test checks nothing");
    assert!(worst < 0.05, "an interpolated texel on a shadow edge is {:.1} % off its exact value", 100.0 * worst);
}
