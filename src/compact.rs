//! Dropping the accessors and buffer views that nothing references any more (the vertex data that
//! baked primitives were re-indexed away from), and packing the binary buffer to what remains.
//!
//! Only references whose place the glTF specification (or a known extension) defines are followed;
//! a document that uses an extension which might hold accessor or buffer-view indices of its own is
//! left as it is.

use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Extensions known not to hold accessor or bufferView indices (or whose indices this module follows).
const FOLLOWED: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_materials_unlit",
    "KHR_materials_ior",
    "KHR_materials_specular",
    "KHR_materials_transmission",
    "KHR_materials_volume",
    "KHR_materials_clearcoat",
    "KHR_materials_sheen",
    "KHR_materials_iridescence",
    "KHR_materials_anisotropy",
    "KHR_materials_dispersion",
    "KHR_materials_pbrSpecularGlossiness",
    "KHR_materials_variants",
    "KHR_texture_transform",
    "KHR_texture_basisu",
    "KHR_mesh_quantization",
    "EXT_texture_webp",
    "EXT_mesh_gpu_instancing",
    "MOZ_lightmap",
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "KHR_animation_pointer",
];

/// Every place that holds an accessor index, as a mutable reference.
fn accessor_refs(root: &mut Value, mut f: impl FnMut(&mut Value)) {
    if let Some(meshes) = root.get_mut("meshes").and_then(Value::as_array_mut) {
        for m in meshes {
            for p in m.get_mut("primitives").and_then(Value::as_array_mut).into_iter().flatten() {
                if let Some(a) = p.get_mut("attributes").and_then(Value::as_object_mut) {
                    a.values_mut().for_each(&mut f);
                }
                if let Some(i) = p.get_mut("indices") {
                    f(i);
                }
                for t in p.get_mut("targets").and_then(Value::as_array_mut).into_iter().flatten() {
                    if let Some(a) = t.as_object_mut() {
                        a.values_mut().for_each(&mut f);
                    }
                }
            }
        }
    }
    for a in root.get_mut("animations").and_then(Value::as_array_mut).into_iter().flatten() {
        for s in a.get_mut("samplers").and_then(Value::as_array_mut).into_iter().flatten() {
            for k in ["input", "output"] {
                if let Some(v) = s.get_mut(k) {
                    f(v);
                }
            }
        }
    }
    for s in root.get_mut("skins").and_then(Value::as_array_mut).into_iter().flatten() {
        if let Some(v) = s.get_mut("inverseBindMatrices") {
            f(v);
        }
    }
    for n in root.get_mut("nodes").and_then(Value::as_array_mut).into_iter().flatten() {
        let inst = n.pointer_mut("/extensions/EXT_mesh_gpu_instancing/attributes").and_then(Value::as_object_mut);
        if let Some(a) = inst {
            a.values_mut().for_each(&mut f);
        }
    }
}

fn remap(v: &mut Value, map: &BTreeMap<u64, u64>) {
    if let Some(i) = v.as_u64() {
        if let Some(&n) = map.get(&i) {
            *v = json!(n);
        }
    }
}

/// The bytes of the views `view_used` keeps, packed 4-byte aligned (a meshopt view's compressed
/// stream with it), and the views pointing into them.
fn pack_views(root: &Value, view_used: &[bool], bin: &[u8]) -> (Vec<u8>, Vec<Value>) {
    let mut packed = Vec::with_capacity(bin.len());
    let mut views = Vec::new();
    for (i, v) in root["bufferViews"].as_array().into_iter().flatten().enumerate() {
        if !view_used[i] {
            continue;
        }
        let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
        let len = v["byteLength"].as_u64().unwrap_or(0) as usize;
        while !packed.len().is_multiple_of(4) {
            packed.push(0);
        }
        let mut nv = v.clone();
        nv["byteOffset"] = json!(packed.len());
        packed.extend_from_slice(bin.get(off..off + len).unwrap_or(&[]));
        // A meshopt view keeps its compressed stream as well (in the one buffer, as the export
        // merged it).
        for name in crate::decode::MESHOPT {
            if let Some(m) = nv.pointer_mut(&format!("/extensions/{name}")) {
                let off = m["byteOffset"].as_u64().unwrap_or(0) as usize;
                let len = m["byteLength"].as_u64().unwrap_or(0) as usize;
                while !packed.len().is_multiple_of(4) {
                    packed.push(0);
                }
                m["buffer"] = json!(0);
                m["byteOffset"] = json!(packed.len());
                packed.extend_from_slice(bin.get(off..off + len).unwrap_or(&[]));
            }
        }
        views.push(nv);
    }
    while !packed.len().is_multiple_of(4) {
        packed.push(0);
    }
    (packed, views)
}

/// Removes unreferenced accessors and buffer views and repacks `bin` (the document's only buffer).
/// Returns the new buffer; the document is left unchanged when it uses an extension not followed.
pub fn compact(root: &mut Value, bin: Vec<u8>) -> Vec<u8> {
    let used_ext = root.get("extensionsUsed").and_then(Value::as_array).cloned().unwrap_or_default();
    if used_ext.iter().any(|e| e.as_str().is_none_or(|s| !FOLLOWED.contains(&s))) {
        return bin;
    }
    let n_acc = root.get("accessors").and_then(Value::as_array).map_or(0, Vec::len);
    let mut used = vec![false; n_acc];
    accessor_refs(root, |v| {
        if let Some(i) = v.as_u64().filter(|&i| (i as usize) < n_acc) {
            used[i as usize] = true;
        }
    });
    let acc_map: BTreeMap<u64, u64> =
        (0..n_acc).filter(|&i| used[i]).enumerate().map(|(new, old)| (old as u64, new as u64)).collect();
    accessor_refs(root, |v| remap(v, &acc_map));
    let accessors: Vec<Value> = root["accessors"]
        .as_array()
        .map(|a| a.iter().enumerate().filter(|(i, _)| used[*i]).map(|(_, v)| v.clone()).collect())
        .unwrap_or_default();

    // Buffer views still referenced by accessors (dense and sparse parts) and images.
    let n_views = root.get("bufferViews").and_then(Value::as_array).map_or(0, Vec::len);
    let mut view_used = vec![false; n_views];
    let mut mark = |v: Option<&Value>| {
        if let Some(i) = v.and_then(Value::as_u64).filter(|&i| (i as usize) < n_views) {
            view_used[i as usize] = true;
        }
    };
    for a in &accessors {
        mark(a.get("bufferView"));
        mark(a.pointer("/sparse/indices/bufferView"));
        mark(a.pointer("/sparse/values/bufferView"));
    }
    for img in root.get("images").and_then(Value::as_array).into_iter().flatten() {
        mark(img.get("bufferView"));
    }
    for p in draco_streams(root) {
        mark(Some(p));
    }
    let view_map: BTreeMap<u64, u64> =
        (0..n_views).filter(|&i| view_used[i]).enumerate().map(|(new, old)| (old as u64, new as u64)).collect();

    let (packed, views) = pack_views(root, &view_used, &bin);
    let mut accessors = accessors;
    for a in &mut accessors {
        for p in ["/bufferView", "/sparse/indices/bufferView", "/sparse/values/bufferView"] {
            if let Some(v) = a.pointer_mut(p) {
                remap(v, &view_map);
            }
        }
    }
    for img in root.get_mut("images").and_then(Value::as_array_mut).into_iter().flatten() {
        if let Some(v) = img.get_mut("bufferView") {
            remap(v, &view_map);
        }
    }
    for m in root.get_mut("meshes").and_then(Value::as_array_mut).into_iter().flatten() {
        for p in m.get_mut("primitives").and_then(Value::as_array_mut).into_iter().flatten() {
            if let Some(v) = p.pointer_mut(&format!("/extensions/{}/bufferView", crate::decode::DRACO)) {
                remap(v, &view_map);
            }
        }
    }
    root["accessors"] = json!(accessors);
    root["bufferViews"] = json!(views);
    packed
}

/// The buffer views of the Draco streams primitives still hold.
fn draco_streams(root: &Value) -> impl Iterator<Item = &Value> {
    root.get("meshes")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .flat_map(|m| m.get("primitives").and_then(Value::as_array).into_iter().flatten())
        .filter_map(|p| p.pointer(&format!("/extensions/{}/bufferView", crate::decode::DRACO)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreferenced_accessors_and_views_are_dropped_and_references_renumbered() {
        let mut root = json!({
            "meshes": [{"primitives": [{"attributes": {"POSITION": 2}, "indices": 0}]}],
            "accessors": [
                {"bufferView": 0, "componentType": 5123, "count": 2, "type": "SCALAR"},
                {"bufferView": 1, "componentType": 5126, "count": 1, "type": "VEC3"},
                {"bufferView": 2, "componentType": 5126, "count": 1, "type": "VEC3"}
            ],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": 4},
                {"buffer": 0, "byteOffset": 4, "byteLength": 12},
                {"buffer": 0, "byteOffset": 16, "byteLength": 12}
            ]
        });
        let bin: Vec<u8> = (0..28).collect();
        let out = compact(&mut root, bin);
        assert_eq!(root["accessors"].as_array().unwrap().len(), 2);
        assert_eq!(root["meshes"][0]["primitives"][0]["attributes"]["POSITION"], 1);
        assert_eq!(root["accessors"][1]["bufferView"], 1);
        assert_eq!(root["bufferViews"][1]["byteOffset"], 4);
        assert_eq!(out, [0u8, 1, 2, 3].into_iter().chain(16..28).collect::<Vec<u8>>());
    }

    #[test]
    fn documents_with_unknown_extensions_are_left_alone() {
        let mut root = json!({"extensionsUsed": ["VENDOR_private"], "accessors": [{"count": 1}], "bufferViews": []});
        let before = root.clone();
        let bin = compact(&mut root, vec![1, 2, 3, 4]);
        assert_eq!(root, before);
        assert_eq!(bin, vec![1, 2, 3, 4]);
    }
}
