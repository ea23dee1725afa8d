//! The bake checked by the real tools users judge it with: the Khronos glTF-Validator, Blender 3.4
//! (Debian's `blender`) and Blender 5 (pip `bpy` 5.0.1 in tools/.venv-bpy). `.ci/run` installs all
//! three; a missing tool's tests show as ignored (in CI, where `CI` is set, they fail instead).

mod common;

use bake::raster::for_each_covered;
use common::bakeable::{bake_into, inputs, quick, MAX_TRIANGLES};
use glam::Vec2;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs a tool with its output in files and a time limit: a tool that hangs fails the test naming
/// what it ran instead of stalling the suite.
fn run_limited(cmd: &mut Command, what: &str, limit: Duration) -> Output {
    let logs = tempfile::tempdir().unwrap();
    let (out, err) = (logs.path().join("stdout"), logs.path().join("stderr"));
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{what}: still running after {} s; stderr: {}",
                limit.as_secs(),
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output { status, stdout: std::fs::read(&out).unwrap(), stderr: std::fs::read(&err).unwrap() }
}

/// Generous next to the few seconds each tool takes per scene here.
const TOOL_LIMIT: Duration = Duration::from_secs(180);

/// Every input with its bake, baked once for all the tool tests (the first test to ask waits for
/// the bakes; the others reuse them).
fn bakes() -> &'static [(PathBuf, PathBuf)] {
    static BAKES: std::sync::OnceLock<Vec<(PathBuf, PathBuf)>> = std::sync::OnceLock::new();
    BAKES.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("tools");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut all: Vec<(PathBuf, PathBuf)> = Vec::new();
        for (i, input) in inputs(&dir, MAX_TRIANGLES).into_iter().enumerate() {
            let out = bake_into(&input, &dir, i);
            all.push((input.clone(), out));
            // Scenes with several baked materials again with `--atlas shared`: their pages must
            // load and read back the same way.
            let scene = bake::scene::load(&input).unwrap();
            let used: BTreeSet<usize> = scene.instances.iter().map(|inst| inst.material).collect();
            if used.len() > 1 {
                let mut s = quick();
                s.unwrap.atlas = bake::unwrap::AtlasMode::Shared;
                let shared = dir.join(format!("shared{i}"));
                bake::bake(&input, &shared, &s).unwrap_or_else(|e| panic!("{e}"));
                all.push((
                    input.clone(),
                    shared.join(format!("{}.gltf", input.file_stem().unwrap().to_string_lossy())),
                ));
            }
            // The glass scene (an emitter and the sky) again with `--light-groups`: the Blender
            // script sums its groups' lightmaps, each at its slider's 1, into the full one.
            if input.file_name().is_some_and(|n| n == "glass.gltf") {
                let mut s = quick();
                s.light_groups = true;
                let groups = dir.join(format!("groups{i}"));
                let r = bake::bake(&input, &groups, &s).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(r.light_groups.len(), 2, "the emitter and the sky");
                all.push((input.clone(), groups.join("glass.gltf")));
            }
        }
        all
    })
}

fn validate(file: &Path) -> Value {
    let o = run_limited(
        Command::new("node").arg(repo().join("tools/validate.mjs")).arg(file).current_dir(repo().join("tools")),
        &format!("validator on {}", file.display()),
        TOOL_LIMIT,
    );
    assert!(o.status.success(), "validator failed on {}: {}", file.display(), String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn issues(report: &Value) -> Vec<(String, i64, String)> {
    report["issues"]["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["code"].as_str().unwrap().to_string(),
                m["severity"].as_i64().unwrap(),
                m["pointer"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect()
}

fn validator_finds_nothing_the_bake_introduced_beyond_the_expected_exr_and_lightmap_notes() {
    for (input, out) in bakes() {
        let report_in = validate(input);
        let before: BTreeSet<(String, i64, String)> = issues(&report_in).into_iter().collect();
        let after = validate(out);
        let doc: Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        let errors_in = report_in["issues"]["numErrors"].as_u64().unwrap() as usize;
        assert!(after["issues"]["numErrors"].as_u64().unwrap() as usize <= errors_in, "{}: new errors", out.display());
        // What only MOZ_lightmap uses: its textures (and direction maps), and the lightmap UV sets of
        // baked primitives.
        let mut lightmap_textures = BTreeSet::new();
        let mut lightmap_sets = BTreeMap::new();
        for (mi, m) in doc["materials"].as_array().unwrap().iter().enumerate() {
            if let Some(moz) = m["extensions"].get("MOZ_lightmap") {
                lightmap_textures.insert(format!("/textures/{}", moz["index"]));
                // A direction map is referenced from the extension's extras, which the validator
                // does not follow either.
                if let Some(d) = moz["extras"].get("direction") {
                    lightmap_textures.insert(format!("/textures/{}", d["index"]));
                }
                lightmap_sets.insert(mi as u64, moz["texCoord"].as_u64().unwrap());
            }
        }
        // Accessors and buffer views are renumbered: unused ones are compared by count.
        let renumbered = |list: &[(String, i64, String)]| {
            list.iter()
                .filter(|i| {
                    i.0 == "UNUSED_OBJECT" && (i.2.starts_with("/accessors/") || i.2.starts_with("/bufferViews/"))
                })
                .count()
        };
        let after_list = issues(&after);
        assert!(renumbered(&after_list) <= renumbered(&issues(&report_in)), "{}: more unused accessors", out.display());
        // Split instances copy a mesh: a message the input had on the original applies to the copy.
        let input_doc = &bake::scene::load(input).unwrap().json;
        let mesh_key = |d: &Value, ptr: &str| -> Option<(String, String)> {
            let parts: Vec<&str> = ptr.split('/').collect();
            (parts.len() >= 3 && parts[1] == "meshes").then(|| {
                let m = parts[2].parse::<usize>().unwrap();
                (d["meshes"][m]["name"].to_string(), parts[3..].join("/"))
            })
        };
        let before_by_mesh: BTreeSet<(String, (String, String))> =
            before.iter().filter_map(|(c, _, p)| mesh_key(input_doc, p).map(|k| (c.clone(), k))).collect();
        for (code, sev, ptr) in after_list {
            if mesh_key(&doc, &ptr).is_some_and(|k| before_by_mesh.contains(&(code.clone(), k))) {
                continue;
            }
            if before.contains(&(code.clone(), sev, ptr.clone()))
                || code == "UNUSED_OBJECT" && (ptr.starts_with("/accessors/") || ptr.starts_with("/bufferViews/"))
            {
                continue;
            }
            let ok = match (code.as_str(), sev) {
                ("IMAGE_UNRECOGNIZED_FORMAT", 1) => ptr.starts_with("/images/"),
                ("UNSUPPORTED_EXTENSION", 2) => true,
                ("UNUSED_OBJECT", 2) => {
                    lightmap_textures.contains(&ptr) || {
                        // /meshes/M/primitives/P/attributes/TEXCOORD_n with n ≤ the lightmap set
                        let parts: Vec<&str> = ptr.split('/').collect();
                        parts.len() == 7 && parts[6].starts_with("TEXCOORD_") && {
                            let p = &doc["meshes"][parts[2].parse::<usize>().unwrap()]["primitives"]
                                [parts[4].parse::<usize>().unwrap()];
                            let set = lightmap_sets[&p["material"].as_u64().unwrap()];
                            parts[6][9..].parse::<u64>().unwrap() <= set
                        }
                    }
                }
                _ => false,
            };
            assert!(ok, "{}: the bake introduced {code} (severity {sev}) at {ptr}", out.display());
        }
    }
}

/// Runs tools/blender_check.py with a Blender and returns its JSON.
fn blender(cmd: &mut Command, scene: &Path, dir: &Path, tag: &str) -> Value {
    blender_try(cmd, scene, dir, tag).unwrap_or_else(|e| panic!("{e}"))
}

/// [`blender`], with a failed import as an error.
fn blender_try(cmd: &mut Command, scene: &Path, dir: &Path, tag: &str) -> Result<Value, String> {
    let out = dir.join(format!("{tag}.json"));
    let o = run_limited(cmd.arg(scene).arg(&out), &format!("Blender on {}", scene.display()), TOOL_LIMIT);
    if !(o.status.success() && out.is_file()) {
        return Err(format!("Blender failed on {}: {}", scene.display(), String::from_utf8_lossy(&o.stderr)));
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap())
}

/// Whether `input` requires a mesh compression (Debian's Blender 3.4 ships without its Draco
/// library and cannot open such an input; the bake, written plain, it opens).
fn requires_mesh_compression(input: &Path) -> bool {
    let req = bake::load_scene(input).map(|s| s.json["extensionsRequired"].to_string()).unwrap_or_default();
    req.contains("draco") || req.contains("meshopt")
}

fn base_name(n: &str) -> &str {
    // Blender makes names unique with ".001"-style suffixes.
    match n.rsplit_once('.') {
        Some((b, s)) if s.len() == 3 && s.chars().all(|c| c.is_ascii_digit()) => b,
        _ => n,
    }
}

fn check_in_blender(make: &dyn Fn() -> Command, name: &str) {
    let dir = tempfile::tempdir().unwrap();
    for (i, (input, out)) in bakes().iter().enumerate() {
        let b = blender(&mut make(), out, dir.path(), &format!("out{i}"));
        assert_eq!(b["import"], serde_json::json!(["FINISHED"]), "{name}: import of {}", out.display());
        // The input's own import is what the output's is compared with.
        let a = match blender_try(&mut make(), input, dir.path(), &format!("in{i}")) {
            Ok(a) => a,
            Err(e) if requires_mesh_compression(input) => {
                eprintln!(
                    "{name}: the compressed input itself does not import ({}); its bake does",
                    e.lines().last().unwrap_or("")
                );
                b.clone()
            }
            Err(e) => panic!("{e}"),
        };
        let objects = |r: &Value| -> Vec<(String, Option<String>)> {
            let mut v: Vec<_> = r["objects"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| {
                    (o["name"].as_str().unwrap().to_string(), o["mesh"].as_str().map(|m| base_name(m).to_string()))
                })
                .collect();
            v.sort();
            v
        };
        assert_eq!(objects(&a), objects(&b), "{name}: object and mesh names of {}", input.display());
        let mats = |r: &Value| -> BTreeSet<String> {
            r["materials"].as_array().unwrap().iter().map(|m| m.as_str().unwrap().to_string()).collect()
        };
        let (ma, mb) = (mats(&a), mats(&b));
        assert!(
            ma.is_subset(&mb) && mb.difference(&ma).all(|m| m.starts_with("default")),
            "{name}: materials {ma:?} → {mb:?}"
        );

        // UVMap.001 equals TEXCOORD_1 with V flipped, per object, loop by loop.
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(out.parent().unwrap().join("report.json")).unwrap()).unwrap();
        let scene = bake::scene::load(out).unwrap();
        let doc = &scene.json;
        let mut claimed = BTreeSet::new();
        for o in b["objects"].as_array().unwrap().iter().filter(|o| o["type"] == "MESH") {
            // Blender names an object after its node, or after its mesh (Mesh_<index> when unnamed)
            // when the node has no name.
            let nodes = doc["nodes"].as_array().unwrap();
            let mesh_named = |i: usize| {
                nodes[i].get("mesh").is_some_and(|m| {
                    let mi = m.as_u64().unwrap() as usize;
                    let mesh_name =
                        doc["meshes"][mi]["name"].as_str().map(str::to_string).unwrap_or(format!("Mesh_{mi}"));
                    mesh_name == base_name(o["name"].as_str().unwrap())
                })
            };
            // Several unnamed nodes may show meshes of one name ("body", "body.001", …): the
            // candidates are tried in turn and the object must match one of them exactly.
            let candidates: Vec<usize> = match nodes.iter().position(|n| n["name"] == o["name"]) {
                Some(i) => vec![i],
                None => (0..nodes.len())
                    .filter(|&i| nodes[i].get("name").is_none() && !claimed.contains(&i) && mesh_named(i))
                    .collect(),
            };
            let gpu_instancing =
                doc["extensionsUsed"].as_array().is_some_and(|u| u.iter().any(|e| e == "EXT_mesh_gpu_instancing"));
            if candidates.is_empty() {
                // Blender 5 expands EXT_mesh_gpu_instancing into objects that no node names.
                assert!(gpu_instancing, "{name}: no node for object {} in {}", o["name"], out.display());
                continue;
            }
            let got: Option<Vec<[f64; 2]>> = o["uv_maps"].get("UVMap.001").map(|m| {
                m.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
            });
            let mut mismatch = None;
            let mut matched = None;
            for &node in &candidates {
                if !scene.instances.iter().any(|inst| inst.node == node) {
                    matched = Some(node); // points and lines carry no lightmap
                    break;
                }
                let mut want: Vec<[f64; 2]> = Vec::new();
                for inst in scene.instances.iter().filter(|inst| inst.node == node) {
                    let m = scene.materials[inst.material].gltf_index.unwrap();
                    assert_eq!(
                        doc["materials"][m]["extensions"]["MOZ_lightmap"]["texCoord"], 1,
                        "lightmap set of node {node}"
                    );
                    // Blender drops a face that names one vertex twice (2CylinderEngine has some),
                    // and starts each at the file's first corner (the loader turns it to its lowest).
                    for (t, &turn) in inst.indices.chunks(3).zip(&inst.turned) {
                        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                            continue;
                        }
                        let mut t = [t[0], t[1], t[2]];
                        t.rotate_right(turn as usize);
                        for k in t {
                            let p = inst.texcoords[1][k as usize];
                            want.push([p.x as f64, 1.0 - p.y as f64]);
                        }
                    }
                }
                let got = got.as_ref().unwrap_or_else(|| panic!("{name}: {} has no UVMap.001", o["name"]));
                // Blender's loops follow the glTF triangle corners in order.
                let bad =
                    (want.len() != got.len()).then(|| format!("{} loops vs {}", got.len(), want.len())).or_else(|| {
                        want.iter()
                            .zip(got)
                            .position(|(w, g)| (w[0] - g[0]).abs() >= 1e-5 || (w[1] - g[1]).abs() >= 1e-5)
                            .map(|i| format!("loop {i}: {:?} vs TEXCOORD_1 {:?}", got[i], want[i]))
                    });
                match bad {
                    None => {
                        matched = Some(node);
                        break;
                    }
                    Some(b) => mismatch = mismatch.or(Some(format!("node {node}: {b}"))),
                }
            }
            let Some(node) = matched else {
                panic!("{name}: UVMap.001 of {} matches no candidate node: {}", o["name"], mismatch.unwrap());
            };
            claimed.insert(node);
        }

        // Each lightmap opens as a float image of the reported size; the texels that its materials
        // cover (one material's, or a shared page's) sum to those materials' texel sums.
        for img in b["images"].as_array().unwrap() {
            let uri = urlencoding::decode(img["uri"].as_str().unwrap()).unwrap().to_string();
            let readers: Vec<&Value> = report["materials"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|m| m["lightmap"].as_str() == Some(&uri))
                .collect();
            assert!(!readers.is_empty(), "{name}: no material reads {uri}");
            let page =
                report["pages"].as_array().unwrap().iter().find(|p| p["lightmap"].as_str() == Some(&uri)).unwrap();
            assert_eq!(page["materials"].as_array().unwrap().len(), readers.len(), "{name}: readers of {uri}");
            let (w, h) = (page["width"].as_u64().unwrap() as usize, page["height"].as_u64().unwrap() as usize);
            assert_eq!((img["width"].as_u64().unwrap() as usize, img["height"].as_u64().unwrap() as usize), (w, h));
            assert_eq!(img["float"], true, "{name}: {} loads as float", img["uri"]);
            let bytes = std::fs::read(PathBuf::from(img["pixels"].as_str().unwrap())).unwrap();
            let px: &[f32] = bytemuck::cast_slice(&bytes);
            let mut covered = vec![false; w * h];
            let mut want = [0.0f64; 3];
            for m in &readers {
                let mi = scene.materials.iter().position(|x| x.name == m["name"].as_str().unwrap()).unwrap();
                let set = m["tex_coord"].as_u64().unwrap() as usize;
                for k in 0..3 {
                    want[k] += m["texel_sum"][k].as_f64().unwrap();
                }
                for inst in scene.instances.iter().filter(|i| i.material == mi) {
                    for t in 0..inst.triangle_count() {
                        let c = [0, 1, 2].map(|k| {
                            inst.texcoords[set][inst.indices[3 * t + k] as usize] * Vec2::new(w as f32, h as f32)
                        });
                        let [p0, p1, p2] = inst.triangle(t);
                        if (p1 - p0).cross(p2 - p0).length() > 0.0 {
                            for_each_covered(c, w as u32, h as u32, |x, y, _, _| {
                                covered[y as usize * w + x as usize] = true
                            });
                        }
                    }
                }
            }
            let mut sum = [0.0f64; 3];
            for y in 0..h {
                for x in 0..w {
                    if covered[y * w + x] {
                        let j = ((h - 1 - y) * w + x) * 4;
                        for k in 0..3 {
                            sum[k] += px[j + k] as f64;
                        }
                    }
                }
            }
            for k in 0..3 {
                assert!(
                    (sum[k] - want[k]).abs() <= 1e-3 * want[k].abs().max(1e-9),
                    "{name}: {} channel {k}: {} vs report {}",
                    img["uri"],
                    sum[k],
                    want[k]
                );
            }
        }
    }
}

fn blender_3_4_imports_the_bake_with_lightmap_uvs_and_float_lightmaps() {
    let script = repo().join("tools/blender_check.py");
    check_in_blender(
        &|| {
            let mut c = Command::new("blender");
            c.args(["-b", "--factory-startup", "--python"]).arg(&script).arg("--");
            c
        },
        "Blender 3.4",
    );
}

fn blender_5_imports_the_bake_with_lightmap_uvs_and_float_lightmaps() {
    let py = repo().join("tools/.venv-bpy/bin/python");
    let script = repo().join("tools/blender_check.py");
    check_in_blender(
        &|| {
            let mut c = Command::new(&py);
            c.arg(&script);
            c
        },
        "Blender 5",
    );
}

/// Mean, median and 99th percentile of |a − b| over all 8-bit values, and a's and b's means.
fn picture_difference(a: &image::RgbImage, b: &image::RgbImage) -> (f64, f64, u8, u8) {
    let mean = |i: &image::RgbImage| i.as_raw().iter().map(|&c| c as f64).sum::<f64>() / i.as_raw().len() as f64;
    let mut d: Vec<u8> = a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).collect();
    d.sort_unstable();
    (mean(a), mean(b), d[d.len() / 2], d[d.len() * 99 / 100])
}

/// Blender 3.4 rendering the bake `out` through tools/blender_preview.py into `png`.
fn preview_render(out: &Path, png: &Path, extra: &[&str], what: &str) -> Output {
    run_limited(
        Command::new("blender")
            .args(["-b", "--factory-startup", "--python"])
            .arg(repo().join("tools/blender_preview.py"))
            .arg("--")
            .arg(out)
            .arg("--render")
            .arg(png)
            .args(extra),
        what,
        TOOL_LIMIT,
    )
}

fn blender_3_4_renders_the_wired_lightmaps_like_preview_png() {
    // Automatic camera, the file's camera (perspective with a parent, and an aspect ratio of 1),
    // base colour and emissive textures, a fully metallic default material (a lighting-only
    // preview, which the script draws in the same grey), a tinted pane the
    // camera looks through, a metallicRoughness texture under metallicFactor 1.
    let wanted = [
        "CornellBox.glb",
        "Duck.glb",
        "MultiUVTest.glb",
        "Cameras.gltf",
        "BoxTextured.gltf",
        "glass.gltf",
        "TwoSidedPlane.gltf",
        "bumps.gltf",
    ];
    let dir = tempfile::tempdir().unwrap();
    let mut seen = BTreeSet::new();
    for (input, out) in bakes() {
        let name = input.file_name().unwrap().to_string_lossy().to_string();
        if !wanted.contains(&name.as_str()) {
            continue;
        }
        seen.insert(name.clone());
        let render = dir.path().join(format!("{}.png", out.parent().unwrap().file_name().unwrap().to_string_lossy()));
        let o = preview_render(out, &render, &[], &format!("Blender preview render of {name}"));
        assert!(o.status.success() && render.is_file(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let ours = image::open(out.parent().unwrap().join("preview.png")).unwrap().to_rgb8();
        let theirs = image::open(&render).unwrap().to_rgb8();
        assert_eq!(ours.dimensions(), theirs.dimensions(), "{name}");
        let lit = theirs.pixels().filter(|p| p.0.iter().any(|&c| c > 10)).count();
        assert!(lit * 10 > theirs.len() / 3, "{name}: Blender's render is black ({lit} lit pixels)");
        let (m_ours, m_theirs, median, p99) = picture_difference(&ours, &theirs);
        eprintln!(
            "{name}: mean {m_ours:.2} vs Blender {m_theirs:.2}, |difference| median {median}, 99th percentile {p99}"
        );
        assert!((m_theirs - m_ours).abs() <= 0.03 * m_ours, "{name}: mean brightness {m_theirs} vs {m_ours}");
        assert!(median <= 1 && p99 <= 3, "{name}: pictures differ (median {median}, 99th percentile {p99})");
        // A light-groups bake: its sliders scale what they name. The emitter's group at 0 leaves
        // the floor to the sky, the sky's at 0 leaves it to the emitter: each is darker than both
        // (Cycles renders the same picture twice here: a fixed seed, no adaptive sampling).
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(out.parent().unwrap().join("report.json")).unwrap()).unwrap();
        for g in report["light_groups"].as_array().into_iter().flatten() {
            let group = g["name"].as_str().unwrap();
            let dimmed = dir.path().join(format!("{group}-off.png"));
            let o = preview_render(
                out,
                &dimmed,
                &["--group", &format!("{group}=0")],
                &format!("Blender render of {name} without {group}"),
            );
            assert!(o.status.success(), "{name} without {group}: {}", String::from_utf8_lossy(&o.stderr));
            let (_, m_off, _, _) = picture_difference(&ours, &image::open(&dimmed).unwrap().to_rgb8());
            eprintln!("{name}: group {group} at 0: mean {m_off:.2}");
            assert!(m_off < m_theirs && m_off > 0.0, "{name}: group {group} at 0 gives mean {m_off} of {m_theirs}");
        }
    }
    assert_eq!(seen.len(), wanted.len(), "every wanted scene is among the bakes: {seen:?}");
}

fn validator_finds_no_error_and_recognises_every_image_of_the_web_variant() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = common::bakeable::quick();
    s.web = true;
    let out = dir.path().join("baked");
    bake::bake(&common::fixtures().join("cornell_box/CornellBox.glb"), &out, &s).unwrap();
    let report = validate(&out.join("CornellBox.web.gltf"));
    assert_eq!(report["issues"]["numErrors"].as_u64(), Some(0), "{report}");
    let codes: Vec<(String, i64, String)> = issues(&report);
    assert!(!codes.iter().any(|c| c.0 == "IMAGE_UNRECOGNIZED_FORMAT"), "{codes:?}");
    assert_eq!(
        report["info"]["resources"].as_array().map(|r| r.iter().filter(|x| x["mimeType"] == "image/png").count()),
        Some(5),
        "{report}"
    );
}

fn main() {
    use common::trials::{run, Tool};
    let tool = |what, found| -> &'static Tool { Box::leak(Box::new(Tool { what, found })) };
    let validator = tool(
        "the glTF-Validator (npm gltf-validator in tools/)",
        repo().join("tools/node_modules/gltf-validator").is_dir(),
    );
    let blender_3 = tool(
        "Blender 3.4 (apt package blender)",
        Command::new("blender").arg("--version").output().is_ok_and(|o| o.status.success()),
    );
    let blender_5 =
        tool("Blender 5 (pip bpy==5.0.1 in tools/.venv-bpy)", repo().join("tools/.venv-bpy/bin/python").is_file());
    run(vec![
        (
            "validator_finds_nothing_the_bake_introduced_beyond_the_expected_exr_and_lightmap_notes",
            validator,
            validator_finds_nothing_the_bake_introduced_beyond_the_expected_exr_and_lightmap_notes,
        ),
        (
            "validator_finds_no_error_and_recognises_every_image_of_the_web_variant",
            validator,
            validator_finds_no_error_and_recognises_every_image_of_the_web_variant,
        ),
        (
            "blender_3_4_imports_the_bake_with_lightmap_uvs_and_float_lightmaps",
            blender_3,
            blender_3_4_imports_the_bake_with_lightmap_uvs_and_float_lightmaps,
        ),
        (
            "blender_3_4_renders_the_wired_lightmaps_like_preview_png",
            blender_3,
            blender_3_4_renders_the_wired_lightmaps_like_preview_png,
        ),
        (
            "blender_5_imports_the_bake_with_lightmap_uvs_and_float_lightmaps",
            blender_5,
            blender_5_imports_the_bake_with_lightmap_uvs_and_float_lightmaps,
        ),
    ])
}
