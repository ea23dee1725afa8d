//! Nothing of the input is lost: a structural comparison of input and output documents shows only
//! the intended changes (lightmap UVs, re-indexed vertices, split instances, MOZ_lightmap, the
//! default material made explicit). Vertex data is compared through the triangles: output corner k
//! of triangle t carries the same attributes as input corner k of triangle t.

mod common;

use bake::accessor::read_raw;
use bake::scene::{load, Scene};
use common::bakeable::{bake_into, inputs};
use serde_json::Value;

fn accessor_bytes(s: &Scene, index: &Value) -> Vec<u8> {
    let acc = s.document.accessors().nth(index.as_u64().unwrap() as usize).unwrap();
    read_raw(&s.buffers, &acc).unwrap().data
}

/// Element bytes of attribute `acc` at each triangle corner of `prim`.
fn corner_values(s: &Scene, prim: &Value, acc: &Value) -> Vec<Vec<u8>> {
    let a = s.document.accessors().nth(acc.as_u64().unwrap() as usize).unwrap();
    let raw = read_raw(&s.buffers, &a).unwrap();
    let idx: Vec<u32> = match prim.get("indices") {
        Some(i) => {
            let ia = s.document.accessors().nth(i.as_u64().unwrap() as usize).unwrap();
            read_raw(&s.buffers, &ia).unwrap().to_u32().unwrap()
        }
        None => (0..raw.count as u32).collect(),
    };
    // Strips and fans in the input: their triangles, corners in the order the loader gives them.
    let mode = prim.get("mode").and_then(Value::as_u64).unwrap_or(4);
    let tris: Vec<u32> = match mode {
        5 => (2..idx.len())
            .flat_map(|i| if i % 2 == 0 { [idx[i - 2], idx[i - 1], idx[i]] } else { [idx[i - 1], idx[i - 2], idx[i]] })
            .collect(),
        6 => (2..idx.len()).flat_map(|i| [idx[i - 1], idx[i], idx[0]]).collect(),
        _ => idx,
    };
    tris.iter().map(|&i| raw.data[i as usize * raw.elem_size..(i as usize + 1) * raw.elem_size].to_vec()).collect()
}

/// A contact cut ([`bake::cut`]) primitive's attribute: every output value is one of the file's
/// or lies within the file's range (a blend of its values), and normals stay unit length.
fn cut_attribute_is_the_files_blended(input: &Scene, acc: &Value, output: &Scene, out_acc: &Value, sem: &str) {
    let read = |s: &Scene, v: &Value| {
        let a = s.document.accessors().nth(v.as_u64().unwrap() as usize).unwrap();
        let raw = read_raw(&s.buffers, &a).unwrap();
        let n = raw.components();
        let f = raw.to_f32();
        (
            f.chunks_exact(n).map(<[f32]>::to_vec).collect::<Vec<_>>(),
            raw.data.chunks_exact(raw.elem_size).map(<[u8]>::to_vec).collect::<Vec<_>>(),
        )
    };
    let ((vin, bin), (vout, bout)) = (read(input, acc), read(output, out_acc));
    let known: std::collections::HashSet<&Vec<u8>> = bin.iter().collect();
    let n = vin.first().map_or(0, Vec::len);
    let lo: Vec<f32> = (0..n).map(|c| vin.iter().map(|v| v[c]).fold(f32::INFINITY, f32::min)).collect();
    let hi: Vec<f32> = (0..n).map(|c| vin.iter().map(|v| v[c]).fold(f32::NEG_INFINITY, f32::max)).collect();
    for (v, b) in vout.iter().zip(&bout) {
        if known.contains(b) {
            continue;
        }
        if sem == "NORMAL" || sem == "TANGENT" {
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-3, "a cut vertex's {sem} has length {len}");
        } else {
            let slack = |c: usize| 1e-4 * (hi[c] - lo[c]).abs().max(1.0);
            assert!(
                (0..n).all(|c| v[c] >= lo[c] - slack(c) && v[c] <= hi[c] + slack(c)),
                "a cut vertex's {sem} {v:?} is no blend of the file's"
            );
        }
    }
}

fn without(v: &Value, keys: &[&str]) -> Value {
    let mut v = v.clone();
    if let Some(o) = v.as_object_mut() {
        for k in keys {
            o.remove(*k);
        }
    }
    v
}

/// Compression the output no longer needs (baked primitives are written plain): Draco goes from
/// both lists when no primitive keeps a stream, meshopt from the required list (its views hold
/// their decoded bytes) and from the used list when no view keeps a stream.
fn without_spent_compression(list: Option<&Value>, output: &Value, required: bool) -> Option<Value> {
    let draco_left = output.to_string().contains("\"KHR_draco_mesh_compression\":{");
    let meshopt_left = |n: &str| output["bufferViews"].to_string().contains(&format!("\"{n}\""));
    let kept: Vec<Value> = list?
        .as_array()?
        .iter()
        .filter(|e| match e.as_str().unwrap_or("") {
            "KHR_draco_mesh_compression" => draco_left,
            n @ ("EXT_meshopt_compression" | "KHR_meshopt_compression") => !required && meshopt_left(n),
            _ => true,
        })
        .cloned()
        .collect();
    (!kept.is_empty()).then_some(Value::Array(kept))
}

fn compare(input: &Scene, output: &Scene) {
    let (a, b) = (&input.json, &output.json);
    let required = without_spent_compression(a.get("extensionsRequired"), b, true);
    assert_eq!(required.as_ref(), b.get("extensionsRequired"), "extensionsRequired changed");
    for key in ["asset", "scene", "scenes", "cameras", "extensions", "extras", "skins"] {
        if key == "skins" {
            for (sa, sb) in a[key].as_array().into_iter().flatten().zip(b[key].as_array().into_iter().flatten()) {
                assert_eq!(without(sa, &["inverseBindMatrices"]), without(sb, &["inverseBindMatrices"]));
                if let (Some(x), Some(y)) = (sa.get("inverseBindMatrices"), sb.get("inverseBindMatrices")) {
                    assert_eq!(accessor_bytes(input, x), accessor_bytes(output, y));
                }
            }
            continue;
        }
        assert_eq!(a.get(key), b.get(key), "{key} changed");
    }
    let used_in = without_spent_compression(a.get("extensionsUsed"), b, false).unwrap_or(Value::Array(vec![]));
    let used_in: Vec<&Value> = used_in.as_array().map(|v| v.iter().collect()).unwrap_or_default();
    let used_out: Vec<&Value> = b["extensionsUsed"].as_array().unwrap().iter().collect();
    assert_eq!(used_in[..], used_out[..used_in.len()], "extensionsUsed keeps the input's list in order");
    assert_eq!(used_out[used_in.len()..].iter().filter(|v| **v != "MOZ_lightmap").count(), 0);

    // Nodes: identical but for the mesh a split instance now points to.
    let baked_nodes: std::collections::BTreeSet<usize> = input.instances.iter().map(|i| i.node).collect();
    let (na, nb) = (a["nodes"].as_array().unwrap(), b["nodes"].as_array().unwrap());
    assert_eq!(na.len(), nb.len());
    for (x, y) in na.iter().zip(nb) {
        let gpu = "/extensions/EXT_mesh_gpu_instancing/attributes";
        let strip_gpu = |n: &Value| {
            let mut n = without(n, &["mesh"]);
            if let Some(a) = n.pointer_mut(gpu) {
                *a = Value::Null;
            }
            n
        };
        assert_eq!(strip_gpu(x), strip_gpu(y));
        if let (Some(ia), Some(ib)) = (x.pointer(gpu), y.pointer(gpu)) {
            for (k, v) in ia.as_object().unwrap() {
                assert_eq!(accessor_bytes(input, v), accessor_bytes(output, &ib[k]), "instancing {k}");
            }
        }
        let (Some(mx), Some(my)) = (x.get("mesh"), y.get("mesh")) else {
            assert_eq!(x.get("mesh"), y.get("mesh"));
            continue;
        };
        let (ma, mb) = (&a["meshes"][mx.as_u64().unwrap() as usize], &b["meshes"][my.as_u64().unwrap() as usize]);
        assert_eq!(without(ma, &["primitives"]), without(mb, &["primitives"]), "mesh {mx} properties");
        let (pa, pb) = (ma["primitives"].as_array().unwrap(), mb["primitives"].as_array().unwrap());
        assert_eq!(pa.len(), pb.len());
        for (p, q) in pa.iter().zip(pb) {
            let node_index = na.iter().position(|n| std::ptr::eq(n, x)).unwrap();
            let mode = p.get("mode").and_then(Value::as_u64).unwrap_or(4);
            if !baked_nodes.contains(&node_index) || !(4..=6).contains(&mode) {
                // Not baked (points, lines, a node of another scene): the same primitive, its
                // accessors renumbered at most.
                assert_eq!(
                    without(p, &["attributes", "indices", "targets"]),
                    without(q, &["attributes", "indices", "targets"])
                );
                for (sem, acc) in p["attributes"].as_object().unwrap() {
                    assert_eq!(accessor_bytes(input, acc), accessor_bytes(output, &q["attributes"][sem]), "{sem}");
                }
                if let Some(i) = p.get("indices") {
                    assert_eq!(accessor_bytes(input, i), accessor_bytes(output, &q["indices"]));
                }
                continue;
            }
            let strip = ["attributes", "indices", "mode", "targets", "material"];
            // A Draco stream is taken off a primitive the bake rewrote (its accessors are plain).
            let mut p_plain = without(p, &strip);
            if let Some(e) = p_plain.get_mut("extensions").and_then(Value::as_object_mut) {
                e.remove("KHR_draco_mesh_compression");
                if e.is_empty() {
                    p_plain.as_object_mut().unwrap().remove("extensions");
                }
            }
            assert_eq!(p_plain, without(q, &strip), "primitive properties");
            match p.get("material") {
                Some(m) => assert_eq!(Some(m), q.get("material")),
                None => assert!(q.get("material").is_some(), "the default material is made explicit"),
            }
            let set = b["materials"][q["material"].as_u64().unwrap() as usize]["extensions"]["MOZ_lightmap"]
                ["texCoord"]
                .as_u64()
                .unwrap();
            let lightmap_set = format!("TEXCOORD_{set}");
            let attrs_in = p["attributes"].as_object().unwrap();
            let attrs_out = q["attributes"].as_object().unwrap();
            let cut = corner_values(input, p, &attrs_in["POSITION"]).len()
                != corner_values(output, q, &attrs_out["POSITION"]).len();
            for (sem, acc) in attrs_in {
                let out_acc = attrs_out.get(sem).unwrap_or_else(|| panic!("{sem} lost"));
                if cut {
                    if *sem != lightmap_set {
                        cut_attribute_is_the_files_blended(input, acc, output, out_acc, sem);
                    }
                    continue;
                }
                let (xa, xb) = (corner_values(input, p, acc), corner_values(output, q, out_acc));
                // Only the lightmap set may be replaced (when it was no valid layout and no texture read it).
                assert!(xa == xb || *sem == lightmap_set, "{sem} of mesh {mx} differs at triangle corners");
            }
            if cut {
                let area = |s: &Scene, prim: &Value| {
                    let corners = corner_values(s, prim, &prim["attributes"]["POSITION"]);
                    let p: Vec<glam::DVec3> = corners
                        .iter()
                        .map(|b| {
                            glam::DVec3::from_array(
                                [0, 1, 2].map(|k| f32::from_le_bytes(b[4 * k..4 * k + 4].try_into().unwrap()) as f64),
                            )
                        })
                        .collect();
                    p.chunks_exact(3).map(|t| 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length()).sum::<f64>()
                };
                let (x, y) = (area(input, p), area(output, q));
                assert!((x - y).abs() <= 1e-5 * x, "a cut primitive of mesh {mx} has area {y}, not {x}");
            }
            for sem in attrs_out.keys() {
                let n: u64 = sem.strip_prefix("TEXCOORD_").and_then(|n| n.parse().ok()).unwrap_or(u64::MAX);
                assert!(attrs_in.contains_key(sem) || n <= set, "unexpected new attribute {sem}");
            }
            let (ta, tb) = (
                p["targets"].as_array().cloned().unwrap_or_default(),
                q["targets"].as_array().cloned().unwrap_or_default(),
            );
            assert_eq!(ta.len(), tb.len(), "morph targets");
            for (t, u) in ta.iter().zip(&tb) {
                for (sem, acc) in t.as_object().unwrap() {
                    assert_eq!(corner_values(input, p, acc), corner_values(output, q, &u[sem]), "target {sem}");
                }
            }
        }
    }
    // Materials: identical but for MOZ_lightmap; added materials only for the default material.
    let (ma, mb) = (a["materials"].as_array().cloned().unwrap_or_default(), b["materials"].as_array().unwrap().clone());
    for (x, y) in ma.iter().zip(&mb) {
        let mut y = y.clone();
        let ext = y["extensions"].as_object_mut().unwrap();
        assert!(ext.remove("MOZ_lightmap").is_some() || !x.is_null());
        if ext.is_empty() && x.get("extensions").is_none() {
            y.as_object_mut().unwrap().remove("extensions");
        }
        assert_eq!(x, &y, "material changed beyond MOZ_lightmap");
    }
    for extra in &mb[ma.len()..] {
        assert!(extra["extensions"].get("MOZ_lightmap").is_some());
    }
    // Textures, samplers: the input's come first, unchanged. Images: same name, uri and bytes.
    for key in ["textures", "samplers"] {
        let (x, y) = (a[key].as_array().cloned().unwrap_or_default(), b[key].as_array().cloned().unwrap_or_default());
        assert_eq!(x[..], y[..x.len()], "{key}");
    }
    for (x, y) in a["images"].as_array().into_iter().flatten().zip(b["images"].as_array().unwrap()) {
        assert_eq!(without(x, &["bufferView"]), without(y, &["bufferView"]));
        if let (Some(vx), Some(vy)) = (x.get("bufferView"), y.get("bufferView")) {
            let get = |s: &Scene, v: &Value| {
                let view = s.document.views().nth(v.as_u64().unwrap() as usize).unwrap();
                s.buffers[view.buffer().index()][view.offset()..view.offset() + view.length()].to_vec()
            };
            assert!(get(input, vx) == get(output, vy), "embedded image bytes");
        }
    }
    // Animations: channels unchanged, sampler data equal.
    for (x, y) in a["animations"].as_array().into_iter().flatten().zip(b["animations"].as_array().into_iter().flatten())
    {
        assert_eq!(without(x, &["samplers"]), without(y, &["samplers"]));
        for (s, t) in x["samplers"].as_array().unwrap().iter().zip(y["samplers"].as_array().unwrap()) {
            assert_eq!(s.get("interpolation"), t.get("interpolation"));
            assert_eq!(accessor_bytes(input, &s["input"]), accessor_bytes(output, &t["input"]));
            assert_eq!(accessor_bytes(input, &s["output"]), accessor_bytes(output, &t["output"]));
        }
    }
}

#[test]
fn output_documents_differ_from_their_inputs_only_by_the_intended_changes() {
    let dir = tempfile::tempdir().unwrap();
    for (i, input) in inputs(dir.path(), common::bakeable::MAX_TRIANGLES).iter().enumerate() {
        let out = bake_into(input, dir.path(), i);
        let (a, b) = (load(input).unwrap(), load(&out).unwrap());
        let r = std::panic::catch_unwind(|| compare(&a, &b));
        assert!(r.is_ok(), "{} → {}: see the message above", input.display(), out.display());
    }
}
