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
    for e in 0..interp.texels.elements.len() {
        let Some(set) = interp.rows.anchors[e] else { continue };
        let h = set.at.map(|a| lum(exact.solution.irradiance[a as usize]));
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

#[test]
fn a_plane_under_the_sky_casts_only_its_lattice_corners_and_every_texel_gets_pi_l() {
    // An unoccluded square under a uniform sky: every texel's first bounce is the same, so every
    // coarsest cell agrees and only the chart's lattice corners (every `stride` texels from its
    // first row and column, and its last ones) cast; each texel's irradiance is π·L.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let grey = sb.material(common::Mat::diffuse(0.5));
    let v = glam::Vec3::new;
    sb.quad([v(0., 0., 0.), v(0., 0., 1.), v(1., 0., 1.), v(1., 0., 0.)], grey, 1);
    let path = sb.write(dir.path(), "plane.gltf");
    for stride in [2u32, 4, 8] {
        let mut s = settings(0.1);
        s.unwrap.texel_budget = 1024;
        s.sky = [1.0; 3];
        s.interpolate_stride = stride;
        let b = bake_in_memory(&path, &s).unwrap();
        let el = &b.texels.elements;
        let (x0, x1) = (el.iter().map(|e| e.x).min().unwrap(), el.iter().map(|e| e.x).max().unwrap());
        let (y0, y1) = (el.iter().map(|e| e.y).min().unwrap(), el.iter().map(|e| e.y).max().unwrap());
        let lines = |lo: u32, hi: u32| (lo..hi).step_by(stride as usize).count() + 1;
        let corners = lines(x0, x1) * lines(y0, y1);
        let n = el.len();
        assert_eq!(n, ((x1 - x0 + 1) * (y1 - y0 + 1)) as usize, "the plane is one rectangular chart");
        assert_eq!(b.rows.interpolated, n - corners, "stride {stride}: {n} texels, {corners} lattice corners");
        let cube = b.rows.rays / corners as u64;
        assert_eq!(b.rows.rays, cube * corners as u64);
        let worst =
            b.solution.irradiance.iter().map(|h| (h.x as f64 / std::f64::consts::PI - 1.0).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-4, "stride {stride}: a texel is {worst:e} off π·L");
    }
}

#[test]
fn interpolation_judges_texels_by_an_estimate_of_all_their_light_not_its_first_bounce() {
    // A grey room open to a uniform sky through its whole roof: the walls' first bounce (the sky
    // they see) falls from the roof's edge to the floor, while the light the room reflects, a large
    // share of the total at reflectance 0.7, fills it evenly. The estimate corners are judged by
    // must follow the solved irradiance, which the first bounce alone does not.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let grey = sb.material(common::Mat::diffuse(0.7));
    let v = glam::Vec3::new;
    let p = |x: f32, y: f32, z: f32| v(x * 4.0, y * 2.0, z * 4.0);
    // Floor and four walls facing in; no roof.
    let faces = [
        [p(0., 0., 0.), p(1., 0., 0.), p(1., 0., 1.), p(0., 0., 1.)],
        [p(0., 0., 0.), p(0., 1., 0.), p(1., 1., 0.), p(1., 0., 0.)],
        [p(0., 0., 1.), p(1., 0., 1.), p(1., 1., 1.), p(0., 1., 1.)],
        [p(0., 0., 0.), p(0., 0., 1.), p(0., 1., 1.), p(0., 1., 0.)],
        [p(1., 0., 0.), p(1., 1., 0.), p(1., 1., 1.), p(1., 0., 1.)],
    ];
    for mut f in faces {
        f.reverse();
        sb.quad(f, grey, 4);
    }
    let path = sb.write(dir.path(), "open_room.gltf");
    let mut s = settings(0.1);
    s.sky = [1.0; 3];
    let b = bake_in_memory(&path, &s).unwrap();
    let n = b.texels.elements.len();
    assert_eq!(b.rows.estimate.len(), n);
    let lum = |v: glam::Vec3| (v.x + v.y + v.z) as f64 / 3.0;
    let cast: Vec<usize> = (0..n).filter(|&e| b.rows.anchors[e].is_none() && b.rows.estimate[e] > 0.0).collect();
    assert!(cast.len() > n / 10, "{} of {n} texels cast", cast.len());
    let solved = cast.iter().map(|&e| lum(b.solution.irradiance[e])).sum::<f64>() / cast.len() as f64;
    let off = |f: &dyn Fn(usize) -> f64| {
        cast.iter().map(|&e| (f(e) - lum(b.solution.irradiance[e])).abs()).sum::<f64>() / cast.len() as f64 / solved
    };
    let estimate = off(&|e| b.rows.estimate[e] as f64);
    let first = off(&|e| std::f64::consts::PI * b.rows.escaped[e] as f64);
    eprintln!("mean |Δ| from the solved irradiance: estimate {estimate:.3}, first bounce {first:.3}");
    assert!(estimate < 0.05, "the estimate is {estimate} off the solved irradiance");
    assert!(first > 4.0 * estimate, "the first bounce is {first} off, the estimate {estimate}");
}

/// One grey triangle, legs 1 and `height`, under a uniform sky of radiance 1, baked at 1024 texels
/// with spread 0.1 on cells of `stride`.
fn triangle_under_sky(height: f32, stride: u32) -> bake::Baked {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let grey = sb.material(common::Mat::diffuse(0.5));
    let v = glam::Vec3::new;
    sb.triangle([v(0., 0., 0.), v(0., 0., height), v(1., 0., 0.)], grey);
    let path = sb.write(dir.path(), "triangle.gltf");
    let mut s = settings(0.1);
    s.unwrap.texel_budget = 1024;
    s.sky = [1.0; 3];
    s.interpolate_stride = stride;
    bake_in_memory(&path, &s).unwrap()
}

/// Nothing but the sky in view: every texel's irradiance is π·L, interpolated or cast.
fn assert_every_texel_gets_pi_l(b: &bake::Baked) {
    let worst =
        b.solution.irradiance.iter().map(|h| (h.x as f64 / std::f64::consts::PI - 1.0).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-4, "a texel is {worst:e} off π·L");
}

#[test]
fn a_cell_with_a_corner_off_a_triangular_chart_blends_its_other_three() {
    // One triangle under a uniform sky: its chart is not a rectangle, so the cells along its long
    // edge have a corner off the chart. Their texels take the blend of the three corners on it
    // (one weight zero, the others renormalised: still π·L) instead of casting.
    let b = triangle_under_sky(1.0, 4);
    let three = b.rows.anchors.iter().flatten().filter(|a| a.w.iter().filter(|&&w| w == 0.0).count() == 1).count();
    assert!(three > 0, "no texel blends three corners ({} interpolated)", b.rows.interpolated);
    for a in b.rows.anchors.iter().flatten() {
        assert!((a.w.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{a:?}");
    }
    assert_every_texel_gets_pi_l(&b);
}

#[test]
fn a_finest_cell_with_two_corners_on_the_chart_blends_them_by_distance() {
    // A long, shallow triangle: along its long edge the smallest cells (2 × 2 texel steps) keep
    // only two corners on the chart. Where those agree, the cell's texels on the chart blend the
    // two by inverse squared distance (two weights, the other two zero) instead of casting.
    let b = triangle_under_sky(0.3, 2);
    let pairs: Vec<_> = b
        .rows
        .anchors
        .iter()
        .flatten()
        .filter(|a| a.w[2] == 0.0 && a.w[3] == 0.0 && a.w[0] > 0.0 && a.w[1] > 0.0 && a.at[0] != a.at[1])
        .collect();
    assert!(!pairs.is_empty(), "no texel blends two corners ({} interpolated)", b.rows.interpolated);
    for a in &pairs {
        assert!((a.w[0] + a.w[1] - 1.0).abs() < 1e-5, "{a:?}");
        // Both anchors cast their own hemicubes.
        assert!(b.rows.anchors[a.at[0] as usize].is_none() && b.rows.anchors[a.at[1] as usize].is_none());
    }
    assert_every_texel_gets_pi_l(&b);
}

#[test]
fn the_refinement_casts_its_own_hemicube_after_the_first_lattice_and_keeps_the_light() {
    // The Cornell box at hemicube 16 with the refinement at 8: the first lattice's corners and the
    // texels that never interpolate cast 3·16² rays each, every texel the refinement adds after
    // them 3·8², and the box's light stays within the coarser quadrature's reach of the uniform
    // bake's.
    let path = fixtures().join("cornell_box/CornellBox.glb");
    let uniform = bake_in_memory(&path, &settings(0.1)).unwrap();
    let mut s = settings(0.1);
    s.refine_hemicube = Some(8);
    let refined = bake_in_memory(&path, &s).unwrap();
    let first = bake::formfactor::first_round(&refined.texels, &refined.unwrap, s.interpolate_stride);
    let first = first.iter().filter(|&&f| f).count() as u64;
    let cast = (refined.texels.elements.len() - refined.rows.interpolated) as u64;
    assert!(first < cast, "the refinement casts: {first} first-round texels of {cast}");
    assert_eq!(refined.rows.rays, first * 3 * 16 * 16 + (cast - first) * 3 * 8 * 8);
    assert_eq!(refined.report.refine_hemicube_resolution, 8);
    assert_eq!(uniform.report.refine_hemicube_resolution, 16);
    assert_eq!(uniform.rows.rays, (uniform.texels.elements.len() - uniform.rows.interpolated) as u64 * 3 * 16 * 16);
    assert!(refined.rows.rays < uniform.rows.rays);
    let lum = |b: &bake::Baked| b.solution.irradiance.iter().map(|h| (h.x + h.y + h.z) as f64).sum::<f64>();
    let (a, b) = (lum(&uniform), lum(&refined));
    assert!((a - b).abs() / a < 0.01, "total irradiance {a} uniform, {b} refined at 8");
}
