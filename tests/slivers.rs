//! The sky through openings narrower than a hemicube pixel: a closed black room whose ceiling
//! holds two 3 cm slits 3 m above the floor, under a uniform sky. Each floor texel's light is
//! exactly π·L times the slits' form factor (Lambert's contour formula); with the sky's slivers
//! looked for (the default), the texels come about twice as close to it as with the sky's outline
//! alone, and their mean stays on it (the pass is unbiased).

mod common;

use bake::{bake_in_memory, Settings};
use common::{point_to_polygon, Mat, SceneBuilder};
use glam::Vec3;
use std::f64::consts::PI;

/// The room, x and z in [−2, 2], y in [0, 3], every surface black; the ceiling open at the two
/// slits (`slits()`), 3 cm wide along z from −1 to 1.
fn slit_room(dir: &std::path::Path) -> std::path::PathBuf {
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], black, 4);
    for (a, b) in [(v(-2., 0., -2.), v(2., 0., -2.)), (v(2., 0., 2.), v(-2., 0., 2.))] {
        sb.quad([a, b, b + Vec3::Y * 3.0, a + Vec3::Y * 3.0], black, 2);
    }
    for (a, b) in [(v(-2., 0., 2.), v(-2., 0., -2.)), (v(2., 0., -2.), v(2., 0., 2.))] {
        sb.quad([a, b, b + Vec3::Y * 3.0, a + Vec3::Y * 3.0], black, 2);
    }
    // The ceiling, facing down, in strips round the slits.
    let ceiling = |sb: &mut SceneBuilder, x0: f32, x1: f32, z0: f32, z1: f32| {
        sb.quad([v(x0, 3., z0), v(x1, 3., z0), v(x1, 3., z1), v(x0, 3., z1)], black, 1);
    };
    let mut x = -2.0;
    for [s0, s1] in slits() {
        ceiling(&mut sb, x, s0, -2.0, 2.0);
        ceiling(&mut sb, s0, s1, -2.0, -1.0);
        ceiling(&mut sb, s0, s1, 1.0, 2.0);
        x = s1;
    }
    ceiling(&mut sb, x, 2.0, -2.0, 2.0);
    sb.write(dir, "slits.gltf")
}

/// The slits' x ranges.
fn slits() -> [[f32; 2]; 2] {
    [[-0.315, -0.285], [0.385, 0.415]]
}

/// Per floor texel away from the walls: (bake's irradiance, π·L·F to the slits).
fn floor(slivers: bool, path: &std::path::Path) -> Vec<(f64, f64)> {
    let s = Settings { sky: [1.0; 3], sky_slivers: slivers, ..Default::default() };
    let b = bake_in_memory(path, &s).unwrap();
    let openings: Vec<[Vec3; 4]> = slits()
        .iter()
        .map(|&[x0, x1]| [Vec3::new(x0, 3., -1.), Vec3::new(x0, 3., 1.), Vec3::new(x1, 3., 1.), Vec3::new(x1, 3., -1.)])
        .collect();
    b.texels
        .elements
        .iter()
        .zip(&b.solution.irradiance)
        .filter(|(e, _)| e.face_normal.y > 0.9 && e.position.x.abs() < 1.5 && e.position.z.abs() < 1.5 && !e.straddles)
        .map(|(e, h)| {
            let exact: f64 = openings.iter().map(|o| PI * point_to_polygon(e.position, Vec3::Y, o)).sum();
            (h.x as f64, exact)
        })
        .collect()
}

/// Mean |bake − exact| over the mean exact, and the mean bake over the mean exact.
fn error_and_bias(texels: &[(f64, f64)]) -> (f64, f64) {
    let exact: f64 = texels.iter().map(|t| t.1).sum();
    let off: f64 = texels.iter().map(|t| (t.0 - t.1).abs()).sum();
    let bake: f64 = texels.iter().map(|t| t.0).sum();
    (off / exact, bake / exact)
}

#[test]
fn floor_texels_under_slits_narrower_than_a_hemicube_pixel_come_closer_to_the_exact_sky_and_stay_unbiased() {
    let dir = tempfile::tempdir().unwrap();
    let path = slit_room(dir.path());
    let (with, without) = (floor(true, &path), floor(false, &path));
    assert!(with.len() > 400, "{} floor texels", with.len());
    let ((e_with, bias_with), (e_without, bias_without)) = (error_and_bias(&with), error_and_bias(&without));
    eprintln!(
        "{} floor texels: mean error {:.1} % with the slivers, {:.1} % without; bias {:.3} and {:.3}",
        with.len(),
        100.0 * e_with,
        100.0 * e_without,
        bias_with,
        bias_without
    );
    // Each pixel found is cast as 2 × 2 parts: its error about halves (46 % against 89 % when
    // measured); pixels no texel beside saw the slits through keep theirs.
    assert!(e_with < 0.6 * e_without, "slivers: {e_with:.4} against {e_without:.4} without");
    assert!((bias_with - 1.0).abs() < 0.03, "the mean with the slivers is {bias_with:.4} of the exact");
}
