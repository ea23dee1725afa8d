//! Test harness: small glTF scenes written to a temporary folder, and helpers to read bakes back.
#![allow(dead_code)]

pub mod bakeable;
pub mod sphere;
pub mod trials;

use base64::Engine;
use glam::Vec3;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// A material for generated scenes.
#[derive(Clone, Copy)]
pub struct Mat {
    pub albedo: [f32; 3],
    pub emission: [f32; 3],
    pub strength: f32,
}

impl Mat {
    pub fn diffuse(r: f32) -> Mat {
        Mat { albedo: [r; 3], emission: [0.0; 3], strength: 1.0 }
    }
    pub fn emitter(l: f32, albedo: f32) -> Mat {
        Mat { albedo: [albedo; 3], emission: [1.0; 3], strength: l }
    }
}

/// Positions, normals, indices and material of one generated mesh.
type QuadMesh = (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u32>, Option<usize>);

/// Builds a glTF with one node per quad (each quad split into n×n cells).
#[derive(Default)]
pub struct SceneBuilder {
    materials: Vec<Mat>,
    meshes: Vec<QuadMesh>,
    /// Extra nodes: (mesh, translation).
    instances: Vec<(usize, [f32; 3])>,
    /// KHR_lights_punctual lights: (light JSON, translation, rotation quaternion).
    lights: Vec<(Value, [f32; 3], [f32; 4])>,
    /// Per mesh: TEXCOORD_0 (a quad's own (u, v) grid), written for meshes of textured materials.
    uvs: Vec<Vec<[f32; 2]>>,
    /// Textured materials: (material, PNG bytes of the base colour texture, alphaCutoff for an
    /// alphaMode MASK material, `None` for an opaque one).
    masks: Vec<(usize, Vec<u8>, Option<f32>)>,
    /// Cameras: (camera JSON, translation, rotation quaternion).
    cameras: Vec<(Value, [f32; 3], [f32; 4])>,
    /// Double-sided materials.
    double_sided: Vec<usize>,
    /// Materials with KHR_materials_transmission: (material, transmissionFactor).
    transmission: Vec<(usize, f32)>,
    /// alphaMode BLEND materials: (material, base colour alpha).
    blend: Vec<(usize, f32)>,
}

impl SceneBuilder {
    pub fn material(&mut self, m: Mat) -> usize {
        self.materials.push(m);
        self.materials.len() - 1
    }

    /// A planar quad with corners in counter-clockwise order seen from its front side.
    pub fn quad(&mut self, c: [Vec3; 4], material: usize, cells: u32) {
        self.quad_with(c, Some(material), cells);
    }

    /// Another node showing mesh `mesh` (0-based, in creation order) moved by `t`.
    pub fn instance(&mut self, mesh: usize, t: Vec3) {
        self.instances.push((mesh, t.to_array()));
    }

    /// One triangle (counter-clockwise from its front), possibly degenerate.
    pub fn triangle(&mut self, c: [Vec3; 3], material: usize) {
        let n = (c[1] - c[0]).cross(c[2] - c[0]).normalize_or_zero();
        let n = if n == Vec3::ZERO { Vec3::Y } else { n };
        self.meshes.push((c.map(|p| p.to_array()).to_vec(), vec![n.to_array(); 3], vec![0, 1, 2], Some(material)));
        self.uvs.push(vec![[0.0; 2]; 3]);
    }

    /// A quad with an optional material (`None`: the glTF default material).
    pub fn quad_with(&mut self, c: [Vec3; 4], material: Option<usize>, cells: u32) {
        let n = (c[1] - c[0]).cross(c[3] - c[0]).normalize();
        let mut pos = Vec::new();
        let mut nor = Vec::new();
        let mut idx = Vec::new();
        let mut uv = Vec::new();
        let k = cells.max(1);
        for j in 0..=k {
            for i in 0..=k {
                let (u, v) = (i as f32 / k as f32, j as f32 / k as f32);
                let p = c[0] + (c[1] - c[0]) * u + (c[3] - c[0]) * v;
                pos.push(p.to_array());
                nor.push(n.to_array());
                uv.push([u, v]);
            }
        }
        self.uvs.push(uv);
        for j in 0..k {
            for i in 0..k {
                let a = j * (k + 1) + i;
                let (b, d) = (a + 1, a + k + 1);
                idx.extend([a, b, d + 1, a, d + 1, d]);
            }
        }
        self.meshes.push((pos, nor, idx, material));
    }

    /// An axis-aligned box [lo, hi] whose faces point inward (a closed room) or outward.
    pub fn cube(&mut self, lo: Vec3, hi: Vec3, material: usize, inward: bool, cells: u32) {
        let p = |x: f32, y: f32, z: f32| {
            Vec3::new(
                if x > 0.0 { hi.x } else { lo.x },
                if y > 0.0 { hi.y } else { lo.y },
                if z > 0.0 { hi.z } else { lo.z },
            )
        };
        // Outward-facing faces, counter-clockwise from outside.
        let faces = [
            [p(0., 0., 0.), p(0., 1., 0.), p(1., 1., 0.), p(1., 0., 0.)], // -z
            [p(0., 0., 1.), p(1., 0., 1.), p(1., 1., 1.), p(0., 1., 1.)], // +z
            [p(0., 0., 0.), p(1., 0., 0.), p(1., 0., 1.), p(0., 0., 1.)], // -y
            [p(0., 1., 0.), p(0., 1., 1.), p(1., 1., 1.), p(1., 1., 0.)], // +y
            [p(0., 0., 0.), p(0., 0., 1.), p(0., 1., 1.), p(0., 1., 0.)], // -x
            [p(1., 0., 0.), p(1., 1., 0.), p(1., 1., 1.), p(1., 0., 1.)], // +x
        ];
        for mut f in faces {
            if inward {
                f.reverse();
            }
            self.quad(f, material, cells);
        }
    }

    /// A UV sphere with shared vertices and radial normals (`segments` around, `segments / 2` rings).
    pub fn sphere(&mut self, centre: Vec3, radius: f32, material: usize, segments: u32) {
        let rings = (segments / 2).max(2);
        let (mut pos, mut nor, mut idx) = (Vec::new(), Vec::new(), Vec::new());
        // Poles are single vertices; ring vertices are shared around (no duplicated seam column).
        pos.push((centre + Vec3::Y * radius).to_array());
        nor.push([0.0, 1.0, 0.0]);
        for r in 1..rings {
            let theta = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..segments {
                let phi = std::f32::consts::TAU * s as f32 / segments as f32;
                let n = Vec3::new(theta.sin() * phi.cos(), theta.cos(), -theta.sin() * phi.sin());
                pos.push((centre + n * radius).to_array());
                nor.push(n.to_array());
            }
        }
        pos.push((centre - Vec3::Y * radius).to_array());
        nor.push([0.0, -1.0, 0.0]);
        let ring = |r: u32, s: u32| 1 + (r - 1) * segments + s % segments;
        let last = pos.len() as u32 - 1;
        for s in 0..segments {
            idx.extend([0, ring(1, s), ring(1, s + 1)]);
            for r in 1..rings - 1 {
                let (a, b, c, d) = (ring(r, s), ring(r + 1, s), ring(r + 1, s + 1), ring(r, s + 1));
                idx.extend([a, b, c, a, c, d]);
            }
            idx.extend([ring(rings - 1, s), last, ring(rings - 1, s + 1)]);
        }
        self.uvs.push(vec![[0.0; 2]; pos.len()]);
        self.meshes.push((pos, nor, idx, Some(material)));
    }

    /// A KHR_lights_punctual light (its JSON, e.g. `{"type": "point", "intensity": 100}`) on a
    /// node at `t` turned by the quaternion `r` (lights shine along their node's −Z); a
    /// `"node_extras"` key in the JSON becomes the node's `extras` instead.
    pub fn light(&mut self, light: Value, t: Vec3, r: glam::Quat) {
        self.lights.push((light, t.to_array(), r.to_array()));
    }

    /// Makes `material` alphaMode MASK with `png` as its base colour texture (read through each
    /// quad's own (u, v): corner 0 at (0, 0), corner 1 at (1, 0), corner 3 at (0, 1)).
    pub fn mask(&mut self, material: usize, png: Vec<u8>, cutoff: f32) {
        self.masks.push((material, png, Some(cutoff)));
    }

    /// Gives the opaque `material` `png` as its base colour texture (read as [`Self::mask`]'s).
    pub fn texture(&mut self, material: usize, png: Vec<u8>) {
        self.masks.push((material, png, None));
    }

    /// A glTF camera (its JSON, e.g. `{"type": "perspective", "perspective": {"yfov": 0.5, "znear": 0.01}}`)
    /// on a node at `t` turned by `r` (cameras look along their node's −Z).
    pub fn camera(&mut self, camera: Value, t: Vec3, r: glam::Quat) {
        self.cameras.push((camera, t.to_array(), r.to_array()));
    }

    /// A mesh as given: positions, their normals (shared vertices keep one normal: a smooth-shaded
    /// mesh), triangles counter-clockwise from their front.
    pub fn mesh(&mut self, pos: Vec<[f32; 3]>, nor: Vec<[f32; 3]>, idx: Vec<u32>, material: usize) {
        self.uvs.push(vec![[0.0; 2]; pos.len()]);
        self.meshes.push((pos, nor, idx, Some(material)));
    }

    /// Makes `material` alphaMode BLEND with base colour alpha `alpha`.
    pub fn blend(&mut self, material: usize, alpha: f32) {
        self.blend.push((material, alpha));
    }

    /// Makes `material` double-sided.
    pub fn double_sided(&mut self, material: usize) {
        self.double_sided.push(material);
    }

    /// Gives `material` KHR_materials_transmission with `factor`.
    pub fn transmission(&mut self, material: usize, factor: f32) {
        self.transmission.push((material, factor));
    }

    pub fn json(&self) -> Value {
        let mut bin: Vec<u8> = Vec::new();
        let mut views = Vec::new();
        let mut accessors = Vec::new();
        let mut meshes = Vec::new();
        let mut nodes = Vec::new();
        for (mi, (pos, nor, idx, mat)) in self.meshes.iter().enumerate() {
            let mut push = |bytes: &[u8], target: u32| {
                while !bin.len().is_multiple_of(4) {
                    bin.push(0);
                }
                views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target}));
                bin.extend_from_slice(bytes);
                views.len() - 1
            };
            let pv = push(bytemuck::cast_slice(pos), 34962);
            let nv = push(bytemuck::cast_slice(nor), 34962);
            let iv = push(bytemuck::cast_slice(idx), 34963);
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in pos {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            let a = accessors.len();
            accessors.push(json!({"bufferView": pv, "componentType": 5126, "count": pos.len(), "type": "VEC3", "min": lo, "max": hi}));
            accessors.push(json!({"bufferView": nv, "componentType": 5126, "count": nor.len(), "type": "VEC3"}));
            accessors.push(json!({"bufferView": iv, "componentType": 5125, "count": idx.len(), "type": "SCALAR"}));
            let mut prim = json!({"attributes": {"POSITION": a, "NORMAL": a + 1}, "indices": a + 2});
            if mat.is_some_and(|m| self.masks.iter().any(|k| k.0 == m)) {
                let uv = &self.uvs[mi];
                let tv = push(bytemuck::cast_slice(uv), 34962);
                accessors.push(json!({"bufferView": tv, "componentType": 5126, "count": uv.len(), "type": "VEC2"}));
                prim["attributes"]["TEXCOORD_0"] = json!(accessors.len() - 1);
            }
            if let Some(m) = mat {
                prim["material"] = json!(m);
            }
            meshes.push(json!({"name": format!("quad{mi}"), "primitives": [prim]}));
            nodes.push(json!({"name": format!("quad{mi}"), "mesh": mi}));
        }
        for (k, (mesh, t)) in self.instances.iter().enumerate() {
            nodes.push(json!({"name": format!("instance{k}"), "mesh": mesh, "translation": t}));
        }
        for (k, (light, t, r)) in self.lights.iter().enumerate() {
            let mut node = json!({"name": format!("light{k}"), "translation": t, "rotation": r,
                "extensions": {"KHR_lights_punctual": {"light": k}}});
            if let Some(extras) = light.get("node_extras") {
                node["extras"] = extras.clone();
            }
            nodes.push(node);
        }
        for (k, (_, t, r)) in self.cameras.iter().enumerate() {
            nodes.push(json!({"name": format!("camera{k}"), "translation": t, "rotation": r, "camera": k}));
        }
        let materials: Vec<Value> = self
            .materials
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut v = json!({"name": format!("m{i}"), "pbrMetallicRoughness": {"baseColorFactor": [m.albedo[0], m.albedo[1], m.albedo[2], 1.0], "metallicFactor": 0.0}});
                if self.double_sided.contains(&i) {
                    v["doubleSided"] = json!(true);
                }
                if let Some(k) = self.masks.iter().position(|k| k.0 == i) {
                    if let Some(cutoff) = self.masks[k].2 {
                        v["alphaMode"] = json!("MASK");
                        v["alphaCutoff"] = json!(cutoff);
                    }
                    v["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": k});
                }
                if m.emission.iter().any(|&e| e > 0.0) {
                    v["emissiveFactor"] = json!(m.emission);
                    v["extensions"] = json!({"KHR_materials_emissive_strength": {"emissiveStrength": m.strength}});
                }
                if let Some((_, alpha)) = self.blend.iter().find(|k| k.0 == i) {
                    v["alphaMode"] = json!("BLEND");
                    v["pbrMetallicRoughness"]["baseColorFactor"][3] = json!(alpha);
                }
                if let Some((_, t)) = self.transmission.iter().find(|k| k.0 == i) {
                    v["extensions"]["KHR_materials_transmission"] = json!({"transmissionFactor": t});
                }
                v
            })
            .collect();
        let b64 = |bytes: &[u8]| base64::engine::general_purpose::STANDARD.encode(bytes);
        let uri = format!("data:application/octet-stream;base64,{}", b64(&bin));
        let images: Vec<Value> =
            self.masks.iter().map(|k| json!({"uri": format!("data:image/png;base64,{}", b64(&k.1))})).collect();
        let textures: Vec<Value> = (0..self.masks.len()).map(|k| json!({"source": k, "sampler": 0})).collect();
        let mut used = vec!["KHR_materials_emissive_strength"];
        if !self.transmission.is_empty() {
            used.push("KHR_materials_transmission");
        }
        let mut extensions = json!({});
        if !self.lights.is_empty() {
            used.push("KHR_lights_punctual");
            extensions = json!({"KHR_lights_punctual": {"lights": self.lights.iter().map(|l| {
                    let mut light = l.0.clone();
                    if let Some(o) = light.as_object_mut() {
                        o.remove("node_extras");
                    }
                    light
                }).collect::<Vec<_>>()}});
        }
        let mut doc = json!({
            "asset": {"version": "2.0"},
            "extensionsUsed": used,
            "extensions": extensions,
            "scene": 0,
            "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
            "nodes": nodes,
            "meshes": meshes,
            "materials": materials,
            "accessors": accessors,
            "bufferViews": views,
            "buffers": [{"byteLength": bin.len(), "uri": uri}],
        });
        if !self.cameras.is_empty() {
            doc["cameras"] = json!(self.cameras.iter().map(|c| c.0.clone()).collect::<Vec<_>>());
        }
        if !images.is_empty() {
            // Nearest filtering keeps a cut-out's edge where its texels change.
            doc["images"] = json!(images);
            doc["textures"] = json!(textures);
            doc["samplers"] = json!([{"magFilter": 9728, "minFilter": 9728, "wrapS": 33071, "wrapT": 33071}]);
        }
        doc
    }

    pub fn write(&self, dir: &Path, name: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, serde_json::to_string_pretty(&self.json()).unwrap()).unwrap();
        p
    }
}

/// The shared scene corpus (next to the repository).
pub fn shared_scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes")
}

/// The repository's fixtures.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// Form factor from a differential area at `p` with normal `n` to a planar polygon (Lambert's
/// contour formula): F = (1/2π) Σ θ_i (n · γ_i), γ_i the unit normal of the triangle (p, v_i, v_i+1).
pub fn point_to_polygon(p: Vec3, n: Vec3, poly: &[Vec3]) -> f64 {
    let mut f = 0.0f64;
    for i in 0..poly.len() {
        let a = (poly[i] - p).as_dvec3();
        let b = (poly[(i + 1) % poly.len()] - p).as_dvec3();
        let theta = a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos();
        let g = a.cross(b).normalize();
        f += theta * n.as_dvec3().dot(g);
    }
    (f / (2.0 * std::f64::consts::PI)).abs()
}

/// Every .gltf and .glb under ../shared/scenes, sorted.
pub fn corpus_files() -> Vec<PathBuf> {
    bake::scene::gltf_files(&shared_scenes())
}

/// Files the corpus README lists as broken: out-of-range indices, missing .bin, node cycles,
/// NaN/Inf positions, wrong JSON types, no scene. (Draco-compressed files, once refused, bake:
/// tests/compressed.rs.)
pub const BROKEN: &[&str] = &[
    "BoxWithInfinites.glb",
    "IncorrectVertexArrays/Cube.gltf",
    "AllIndicesOutOfRange.gltf",
    "IndexOutOfRange/IndexOutOfRange.gltf",
    "MissingBin/BoxTextured.gltf",
    "RecursiveNodes.gltf",
    "NoScene.gltf",
    "badArray.gltf",
    "badExtension.gltf",
    "badNumber.gltf",
    "badObject.gltf",
    "badString.gltf",
    "badUint.gltf",
];

/// Whether `p` is one of the [`BROKEN`] files.
pub fn is_broken(p: &Path) -> bool {
    BROKEN.iter().any(|b| p.to_string_lossy().ends_with(b))
}

/// Area-weighted mean irradiance (channel 0) over the elements of one material.
pub fn mean_irradiance(b: &bake::Baked, material: usize) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (i, e) in b.texels.elements.iter().enumerate() {
        if b.scene.instances[e.instance as usize].material == material {
            num += b.solution.irradiance[i].x as f64 * e.area as f64;
            den += e.area as f64;
        }
    }
    num / den
}

/// Every file of a bake's output folder by relative path, its `.cache/` and `report.json` (whose
/// timings differ from run to run) left out.
#[allow(dead_code)]
pub fn output_files(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            if rel.starts_with(".cache") || rel == Path::new("report.json") {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else {
                files.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    files
}

/// Runs the `bake` binary on `input` into `out` with `flags`; panics with its error otherwise.
pub fn bake_cli(input: &Path, out: &Path, flags: &[&str]) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_bake"))
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(flags)
        .output()
        .unwrap();
    assert!(o.status.success(), "bake {}: {}", input.display(), String::from_utf8_lossy(&o.stderr));
}

/// Mean of each picture, and the median and 99th percentile of |a − b| over all 8-bit values.
pub fn picture_difference(a: &image::RgbImage, b: &image::RgbImage) -> (f64, f64, u8, u8) {
    let mean = |i: &image::RgbImage| i.as_raw().iter().map(|&c| c as f64).sum::<f64>() / i.as_raw().len() as f64;
    let mut d: Vec<u8> = a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).collect();
    d.sort_unstable();
    (mean(a), mean(b), d[d.len() / 2], d[d.len() * 99 / 100])
}
