//! Rooms as others model them: lamps flush against the surfaces they light, a building lit only
//! by its glowing windows, a box room shaded smooth. The energy audit holds each within half a
//! percent at the default settings, and says what shading normals add (tools/make_room.py writes
//! the same rooms for the bench).

mod common;

use bake::{bake_in_memory, Baked, Settings};
use common::{Mat, SceneBuilder};
use glam::Vec3;

/// The inward faces of a 4 × 3 × 4 m room (x 0..4, y 0..3, z 0..4) open on its +z side, each
/// counter-clockwise from inside.
fn room_faces() -> Vec<[Vec3; 4]> {
    let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    let (w, h, d) = (4.0, 3.0, 4.0);
    vec![
        [v(0., 0., 0.), v(0., 0., d), v(w, 0., d), v(w, 0., 0.)],
        [v(0., h, 0.), v(w, h, 0.), v(w, h, d), v(0., h, d)],
        [v(0., 0., 0.), v(w, 0., 0.), v(w, h, 0.), v(0., h, 0.)],
        [v(0., 0., d), v(0., 0., 0.), v(0., h, 0.), v(0., h, d)],
        [v(w, 0., 0.), v(w, 0., d), v(w, h, d), v(w, h, 0.)],
    ]
}

/// The room's faces as one mesh whose corners are shared, each vertex's normal the normalized sum
/// of its faces' (Blender's "shade smooth" on a box: up to 55° off the faces at the corners).
fn smooth_room(sb: &mut SceneBuilder, material: usize) {
    let (mut pos, mut sums, mut idx): (Vec<Vec3>, Vec<Vec3>, Vec<u32>) = (Vec::new(), Vec::new(), Vec::new());
    for f in room_faces() {
        let n = (f[1] - f[0]).cross(f[3] - f[0]).normalize();
        let ids: Vec<u32> = f
            .iter()
            .map(|&p| {
                let k = pos.iter().position(|&q| q.distance(p) < 1e-6).unwrap_or_else(|| {
                    pos.push(p);
                    sums.push(Vec3::ZERO);
                    pos.len() - 1
                });
                sums[k] += n;
                k as u32
            })
            .collect();
        idx.extend([ids[0], ids[1], ids[2], ids[0], ids[2], ids[3]]);
    }
    let nor = sums.iter().map(|n| n.normalize().to_array()).collect();
    sb.mesh(pos.iter().map(|p| p.to_array()).collect(), nor, idx, material);
}

/// The room (flat or smooth-shaded) lit by a 1 × 1 × 0.05 m slab of emission 8 flush against
/// its ceiling.
fn slab_room(dir: &std::path::Path, smooth: bool) -> Baked {
    let mut sb = SceneBuilder::default();
    let wall = sb.material(Mat::diffuse(0.7));
    let lamp = sb.material(Mat::emitter(8.0, 0.8));
    if smooth {
        smooth_room(&mut sb, wall);
    } else {
        for f in room_faces() {
            sb.quad(f, wall, 1);
        }
    }
    sb.cube(Vec3::new(1.5, 2.95, 1.5), Vec3::new(2.5, 3.0, 2.5), lamp, false, 1);
    let path = sb.write(dir, if smooth { "smooth.gltf" } else { "flat.gltf" });
    bake_in_memory(&path, &Settings::default()).unwrap()
}

#[test]
fn a_lamp_slab_flush_against_a_ceiling_keeps_the_audit_within_half_a_percent() {
    let dir = tempfile::tempdir().unwrap();
    let b = slab_room(dir.path(), false);
    let e = &b.report.energy;
    // Before the ceiling texels along the slab's sides were sampled in their open part and probed
    // finely, and took their texel's mean form factor, the receivers took 10–16 % less of the
    // sides' light than the sides sent: 1.16 %.
    assert!(e.balance_error < 0.005, "balance {}", e.balance_error);
    assert!(e.shading_normals.is_none(), "face normals only: {:?}", e.shading_normals);
}

/// The flat room lit only by a glowing 0.02 × 0.6 × 1.2 m panel (emission 4) whose back lies at
/// x = `back` (0: on the x = 0 wall; negative: pressed into it).
fn panel_room(dir: &std::path::Path, back: f32) -> Baked {
    let mut sb = SceneBuilder::default();
    let wall = sb.material(Mat::diffuse(0.7));
    let panel = sb.material(Mat::emitter(4.0, 0.8));
    for f in room_faces() {
        sb.quad(f, wall, 1);
    }
    sb.cube(Vec3::new(back, 1.0, 1.4), Vec3::new(back + 0.02, 1.6, 2.6), panel, false, 1);
    let path = sb.write(dir, "panel.gltf");
    bake_in_memory(&path, &Settings::default()).unwrap()
}

#[test]
fn a_glowing_panel_on_a_wall_keeps_the_audit_within_half_a_percent() {
    let dir = tempfile::tempdir().unwrap();
    let b = panel_room(dir.path(), 0.0);
    assert!(b.report.energy.balance_error < 0.005, "balance {}", b.report.energy.balance_error);
}

#[test]
fn a_panel_hung_a_little_in_front_of_a_wall_keeps_the_audit_within_half_a_percent() {
    let dir = tempfile::tempdir().unwrap();
    let b = panel_room(dir.path(), 0.03);
    // The wall behind the panel holds the light bouncing in the 3 cm between them. Before its
    // texels formed patches apart from the wall beside the panel, those patches averaged the two
    // and the audit was off by 1.06 %.
    assert!(b.report.energy.balance_error < 0.005, "balance {}", b.report.energy.balance_error);
}

#[test]
fn a_panel_hung_a_millimetre_off_a_wall_touches_it_balances_and_leaves_no_bright_print_behind() {
    let dir = tempfile::tempdir().unwrap();
    let b = panel_room(dir.path(), 0.001);
    let e = &b.report.energy;
    // The gap is a sixty-fifth of a texel: the wall behind the panel and the panel's back touch
    // (before: 2.8 %, the wall's texels along the panel's outline standing for their whole texel
    // from one side of the gap or the other).
    assert!(e.balance_error < 0.005, "balance {}", e.balance_error);
    let touching: Vec<_> = b.texels.elements.iter().filter(|e| e.touching).collect();
    assert!(touching.iter().all(|e| e.hidden));
    assert!(b.report.notes.iter().any(|n| n.contains("face another surface")), "{:?}", b.report.notes);
    // Wall behind and back in front: the two 1.2 × 0.6 m faces, within a texel row around them.
    let area: f32 = touching.iter().map(|e| e.area).sum();
    assert!((area / (2.0 * 0.72) - 1.0).abs() < 0.1, "touching area {area}");
    // What it emits: front and sides, not the back that faces the wall.
    let exact = std::f64::consts::PI * 4.0 * (0.72 + 0.072) * 3.0;
    let emitted: f64 = e.emitted.iter().sum();
    assert!((emitted / exact - 1.0).abs() < 0.01, "emitted {emitted} against {exact}");
    // The wall's texels behind the panel are filled from their neighbours: none holds the gap's
    // light (ten times the wall beside the panel before), which bilinear filtering would show as
    // a bright rim around it.
    for (ai, lm) in b.lightmaps.iter().enumerate() {
        let value = |e: &bake::raster::Element| lm.texels[(e.y * lm.width + e.x) as usize][0];
        let here = b.texels.elements.iter().filter(|e| e.atlas as usize == ai);
        let open = here.clone().filter(|e| !e.touching).map(value).fold(0.0f32, f32::max);
        let filled = here.filter(|e| e.touching).map(value).fold(0.0f32, f32::max);
        assert!(filled <= open, "atlas {ai}: a touching texel holds {filled}, the others at most {open}");
    }
}

#[test]
fn a_panel_pressed_half_into_a_wall_sends_only_from_its_part_in_the_room_and_balances() {
    let dir = tempfile::tempdir().unwrap();
    let b = panel_room(dir.path(), -0.01);
    let e = &b.report.energy;
    // Its 2 cm sides' texels run through the wall's plane. Before their pieces were clipped to
    // their sample point's side of it, their hemicubes sent the whole texel's light into the room
    // while the wall's texels took the light of the part in the room: 0.73 %.
    assert!(e.balance_error < 0.005, "balance {}", e.balance_error);
    // What it emits: front and back whole (the back shines into the void behind the wall), and
    // of its sides the half on each texel's sample point's side of the wall, the room's half or
    // the void's: π·L·(0.72 + 0.72 + 0.036) m² with L = 4 in each channel.
    let exact = std::f64::consts::PI * 4.0 * (0.72 + 0.72 + 0.036) * 3.0;
    let emitted: f64 = e.emitted.iter().sum();
    assert!((emitted / exact - 1.0).abs() < 0.01, "emitted {emitted} against {exact}");
}

#[test]
fn a_closed_chapel_lit_only_by_blended_glowing_glass_keeps_the_audit_within_half_a_percent() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let stone = sb.material(Mat::diffuse(0.7));
    let glass = sb.material(Mat { albedo: [0.8, 0.85, 1.0], emission: [1.0, 0.95, 0.85], strength: 3.0 });
    sb.blend(glass, 0.35);
    sb.double_sided(glass);
    sb.transmission(glass, 0.5);
    let v = Vec3::new;
    let (w, h, d) = (8.0f32, 6.0f32, 16.0f32);
    sb.quad([v(0., 0., 0.), v(0., 0., d), v(w, 0., d), v(w, 0., 0.)], stone, 1);
    sb.quad([v(0., h, 0.), v(w, h, 0.), v(w, h, d), v(0., h, d)], stone, 1);
    sb.quad([v(0., 0., 0.), v(w, 0., 0.), v(w, h, 0.), v(0., h, 0.)], stone, 1);
    sb.quad([v(w, 0., d), v(0., 0., d), v(0., h, d), v(w, h, d)], stone, 1);
    // Side walls with five 1.5 × 3 m windows each, 2 m up, the glass in the openings.
    for (x, flip) in [(0.0f32, true), (w, false)] {
        let mut cuts = vec![0.0f32];
        for k in 0..5 {
            cuts.extend([1.25 + 3.0 * k as f32, 2.75 + 3.0 * k as f32]);
        }
        cuts.push(d);
        let mut face = |z0: f32, z1: f32, y0: f32, y1: f32, m: usize| {
            let q = [v(x, y0, z0), v(x, y0, z1), v(x, y1, z1), v(x, y1, z0)];
            // Counter-clockwise from inside: the x = 0 wall faces +x, the x = w wall −x.
            sb.quad(if flip { [q[1], q[0], q[3], q[2]] } else { q }, m, 1);
        };
        for k in 0..cuts.len() - 1 {
            let (z0, z1) = (cuts[k], cuts[k + 1]);
            if k % 2 == 0 {
                face(z0, z1, 0.0, h, stone);
            } else {
                face(z0, z1, 0.0, 2.0, stone);
                face(z0, z1, 5.0, h, stone);
                face(z0, z1, 2.0, 5.0, glass);
            }
        }
    }
    for z in [3.5f32, 6.5, 9.5, 12.5] {
        for x in [2.5f32, 5.5] {
            sb.cube(v(x - 0.25, 0.0, z - 0.25), v(x + 0.25, h, z + 0.25), stone, false, 1);
        }
    }
    let path = sb.write(dir.path(), "chapel.gltf");
    let b = bake_in_memory(&path, &Settings::default()).unwrap();
    let e = &b.report.energy;
    assert!(e.balance_error < 0.005, "balance {}", e.balance_error);
    // The glass passes half of what reaches it out of the building: some light escapes, and
    // nothing else does (the shell is closed).
    let escaped: f64 = e.escaped.iter().sum();
    assert!(escaped > 0.01 * e.emitted.iter().sum::<f64>(), "escaped {escaped}");
}

#[test]
fn a_smooth_shaded_box_room_reports_what_its_normals_add_and_balances_the_rest_as_the_flat_room() {
    let dir = tempfile::tempdir().unwrap();
    let (smooth, flat) = (slab_room(dir.path(), true), slab_room(dir.path(), false));
    let (e, f) = (&smooth.report.energy, &flat.report.energy);
    let s = e.shading_normals.as_ref().expect("the smooth room's normals leave their faces");
    assert!(s.texels > smooth.texels.elements.len() / 2 && s.max_tilt_degrees > 50.0, "{s:?}");
    // Every tilted texel gathered along its face: the share is exact.
    assert_eq!((s.gathered, s.share_error), (s.texels, 0.0));
    // Counted with every texel's own hemicube the audit is off by several percent (7.8 %
    // measured, 13.8 % under --emitter-sampling off): the hemicubes tilted toward the room see
    // less of its open side than the faces do (8.1 %), and the light the texels gather changes by
    // a tenth of that (−0.1 %; +5.3 % under --emitter-sampling off).
    assert!(s.balance_error_as_shaded > 0.03 && s.escaped_share > 0.03, "{s:?}");
    assert!(s.gathered_share.abs() < s.escaped_share, "{s:?}");
    // What the faces leave is the flat room's own error, within half a percent.
    assert!(e.balance_error < 0.005, "rest {} against the flat room's {}", e.balance_error, f.balance_error);
    assert!((e.balance_error - f.balance_error).abs() < 0.002, "rest {} against {}", e.balance_error, f.balance_error);
    // The parts make the whole: |I| lies between |S| − |R| and |S| + |R|.
    let (whole, part, rest) = (s.balance_error_as_shaded, (s.gathered_share + s.escaped_share).abs(), e.balance_error);
    assert!(whole <= part + rest + 1e-12 && whole >= part - rest - 1e-12, "{whole} from {part} and {rest}");
}
