//! Walls standing on a floor that runs under them: the floor is cut along their feet, so that a
//! lightmap read on one side never shows the light of the other.

mod common;

use bake::settings::ContactCuts;
use bake::{bake_in_memory, Baked, Settings};
use common::{Mat, SceneBuilder};
use glam::{Vec2, Vec3};

/// A closed 4 × 3 × 8 m shed of 0.1 m walls and roof standing on a 12 × 12 m ground that is one
/// quad running under its walls (tools/make_room.py's `shed`), under a uniform sky of radiance 1.
fn shed(cuts: ContactCuts) -> Baked {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let ground = sb.material(Mat::diffuse(0.7));
    let wall = sb.material(Mat::diffuse(0.7));
    let v = Vec3::new;
    sb.quad([v(0., 0., 0.), v(0., 0., 12.), v(12., 0., 12.), v(12., 0., 0.)], ground, 1);
    let (t, h) = (0.1, 3.0);
    sb.cube(v(2., 0., 2.), v(2. + t, h, 10. + t), wall, false, 1);
    sb.cube(v(6., 0., 2.), v(6. + t, h, 10. + t), wall, false, 1);
    sb.cube(v(2. + t, 0., 2.), v(6., h, 2. + t), wall, false, 1);
    sb.cube(v(2. + t, 0., 10.), v(6., h, 10. + t), wall, false, 1);
    sb.cube(v(2., h, 2.), v(6. + t, h + t, 10. + t), wall, false, 1);
    let path = sb.write(dir.path(), "shed.gltf");
    let mut s = Settings { sky: [1.0; 3], ..Default::default() };
    s.unwrap.contact_cuts = cuts;
    bake_in_memory(&path, &s).unwrap()
}

/// What a viewer reads on the ground at (x, z): the lightmap's bilinear value at that point's
/// lightmap UV (luminance).
fn ground_read(b: &Baked, x: f32, z: f32) -> f32 {
    let p = Vec2::new(x, z);
    for (ii, inst) in b.scene.instances.iter().enumerate().filter(|(_, i)| i.material == 0) {
        for t in 0..inst.triangle_count() {
            let c = inst.triangle(t).map(|q| Vec2::new(q.x, q.z));
            let area = (c[1] - c[0]).perp_dot(c[2] - c[0]);
            let w1 = (p - c[0]).perp_dot(c[2] - c[0]) / area;
            let w2 = (c[1] - c[0]).perp_dot(p - c[0]) / area;
            if w1 >= 0.0 && w2 >= 0.0 && w1 + w2 <= 1.0 {
                let uv = b.unwrap.uvs[ii].corners(t);
                let at = uv[0] * (1.0 - w1 - w2) + uv[1] * w1 + uv[2] * w2;
                let lm = &b.lightmaps[b.unwrap.atlas_of_instance[ii]];
                let c = bake::preview::sample_lightmap(lm, at);
                return 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
            }
        }
    }
    panic!("no ground at ({x}, {z})");
}

/// Per distance from the walls: the brightest read inside the shed over the mean read outside,
/// at points that distance from each wall's inner and outer face.
fn leak(b: &Baked) -> Vec<(f32, f32)> {
    [0.01f32, 0.05, 0.1]
        .into_iter()
        .map(|d| {
            let inside =
                [(2.1 + d, 6.0), (6.0 - d, 6.0), (4.0, 2.1 + d), (4.0, 10.0 - d), (2.1 + d, 3.0), (6.0 - d, 9.0)];
            let outside =
                [(2.0 - d, 6.0), (6.1 + d, 6.0), (4.0, 2.0 - d), (4.0, 10.1 + d), (2.0 - d, 3.0), (6.1 + d, 9.0)];
            let worst = inside.iter().map(|&(x, z)| ground_read(b, x, z)).fold(0.0, f32::max);
            let lit = outside.iter().map(|&(x, z)| ground_read(b, x, z)).sum::<f32>() / outside.len() as f32;
            (d, worst / lit)
        })
        .collect()
}

#[test]
fn no_lightmap_read_inside_a_closed_shed_shows_the_sky_lit_ground_outside_its_walls() {
    let cut = shed(ContactCuts::Feet);
    for (d, ratio) in leak(&cut) {
        assert!(ratio < 0.01, "{d} m inside the walls the ground reads {:.1} % of the outside", 100.0 * ratio);
    }
    // Uncut, the ground's texels along each wall hold both sides: the read 1 cm inside shows
    // a good part of the outside's light (the leak this cut is for).
    let uncut = shed(ContactCuts::Off);
    let (_, ratio) = leak(&uncut)[0];
    assert!(ratio > 0.1, "uncut, 1 cm inside reads only {:.1} % of the outside", 100.0 * ratio);
    let summary = bake::cut::summary(&cut.scene);
    assert!(summary.cut > 0 && bake::cut::summary(&uncut.scene).cut == 0);
}

#[test]
fn a_cut_ground_keeps_its_area_and_its_plane_and_the_plan_says_what_was_cut() {
    let b = shed(ContactCuts::Feet);
    let ground: Vec<_> = b.scene.instances.iter().filter(|i| i.material == 0).collect();
    let area: f64 = ground
        .iter()
        .flat_map(|i| (0..i.triangle_count()).map(move |t| i.triangle(t)))
        .map(|[a, b, c]| 0.5 * (b - a).cross(c - a).length() as f64)
        .sum();
    assert!((area - 144.0).abs() < 1e-3, "the cut ground's area is {area} m², not 144");
    for inst in &ground {
        assert!(inst.triangle_count() > 2);
        assert!(inst.positions.iter().all(|p| p.y.abs() < 1e-6));
        assert!((0..inst.triangle_count()).all(|t| inst.face_normal(t).y > 0.999));
    }
    let effect = b.report.plan.effects.iter().find(|e| e.name == "contact cuts").unwrap();
    assert!(effect.on && effect.reason.contains("cut where other surfaces stand on them"), "{}", effect.reason);
    // The report counts the file's triangles, not the pieces.
    assert_eq!(b.report.triangles, 2 + 5 * 12);
}
