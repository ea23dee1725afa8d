//! Light groups: one lightmap set per group of sources from one set of form factors; a material's
//! groups sum to its full lightmap (radiosity is linear in what emits), and `extras.bake_group`
//! merges sources.

mod common;

use common::{fixtures, Mat, SceneBuilder};
use glam::{Quat, Vec3};
use serde_json::json;
use std::path::{Path, PathBuf};

/// A floor and a wall under two emissive tiles (m2 "lamp", m3 "glow" with `bake_group` "fire"),
/// a point light on a node with `bake_group` "fire" and another named "key", written to
/// `dir/scene.gltf`.
fn scene(dir: &Path) -> PathBuf {
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.6));
    let wall = sb.material(Mat::diffuse(0.8));
    let lamp = sb.material(Mat::emitter(4.0, 0.0));
    let glow = sb.material(Mat { albedo: [0.2; 3], emission: [1.0, 0.4, 0.1], strength: 2.0 });
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 2);
    sb.quad([v(-2., 0., -2.), v(2., 0., -2.), v(2., 2., -2.), v(-2., 2., -2.)], wall, 2);
    sb.quad([v(-0.5, 2., -0.5), v(0.5, 2., -0.5), v(0.5, 2., 0.5), v(-0.5, 2., 0.5)], lamp, 1);
    sb.quad([v(1.0, 0.3, 1.0), v(1.0, 0.3, 1.4), v(1.4, 0.3, 1.4), v(1.4, 0.3, 1.0)].map(|p| p), glow, 1);
    sb.light(json!({"type": "point", "intensity": 6.0, "name": "bulb"}), v(-1.0, 1.0, 1.0), Quat::IDENTITY);
    sb.light(json!({"type": "point", "intensity": 3.0, "name": "key"}), v(1.0, 1.5, -1.0), Quat::IDENTITY);
    let mut doc = sb.json();
    doc["materials"][2]["name"] = json!("lamp");
    doc["materials"][3]["name"] = json!("glow");
    doc["materials"][3]["extras"] = json!({"bake_group": "fire"});
    for n in doc["nodes"].as_array_mut().unwrap() {
        if n.pointer("/extensions/KHR_lights_punctual/light") == Some(&json!(0)) {
            n["extras"] = json!({"bake_group": "fire"});
        }
    }
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("scene.gltf");
    std::fs::write(&p, serde_json::to_string(&doc).unwrap()).unwrap();
    p
}

fn read(path: &Path) -> Vec<[f32; 3]> {
    bake::lightmap::read_exr(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).2
}

#[test]
fn each_material_s_light_groups_sum_to_its_full_lightmap_and_bake_group_merges_sources() {
    let dir = tempfile::tempdir().unwrap();
    let input = scene(&dir.path().join("src"));
    let out = dir.path().join("out");
    let mut s = common::bakeable::quick();
    s.sky = [0.3; 3];
    s.light_groups = true;
    let r = bake::bake(&input, &out, &s).unwrap();
    let names: Vec<&str> = r.light_groups.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["fire", "key", "lamp", "sky"], "lights first, then emissive materials, then the sky");
    assert_eq!(r.light_groups[0].sources, ["light bulb", "material glow"]);
    assert_eq!(r.light_groups[3].sources, ["sky"]);
    let files: Vec<String> = r.materials.iter().map(|m| m.lightmap.clone()).collect();
    for (k, file) in files.iter().enumerate() {
        let full = read(&out.join(file));
        let parts: Vec<Vec<[f32; 3]>> = r.light_groups.iter().map(|g| read(&out.join(&g.files[k]))).collect();
        for c in 0..3 {
            let peak = full.iter().map(|p| p[c]).fold(0.0f32, f32::max) as f64;
            assert!(peak > 0.0, "{file} is lit");
            let worst = (0..full.len())
                .map(|t| (parts.iter().map(|p| p[t][c] as f64).sum::<f64>() - full[t][c] as f64).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-5 * peak, "{file} channel {c}: groups sum off by {worst} of {peak}");
        }
        // Every group lights every material here, each less than all of them together.
        for (g, p) in r.light_groups.iter().zip(&parts) {
            let (e, total): (f64, f64) = (p.iter().map(|v| v[0] as f64).sum(), full.iter().map(|v| v[0] as f64).sum());
            assert!(e > 0.0 && e < total, "{file}: group {} holds {e} of {total}", g.name);
        }
    }
}

#[test]
fn a_single_group_holding_every_source_writes_the_full_lightmaps_bits() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = bake::Settings::default();
    s.unwrap.texel_budget = 4096;
    s.light_groups = true;
    let out = dir.path().join("out");
    let r = bake::bake(&fixtures().join("cornell_box/CornellBox.glb"), &out, &s).unwrap();
    assert_eq!(r.light_groups.len(), 1, "the Cornell box has one emissive material and no other light");
    for (m, g) in r.materials.iter().zip(&r.light_groups[0].files) {
        let (a, b) = (std::fs::read(out.join(&m.lightmap)).unwrap(), std::fs::read(out.join(g)).unwrap());
        assert!(a == b, "{g} differs from {}", m.lightmap);
    }
    // Without the flag no group is baked.
    s.light_groups = false;
    let r = bake::bake(&fixtures().join("cornell_box/CornellBox.glb"), &dir.path().join("plain"), &s).unwrap();
    assert!(r.light_groups.is_empty());
}
