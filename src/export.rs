//! Writing the baked scene: the input document with lightmap UVs on every baked primitive and a
//! MOZ_lightmap reference on every baked material, everything else carried over unchanged.
//!
//! The document is edited as JSON (the input's own JSON, not a re-serialized model), so fields and
//! extensions that no Rust type knows survive byte-for-byte in meaning.

use crate::accessor::{read_raw, RawAccessor};
use crate::scene::Cut;
use crate::scene::Scene;
use crate::unwrap::Unwrap;
use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// glTF componentType codes.
fn component_code(t: gltf::accessor::DataType) -> u32 {
    use gltf::accessor::DataType::*;
    match t {
        I8 => 5120,
        U8 => 5121,
        I16 => 5122,
        U16 => 5123,
        U32 => 5125,
        F32 => 5126,
    }
}

fn type_name(d: gltf::accessor::Dimensions) -> &'static str {
    use gltf::accessor::Dimensions::*;
    match d {
        Scalar => "SCALAR",
        Vec2 => "VEC2",
        Vec3 => "VEC3",
        Vec4 => "VEC4",
        Mat2 => "MAT2",
        Mat3 => "MAT3",
        Mat4 => "MAT4",
    }
}

/// Percent-encodes a relative file path (segment by segment) for use as a glTF URI.
pub fn uri_encode(path: &str) -> String {
    path.split('/').map(|seg| urlencoding::encode(seg).into_owned()).collect::<Vec<_>>().join("/")
}

struct Writer {
    /// Index of the first new bufferView in the output document.
    view_base: usize,
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Writer {
    fn align(&mut self) {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
    }

    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        self.align();
        let mut v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.view_base + self.views.len() - 1
    }

    /// Appends an accessor; returns its index in the output document.
    fn accessor(&mut self, raw: &RawAccessor, target: Option<u32>, with_bounds: bool) -> usize {
        // Vertex attributes must start every element on a 4-byte boundary (glTF 3.6.2.4): elements
        // of 6 bytes (a quantized VEC3 of i16) get a stride of 8.
        let stride = raw.elem_size.next_multiple_of(4);
        let view = if target == Some(34962) && stride != raw.elem_size {
            let mut padded = Vec::with_capacity(raw.count * stride);
            for e in raw.data.chunks_exact(raw.elem_size) {
                padded.extend_from_slice(e);
                padded.resize(padded.len() + stride - raw.elem_size, 0);
            }
            let v = self.view(&padded, target);
            self.views.last_mut().expect("just pushed")["byteStride"] = json!(stride);
            v
        } else {
            self.view(&raw.data, target)
        };
        let mut a = json!({
            "bufferView": view,
            "componentType": component_code(raw.data_type),
            "count": raw.count,
            "type": type_name(raw.dimensions),
        });
        if raw.normalized {
            a["normalized"] = json!(true);
        }
        if with_bounds && raw.count > 0 {
            // min/max are in the accessor's own component values (before normalization).
            let vals = RawAccessor { normalized: false, ..raw.clone() }.to_f32();
            let n = raw.components();
            let mut lo = vec![f64::INFINITY; n];
            let mut hi = vec![f64::NEG_INFINITY; n];
            for e in vals.chunks_exact(n) {
                for k in 0..n {
                    lo[k] = lo[k].min(e[k] as f64);
                    hi[k] = hi[k].max(e[k] as f64);
                }
            }
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

fn f32_accessor(values: &[f32], dims: gltf::accessor::Dimensions) -> RawAccessor {
    let n = match dims {
        gltf::accessor::Dimensions::Vec2 => 2,
        _ => 3,
    };
    RawAccessor {
        elem_size: 4 * n,
        count: values.len() / n,
        data: bytemuck::cast_slice(values).to_vec(),
        data_type: gltf::accessor::DataType::F32,
        dimensions: dims,
        normalized: false,
    }
}

fn index_accessor(indices: &[u32], vertex_count: usize) -> RawAccessor {
    let (data, t, size) = if vertex_count <= u16::MAX as usize {
        let v: Vec<u16> = indices.iter().map(|&i| i as u16).collect();
        (bytemuck::cast_slice(&v).to_vec(), gltf::accessor::DataType::U16, 2)
    } else {
        (bytemuck::cast_slice(indices).to_vec(), gltf::accessor::DataType::U32, 4)
    };
    RawAccessor {
        elem_size: size,
        count: indices.len(),
        data,
        data_type: t,
        dimensions: gltf::accessor::Dimensions::Scalar,
        normalized: false,
    }
}

/// Texture coordinate sets that a material's textures read (including KHR_texture_transform overrides).
fn texcoords_used(material: &Value, out: &mut BTreeSet<u64>) {
    match material {
        Value::Object(map) => {
            // Inside a material, an object with an "index" is a textureInfo.
            if map.contains_key("index") {
                out.insert(map.get("texCoord").and_then(Value::as_u64).unwrap_or(0));
            }
            for (k, v) in map {
                if k == "KHR_texture_transform" {
                    if let Some(t) = v.get("texCoord").and_then(Value::as_u64) {
                        out.insert(t);
                    }
                }
                if k != "MOZ_lightmap" {
                    texcoords_used(v, out);
                }
            }
        }
        Value::Array(a) => a.iter().for_each(|v| texcoords_used(v, out)),
        _ => {}
    }
}

/// What `write` needs besides the scene.
pub struct ExportPlan<'a> {
    /// The unwrap.
    pub unwrap: &'a Unwrap,
    /// Lightmap file name (relative to the output folder) per atlas.
    pub lightmap_files: &'a [String],
    /// Output file stem.
    pub stem: &'a str,
    /// Write one `<stem>.glb` (JSON and buffer in one file) instead of `<stem>.gltf` + `.bin`.
    pub glb: bool,
    /// MOZ_lightmap `intensity` per atlas: what a texel is multiplied by to give irradiance (1 for
    /// irradiance lightmaps, π for radiance ones, the PNG scale for web lightmaps).
    pub intensity: Vec<f64>,
    /// Direction map file per atlas, where it has one (see [`crate::direction`]): referenced from
    /// `MOZ_lightmap.extras.direction` of its materials.
    pub direction_files: &'a [Option<String>],
}

/// The lightmap UV set index per scene material, as written into MOZ_lightmap.texCoord (1 for
/// materials without a lightmap).
pub fn lightmap_sets(scene: &Scene, unwrap: &Unwrap) -> Vec<usize> {
    let mut sets = vec![1; scene.materials.len()];
    for a in unwrap.atlases.iter().filter(|a| !a.kept_existing_uvs) {
        for &mi in &a.materials {
            let m = &scene.materials[mi];
            let mut used = BTreeSet::new();
            if let Some(gi) = m.gltf_index {
                texcoords_used(&scene.json["materials"][gi], &mut used);
            }
            if used.contains(&1) {
                // TEXCOORD_1 carries texture UVs: the lightmap takes the first free set.
                sets[mi] = a
                    .instances
                    .iter()
                    .filter(|&&i| scene.instances[i].material == mi)
                    .map(|&i| scene.instances[i].texcoords.len())
                    .max()
                    .unwrap_or(1)
                    .max(2);
            }
        }
    }
    sets
}

/// Writes `<stem>.gltf` and `<stem>.bin` into `dir` and copies external images the document uses.
pub fn write(scene: &Scene, plan: &ExportPlan, dir: &Path) -> Result<(), String> {
    let mut root = scene.json.clone();
    let n_views = root["bufferViews"].as_array().map_or(0, Vec::len);
    let mut w = Writer { view_base: n_views, bin: Vec::new(), views: Vec::new(), accessors: Vec::new() };
    merge_buffers(scene, &mut root, &mut w);
    copy_images(scene, &mut root, dir)?;
    let sets = lightmap_sets(scene, plan.unwrap);
    write_primitives(scene, plan.unwrap, &sets, &mut root, &mut w)?;
    add_lightmaps(scene, plan, &sets, &mut root);
    finish(root, w, n_views, plan, dir)
}

/// All input buffers become one, so every existing bufferView keeps its bytes.
fn merge_buffers(scene: &Scene, root: &mut Value, w: &mut Writer) {
    let mut base = Vec::new();
    for b in &scene.buffers {
        w.align();
        base.push(w.bin.len());
        w.bin.extend_from_slice(b);
    }
    if let Some(views) = root.get_mut("bufferViews").and_then(Value::as_array_mut) {
        for v in views {
            let bi = v["buffer"].as_u64().unwrap_or(0) as usize;
            let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
            v["buffer"] = json!(0);
            v["byteOffset"] = json!(base.get(bi).copied().unwrap_or(0) + off);
            // A meshopt view's compressed stream moves with its buffer; the view's own place now
            // holds the decoded bytes (its fallback buffer was filled by the loader).
            for name in crate::decode::MESHOPT {
                if let Some(m) = v.pointer_mut(&format!("/extensions/{name}")) {
                    let bi = m["buffer"].as_u64().unwrap_or(0) as usize;
                    let off = m["byteOffset"].as_u64().unwrap_or(0) as usize;
                    m["buffer"] = json!(0);
                    m["byteOffset"] = json!(base.get(bi).copied().unwrap_or(0) + off);
                }
            }
        }
    }
}

/// External images travel with the document (one outside the input's folder is copied under
/// `images/`).
fn copy_images(scene: &Scene, root: &mut Value, dir: &Path) -> Result<(), String> {
    let base_dir = scene.path.parent().unwrap_or(Path::new("."));
    if let Some(images) = root.get_mut("images").and_then(Value::as_array_mut) {
        for (i, img) in images.iter_mut().enumerate() {
            let Some(uri) = img["uri"].as_str().map(str::to_string) else {
                continue;
            };
            if uri.starts_with("data:") {
                continue;
            }
            let rel = urlencoding::decode(&uri).map(|c| c.into_owned()).unwrap_or_else(|_| uri.clone());
            let src = base_dir.join(&rel);
            let safe = !rel.contains("..") && !Path::new(&rel).is_absolute();
            let dest_rel = if safe {
                rel.clone()
            } else {
                format!(
                    "images/{i}_{}",
                    Path::new(&rel).file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default()
                )
            };
            if !safe {
                img["uri"] = json!(uri_encode(&dest_rel));
            }
            if src.is_file() {
                let dest = dir.join(&dest_rel);
                if let Some(p) = dest.parent() {
                    std::fs::create_dir_all(p).map_err(|e| e.to_string())?;
                }
                std::fs::copy(&src, &dest).map_err(|e| format!("cannot copy image {}: {e}", src.display()))?;
            }
        }
    }

    Ok(())
}

/// Every baked primitive with its attributes gathered through the unwrap's vertex map and its
/// lightmap UVs added; a node sharing a mesh another node already wrote gets a copy.
fn write_primitives(
    scene: &Scene,
    unwrap: &Unwrap,
    sets: &[usize],
    root: &mut Value,
    w: &mut Writer,
) -> Result<(), String> {
    let original = &scene.json;
    let n_accessors = root["accessors"].as_array().map_or(0, Vec::len);
    let mut by_node: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (ii, inst) in scene.instances.iter().enumerate() {
        by_node.entry(inst.node).or_default().push(ii);
    }
    let mut claimed = BTreeSet::new();
    let mut new_meshes = Vec::new();
    let n_meshes = root["meshes"].as_array().map_or(0, Vec::len);
    let accessors: Vec<gltf::Accessor> = scene.document.accessors().collect();
    // The mesh (index into root.meshes or new_meshes) each node writes into.
    for (&node, insts) in &by_node {
        let mesh = scene.instances[insts[0]].mesh;
        let target = if claimed.insert(mesh) {
            mesh
        } else {
            new_meshes.push(original["meshes"][mesh].clone());
            root["nodes"][node]["mesh"] = json!(n_meshes + new_meshes.len() - 1);
            n_meshes + new_meshes.len() - 1
        };
        for &ii in insts {
            let inst = &scene.instances[ii];
            let ai = unwrap.atlas_of_instance[ii];
            let atlas = &unwrap.atlases[ai];
            let u = &unwrap.uvs[ii];
            let set = sets[inst.material];
            let prim: &mut Value = if target < n_meshes {
                &mut root["meshes"][target]["primitives"][inst.primitive]
            } else {
                &mut new_meshes[target - n_meshes]["primitives"][inst.primitive]
            };
            if atlas.kept_existing_uvs {
                continue;
            }
            // The file's corner order: the loader turned each triangle to start at its lowest index.
            let mut indices = u.indices.clone();
            for (t, &k) in indices.chunks_exact_mut(3).zip(&inst.turned) {
                t.rotate_right(k as usize);
            }
            rewrite_primitive(scene, prim, (u, &indices, inst.cut.as_deref()), set, n_accessors, w, &accessors)?;
        }
    }
    if !new_meshes.is_empty() {
        root["meshes"].as_array_mut().ok_or("meshes is not an array")?.extend(new_meshes);
    }

    Ok(())
}

/// The attributes of `prim` regathered through the unwrap's vertex map, its lightmap UVs in set
/// `set` (and every lower set it lacks), and its new `indices` (into the unwrap's vertices).
fn rewrite_primitive(
    scene: &Scene,
    prim: &mut Value,
    (u, indices, cut): (&crate::unwrap::InstanceUv, &[u32], Option<&Cut>),
    set: usize,
    n_accessors: usize,
    w: &mut Writer,
    accessors: &[gltf::Accessor],
) -> Result<(), String> {
    let mut regather = |acc_index: &Value, name: &str, target: bool| -> Result<Value, String> {
        let i = acc_index.as_u64().ok_or("attribute is not an accessor index")? as usize;
        let acc = accessors.get(i).ok_or(format!("accessor {i} does not exist"))?;
        let raw = read_raw(&scene.buffers, acc)?;
        let g = match cut {
            Some(cut) => blended(&raw, &u.xref, cut, Mix::of(name, target, &raw)),
            None => raw.gather(&u.xref),
        };
        Ok(json!(n_accessors + w.accessor(&g, Some(34962), name == "POSITION")))
    };
    if let Some(attrs) = prim.get_mut("attributes").and_then(Value::as_object_mut) {
        for (name, v) in attrs.iter_mut() {
            *v = regather(v, name, false)?;
        }
    }
    if let Some(targets) = prim.get_mut("targets").and_then(Value::as_array_mut) {
        for t in targets {
            if let Some(attrs) = t.as_object_mut() {
                for (name, v) in attrs.iter_mut() {
                    *v = regather(v, name, true)?;
                }
            }
        }
    }
    let flat: Vec<f32> = u.uv.iter().flat_map(|p| [p.x, p.y]).collect();
    let lm = n_accessors + w.accessor(&f32_accessor(&flat, gltf::accessor::Dimensions::Vec2), Some(34962), false);
    for s in 0..=set {
        let key = format!("TEXCOORD_{s}");
        if s == set || prim["attributes"].get(&key).is_none() {
            prim["attributes"][key] = json!(lm);
        }
    }
    let idx = n_accessors + w.accessor(&index_accessor(indices, u.uv.len()), Some(34963), false);
    prim["indices"] = json!(idx);
    if let Some(o) = prim.as_object_mut() {
        o.remove("mode");
        // Its attributes and indices are plain accessors now: a Draco stream left on it would
        // override them in any loader that reads Draco.
        if let Some(ext) = o.get_mut("extensions").and_then(Value::as_object_mut) {
            ext.remove(crate::decode::DRACO);
            if ext.is_empty() {
                o.remove("extensions");
            }
        }
    }
    Ok(())
}

/// How a vertex a contact cut added gets an attribute from the file vertices it blends.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mix {
    /// Blended by weight: positions, texture coordinates, colours, morph targets' offsets.
    Lerp,
    /// Blended, then made unit length: normals.
    Unit,
    /// Blended and made unit length in x, y, z; w (the handedness) from the nearest vertex.
    Tangent,
    /// Taken from the vertex that weighs most: joints and their weights (which go together), and
    /// integer attributes that are not fractions.
    Nearest,
}

impl Mix {
    fn of(name: &str, target: bool, raw: &RawAccessor) -> Mix {
        let integer = raw.data_type != gltf::accessor::DataType::F32 && !raw.normalized;
        match name {
            _ if name.starts_with("JOINTS_") || name.starts_with("WEIGHTS_") || integer => Mix::Nearest,
            "NORMAL" if !target => Mix::Unit,
            "TANGENT" if !target => Mix::Tangent,
            _ => Mix::Lerp,
        }
    }
}

/// `raw` gathered through `xref` (output vertex → instance vertex), the vertices past the file's
/// made as their blends say.
fn blended(raw: &RawAccessor, xref: &[u32], cut: &Cut, mix: Mix) -> RawAccessor {
    let n = raw.components();
    let mut data = Vec::with_capacity(xref.len() * raw.elem_size);
    let copy =
        |v: usize, data: &mut Vec<u8>| data.extend_from_slice(&raw.data[v * raw.elem_size..(v + 1) * raw.elem_size]);
    for &r in xref {
        let Some(b) = (r as usize).checked_sub(cut.file_vertices).and_then(|k| cut.blends.get(k)) else {
            copy(r as usize, &mut data);
            continue;
        };
        if mix == Mix::Nearest {
            copy(b.nearest() as usize, &mut data);
            continue;
        }
        let mut v: Vec<f32> =
            (0..n).map(|c| (0..3).map(|k| b.w[k] * raw.component(b.of[k] as usize * n + c)).sum()).collect();
        if matches!(mix, Mix::Unit | Mix::Tangent) && n >= 3 {
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if len > 0.0 {
                v[..3].iter_mut().for_each(|x| *x /= len);
            }
            if mix == Mix::Tangent && n == 4 {
                v[3] = raw.component(b.nearest() as usize * n + 3);
            }
        }
        v.iter().for_each(|&x| raw.encode(x, &mut data));
    }
    RawAccessor { count: xref.len(), data, ..raw.clone() }
}

/// The lightmap textures and each material's `MOZ_lightmap` reference.
fn add_lightmaps(scene: &Scene, plan: &ExportPlan, sets: &[usize], root: &mut Value) {
    let unwrap = plan.unwrap;
    let mut images = root["images"].as_array().cloned().unwrap_or_default();
    let mut textures = root["textures"].as_array().cloned().unwrap_or_default();
    let mut samplers = root["samplers"].as_array().cloned().unwrap_or_default();
    let mut materials = root["materials"].as_array().cloned().unwrap_or_default();
    samplers.push(json!({"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071, "name": "lightmap"}));
    let sampler = samplers.len() - 1;
    for (ai, atlas) in unwrap.atlases.iter().enumerate() {
        // A material's own lightmap is named for it; a shared page for its number.
        let label = match &atlas.materials[..] {
            [one] => format!("lightmap {}", scene.materials[*one].name),
            _ => format!("lightmap page {ai}"),
        };
        images.push(json!({"uri": uri_encode(&plan.lightmap_files[ai]), "name": label}));
        textures.push(json!({"source": images.len() - 1, "sampler": sampler, "name": label}));
        let tex = textures.len() - 1;
        let direction_texture = plan.direction_files.get(ai).and_then(|f| f.as_ref()).map(|file| {
            let label = format!("{label} direction");
            images.push(json!({"uri": uri_encode(file), "name": label}));
            textures.push(json!({"source": images.len() - 1, "sampler": sampler, "name": label}));
            textures.len() - 1
        });
        for &mat_index in &atlas.materials {
            let m = &scene.materials[mat_index];
            let mi = match m.gltf_index {
                Some(i) => i,
                None => {
                    // Primitives without a material use the spec's default; they need one to carry
                    // the lightmap.
                    materials.push(json!({"name": m.name, "pbrMetallicRoughness": {}}));
                    let mi = materials.len() - 1;
                    for &ii in atlas.instances.iter().filter(|&&i| scene.instances[i].material == mat_index) {
                        let inst = &scene.instances[ii];
                        let mesh = root["nodes"][inst.node]["mesh"].as_u64().unwrap_or(0) as usize;
                        root["meshes"][mesh]["primitives"][inst.primitive]["material"] = json!(mi);
                    }
                    mi
                }
            };
            let mat = &mut materials[mi];
            if mat.get("extensions").is_none() {
                mat["extensions"] = json!({});
            }
            mat["extensions"]["MOZ_lightmap"] =
                json!({"index": tex, "texCoord": sets[mat_index], "intensity": plan.intensity[ai]});
            if let Some(dir_tex) = direction_texture {
                mat["extensions"]["MOZ_lightmap"]["extras"] =
                    json!({"direction": {"index": dir_tex, "texCoord": sets[mat_index], "encoding": "(d + 1) / 2"}});
            }
        }
    }
    root["images"] = json!(images);
    root["textures"] = json!(textures);
    root["samplers"] = json!(samplers);
    root["materials"] = json!(materials);
    let mut used: Vec<Value> = root["extensionsUsed"].as_array().cloned().unwrap_or_default();
    if !used.iter().any(|v| v == "MOZ_lightmap") {
        used.push(json!("MOZ_lightmap"));
    }
    root["extensionsUsed"] = json!(used);
}

/// The new bufferViews and accessors, the compacted buffer, and the files.
fn finish(mut root: Value, mut w: Writer, n_views: usize, plan: &ExportPlan, dir: &Path) -> Result<(), String> {
    w.align();
    let bin_name = format!("{}.bin", plan.stem);
    let mut views = root["bufferViews"].as_array().cloned().unwrap_or_default();
    debug_assert_eq!(views.len(), n_views);
    views.extend(w.views);
    root["bufferViews"] = json!(views);
    let mut accs = root["accessors"].as_array().cloned().unwrap_or_default();
    accs.extend(w.accessors);
    root["accessors"] = json!(accs);

    let bin = crate::compact::compact(&mut root, std::mem::take(&mut w.bin));
    drop_unused_compression(&mut root);
    if plan.glb {
        // The GLB's BIN chunk is buffer 0, which then has no uri.
        root["buffers"] = json!([{"byteLength": bin.len()}]);
        let name = format!("{}.glb", plan.stem);
        let bytes = glb_bytes(&root, &bin)?;
        std::fs::write(dir.join(&name), bytes).map_err(|e| format!("cannot write {name}: {e}"))?;
        return Ok(());
    }
    root["buffers"] = json!([{"byteLength": bin.len(), "uri": uri_encode(&bin_name)}]);
    std::fs::write(dir.join(&bin_name), &bin).map_err(|e| format!("cannot write {bin_name}: {e}"))?;
    let text = serde_json::to_string_pretty(&root).map_err(|e| e.to_string())?;
    std::fs::write(dir.join(format!("{}.gltf", plan.stem)), text)
        .map_err(|e| format!("cannot write {}.gltf: {e}", plan.stem))?;
    Ok(())
}

/// The compression extensions the written document no longer needs: Draco once no primitive
/// holds a stream, meshopt from the required list always (every view's place holds its decoded
/// bytes, so any loader reads the file) and from the used list once no view is compressed.
fn drop_unused_compression(root: &mut Value) {
    let draco_left = root["meshes"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|m| m["primitives"].as_array().into_iter().flatten())
        .any(|p| p.pointer(&format!("/extensions/{}", crate::decode::DRACO)).is_some());
    let meshopt_left = |name: &str| {
        root["bufferViews"]
            .as_array()
            .into_iter()
            .flatten()
            .any(|v| v.pointer(&format!("/extensions/{name}")).is_some())
    };
    let mut gone: Vec<&str> = Vec::new();
    if !draco_left {
        gone.push(crate::decode::DRACO);
    }
    let unused_meshopt: Vec<&str> = crate::decode::MESHOPT.into_iter().filter(|n| !meshopt_left(n)).collect();
    for key in ["extensionsUsed", "extensionsRequired"] {
        let Some(list) = root.get_mut(key).and_then(Value::as_array_mut) else { continue };
        list.retain(|e| {
            let e = e.as_str().unwrap_or("");
            let meshopt =
                crate::decode::MESHOPT.contains(&e) && (key == "extensionsRequired" || unused_meshopt.contains(&e));
            !gone.contains(&e) && !meshopt
        });
        if list.is_empty() {
            if let Some(o) = root.as_object_mut() {
                o.remove(key);
            }
        }
    }
    // Buffers are written anew by the caller: no fallback flag survives.
}

/// A binary glTF: header, JSON chunk (space-padded), BIN chunk (zero-padded).
fn glb_bytes(root: &Value, bin: &[u8]) -> Result<Vec<u8>, String> {
    let mut json = serde_json::to_vec(root).map_err(|e| e.to_string())?;
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let total = u32::try_from(total).map_err(|_| "the scene is too large for a .glb (4 GiB)".to_string())?;
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Blend;
    use gltf::accessor::{DataType, Dimensions};

    fn raw(data_type: DataType, dimensions: Dimensions, normalized: bool, values: &[f32]) -> RawAccessor {
        let proto = RawAccessor { elem_size: 0, count: 0, data: Vec::new(), data_type, dimensions, normalized };
        let mut data = Vec::new();
        values.iter().for_each(|&x| proto.encode(x, &mut data));
        let n = proto.components();
        RawAccessor { elem_size: data.len() / (values.len() / n), count: values.len() / n, data, ..proto }
    }

    /// Two file vertices and one cut vertex a quarter of the way from the first to the second.
    fn quarter() -> Cut {
        let b = Blend { of: [0, 1, 0], w: [0.75, 0.25, 0.0] };
        Cut { file_vertices: 2, file_triangles: 1, cut: 1, conformed: 0, blends: vec![b], barriers: Vec::new() }
    }

    #[test]
    fn a_cut_vertex_blends_positions_and_colours_renormalizes_normals_and_takes_joints_whole() {
        let cut = quarter();
        let xref = [0, 1, 2];
        let pos = raw(DataType::F32, Dimensions::Vec3, false, &[0.0, 0.0, 0.0, 4.0, 8.0, 0.0]);
        let g = blended(&pos, &xref, &cut, Mix::of("POSITION", false, &pos)).to_f32();
        assert_eq!(&g[6..9], &[1.0, 2.0, 0.0]);
        // Normalized u8 colours blend in value and round to the nearest step.
        let col = raw(DataType::U8, Dimensions::Vec4, true, &[0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
        let g = blended(&col, &xref, &cut, Mix::of("COLOR_0", false, &col));
        assert_eq!(&g.data[8..12], &[64, 191, 0, 255]);
        // A normal between +x and +y is made unit length again.
        let nrm = raw(DataType::F32, Dimensions::Vec3, false, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let g = blended(&nrm, &xref, &cut, Mix::of("NORMAL", false, &nrm)).to_f32();
        let len = (g[6] * g[6] + g[7] * g[7] + g[8] * g[8]).sqrt();
        assert!((len - 1.0).abs() < 1e-6 && (g[7] / g[6] - 1.0 / 3.0).abs() < 1e-6);
        // Joints and their weights come whole from the nearer vertex.
        let joints = raw(DataType::U8, Dimensions::Vec4, false, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        let g = blended(&joints, &xref, &cut, Mix::of("JOINTS_0", false, &joints));
        assert_eq!(&g.data[8..12], &[1, 2, 3, 4]);
        // A morph target's normal offsets blend without renormalizing.
        let g = blended(&nrm, &xref, &cut, Mix::of("NORMAL", true, &nrm)).to_f32();
        assert_eq!(&g[6..9], &[0.75, 0.25, 0.0]);
    }
}
