//! Lightmap UVs from xatlas: the texel budget holds where charts are many or objects are small.

mod common;

use bake::{raster, scene, unwrap, Settings};
use common::shared_scenes;

#[test]
fn small_finely_tessellated_spheres_on_a_large_board_get_their_share_of_the_texel_budget() {
    // MetalRoughSpheres: 98 spheres of 0.35 mm radius (10.6k triangles each) on a board 100 times
    // their size. Scaled with the whole scene, xatlas took the faces round each pole for degenerate
    // and one chart per sphere came out up to 10⁴ times too large: 179k texels for a budget of 8192.
    let path = shared_scenes().join("khronos_MetalRoughSpheresNoTextures_glTF-Binary/MetalRoughSpheresNoTextures.glb");
    let sc = scene::load(&path).unwrap();
    let s = Settings::default();
    let uw = unwrap::unwrap(&sc, &s.unwrap).unwrap();
    let tx = raster::build(&sc, &uw, s.patch_size);
    let budget = s.unwrap.texel_budget as usize;
    let n = tx.elements.len();
    assert!(n <= budget * 3 / 2, "{n} texels for a budget of {budget}");
    // Per atlas (each sphere has its own material): covered texels against the atlas's share of the budget (area × density²).
    let tpu2 = (uw.texels_per_unit as f64).powi(2);
    for (a, info) in uw.atlases.iter().enumerate() {
        let area: f64 = info
            .instances
            .iter()
            .flat_map(|&i| {
                let inst = &sc.instances[i];
                (0..inst.triangle_count()).map(move |t| inst.triangle(t))
            })
            .map(|[p, q, r]| ((q - p).cross(r - p).length() * 0.5) as f64)
            .sum();
        let covered = tx.elements.iter().filter(|e| e.atlas as usize == a).count() as f64;
        // Below some 50 texels a share is ruled by the texel each chart covers at least (the
        // board's many small parts), not by the parameterization.
        if area * tpu2 >= 50.0 {
            assert!(covered <= 3.0 * area * tpu2, "atlas {a}: {covered} texels for a share of {:.0}", area * tpu2);
        }
    }
}

/// The atlas of the scene's only material, and its new unwrap's figures.
fn only_atlas(uw: &unwrap::Unwrap) -> (&unwrap::AtlasInfo, &unwrap::AtlasStats) {
    assert_eq!(uw.atlases.len(), 1);
    let a = &uw.atlases[0];
    (a, a.stats.as_ref().expect("a new unwrap"))
}

#[test]
fn a_floor_of_separate_quads_with_split_vertices_unwraps_to_one_chart_that_fills_its_atlas() {
    // 6×6 quads of 1 m, each its own mesh (every vertex split at every quad edge, as a converter
    // writes a level): one flat chart, its box on texel centres, so every atlas texel is covered.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let m = sb.material(common::Mat::diffuse(0.5));
    for j in 0..6 {
        for i in 0..6 {
            let (x, z) = (i as f32, j as f32);
            let v = |dx: f32, dz: f32| glam::Vec3::new(x + dx, 0.0, z + dz);
            sb.quad([v(0.0, 1.0), v(1.0, 1.0), v(1.0, 0.0), v(0.0, 0.0)], m, 1);
        }
    }
    let sc = scene::load(&sb.write(dir.path(), "floor.gltf")).unwrap();
    assert_eq!(sc.instances.len(), 36);
    let s = Settings::default();
    let uw = unwrap::unwrap(&sc, &s.unwrap).unwrap();
    let (a, st) = only_atlas(&uw);
    assert_eq!((st.charts, st.flat_charts), (1, 1));
    assert!(uw.uvs.iter().all(|u| u.chart.iter().all(|&c| c == 0)));
    // 36 m² at the budget: a side of 6·√(16384/36) = 128 texels, 129 covered with the half texels.
    let side = (6.0 * (s.unwrap.texel_budget as f64 / 36.0).sqrt()).ceil() as u32 + 1;
    assert_eq!((a.width, a.height), (side, side));
    assert_eq!(st.utilization, 1.0);
    let tx = raster::build(&sc, &uw, s.patch_size);
    assert_eq!(tx.elements.len() as u32, side * side);
    let area: f64 = tx.elements.iter().map(|e| e.area as f64).sum();
    assert!((area - 36.0).abs() < 1e-3, "texel areas add up to {area} m²");
}

#[test]
fn islands_under_a_texel_take_one_texel_each_and_keep_their_area() {
    // A 4 m floor and 12 bolts (outward cubes of 1 cm, six faces each) lying apart on it.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let m = sb.material(common::Mat::diffuse(0.5));
    let v = |x: f32, z: f32| glam::Vec3::new(x, 0.0, z);
    sb.quad([v(0.0, 4.0), v(4.0, 4.0), v(4.0, 0.0), v(0.0, 0.0)], m, 1);
    for k in 0..12 {
        let lo = glam::Vec3::new(0.3 * k as f32 + 0.2, 0.0, 1.0 + 0.1 * k as f32);
        sb.cube(lo, lo + glam::Vec3::splat(0.01), m, false, 1);
    }
    let sc = scene::load(&sb.write(dir.path(), "bolts.gltf")).unwrap();
    let s = Settings::default();
    let uw = unwrap::unwrap(&sc, &s.unwrap).unwrap();
    let (_, st) = only_atlas(&uw);
    assert!(uw.texels_per_unit * 0.01 * 3f32.sqrt() < 2.0, "a bolt is under two texels across");
    assert_eq!((st.point_charts, st.flat_charts), (12, 1));
    let tx = raster::build(&sc, &uw, s.patch_size);
    let floor_chart = uw.uvs[0].chart[0];
    let bolts: Vec<_> = tx.elements.iter().filter(|e| e.chart != floor_chart).collect();
    assert_eq!(bolts.len(), 12, "one texel per bolt");
    for e in bolts {
        assert!((e.area - 6e-4).abs() < 1e-7, "a bolt's texel holds its six faces: {} m²", e.area);
    }
}

#[test]
fn a_smooth_pillar_of_separate_quads_unwraps_into_a_few_curved_charts() {
    // An octagonal pillar (45° facets, radius 0.35 m, 4 m tall) in 8 rings, every quad its own
    // mesh: xatlas grows charts over shared vertices only, and unwelded it charted each of the 64
    // quads alone (point charts and strips at 2 texels per metre).
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let m = sb.material(common::Mat::diffuse(0.5));
    let r = 0.35f32;
    let at = |k: u32, y: f32| {
        let a = k as f32 * std::f32::consts::FRAC_PI_4;
        glam::Vec3::new(r * a.cos(), y, r * a.sin())
    };
    for ring in 0..8 {
        let (ya, yb) = (ring as f32 * 0.5, (ring + 1) as f32 * 0.5);
        for k in 0..8 {
            sb.quad([at(k + 1, ya), at(k, ya), at(k, yb), at(k + 1, yb)], m, 1);
        }
    }
    let sc = scene::load(&sb.write(dir.path(), "pillar.gltf")).unwrap();
    let mut s = Settings::default();
    s.unwrap.texels_per_unit = Some(2.0);
    let uw = unwrap::unwrap(&sc, &s.unwrap).unwrap();
    let (_, st) = only_atlas(&uw);
    assert!(st.charts <= 4 && st.curved_charts == st.charts, "{st:?}");
    // 8.6 m² at 2 texels per metre call for 34 texels.
    assert!(st.border_overhead < 2.0, "{st:?}");
}

#[test]
fn a_bolt_on_a_slab_counts_the_faces_it_shows_and_not_the_one_it_stands_on() {
    // A 4 m slab 0.2 m thick (a closed box) with twelve 1 cm bolts standing on it: each bolt is a
    // point chart whose one texel holds its six faces. The burial probe tests them face by face:
    // the bottom face lies on the slab (its lifted point is inside the slab), so the texel counts
    // the five open faces only. Probed on the texel's grid instead, points off the squeezed
    // faces' row land nowhere near the bolt.
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let m = sb.material(common::Mat::diffuse(0.5));
    sb.cube(glam::Vec3::new(0.0, -0.2, 0.0), glam::Vec3::new(4.0, 0.0, 4.0), m, false, 1);
    for k in 0..12 {
        let lo = glam::Vec3::new(0.3 * k as f32 + 0.2, 0.0, 1.0 + 0.1 * k as f32);
        sb.cube(lo, lo + glam::Vec3::splat(0.01), m, false, 1);
    }
    let path = sb.write(dir.path(), "slab.gltf");
    let s = Settings { sky: [1.0; 3], hemicube_resolution: 4, preview: false, ..Settings::default() };
    let b = bake::bake_in_memory(&path, &s).unwrap();
    let sc = scene::load(&path).unwrap();
    let small = |i: u32| {
        let inst = &sc.instances[i as usize];
        let (lo, hi) = (0..inst.triangle_count())
            .flat_map(|t| inst.triangle(t))
            .fold((glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(p), hi.max(p)));
        (hi - lo).max_element() < 0.02
    };
    let bolts: Vec<_> = b.texels.elements.iter().filter(|e| small(e.instance)).collect();
    assert_eq!(bolts.len(), 12, "one texel per bolt");
    for e in bolts {
        assert!((e.area - 5e-4).abs() < 1e-7, "a bolt's texel holds its five open faces: {} m²", e.area);
        assert!(e.face_normal.y > -0.5, "it samples an open face, not the one on the slab: {}", e.face_normal);
    }
    assert!(b.report.energy.balance_error < 0.005, "{}", b.report.energy.balance_error);
}
