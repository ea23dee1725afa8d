//! A floor under a skylight: the sky through an opening a few hemicube cells wide, against the
//! analytic form factor of the opening.

mod common;

use bake::{bake_in_memory, Settings};
use common::{Mat, SceneBuilder};
use glam::Vec3;
use std::f64::consts::PI;

/// A closed black 4 × 3 × 4 m room whose roof has a 0.6 × 0.6 m hole, under a uniform sky of
/// radiance 1, baked with `outline` (the sky-outline parts per cell): per floor texel its
/// irradiance and π · the hole's form factor from its sample point.
fn floor_under_a_skylight(outline: u32) -> Vec<(f64, f64)> {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], black, 1);
    // Walls: black, so each side only blocks (a back face absorbs what it meets).
    sb.quad([v(-2., 0., -2.), v(2., 0., -2.), v(2., 3., -2.), v(-2., 3., -2.)], black, 1);
    sb.quad([v(2., 0., 2.), v(-2., 0., 2.), v(-2., 3., 2.), v(2., 3., 2.)], black, 1);
    sb.quad([v(-2., 0., 2.), v(-2., 0., -2.), v(-2., 3., -2.), v(-2., 3., 2.)], black, 1);
    sb.quad([v(2., 0., -2.), v(2., 0., 2.), v(2., 3., 2.), v(2., 3., -2.)], black, 1);
    // The roof around a hole over x ∈ [0, 0.6], z ∈ [−0.5, 0.1], off the room's middle.
    let (x0, x1, z0, z1) = (0.0f32, 0.6f32, -0.5f32, 0.1f32);
    let roof = |sb: &mut SceneBuilder, (ax, az): (f32, f32), (bx, bz): (f32, f32)| {
        sb.quad([v(ax, 3., az), v(ax, 3., bz), v(bx, 3., bz), v(bx, 3., az)], black, 1)
    };
    roof(&mut sb, (-2., -2.), (x0, 2.));
    roof(&mut sb, (x1, -2.), (2., 2.));
    roof(&mut sb, (x0, -2.), (x1, z0));
    roof(&mut sb, (x0, z1), (x1, 2.));
    let path = sb.write(dir.path(), "skylight.gltf");
    let s = Settings { sky: [1.0; 3], sky_outline: outline, ..Default::default() };
    let b = bake_in_memory(&path, &s).unwrap();
    let hole = [v(x0, 3., z0), v(x1, 3., z0), v(x1, 3., z1), v(x0, 3., z1)];
    (0..b.texels.elements.len())
        .filter(|&i| {
            let e = &b.texels.elements[i];
            e.position.y == 0.0 && e.face_normal.y > 0.9 && !e.straddles && !e.hidden
        })
        .map(|i| {
            let e = &b.texels.elements[i];
            (b.solution.irradiance[i].x as f64, PI * common::point_to_polygon(e.position, Vec3::Y, &hole))
        })
        .collect()
}

/// The floor's mean against the exact mean, and the RMS of each texel's error over the exact mean.
fn errors(floor: &[(f64, f64)]) -> (f64, f64) {
    let n = floor.len() as f64;
    let exact = floor.iter().map(|t| t.1).sum::<f64>() / n;
    let baked = floor.iter().map(|t| t.0).sum::<f64>() / n;
    let rms = (floor.iter().map(|t| (t.0 - t.1).powi(2)).sum::<f64>() / n).sqrt() / exact;
    (baked / exact, rms)
}

#[test]
fn the_sky_outline_sees_a_skylight_evenly_from_texel_to_texel_and_keeps_its_light() {
    let plain = floor_under_a_skylight(0);
    let outlined = floor_under_a_skylight(bake::settings::SKY_OUTLINE);
    assert!(plain.len() > 500, "{} floor texels", plain.len());
    let ((plain_mean, plain_rms), (mean, rms)) = (errors(&plain), errors(&outlined));
    eprintln!(
        "{} floor texels: plain mean {plain_mean:.4} of exact, rms {:.2} %; outlined {mean:.4}, rms {:.2} %",
        plain.len(),
        100.0 * plain_rms,
        100.0 * rms
    );
    // The parts are decided by a cell's neighbours, never by its own ray: no light is lost or
    // gained on average (deciding by the cell's own ray lost 1.4 % of pandora's sky).
    assert!((mean - 1.0).abs() < 0.01, "outlined floor holds {mean} of the exact light");
    assert!((plain_mean - 1.0).abs() < 0.01, "plain floor holds {plain_mean} of the exact light");
    // And the opening, 2–3 cells of a hemicube 16, is seen more evenly: the texels' error at least halves (32 % → 9.5 % when measured).
    assert!(rms < 0.5 * plain_rms, "rms {rms} outlined against {plain_rms} plain");
}
