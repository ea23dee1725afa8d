//! The Cornell box (fixtures/cornell_box, from Bevy's assets): energy balance, the regression on
//! texel energy sums, the output contract, and determinism across thread counts.
//!
//! Refresh the stored energy sums after a deliberate change of the physics with
//! `BAKE_UPDATE_EXPECTED=1 cargo test --release --test cornell`.

mod common;

use bake::{bake, bake_in_memory, Settings};
use common::fixtures;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn cornell() -> PathBuf {
    fixtures().join("cornell_box/CornellBox.glb")
}

/// The settings the stored expectation was made with, every knob pinned so a change of the
/// defaults does not move it.
fn regression_settings() -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 4096;
    s.hemicube_resolution = 16;
    s.patch_size = 2;
    s.solve.tolerance = 1e-4;
    s.interpolate = 0.0;
    s.emitter_sampling = bake::EmitterSampling::Auto;
    s
}

#[test]
fn cornell_box_emitted_power_equals_absorbed_plus_escaped_within_half_a_percent() {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 8192;
    s.hemicube_resolution = 24;
    let b = bake_in_memory(&cornell(), &s).unwrap();
    let e = &b.report.energy;
    eprintln!("energy audit {e:?}");
    assert!(e.balance_error < 5e-3, "balance error {:.3} %", e.balance_error * 100.0);
    // The box is open at the front: a sizeable part of the light escapes, none is created.
    let esc: f64 = e.escaped.iter().sum();
    assert!(esc > 0.05 * e.emitted.iter().sum::<f64>());
}

#[test]
fn cornell_box_texel_energy_sums_match_the_stored_expectation_within_one_percent() {
    let b = bake_in_memory(&cornell(), &regression_settings()).unwrap();
    let path = fixtures().join("cornell_box/expected_energy.json");
    let actual: serde_json::Map<String, Value> =
        b.report.materials.iter().map(|m| (m.name.clone(), serde_json::json!(m.energy))).collect();
    if std::env::var_os("BAKE_UPDATE_EXPECTED").is_some() {
        let doc = serde_json::json!({
            "about": "Per-material texel energy sums (Σ H·area, RGB) of the Cornell box at texel budget 4096, hemicube 16, patch 2, the emitter sampled directly.",
            "materials": actual,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
        return;
    }
    let expected: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let expected = expected["materials"].as_object().unwrap();
    assert_eq!(expected.len(), actual.len(), "materials baked");
    for (name, want) in expected {
        let got = &actual[name];
        for k in 0..3 {
            let (w, g) = (want[k].as_f64().unwrap(), got[k].as_f64().unwrap());
            assert!((g - w).abs() <= 0.01 * w.abs().max(1e-12), "{name} channel {k}: {g} vs stored {w}");
        }
    }
}

/// Checks the output contract of a bake folder against its input.
pub fn check_contract(input: &Path, out: &Path) {
    let stem = input.file_stem().unwrap().to_string_lossy().to_string();
    let gltf_path = out.join(format!("{stem}.gltf"));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&gltf_path).unwrap()).unwrap();
    let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    // The output is valid glTF for the gltf crate and loads in our own loader.
    gltf::Gltf::open(&gltf_path).expect("output parses and validates");
    let baked = bake::scene::load(&gltf_path).expect("output loads");

    let used: Vec<&str> = doc["extensionsUsed"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(used.contains(&"MOZ_lightmap"));
    let required: Vec<&str> =
        doc["extensionsRequired"].as_array().map(|a| a.iter().filter_map(Value::as_str).collect()).unwrap_or_default();
    assert!(!required.contains(&"MOZ_lightmap"));

    let input_scene = bake::scene::load(input).unwrap();
    let input_json = &input_scene.json;
    // Nothing of the input is lost: nodes (names, order), materials, textures, images.
    let names = |d: &Value, k: &str| -> Vec<Value> {
        d[k].as_array().map(|a| a.iter().map(|n| n["name"].clone()).collect()).unwrap_or_default()
    };
    assert_eq!(names(input_json, "nodes"), names(&doc, "nodes"));
    let mats_in = names(input_json, "materials");
    assert_eq!(mats_in[..], names(&doc, "materials")[..mats_in.len()]);
    for k in ["textures", "images", "samplers"] {
        let a = input_json[k].as_array().cloned().unwrap_or_default();
        let b = doc[k].as_array().cloned().unwrap_or_default();
        assert!(b.len() >= a.len());
        for (x, y) in a.iter().zip(&b) {
            if k == "images" {
                assert_eq!(x.get("name"), y.get("name"));
            } else {
                assert_eq!(x, y, "{k} changed");
            }
        }
    }

    for m in report["materials"].as_array().unwrap() {
        let name = m["name"].as_str().unwrap();
        let gi =
            doc["materials"].as_array().unwrap().iter().position(|x| x["name"] == name).expect("material in output");
        let moz = &doc["materials"][gi]["extensions"]["MOZ_lightmap"];
        assert_eq!(moz["intensity"], 1.0);
        let set = moz["texCoord"].as_u64().unwrap() as usize;
        assert_eq!(set, m["tex_coord"].as_u64().unwrap() as usize);
        let tex = &doc["textures"][moz["index"].as_u64().unwrap() as usize];
        let img = &doc["images"][tex["source"].as_u64().unwrap() as usize];
        assert!(img.get("mimeType").is_none(), "EXR image must not carry a mimeType");
        let uri = img["uri"].as_str().unwrap();
        let exr = out.join(urlencoding::decode(uri).unwrap().as_ref());
        let (w, h, _) = bake::lightmap::read_exr(&exr).unwrap();
        assert_eq!((w as u64, h as u64), (m["width"].as_u64().unwrap(), m["height"].as_u64().unwrap()));

        // Every baked primitive of this material has the lightmap set, inside [0, 1], and no
        // texel is shared by triangles of two different charts.
        let mi = baked.materials.iter().position(|x| x.gltf_index == Some(gi)).unwrap();
        let insts: Vec<usize> = (0..baked.instances.len()).filter(|&i| baked.instances[i].material == mi).collect();
        assert!(!insts.is_empty());
        let mut uvs = Vec::new();
        let mut next = 0;
        for &i in &insts {
            let inst = &baked.instances[i];
            let set_uv = inst.texcoords.get(set).unwrap_or_else(|| panic!("node {} lacks TEXCOORD_{set}", inst.node));
            assert!(set == 1 || inst.texcoords.len() > 1, "TEXCOORD_1 exists on node {}", inst.node);
            assert!(set_uv.iter().all(|p| (0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y)));
            let chart = bake::unwrap::charts_by_shared_vertices(&inst.indices, set_uv, next);
            next = chart.iter().max().map_or(next, |c| c + 1);
            uvs.push(bake::unwrap::InstanceUv {
                uv: set_uv.clone(),
                xref: vec![],
                indices: inst.indices.clone(),
                chart,
            });
        }
        bake::unwrap::validate_layout(&baked, &insts, &uvs, w as u32, h as u32).unwrap();
    }
    // Every triangle primitive in the output is baked.
    let baked_materials: Vec<usize> = report["materials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            baked
                .materials
                .iter()
                .position(|x| {
                    x.name == m["name"].as_str().unwrap()
                        || x.gltf_index.is_some_and(|g| doc["materials"][g]["name"] == m["name"])
                })
                .unwrap()
        })
        .collect();
    for inst in &baked.instances {
        assert!(baked_materials.contains(&inst.material), "node {} has no lightmap", inst.node);
    }
}

#[test]
fn cornell_box_bake_meets_the_output_contract() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    bake(&cornell(), &out, &regression_settings()).unwrap();
    check_contract(&cornell(), &out);
}

#[test]
fn instanced_mesh_and_default_material_bake_into_separate_lightmap_regions() {
    let dir = tempfile::tempdir().unwrap();
    let input = common::bakeable::instanced_scene(dir.path());
    let out = dir.path().join("baked");
    let report = bake(&input, &out, &regression_settings()).unwrap();
    check_contract(&input, &out);
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(out.join("instanced.gltf")).unwrap()).unwrap();
    // The two nodes of the tile now own different meshes, each with its own lightmap UVs.
    let (m2, m3) = (doc["nodes"][2]["mesh"].as_u64().unwrap(), doc["nodes"][3]["mesh"].as_u64().unwrap());
    assert_ne!(m2, m3);
    assert_eq!(doc["meshes"][m2 as usize]["name"], doc["meshes"][m3 as usize]["name"]);
    let uv = |m: u64| doc["meshes"][m as usize]["primitives"][0]["attributes"]["TEXCOORD_1"].as_u64().unwrap();
    assert_ne!(uv(m2), uv(m3));
    // The default material became a material of its own, carrying the lightmap.
    let default = report.materials.iter().find(|m| m.gltf_index.is_none()).expect("default material baked");
    assert!(default.texels > 0);
    assert_eq!(doc["materials"].as_array().unwrap().len(), 3);
}

#[test]
fn rebaking_a_baked_scene_reproduces_its_lightmaps_within_one_percent() {
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("first");
    let r1 = bake(&cornell(), &first, &regression_settings()).unwrap();
    let second = dir.path().join("second");
    let r2 = bake(&first.join("CornellBox.gltf"), &second, &regression_settings()).unwrap();
    assert_eq!(r1.materials.len(), r2.materials.len());
    for (a, b) in r1.materials.iter().zip(&r2.materials) {
        assert_eq!(a.name, b.name);
        for k in 0..3 {
            assert!(
                (a.energy[k] - b.energy[k]).abs() <= 0.01 * a.energy[k],
                "{}: {:?} vs {:?}",
                a.name,
                a.energy,
                b.energy
            );
        }
    }
    check_contract(&first.join("CornellBox.gltf"), &second);
}

#[test]
fn same_input_gives_identical_exr_gltf_and_picture_bytes_with_one_or_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: usize| {
        let out = dir.path().join(format!("t{threads}"));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| bake(&cornell(), &out, &regression_settings())).unwrap();
        out
    };
    let (a, b) = (run(1), run(2));
    let mut files: Vec<PathBuf> =
        ["CornellBox.gltf", "CornellBox.bin", "preview.png", "lightmaps.png"].iter().map(PathBuf::from).collect();
    for e in std::fs::read_dir(a.join("lightmaps")).unwrap() {
        files.push(Path::new("lightmaps").join(e.unwrap().file_name()));
    }
    assert!(files.len() > 5);
    for f in files {
        assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{} differs", f.display());
    }
}

#[test]
fn materials_holding_the_same_mesh_at_different_places_share_one_lightmap_layout() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = common::SceneBuilder::default();
    let (a, b) = (sb.material(common::Mat::diffuse(0.3)), sb.material(common::Mat::diffuse(0.7)));
    let light = sb.material(common::Mat::emitter(2.0, 0.0));
    let v = glam::Vec3::new;
    sb.cube(v(0., 0., 0.), v(1., 1., 1.), a, false, 3);
    sb.cube(v(3., 0., 0.), v(4., 1., 1.), b, false, 3);
    sb.quad([v(-1., 3., -1.), v(5., 3., -1.), v(5., 3., 2.), v(-1., 3., 2.)], light, 1);
    let path = sb.write(dir.path(), "two_cubes.gltf");
    let mut s = Settings::default();
    s.unwrap.texel_budget = 2048;
    s.hemicube_resolution = 8;
    let baked = bake_in_memory(&path, &s).unwrap();
    let atlas = |m: usize| baked.unwrap.atlases.iter().find(|x| x.materials == [m]).unwrap();
    let (aa, ab) = (atlas(a), atlas(b));
    assert_eq!((aa.width, aa.height), (ab.width, ab.height));
    assert_eq!(aa.instances.len(), ab.instances.len());
    for (&ia, &ib) in aa.instances.iter().zip(&ab.instances) {
        assert_eq!(baked.unwrap.uvs[ia].uv, baked.unwrap.uvs[ib].uv);
        assert_eq!(baked.unwrap.uvs[ia].indices, baked.unwrap.uvs[ib].indices);
    }
}
