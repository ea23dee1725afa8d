//! Compressed twins bake like their originals. The twins are written by glTF Transform with the
//! encoders production pipelines use (`tools/twins.mjs`: meshoptimizer, Draco, sharp's WebP, Basis
//! Universal's KTX2); `.ci/run` installs them, and without them these tests show as ignored (in
//! CI, where `CI` is set, they fail instead).
//!
//! What each proves:
//! - a lossless encoding (meshopt on the data as it is, lossless WebP) bakes to the same lightmap
//!   bytes as the original;
//! - a lossy one (quantised meshopt, Draco) bakes to the same bytes as its own decoded data
//!   written plain by glTF Transform's decoders (so the loader decodes exactly), its decoded
//!   geometry lies within the quantisation's step of the original's, and each material's energy
//!   within 1 % of the original's (the measured difference: under 0.5 %, from the unwrap's new
//!   layout and the emitter's shifted distance to the ceiling);
//! - a lossy texture (WebP at quality 90, KTX2 UASTC and ETC1S) moves each material's energy by no
//!   more than the decoded reflectance's mean relative error carried through the bounces,
//!   δ / (1 − ρ_max).

mod common;

use common::trials::{run, Tool};
use common::{fixtures, Mat, SceneBuilder};
use glam::Vec3;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Writes the `kind` twin of `input` to `out` with tools/twins.mjs.
fn twin(kind: &str, input: &Path, out: &Path) -> PathBuf {
    let o = Command::new("node").arg(repo().join("tools/twins.mjs")).arg(kind).arg(input).arg(out).output().unwrap();
    assert!(o.status.success(), "twins.mjs {kind} {}: {}", input.display(), String::from_utf8_lossy(&o.stderr));
    out.to_path_buf()
}

fn settings() -> bake::Settings {
    let mut s = common::bakeable::quick();
    s.unwrap.texel_budget = 8192;
    s.sky = [0.0; 3];
    s
}

/// Bakes `input` into `out`; returns each lightmap's bytes by file name and the report. The
/// output, whatever the input's compression, is valid glTF: the validator finds no error.
fn bake_it(input: &Path, out: &Path) -> (BTreeMap<String, Vec<u8>>, Value) {
    bake::bake(input, out, &settings()).unwrap_or_else(|e| panic!("{e}"));
    let baked = out.join(format!("{}.gltf", input.file_stem().unwrap().to_string_lossy()));
    let (errors, validation) = validator_errors(&baked);
    assert_eq!(errors, 0, "{}: {validation}", baked.display());
    let maps = std::fs::read_dir(out.join("lightmaps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    let report = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    (maps, report)
}

/// Each material's energy (Σ texel irradiance × area, R + G + B) from a report.
fn energies(report: &Value) -> BTreeMap<String, f64> {
    report["materials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["name"].as_str().unwrap().to_string(),
                m["energy"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).sum(),
            )
        })
        .collect()
}

fn same_lightmaps(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>, what: &str) {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{what}: the same lightmaps");
    for (name, bytes) in a {
        assert!(bytes == &b[name], "{what}: {name} differs");
    }
}

fn cornell() -> PathBuf {
    fixtures().join("cornell_box/CornellBox.glb")
}

fn meshopt_twin_of_the_data_as_it_is_bakes_to_the_same_lightmap_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let t = twin("meshopt-lossless", &cornell(), &dir.path().join("meshopt.glb"));
    let scene = bake::load_scene(&t).unwrap();
    assert!(scene.decoded.meshopt_views >= 10, "every attribute and index view compressed: {:?}", scene.decoded);
    let (a, _) = bake_it(&cornell(), &dir.path().join("a"));
    let (b, rb) = bake_it(&t, &dir.path().join("b"));
    same_lightmaps(&a, &b, "meshopt twin");
    assert!(rb["plan"].to_string().contains("meshopt"), "the plan says what was decoded: {}", rb["plan"]);
}

/// Total triangle area per material and each triangle's perimeter summed, from a loaded scene.
fn areas(s: &bake::scene::Scene) -> (Vec<f64>, Vec<f64>) {
    let mut area = vec![0.0; s.materials.len()];
    let mut perimeter = vec![0.0; s.materials.len()];
    for inst in &s.instances {
        for t in 0..inst.triangle_count() {
            let [a, b, c] = inst.triangle(t);
            area[inst.material] += 0.5 * (b - a).cross(c - a).length() as f64;
            perimeter[inst.material] += ((b - a).length() + (c - b).length() + (a - c).length()) as f64;
        }
    }
    (area, perimeter)
}

fn quantised_meshopt_and_draco_twins_bake_to_their_decoded_data_and_within_their_quantisation() {
    let dir = tempfile::tempdir().unwrap();
    let original = bake::load_scene(&cornell()).unwrap();
    let (area0, perimeter) = areas(&original);
    let (_, r0) = bake_it(&cornell(), &dir.path().join("original"));
    let e0 = energies(&r0);
    for kind in ["meshopt", "draco"] {
        let t = twin(kind, &cornell(), &dir.path().join(format!("{kind}.glb")));
        let plain = twin("plain", &t, &dir.path().join(format!("{kind}-plain.glb")));
        let s = bake::load_scene(&t).unwrap();
        assert!(s.decoded.any(), "{kind}: {:?}", s.decoded);
        assert!(!bake::load_scene(&plain).unwrap().decoded.any());
        // Exact decoding: the same lightmaps as glTF Transform's own decoding written plain.
        let (a, r) = bake_it(&t, &dir.path().join(kind));
        let (b, _) = bake_it(&plain, &dir.path().join(format!("{kind}-plain")));
        same_lightmaps(&a, &b, kind);
        // Positions are quantised to 14 bits over each mesh's bounds (at most the scene's): a
        // corner moves by at most half a step along each axis, a triangle's area by at most its
        // perimeter times that displacement.
        let step = (original.bounds.1 - original.bounds.0).as_dvec3() / 16383.0;
        let moved = 0.5 * step.length();
        let (area, _) = areas(&s);
        for (m, (a0, a1)) in area0.iter().zip(&area).enumerate() {
            assert!((a1 - a0).abs() <= perimeter[m] * moved, "{kind}: material {m} area {a0} → {a1}");
        }
        for (name, e) in energies(&r) {
            let rel = (e - e0[&name]) / e0[&name];
            assert!(rel.abs() < 0.01, "{kind}: {name} energy {} → {e} ({rel:+.2e})", e0[&name]);
        }
    }
}

/// A closed room lit by a ceiling tile, its floor textured with a colourful PNG (smooth ramps
/// and fine detail, so that lossy encoders have both to keep), written to `dir`.
fn textured_room(dir: &Path) -> PathBuf {
    let (w, h) = (64u32, 64u32);
    let img = image::RgbaImage::from_fn(w, h, |x, y| {
        let stripe = if (x / 4 + y / 4) % 2 == 0 { 40 } else { 0 };
        image::Rgba([(x * 4) as u8 / 2 + 60 + stripe, (y * 4) as u8 / 2 + 40, 200 - stripe, 255])
    });
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    let mut sb = SceneBuilder::default();
    let wall = sb.material(Mat::diffuse(0.7));
    let floor = sb.material(Mat::diffuse(1.0));
    let light = sb.material(Mat::emitter(20.0, 0.0));
    sb.texture(floor, png);
    sb.quad([Vec3::new(-1., 0., -1.), Vec3::new(-1., 0., 1.), Vec3::new(1., 0., 1.), Vec3::new(1., 0., -1.)], floor, 4);
    for f in [
        [Vec3::new(-1., 0., -1.), Vec3::new(1., 0., -1.), Vec3::new(1., 2., -1.), Vec3::new(-1., 2., -1.)],
        [Vec3::new(-1., 0., 1.), Vec3::new(-1., 2., 1.), Vec3::new(1., 2., 1.), Vec3::new(1., 0., 1.)],
        [Vec3::new(-1., 0., -1.), Vec3::new(-1., 2., -1.), Vec3::new(-1., 2., 1.), Vec3::new(-1., 0., 1.)],
        [Vec3::new(1., 0., -1.), Vec3::new(1., 0., 1.), Vec3::new(1., 2., 1.), Vec3::new(1., 2., -1.)],
        [Vec3::new(-1., 2., -1.), Vec3::new(1., 2., -1.), Vec3::new(1., 2., 1.), Vec3::new(-1., 2., 1.)],
    ] {
        sb.quad(f, wall, 4);
    }
    let y = 1.99;
    sb.quad(
        [Vec3::new(-0.3, y, -0.3), Vec3::new(0.3, y, -0.3), Vec3::new(0.3, y, 0.3), Vec3::new(-0.3, y, 0.3)],
        light,
        1,
    );
    sb.write(dir, "room.gltf")
}

/// The linear reflectance of an image's texels (sRGB decoded), as the bake reads it.
fn linear(img: &image::RgbaImage) -> Vec<f64> {
    let lin = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    img.pixels().flat_map(|p| [lin(p[0]), lin(p[1]), lin(p[2])]).collect()
}

/// The first texture's image of a .glb twin (its KTX2 or WebP extension's), decoded by the bake's
/// own image decoder.
fn first_image(glb: &Path) -> image::RgbaImage {
    let bytes = std::fs::read(glb).unwrap();
    let g = gltf::binary::Glb::from_slice(&bytes).unwrap();
    let doc: Value = serde_json::from_slice(&g.json).unwrap();
    let bin = g.bin.as_deref().unwrap();
    let t = &doc["textures"][0];
    let source = ["KHR_texture_basisu", "EXT_texture_webp"]
        .iter()
        .find_map(|e| t["extensions"][e]["source"].as_u64())
        .unwrap_or_else(|| panic!("{}: texture 0 has no KTX2 or WebP source", glb.display()));
    let view = &doc["bufferViews"][doc["images"][source as usize]["bufferView"].as_u64().unwrap() as usize];
    let (off, len) = (view["byteOffset"].as_u64().unwrap_or(0) as usize, view["byteLength"].as_u64().unwrap() as usize);
    bake::decode::decode_image_bytes(&bin[off..off + len]).unwrap()
}

fn lossless_webp_twin_bakes_to_the_same_lightmap_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let room = textured_room(dir.path());
    let t = twin("webp-lossless", &room, &dir.path().join("webp.glb"));
    assert!(std::fs::read_to_string(&room).unwrap().contains("baseColorTexture"));
    let (a, _) = bake_it(&room, &dir.path().join("a"));
    let (b, _) = bake_it(&t, &dir.path().join("b"));
    same_lightmaps(&a, &b, "lossless WebP twin");
}

fn lossy_webp_and_ktx2_twins_move_the_light_by_no_more_than_their_reflectance_error() {
    let dir = tempfile::tempdir().unwrap();
    let room = textured_room(dir.path());
    let (_, r0) = bake_it(&room, &dir.path().join("original"));
    let e0 = energies(&r0);
    let reference = {
        let doc: Value = serde_json::from_slice(&std::fs::read(&room).unwrap()).unwrap();
        let uri = doc["images"][0]["uri"].as_str().unwrap().to_string();
        use base64::Engine;
        let bytes = base64::engine::general_purpose::STANDARD.decode(uri.split_once(",").unwrap().1).unwrap();
        linear(&bake::decode::decode_image_bytes(&bytes).unwrap())
    };
    let mean = reference.iter().sum::<f64>() / reference.len() as f64;
    // The walls' 0.7 is the highest reflectance: light bounces at most that often on average.
    let rho_max = 0.7f64.max(reference.iter().cloned().fold(0.0, f64::max));
    for kind in ["webp", "ktx2-uastc", "ktx2-etc1s"] {
        let t = twin(kind, &room, &dir.path().join(format!("{kind}.glb")));
        let decoded = linear(&first_image(&t));
        assert_eq!(decoded.len(), reference.len(), "{kind}: the same size");
        let delta =
            decoded.iter().zip(&reference).map(|(a, b)| (a - b).abs()).sum::<f64>() / reference.len() as f64 / mean;
        // Lossy, but the same picture: texel errors average out (a wrong decode, channels swapped
        // or rows flipped, would move the mean).
        let drift = (decoded.iter().sum::<f64>() / decoded.len() as f64 - mean).abs() / mean;
        assert!(delta > 0.0 && drift < 0.02, "{kind}: δ {delta:.3e}, mean moved by {drift:.3e}");
        let bound = delta / (1.0 - rho_max);
        let (_, r) = bake_it(&t, &dir.path().join(kind));
        let mut worst = 0.0f64;
        for (name, e) in energies(&r) {
            let rel = (e - e0[&name]) / e0[&name];
            assert!(rel.abs() <= bound, "{kind}: {name} energy moved {rel:+.2e}, over δ/(1 − ρ) = {bound:.2e}");
            worst = worst.max(rel.abs());
        }
        eprintln!(
            "{kind}: reflectance error δ {delta:.2e} (mean {drift:.1e}), bound {bound:.2e}, energy moved ≤ {worst:.2e}"
        );
    }
}

/// The Khronos glTF-Validator's error count on a file.
fn validator_errors(file: &Path) -> (u64, Value) {
    let o = Command::new("node")
        .arg(repo().join("tools/validate.mjs"))
        .arg(file)
        .current_dir(repo().join("tools"))
        .output()
        .unwrap();
    assert!(o.status.success(), "validator on {}: {}", file.display(), String::from_utf8_lossy(&o.stderr));
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    (report["issues"]["numErrors"].as_u64().unwrap(), report)
}

/// The lit floor scene with a node animation (a translation track of 40 keys) in a second buffer.
fn animated_scene(dir: &Path) -> PathBuf {
    use base64::Engine;
    let mut doc = common::bakeable::lit_floor().json();
    let times: Vec<f32> = (0..40).map(|k| k as f32 / 10.0).collect();
    let moves: Vec<[f32; 3]> = (0..40).map(|k| [0.0, (k as f32 * 0.3).sin() * 0.1, 0.0]).collect();
    let mut bin: Vec<u8> = bytemuck::cast_slice(&times).to_vec();
    bin.extend_from_slice(bytemuck::cast_slice(&moves));
    let (views, accessors) = (doc["bufferViews"].as_array().unwrap().len(), doc["accessors"].as_array().unwrap().len());
    let uri =
        format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    doc["buffers"].as_array_mut().unwrap().push(serde_json::json!({"byteLength": bin.len(), "uri": uri}));
    let v = doc["bufferViews"].as_array_mut().unwrap();
    v.push(serde_json::json!({"buffer": 1, "byteOffset": 0, "byteLength": 160}));
    v.push(serde_json::json!({"buffer": 1, "byteOffset": 160, "byteLength": 480}));
    let a = doc["accessors"].as_array_mut().unwrap();
    a.push(serde_json::json!({"bufferView": views, "componentType": 5126, "count": 40, "type": "SCALAR", "min": [0.0], "max": [3.9]}));
    a.push(serde_json::json!({"bufferView": views + 1, "componentType": 5126, "count": 40, "type": "VEC3"}));
    doc["animations"] = serde_json::json!([{"samplers": [{"input": accessors, "output": accessors + 1}],
        "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]}]);
    let p = dir.join("animated.gltf");
    std::fs::write(&p, serde_json::to_string(&doc).unwrap()).unwrap();
    p
}

fn an_animation_left_compressed_keeps_its_meshopt_stream_and_gains_its_decoded_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let t = twin("meshopt", &animated_scene(dir.path()), &dir.path().join("animated-meshopt.glb"));
    let out = dir.path().join("baked");
    let mut s = settings();
    s.glb = true;
    bake::bake(&t, &out, &s).unwrap_or_else(|e| panic!("{e}"));
    let baked = out.join("animated-meshopt.glb");
    let bytes = std::fs::read(&baked).unwrap();
    let glb = gltf::binary::Glb::from_slice(&bytes).unwrap();
    let doc: Value = serde_json::from_slice(&glb.json).unwrap();
    let used = doc["extensionsUsed"].to_string();
    assert!(used.contains("EXT_meshopt_compression"), "the animation's views stay compressed: {used}");
    assert!(!doc["extensionsRequired"].to_string().contains("meshopt"), "{}", doc["extensionsRequired"]);
    let compressed = doc["bufferViews"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["extensions"]["EXT_meshopt_compression"].is_object())
        .count();
    assert!(compressed >= 1, "{}", doc["bufferViews"]);
    let (errors, report) = validator_errors(&baked);
    assert_eq!(errors, 0, "{report}");
    let keys = |p: &Path| -> Vec<u8> {
        let o = Command::new("node")
            .arg("-e")
            .arg(format!(
                "import('@gltf-transform/core').then(async ({{NodeIO}}) => {{ const {{ALL_EXTENSIONS}} = await import('@gltf-transform/extensions'); \
                 const {{MeshoptDecoder}} = await import('meshoptimizer'); await MeshoptDecoder.ready; \
                 const io = new NodeIO().registerExtensions(ALL_EXTENSIONS).registerDependencies({{'meshopt.decoder': MeshoptDecoder}}); \
                 const d = await io.read({:?}); const s = d.getRoot().listAnimations()[0].listSamplers()[0]; \
                 console.log(JSON.stringify([Array.from(s.getInput().getArray()), Array.from(s.getOutput().getArray())])); }})",
                p.to_string_lossy()
            ))
            .current_dir(repo().join("tools"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o.stdout
    };
    // Any loader reads the same animation: glTF Transform decodes it from the stream, a loader
    // without meshopt reads the view's own bytes.
    let decoded: Value = serde_json::from_slice(&keys(&baked)).unwrap();
    assert_eq!(keys(&baked), keys(&t), "the same keys as the twin's");
    let bin = glb.bin.as_deref().unwrap();
    let sampler = &doc["animations"][0]["samplers"][0];
    for (k, which) in ["input", "output"].iter().enumerate() {
        let a = &doc["accessors"][sampler[which].as_u64().unwrap() as usize];
        let v = &doc["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
        let start = v["byteOffset"].as_u64().unwrap_or(0) as usize + a["byteOffset"].as_u64().unwrap_or(0) as usize;
        let n = a["count"].as_u64().unwrap() as usize * [1, 3][k];
        let (size, value): (usize, fn(&[u8]) -> f64) = match a["componentType"].as_u64().unwrap() {
            5126 => (4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
            // glTF Transform hands quantised tracks over as their stored integers.
            5122 => (2, |b| i16::from_le_bytes([b[0], b[1]]) as f64),
            5123 => (2, |b| u16::from_le_bytes([b[0], b[1]]) as f64),
            5120 => (1, |b| b[0] as i8 as f64),
            5121 => (1, |b| b[0] as f64),
            c => panic!("componentType {c}"),
        };
        let stride = v["byteStride"].as_u64().map_or(size * [1, 3][k], |s| s as usize);
        let per = [1, 3][k];
        let plain: Vec<f64> = (0..n).map(|i| value(&bin[start + (i / per) * stride + (i % per) * size..])).collect();
        let js: Vec<f64> = decoded[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(plain.len(), js.len());
        for (p, j) in plain.iter().zip(&js) {
            assert!((p - j).abs() <= 1e-6 * j.abs().max(1.0), "{which}: fallback {p} against decoded {j}");
        }
    }
}

fn main() {
    let found =
        ["@gltf-transform/core", "@gltf-transform/functions", "meshoptimizer", "draco3dgltf", "sharp", "ktx2-encoder"]
            .iter()
            .all(|p| repo().join("tools/node_modules").join(p).is_dir());
    let tool: &'static Tool = Box::leak(Box::new(Tool {
        what: "glTF Transform and its encoders (npm @gltf-transform/cli and ktx2-encoder in tools/)",
        found,
    }));
    run(vec![
        (
            "meshopt_twin_of_the_data_as_it_is_bakes_to_the_same_lightmap_bytes",
            tool,
            meshopt_twin_of_the_data_as_it_is_bakes_to_the_same_lightmap_bytes,
        ),
        (
            "quantised_meshopt_and_draco_twins_bake_to_their_decoded_data_and_within_their_quantisation",
            tool,
            quantised_meshopt_and_draco_twins_bake_to_their_decoded_data_and_within_their_quantisation,
        ),
        (
            "lossless_webp_twin_bakes_to_the_same_lightmap_bytes",
            tool,
            lossless_webp_twin_bakes_to_the_same_lightmap_bytes,
        ),
        (
            "an_animation_left_compressed_keeps_its_meshopt_stream_and_gains_its_decoded_bytes",
            tool,
            an_animation_left_compressed_keeps_its_meshopt_stream_and_gains_its_decoded_bytes,
        ),
        (
            "lossy_webp_and_ktx2_twins_move_the_light_by_no_more_than_their_reflectance_error",
            tool,
            lossy_webp_and_ktx2_twins_move_the_light_by_no_more_than_their_reflectance_error,
        ),
    ])
}
