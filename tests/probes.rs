//! Irradiance probes (`--probes`, nodes with `extras.bake` `"probe"`): what a probe gathers, where
//! grid probes go, and what probes.json holds.

mod common;

use bake::probes::{irradiance, ProbeSet};
use bake::settings::ProbeSpacing;
use bake::{bake_in_memory, Settings};
use common::{Mat, SceneBuilder};
use glam::Vec3;
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// The 26 directions of a 3 × 3 × 3 grid's neighbours.
fn directions26() -> Vec<Vec3> {
    let mut out = Vec::new();
    for x in -1..=1 {
        for y in -1..=1 {
            for z in -1..=1 {
                if (x, y, z) != (0, 0, 0) {
                    out.push(Vec3::new(x as f32, y as f32, z as f32).normalize());
                }
            }
        }
    }
    out
}

/// `sb`'s scene written to `dir` with a node at each of `probes` whose `extras.bake` is `"probe"`.
fn write_with_probe_nodes(sb: &SceneBuilder, dir: &Path, probes: &[Vec3]) -> PathBuf {
    let mut doc: Value = sb.json();
    for p in probes {
        let nodes = doc["nodes"].as_array_mut().unwrap();
        nodes.push(json!({"name": "probe", "translation": p.to_array(), "extras": {"bake": "probe"}}));
        let i = nodes.len() - 1;
        doc["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(i));
    }
    let path = dir.join("scene.gltf");
    std::fs::write(&path, serde_json::to_string(&doc).unwrap()).unwrap();
    path
}

fn settings(probes: ProbeSpacing) -> Settings {
    let mut s = Settings { probes, cache: bake::settings::Location::Off, ..Default::default() };
    s.unwrap.texel_budget = 4096;
    s
}

fn probes_of(path: &Path, s: &Settings) -> (ProbeSet, bake::report::ProbesReport) {
    let b = bake_in_memory(path, s).unwrap();
    (b.probes.expect("probes asked for"), b.report.probes.expect("the report's probes"))
}

#[test]
fn a_probe_in_a_white_furnace_sees_pi_l_over_one_minus_rho_in_every_direction() {
    let dir = tempfile::tempdir().unwrap();
    let rho = 0.9f32;
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat { albedo: [rho; 3], emission: [1.0; 3], strength: 2.0 });
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 2);
    let path = write_with_probe_nodes(&sb, dir.path(), &[Vec3::splat(0.5), Vec3::new(0.1, 0.9, 0.2)]);
    let (set, report) = probes_of(&path, &settings(ProbeSpacing::Every(0.25)));
    // L = 2 emitted: E = π · L / (1 − ρ) from every side, everywhere inside.
    let expected = PI * 2.0 / (1.0 - rho as f64);
    assert_eq!((report.count, report.dropped, report.from_nodes), (64 + 2, 0, 2));
    let mut worst = 0.0f64;
    for p in &set.probes {
        for n in directions26() {
            let e = irradiance(&p.sh, n);
            for c in e.to_array() {
                worst = worst.max((c as f64 - expected).abs() / expected);
            }
        }
    }
    eprintln!("furnace probes: worst {worst:.2e} of {expected:.3}");
    assert!(worst < 2e-3, "worst relative error {worst}");
}

/// A closed room of white walls lit by a point light of 50 cd at its centre, its +x wall red.
fn red_wall_room(dir: &Path, probes: &[Vec3]) -> PathBuf {
    red_wall_room_lit(dir, probes, json!({"type": "point", "intensity": 50.0}))
}

/// [`red_wall_room`] with `light` (its KHR_lights_punctual JSON) at the centre.
fn red_wall_room_lit(dir: &Path, probes: &[Vec3], light: Value) -> PathBuf {
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.7));
    let red = sb.material(Mat { albedo: [0.8, 0.05, 0.05], emission: [0.0; 3], strength: 0.0 });
    // Inward faces: the room's walls one by one, so one can be red.
    let c = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    sb.quad([c(3.0, 0.0, 0.0), c(3.0, 0.0, 3.0), c(3.0, 3.0, 3.0), c(3.0, 3.0, 0.0)], red, 4);
    sb.quad([c(0.0, 0.0, 0.0), c(0.0, 3.0, 0.0), c(0.0, 3.0, 3.0), c(0.0, 0.0, 3.0)], white, 4);
    sb.quad([c(0.0, 0.0, 0.0), c(0.0, 0.0, 3.0), c(3.0, 0.0, 3.0), c(3.0, 0.0, 0.0)], white, 4);
    sb.quad([c(0.0, 3.0, 0.0), c(3.0, 3.0, 0.0), c(3.0, 3.0, 3.0), c(0.0, 3.0, 3.0)], white, 4);
    sb.quad([c(0.0, 0.0, 0.0), c(3.0, 0.0, 0.0), c(3.0, 3.0, 0.0), c(0.0, 3.0, 0.0)], white, 4);
    sb.quad([c(0.0, 0.0, 3.0), c(0.0, 3.0, 3.0), c(3.0, 3.0, 3.0), c(3.0, 0.0, 3.0)], white, 4);
    sb.light(light, Vec3::splat(1.5), glam::Quat::IDENTITY);
    write_with_probe_nodes(&sb, dir, probes)
}

#[test]
fn a_probe_beside_a_red_wall_is_red_on_that_side_only() {
    let dir = tempfile::tempdir().unwrap();
    let path = red_wall_room(dir.path(), &[Vec3::new(2.6, 1.5, 1.5)]);
    let (set, _) = probes_of(&path, &settings(ProbeSpacing::Off));
    assert_eq!(set.probes.len(), 1);
    let p = &set.probes[0];
    let towards = irradiance(&p.sh, Vec3::X);
    let away = irradiance(&p.sh, -Vec3::X);
    eprintln!("facing the red wall {towards}, facing away {away}");
    // Facing the wall the probe sees mostly red; facing away, mostly white walls and the light.
    assert!(towards.x > 3.0 * towards.y, "towards the red wall: {towards}");
    assert!(away.x < 1.5 * away.y, "away from it: {away}");
    assert!(towards.min_element() > 0.0 && away.min_element() > 0.0);
}

#[test]
fn a_light_baked_indirect_leaves_its_direct_light_out_of_the_probes_and_keeps_its_bounce() {
    let dir = tempfile::tempdir().unwrap();
    // 0.7 under the light: E⊥ = I / d².
    let at = Vec3::new(1.5, 0.8, 1.5);
    let sh = |mode: &str| {
        let d = dir.path().join(mode);
        std::fs::create_dir_all(&d).unwrap();
        let light = json!({"type": "point", "intensity": 50.0, "extras": {"bake": mode}});
        let path = red_wall_room_lit(&d, &[at], light);
        probes_of(&path, &settings(ProbeSpacing::Off)).0.probes[0].sh
    };
    let (all, indirect) = (sh("all"), sh("indirect"));
    // The delta's l ≤ 2 projection read towards it: E⊥ · Σ Â_l (2l + 1) / 4π = 1.0625 E⊥.
    let want = 50.0 / (0.7f64 * 0.7) * 1.0625;
    let direct = irradiance(&all, Vec3::Y) - irradiance(&indirect, Vec3::Y);
    eprintln!("the light's direct part at the probe: {direct} against {want:.3}");
    for c in direct.to_array() {
        assert!((c as f64 - want).abs() < 2e-3 * want, "{c} against {want}");
    }
    // Read facing away, the same delta gives E⊥ · Σ Â_l (2l + 1) P_l(−1) / 4π = 0.0625 E⊥ (the l ≤ 2
    // ringing): the room's bounce is the same surfaces' light in both bakes.
    let away = irradiance(&all, -Vec3::Y) - irradiance(&indirect, -Vec3::Y);
    for c in away.to_array() {
        assert!((c as f64 - want / 17.0).abs() < 2e-3 * want, "{c} against {}", want / 17.0);
    }
    assert!(irradiance(&indirect, -Vec3::Y).min_element() > 0.0, "no bounce left");
}

#[test]
fn grid_probes_inside_a_closed_object_are_dropped_and_none_sits_inside_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let white = sb.material(Mat::diffuse(0.5));
    let glow = sb.material(Mat::emitter(1.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::splat(4.0), glow, true, 4);
    // A solid block holding the 8 nodes at 1.5 and 2.5 along each axis, with room to spare for a
    // quarter-spacing move.
    let (lo, hi) = (Vec3::splat(1.2), Vec3::splat(2.8));
    sb.cube(lo, hi, white, false, 2);
    // A node probe inside the block: kept, and reported.
    let path = write_with_probe_nodes(&sb, dir.path(), &[Vec3::splat(2.0)]);
    let (set, report) = probes_of(&path, &settings(ProbeSpacing::Every(1.0)));
    let grid = set.grid.as_ref().unwrap();
    assert_eq!(grid.counts, [4, 4, 4]);
    assert_eq!(report.dropped, 8, "{report:?}");
    assert_eq!(report.nodes_inside, vec![report_node(&path)]);
    let inside = |p: Vec3| p.cmpgt(lo).all() && p.cmplt(hi).all();
    for (i, &k) in grid.index.iter().enumerate() {
        let at =
            Vec3::from(grid.origin) + Vec3::new((i % 4) as f32, (i / 4 % 4) as f32, (i / 16) as f32) * grid.spacing;
        assert_eq!(k < 0, inside(at), "node {i} at {at}");
    }
    assert!(set.probes.iter().filter(|p| p.node.is_none()).all(|p| !inside(Vec3::from(p.position))));
    assert_eq!(set.probes.len(), 64 - 8 + 1);
}

/// The index of the probe node `write_with_probe_nodes` added last.
fn report_node(path: &Path) -> usize {
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    doc["nodes"].as_array().unwrap().len() - 1
}

#[test]
fn probes_json_holds_the_basis_the_grid_and_every_probe_and_is_the_same_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let path = red_wall_room(dir.path(), &[Vec3::new(1.0, 1.0, 1.0)]);
    let out = |threads: &str| {
        let o = dir.path().join(format!("out{threads}"));
        let run = std::process::Command::new(env!("CARGO_BIN_EXE_bake"))
            .args([
                path.to_str().unwrap(),
                "--out",
                o.to_str().unwrap(),
                "--probes",
                "1",
                "--no-cache",
                "--quality",
                "draft",
            ])
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        std::fs::read(o.join("probes.json")).unwrap()
    };
    let (one, two) = (out("1"), out("2"));
    assert_eq!(one, two, "probes.json differs between 1 and 2 threads");
    let doc: Value = serde_json::from_slice(&one).unwrap();
    assert_eq!(doc["basis"], "sh2-radiance");
    assert_eq!(doc["grid"]["counts"], json!([3, 3, 3]));
    let probes = doc["probes"].as_array().unwrap();
    assert_eq!(probes.len(), 27 + 1);
    assert!(probes.iter().all(|p| p["sh"].as_array().unwrap().len() == 9));
    assert_eq!(probes[27]["node"], json!(report_node(&path)));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out1/report.json")).unwrap()).unwrap();
    assert_eq!(report["probes"]["count"], 28);
    assert_eq!(report["probes"]["spacing"], 1.0);
    // Bevy's volume: the room's cells, its +X side red beside the red wall.
    assert_eq!(doc["grid"]["bevy"]["translation"], json!([1.5, 1.5, 1.5]));
    assert_eq!(doc["grid"]["bevy"]["scale"], json!([3.0, 3.0, 3.0]));
    let file = std::fs::read(dir.path().join("out1/probes.ktx2")).unwrap();
    let ktx = ktx2::Reader::new(&file[..]).expect("a KTX2 file ktx2 reads");
    let h = ktx.header();
    assert_eq!(h.format, Some(ktx2::Format::R16G16B16A16_SFLOAT));
    assert_eq!((h.pixel_width, h.pixel_height, h.pixel_depth, h.level_count), (3, 6, 9, 1));
    assert_eq!(ktx.color_model(), Some(ktx2::ColorModel::RGBSDA));
    assert_eq!(ktx.transfer_function(), Some(ktx2::TransferFunction::Linear));
    let data = ktx.levels().next().unwrap().data;
    let texel = |x: usize, t: usize, p: usize| {
        let at = ((p * 6 + t) * 3 + x) * 8;
        [0, 1, 2].map(|k| {
            exr::prelude::f16::from_bits(u16::from_le_bytes([data[at + 2 * k], data[at + 2 * k + 1]])).to_f32()
        })
    };
    // Node (2, 1, 1), 0.5 from the red wall: +X is t = y, p = z; −X is t = y + Ry.
    let (plus, minus) = (texel(2, 1, 1), texel(2, 1 + 3, 1));
    assert!(plus[0] > 2.0 * plus[1], "+X {plus:?}");
    assert!(minus[0] < 1.5 * minus[1], "−X {minus:?}");
}

#[test]
fn no_probes_are_written_when_none_are_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let glow = sb.material(Mat::emitter(1.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::ONE, glow, true, 2);
    let path = sb.write(dir.path(), "room.gltf");
    let b = bake_in_memory(&path, &settings(ProbeSpacing::Off)).unwrap();
    assert!(b.probes.is_none() && b.report.probes.is_none());
    let line = b.report.plan.effects.iter().find(|e| e.name == "probes").expect("the plan's probes line");
    assert!(!line.on, "{}", line.reason);
}
