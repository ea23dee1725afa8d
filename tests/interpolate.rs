//! Hemicube interpolation: texels between agreeing anchors take their mean instead of casting.

mod common;

use bake::{bake_in_memory, Settings};
use common::fixtures;

fn settings(interpolate: f32) -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 4096;
    s.hemicube_resolution = 32;
    s.interpolate = interpolate;
    s
}

#[test]
fn interpolated_texels_add_no_error_beyond_their_own_hemicubes_and_save_the_rays_they_skip() {
    let path = fixtures().join("cornell_box/CornellBox.glb");
    let exact = bake_in_memory(&path, &settings(0.0)).unwrap();
    let interp = bake_in_memory(&path, &settings(0.1)).unwrap();
    // A finer hemicube as the yardstick: a texel's own 32² hemicube is a quadrature with its own
    // aliasing (up to 20 % between neighbours under the small ceiling light).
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
fn texels_on_a_shadow_edge_cast_their_own_hemicubes() {
    // The Cornell box's tall and short blocks shadow the floor: where the exact bake's neighbouring
    // anchors disagree by more than half, the texel between them must not have been interpolated.
    let path = fixtures().join("cornell_box/CornellBox.glb");
    let exact = bake_in_memory(&path, &settings(0.0)).unwrap();
    let interp = bake_in_memory(&path, &settings(0.1)).unwrap();
    let lum = |v: glam::Vec3| (v.x + v.y + v.z) as f64 / 3.0;
    let mut edges = 0;
    let mut mean = 0.0;
    for h in &exact.solution.irradiance {
        mean += lum(*h) / exact.solution.irradiance.len() as f64;
    }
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
            eprintln!("texel {e} at {:?} interpolated across anchors {h:?}", el.position);
        }
    }
    assert_eq!(edges, 0, "{edges} texels were interpolated across a shadow edge");
}
