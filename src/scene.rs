//! Scene loading: a glTF file → world-space triangles per node instance, materials and textures.
//!
//! Only what a bake needs is decoded: buffers always, images only when a material's albedo or
//! emission reads them (our own EXR lightmaps in a re-baked file are never decoded).

use crate::accessor::{read_raw, RawAccessor};
use crate::error::Error;
use crate::texture::{texture_transform, Image, TextureRef};
use glam::{Mat4, Vec2, Vec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Extensions the loader understands well enough to honour when they are required.
pub const SUPPORTED_REQUIRED: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_texture_transform",
    "KHR_materials_unlit",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "KHR_draco_mesh_compression",
    "KHR_texture_basisu",
    "EXT_texture_webp",
    "KHR_materials_pbrSpecularGlossiness",
    "KHR_materials_variants",
    "KHR_animation_pointer",
    "KHR_materials_transmission",
];

/// A Lambertian view of a glTF material.
#[derive(Clone, Debug)]
pub struct Material {
    /// The glTF material index, `None` for the glTF default material.
    pub gltf_index: Option<usize>,
    /// Name for file names and reports (unique within the scene).
    pub name: String,
    /// Diffuse colour factor: baseColorFactor.rgb × (1 − metallicFactor), clamped to [0, 1]. It
    /// all reflects, unless the material lets light through ([`Material::at`] splits it). With a
    /// metallic texture, the most any point of it can be: baseColorFactor.rgb × (1 − the least
    /// metallic the texture makes it).
    pub albedo: Vec3,
    /// With a metallic texture: baseColorFactor.rgb and metallicFactor, which the texture's blue
    /// channel multiplies at each point (`None` without one: `albedo` is the factor then).
    pub metallic: Option<(Vec3, f32, TextureRef)>,
    /// Base colour texture (sRGB), multiplied into `albedo`.
    pub albedo_texture: Option<TextureRef>,
    /// Emitted radiance: emissiveFactor × emissiveStrength.
    pub emission: Vec3,
    /// Emissive texture (sRGB), multiplied into `emission`.
    pub emission_texture: Option<TextureRef>,
    /// Whether both faces are visible.
    pub double_sided: bool,
    /// The glTF alpha mode.
    pub alpha: Alpha,
    /// baseColorFactor's alpha (multiplied by the base colour texture's alpha).
    pub alpha_factor: f32,
    /// KHR_materials_transmission's factor (0 without it), clamped to [0, 1]: the share of the
    /// dielectric's diffuse lobe replaced by light passing straight through ([`Surface`]).
    pub transmission: f32,
    /// KHR_materials_transmission's texture (linear; its red channel multiplies `transmission`).
    pub transmission_texture: Option<TextureRef>,
    /// Whether the material has a normalTexture: directional baking's `auto` bakes a direction map
    /// for it (see [`crate::direction`]). The texture itself is not decoded for the bake.
    pub normal_map: bool,
    /// The decoded normal map (linear) and its scale, loaded only for the preview's directional
    /// shading ([`load_with`]).
    pub normal_texture: Option<(TextureRef, f32)>,
}

/// What a material is at one surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Diffuse reflectance: (1 − transmission) × base colour × (1 − metallic).
    pub albedo: Vec3,
    /// Emitted radiance.
    pub emission: Vec3,
    /// Share of the light arriving on either face that passes straight through, per channel:
    /// transmission × base colour × (1 − metallic) (KHR_materials_transmission's specular BTDF,
    /// tinted by the base colour, taken as a thin pane with no refraction and no roughness).
    pub transmittance: Vec3,
}

impl Material {
    /// Reflectance, emitted radiance and transmittance at a surface point whose TEXCOORD_n is
    /// `texcoord(n)` (factors × textures, clamped to [0, 1] and to ≥ 0).
    pub fn at(&self, images: &[Image], texcoord: impl Fn(u32) -> Vec2) -> Surface {
        let sample = |t: &TextureRef| {
            let s = t.sample(images, texcoord(t.tex_coord));
            Vec3::new(s[0], s[1], s[2])
        };
        let base_texture = self.albedo_texture.as_ref().map_or(Vec3::ONE, sample);
        let base = match &self.metallic {
            None => (self.albedo * base_texture).clamp(Vec3::ZERO, Vec3::ONE),
            // The metallic share at this point (metallicRoughnessTexture's blue channel).
            Some((colour, factor, t)) => {
                let metal = (factor * sample(t).z).clamp(0.0, 1.0);
                (*colour * base_texture).clamp(Vec3::ZERO, Vec3::ONE) * (1.0 - metal)
            }
        };
        let emission = self.emission * self.emission_texture.as_ref().map_or(Vec3::ONE, sample);
        let t = if self.transmission > 0.0 {
            (self.transmission * self.transmission_texture.as_ref().map_or(1.0, |t| sample(t).x)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        Surface { albedo: base * (1.0 - t), emission: emission.max(Vec3::ZERO), transmittance: base * t }
    }

    /// Whether any light may pass through the material (a transmission factor and a base colour
    /// above zero).
    pub fn transmits(&self) -> bool {
        self.transmission > 0.0 && self.albedo.max_element() > 0.0
    }
}

/// How a material's alpha is used (glTF alphaMode).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Alpha {
    /// Alpha is ignored.
    Opaque,
    /// Cut out where alpha is below the cutoff.
    Mask(f32),
    /// Blended: partly transparent.
    Blend,
}

/// One triangle primitive of one node: its own lightmap owner.
#[derive(Clone, Debug)]
pub struct Instance {
    /// glTF node index.
    pub node: usize,
    /// glTF mesh index.
    pub mesh: usize,
    /// Primitive index within the mesh.
    pub primitive: usize,
    /// Index into `Scene::materials`.
    pub material: usize,
    /// World-space vertex positions.
    pub positions: Vec<Vec3>,
    /// World-space unit vertex normals, if the primitive has them.
    pub normals: Option<Vec<Vec3>>,
    /// All TEXCOORD_n sets, in the primitive's own space.
    pub texcoords: Vec<Vec<Vec2>>,
    /// Triangle list into the vertices, in file winding order (strips and fans expanded).
    pub indices: Vec<u32>,
    /// True when the node's transform mirrors (negative determinant): front faces wind clockwise.
    pub mirrored: bool,
    /// Per triangle, how many places its corners were turned left so that it starts at its lowest
    /// vertex index (the export turns them back: the file's corner order is kept).
    pub turned: Vec<u8>,
    /// What a contact cut ([`crate::cut`]) added to the file's triangles, if it cut any.
    pub cut: Option<Box<Cut>>,
}

/// A contact cut's record on an instance: its triangles are no longer the file's, and its
/// vertices past the file's are blends of file vertices.
#[derive(Clone, Debug, Default)]
pub struct Cut {
    /// The file's vertex count: vertex `file_vertices + k` is `blends[k]`.
    pub file_vertices: usize,
    /// The file's triangle count.
    pub file_triangles: usize,
    /// How many of the file's triangles were cut along a contact, and how many split only where
    /// a cut neighbour's new vertex lies on their edge.
    pub cut: usize,
    /// See `cut`.
    pub conformed: usize,
    /// The new vertices, each a blend of the file's.
    pub blends: Vec<Blend>,
    /// Per triangle, bit k set where its edge from corner k to corner k + 1 lies along a contact:
    /// the chart builder keeps the faces on its two sides apart. Bit k + 3 set where it lies along
    /// the contact's cut further on: apart only where the two sides would otherwise share a chart.
    pub barriers: Vec<u8>,
}

/// A vertex made of file vertices `of` with weights `w` (summing to 1; unused slots weigh 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blend {
    /// File vertex indices.
    pub of: [u32; 3],
    /// Their weights.
    pub w: [f32; 3],
}

impl Blend {
    /// The file vertex this blend weighs most: what attributes that cannot blend (joints, their
    /// weights) are taken from.
    pub fn nearest(&self) -> u32 {
        let k = (0..3).fold(0, |best, k| if self.w[k] > self.w[best] { k } else { best });
        self.of[k]
    }
}

impl Instance {
    /// Geometric unit normal of triangle `t` (front side), or zero for a degenerate triangle.
    pub fn face_normal(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.triangle(t);
        let n = (b - a).cross(c - a);
        let n = if self.mirrored { -n } else { n };
        n.normalize_or_zero()
    }

    /// World-space corners of triangle `t`.
    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        let i = &self.indices[3 * t..3 * t + 3];
        [self.positions[i[0] as usize], self.positions[i[1] as usize], self.positions[i[2] as usize]]
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Number of triangles in the file, before any contact cut.
    pub fn file_triangle_count(&self) -> usize {
        self.cut.as_ref().map_or(self.triangle_count(), |c| c.file_triangles)
    }

    /// The barrier bits of triangle `t` (see [`Cut::barriers`]); 0 for an uncut instance.
    pub fn barriers(&self, t: usize) -> u8 {
        self.cut.as_ref().and_then(|c| c.barriers.get(t).copied()).unwrap_or(0)
    }
}

/// Everything the bake reads from the input file.
pub struct Scene {
    /// The input file.
    pub path: PathBuf,
    /// The parsed document.
    pub document: gltf::Document,
    /// The document's own JSON, as written in the file (the export edits a copy of it).
    pub json: serde_json::Value,
    /// Buffer contents, one per glTF buffer.
    pub buffers: Vec<Vec<u8>>,
    /// Materials; the glTF default material, when used, is the last.
    pub materials: Vec<Material>,
    /// Decoded textures (only those the bake reads).
    pub images: Vec<Image>,
    /// Triangle primitives per node.
    pub instances: Vec<Instance>,
    /// World-space bounds (min, max) of all triangles.
    pub bounds: (Vec3, Vec3),
    /// Problems that did not stop the load.
    pub warnings: Vec<String>,
    /// KHR_lights_punctual lights placed in the scene, in world space.
    pub lights: Vec<PunctualLight>,
    /// What the loader decoded from compressed buffer views and primitives.
    pub decoded: crate::decode::Decoded,
    /// The document's first camera (lowest camera index) placed in the scene, if any.
    pub camera: Option<SceneCamera>,
    /// Every node the default scene places, with its world origin, in the walk's order.
    pub node_origins: Vec<(usize, Vec3)>,
}

/// A glTF camera placed by a node.
#[derive(Clone, Debug)]
pub struct SceneCamera {
    /// glTF camera index.
    pub camera: usize,
    /// The node that places it.
    pub node: usize,
    /// The node's world transform (the camera looks along its −Z, +Y up).
    pub world: Mat4,
    /// The projection.
    pub projection: CameraProjection,
}

/// A glTF camera's projection.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraProjection {
    /// Vertical field of view (radians) and aspect ratio (width / height), if the file gives one.
    Perspective {
        /// Vertical field of view in radians.
        yfov: f32,
        /// Width / height.
        aspect: Option<f32>,
    },
    /// Half the view's width and height in world units.
    Orthographic {
        /// Half width.
        xmag: f32,
        /// Half height.
        ymag: f32,
    },
}

/// What kind of punctual light, with a spot's cone half-angles (radians).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LightKind {
    /// Parallel light travelling along `direction`; intensity in lux.
    Directional,
    /// Light from `position` in all directions; intensity in candela.
    Point,
    /// A point light limited to a cone around `direction`; intensity in candela.
    Spot {
        /// Full intensity inside this angle from the axis.
        inner_cone: f32,
        /// No light beyond this angle.
        outer_cone: f32,
    },
}

/// A KHR_lights_punctual light placed by a node.
#[derive(Clone, Debug)]
pub struct PunctualLight {
    /// The node that places it.
    pub node: usize,
    /// Index into the document's light list.
    pub light: usize,
    /// Kind and cone.
    pub kind: LightKind,
    /// World position (unused by directional lights).
    pub position: Vec3,
    /// Unit direction the light travels (the node's −Z; unused by point lights).
    pub direction: Vec3,
    /// Linear colour × intensity: candela for point and spot lights, lux for directional ones.
    pub intensity: Vec3,
    /// Distance at which the light reaches zero (world units; node scale does not change it).
    pub range: Option<f32>,
}

impl Scene {
    /// Length of the bounds' diagonal: the scene's own length scale.
    pub fn extent(&self) -> f32 {
        (self.bounds.1 - self.bounds.0).length()
    }
}

fn err(path: &Path, msg: impl Into<String>) -> Error {
    Error::Input { path: path.to_path_buf(), message: msg.into() }
}

/// Loads a .gltf or .glb file.
pub fn load(path: &Path) -> Result<Scene, Error> {
    load_with(path, false)
}

/// [`load`], decoding the materials' normal maps too where `normal_maps` (the preview shades
/// normal-mapped materials with their direction maps).
pub fn load_with(path: &Path, normal_maps: bool) -> Result<Scene, Error> {
    let (json, document, buffers, decoded) = read_document(path)?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut warnings = Vec::new();

    // Materials, with the default material appended lazily.
    let mut materials = Vec::new();
    let mut decoded = decoded;
    let mut store = ImageStore { images: Vec::new(), slots: HashMap::new(), decoded: &mut decoded };
    let mut used_names: HashMap<String, usize> = HashMap::new();
    for m in document.materials() {
        materials.push(load_material(path, &base, &buffers, &m, &mut store, &mut used_names, normal_maps)?);
    }
    let images = store.images;
    let mut walk = Walk { materials, used_names, node_origins: Vec::new(), warnings: &mut warnings };
    let (instances, lights, camera) = walk.nodes(path, &document, &buffers)?;
    let (mut materials, node_origins) = (walk.materials, walk.node_origins);
    for m in &mut materials {
        let a = m.albedo;
        if a.max_element() > 1.0 {
            warnings.push(format!("material {} has reflectance {a:?} above 1; clamped", m.name));
        }
        m.albedo = a.clamp(Vec3::ZERO, Vec3::ONE);
    }
    Ok(Scene {
        path: path.to_path_buf(),
        document,
        json,
        buffers,
        materials,
        images,
        bounds: bounds(&instances),
        instances,
        warnings,
        lights,
        decoded,
        camera,
        node_origins,
    })
}

/// What [`read_document`] returns.
type ReadDocument = (serde_json::Value, gltf::Document, Vec<Vec<u8>>, crate::decode::Decoded);

/// The file's JSON as written, the document the gltf crate validated (compressed data decoded:
/// [`crate::decode`]), its buffers, and what was decoded.
fn read_document(path: &Path) -> Result<ReadDocument, Error> {
    use crate::decode;
    crate::decode::regular_file(path).map_err(|m| err(path, m))?;
    let bytes = std::fs::read(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    let (json_bytes, blob): (Vec<u8>, Option<Vec<u8>>) =
        if bytes.starts_with(b"glTF") { decode::split_glb(&bytes).map_err(|m| err(path, m))? } else { (bytes, None) };
    let json: serde_json::Value =
        serde_json::from_slice(&json_bytes).map_err(|e| err(path, format!("is not valid JSON: {e}")))?;
    // Refuse what cannot be read before anything else complains about its consequences.
    if let Some(req) = json.get("extensionsRequired").and_then(|v| v.as_array()) {
        for ext in req.iter().filter_map(|v| v.as_str()) {
            if !SUPPORTED_REQUIRED.contains(&ext) {
                return Err(err(path, format!("requires the extension {ext}, which bake cannot read")));
            }
        }
    }
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut buffers = decode::load_buffers(&json, &base, blob).map_err(|e| err(path, e))?;
    let mut decoded = decode::Decoded::default();
    decode::decode_meshopt(&json, &mut buffers, &mut decoded).map_err(|e| err(path, e))?;
    // What the gltf crate validates: the same document with the required extensions it does not
    // know itself (but this loader reads) taken off the list, Draco primitives' accessors pointed
    // at their decoded data, textures at their KTX2 or WebP images, no animations (a bake does not
    // read them, and the parser rejects some that are valid, such as KHR_animation_pointer's
    // channels without a node; the export carries them over as JSON), and empty scenes given their
    // empty node list (glTF allows a scene without "nodes").
    let mut for_gltf = json.clone();
    if let Some(req) = for_gltf.get_mut("extensionsRequired").and_then(|v| v.as_array_mut()) {
        req.retain(|v| v.as_str().is_some_and(|s| gltf::json::extensions::ENABLED_EXTENSIONS.contains(&s)));
    }
    if let Some(o) = for_gltf.as_object_mut() {
        o.remove("animations");
    }
    decode::decode_draco(&mut for_gltf, &mut buffers, &mut decoded).map_err(|e| err(path, e))?;
    decode::zero_views_for_accessors_without_data(&mut for_gltf, &mut buffers).map_err(|e| err(path, e))?;
    decode::point_textures_at_extension_images(&mut for_gltf);
    if let Some(scenes) = for_gltf.get_mut("scenes").and_then(|v| v.as_array_mut()) {
        for sc in scenes.iter_mut().filter(|s| s.is_object()) {
            if sc.get("nodes").is_none() {
                sc["nodes"] = serde_json::json!([]);
            }
        }
    }
    let root: gltf::json::Root =
        serde_json::from_value(for_gltf).map_err(|e| err(path, format!("is not valid glTF JSON: {e}")))?;
    let document = gltf::Document::from_json(root).map_err(|e| err(path, describe_gltf_error(e)))?;
    Ok((json, document, buffers, decoded))
}

/// The bounds of what the instances' triangles use (zero without any).
fn bounds(instances: &[Instance]) -> (Vec3, Vec3) {
    if instances.is_empty() {
        return (Vec3::ZERO, Vec3::ZERO);
    }
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for inst in instances {
        for &i in &inst.indices {
            let p = inst.positions[i as usize];
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    (lo, hi)
}

fn scene_camera(node: &gltf::Node, cam: &gltf::Camera, world: Mat4) -> SceneCamera {
    let projection = match cam.projection() {
        gltf::camera::Projection::Perspective(p) => {
            CameraProjection::Perspective { yfov: p.yfov(), aspect: p.aspect_ratio() }
        }
        gltf::camera::Projection::Orthographic(o) => CameraProjection::Orthographic { xmag: o.xmag(), ymag: o.ymag() },
    };
    SceneCamera { camera: cam.index(), node: node.index(), world, projection }
}

/// What the node hierarchy places: instances, punctual lights and the camera.
type Placed = (Vec<Instance>, Vec<PunctualLight>, Option<SceneCamera>);

/// The walk through the node hierarchy: the materials (a default one is added the first time a
/// primitive has none) and the warnings it adds to.
struct Walk<'w> {
    materials: Vec<Material>,
    node_origins: Vec<(usize, Vec3)>,
    used_names: HashMap<String, usize>,
    warnings: &'w mut Vec<String>,
}

impl Walk<'_> {
    /// The default scene's instances, lights and camera (the one of the lowest index).
    fn nodes(&mut self, path: &Path, document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<Placed, Error> {
        let (materials, used_names, warnings) = (&mut self.materials, &mut self.used_names, &mut *self.warnings);
        let node_origins = &mut self.node_origins;
        let mut default_material: Option<usize> = None;
        let scene =
            document.default_scene().or_else(|| document.scenes().next()).ok_or_else(|| Error::NothingToBake {
                path: path.to_path_buf(),
                message: "has no scene: nothing places its meshes, so there is nothing to bake".into(),
            })?;

        let mut instances = Vec::new();
        let mut lights = Vec::new();
        let mut camera: Option<SceneCamera> = None;
        let mut visited = vec![false; document.nodes().len()];
        let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
        stack.reverse();
        while let Some((node, parent)) = stack.pop() {
            if std::mem::replace(&mut visited[node.index()], true) {
                return Err(err(
                    path,
                    format!("node {} is reached twice: the node hierarchy has a cycle or a shared child", node.index()),
                ));
            }
            let local = Mat4::from_cols_array_2d(&node.transform().matrix());
            let world = parent * local;
            if !world.is_finite() {
                return Err(err(path, format!("node {} has a transform that is not finite", node.index())));
            }
            node_origins.push((node.index(), world.transform_point3(Vec3::ZERO)));
            if let Some(light) = node.light() {
                lights.push(punctual_light(path, &node, &light, world)?);
            }
            if let Some(cam) = node.camera() {
                if camera.as_ref().is_none_or(|c: &SceneCamera| cam.index() < c.camera) {
                    camera = Some(scene_camera(&node, &cam, world));
                }
            }
            if let Some(mesh) = node.mesh() {
                for prim in mesh.primitives() {
                    use gltf::mesh::Mode;
                    match prim.mode() {
                        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan => {}
                        _ => continue,
                    }
                    let material = match prim.material().index() {
                        Some(i) => i,
                        None => *default_material.get_or_insert_with(|| {
                            materials.push(default_gltf_material(used_names));
                            materials.len() - 1
                        }),
                    };
                    let what = format!("mesh {} primitive {}", mesh.index(), prim.index());
                    let inst = load_primitive(buffers, &node, &mesh, &prim, world, material)
                        .map_err(|m| err(path, format!("{what}: {m}")))?;
                    if inst.indices.is_empty() {
                        warnings.push(format!("{what} has no triangles; skipped"));
                        continue;
                    }
                    instances.push(inst);
                }
            }
            let mut kids: Vec<_> = node.children().map(|c| (c, world)).collect();
            kids.reverse();
            stack.extend(kids);
        }
        Ok((instances, lights, camera))
    }
}

fn punctual_light(
    path: &Path,
    node: &gltf::Node,
    light: &gltf::khr_lights_punctual::Light,
    world: Mat4,
) -> Result<PunctualLight, Error> {
    use gltf::khr_lights_punctual::Kind;
    let bad = |what: String| err(path, format!("light {} (node {}): {what}", light.index(), node.index()));
    let intensity = Vec3::from(light.color()) * light.intensity();
    if !intensity.is_finite() || intensity.min_element() < 0.0 {
        return Err(bad(format!("colour × intensity {intensity:?} is not a valid intensity")));
    }
    let kind = match light.kind() {
        Kind::Directional => LightKind::Directional,
        Kind::Point => LightKind::Point,
        Kind::Spot { inner_cone_angle, outer_cone_angle } => {
            let ok = inner_cone_angle >= 0.0
                && inner_cone_angle < outer_cone_angle
                && outer_cone_angle <= std::f32::consts::FRAC_PI_2 + 1e-6;
            if !ok {
                return Err(bad(format!(
                    "spot cone angles {inner_cone_angle} and {outer_cone_angle} are not 0 ≤ inner < outer ≤ π/2"
                )));
            }
            LightKind::Spot { inner_cone: inner_cone_angle, outer_cone: outer_cone_angle }
        }
    };
    if let Some(r) = light.range() {
        if r.is_nan() || r <= 0.0 || r.is_infinite() {
            return Err(bad(format!("range {r} is not positive")));
        }
    }
    let direction = world.transform_vector3(-Vec3::Z).normalize_or_zero();
    if direction == Vec3::ZERO && kind != LightKind::Point {
        return Err(bad("its node's transform has no direction (zero scale)".into()));
    }
    Ok(PunctualLight {
        node: node.index(),
        light: light.index(),
        kind,
        position: world.transform_point3(Vec3::ZERO),
        direction,
        intensity,
        range: light.range(),
    })
}

fn describe_gltf_error(e: gltf::Error) -> String {
    match e {
        gltf::Error::Validation(v) => {
            let list: Vec<String> = v.iter().take(3).map(|(p, e)| format!("{}: {e}", p.as_str())).collect();
            let more = if v.len() > 3 { format!(" (and {} more)", v.len() - 3) } else { String::new() };
            format!("is not valid glTF: {}{more}", list.join("; "))
        }
        gltf::Error::Deserialize(e) => format!("is not valid glTF JSON: {e}"),
        gltf::Error::Io(e) => format!("cannot read a referenced file: {e}"),
        other => format!("{other}"),
    }
}

fn unique_name(base: &str, used: &mut HashMap<String, usize>) -> String {
    // Keep names file-system safe: they become lightmap file names.
    let mut clean: String =
        base.chars().map(|c| if c.is_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect();
    if clean.is_empty() || clean.starts_with('.') {
        clean = format!("material{clean}");
    }
    let n = used.entry(clean.clone()).or_insert(0);
    *n += 1;
    if *n == 1 {
        clean
    } else {
        format!("{clean}_{}", *n - 1)
    }
}

fn default_gltf_material(used: &mut HashMap<String, usize>) -> Material {
    // The spec's default material is baseColor 1 with metallicFactor 1: a Lambertian reading gives
    // diffuse reflectance 1 × (1 − 1) = 0. It still receives light (its lightmap is not black),
    // it just reflects none, exactly as a renderer that follows the spec shows it.
    Material {
        gltf_index: None,
        name: unique_name("default", used),
        albedo: Vec3::ZERO,
        albedo_texture: None,
        emission: Vec3::ZERO,
        emission_texture: None,
        double_sided: false,
        alpha: Alpha::Opaque,
        alpha_factor: 1.0,
        metallic: None,
        transmission: 0.0,
        transmission_texture: None,
        normal_map: false,
        normal_texture: None,
    }
}

#[allow(clippy::too_many_arguments)]
/// The images decoded so far, each glTF image once, and the tally of their encodings.
struct ImageStore<'d> {
    images: Vec<Image>,
    /// (glTF image, sRGB, largest side) → index into `images`.
    slots: HashMap<(usize, bool, u32), usize>,
    decoded: &'d mut crate::decode::Decoded,
}

/// Where a material's images are read from.
struct Decoding<'a> {
    path: &'a Path,
    base: &'a Path,
    buffers: &'a [Vec<u8>],
    /// The material's index, for errors.
    material: usize,
}

/// A material's use of `texture` on set `tex_coord` through `uv_from_texcoord`, its image decoded
/// once per use (colour textures are sRGB, the transmission and normal textures linear), at most
/// `max_side` pixels across.
fn texture_ref(
    from: &Decoding,
    store: &mut ImageStore,
    texture: gltf::texture::Texture,
    (uv_from_texcoord, tex_coord): (glam::Mat3, u32),
    srgb: bool,
    max_side: u32,
) -> Result<TextureRef, Error> {
    let (path, idx) = (from.path, from.material);
    let source = texture.source();
    let key = (source.index(), srgb, max_side);
    let image = match store.slots.get(&key) {
        Some(&s) => s,
        None => {
            let mut data = decode_image(&source, from.base, from.buffers, store.decoded)
                .map_err(|e| err(path, format!("material {idx}: cannot decode image {}: {e}", source.index())))?;
            let side = data.width().max(data.height());
            if side > max_side {
                let (w, h) = (data.width() * max_side / side, data.height() * max_side / side);
                data = image::imageops::resize(&data, w.max(1), h.max(1), image::imageops::FilterType::Triangle);
            }
            store.images.push(Image::from_rgba8(&data, srgb));
            store.slots.insert(key, store.images.len() - 1);
            store.images.len() - 1
        }
    };
    let sampler = texture.sampler();
    Ok(TextureRef {
        image,
        tex_coord,
        uv_from_texcoord,
        wrap_s: sampler.wrap_s().into(),
        wrap_t: sampler.wrap_t().into(),
    })
}

/// The largest side, in pixels, of a normal map decoded for the preview (larger ones are resized).
const NORMAL_MAP_SIDE: u32 = 1024;

/// A material's texture `info` (through its KHR_texture_transform) where `wanted`: a texture
/// multiplied into a zero factor carries nothing and is not decoded.
fn texture_info(
    from: &Decoding,
    store: &mut ImageStore,
    info: Option<gltf::texture::Info>,
    wanted: bool,
    srgb: bool,
) -> Result<Option<TextureRef>, Error> {
    let Some(info) = info.filter(|_| wanted) else { return Ok(None) };
    let (uv_from_texcoord, tex_coord) = match info.texture_transform() {
        Some(t) => (texture_transform(t.offset(), t.rotation(), t.scale()), t.tex_coord().unwrap_or(info.tex_coord())),
        None => (glam::Mat3::IDENTITY, info.tex_coord()),
    };
    texture_ref(from, store, info.texture(), (uv_from_texcoord, tex_coord), srgb, u32::MAX).map(Some)
}

fn load_material(
    path: &Path,
    base: &Path,
    buffers: &[Vec<u8>],
    m: &gltf::Material,
    store: &mut ImageStore,
    used: &mut HashMap<String, usize>,
    normal_maps: bool,
) -> Result<Material, Error> {
    let idx = m.index().unwrap_or(0);
    let pbr = m.pbr_metallic_roughness();
    // Specular-glossiness (older Blender and Sketchfab exports), where given, holds the diffuse
    // colour itself: its diffuse factor and texture are the reflectance, its specular the lobe a
    // diffuse bake leaves out (as it leaves out metallic-roughness's).
    let spec_gloss = m.pbr_specular_glossiness();
    let (bc, base_texture, metallic, metallic_texture) = match &spec_gloss {
        Some(sg) => (sg.diffuse_factor(), sg.diffuse_texture(), 0.0, None),
        None => (
            pbr.base_color_factor(),
            pbr.base_color_texture(),
            pbr.metallic_factor().clamp(0.0, 1.0),
            pbr.metallic_roughness_texture(),
        ),
    };
    let colour = Vec3::new(bc[0], bc[1], bc[2]);
    let albedo = colour * (1.0 - metallic);
    let emission = Vec3::from(m.emissive_factor()) * m.emissive_strength().unwrap_or(1.0);
    for (what, v) in [("albedo", albedo), ("emission", emission)] {
        if !v.is_finite() || v.min_element() < 0.0 {
            return Err(err(path, format!("material {idx} has an invalid {what} {v:?}")));
        }
    }
    let from = Decoding { path, base, buffers, material: idx };
    let tex = |store: &mut ImageStore, info, wanted, srgb| texture_info(&from, store, info, wanted, srgb);
    // The normal map only where the preview shades with a direction map (its KHR_texture_transform
    // is not read), at most NORMAL_MAP_SIDE pixels across: a preview picture is a few hundred
    // pixels wide, and a 2048² map would take 64 MiB as floats.
    let normal_texture = match m.normal_texture().filter(|_| normal_maps) {
        Some(n) => {
            let t =
                texture_ref(&from, store, n.texture(), (glam::Mat3::IDENTITY, n.tex_coord()), false, NORMAL_MAP_SIDE)?;
            Some((t, n.scale()))
        }
        None => None,
    };
    // A texture multiplied into a zero factor carries nothing: do not decode it.
    // A MASK material's texture also carries its cut-outs.
    let mask = m.alpha_mode() == gltf::material::AlphaMode::Mask;
    // A metallic factor with a texture (what Blender writes for a textured metallic map): the
    // texture's blue channel says how metallic each point is, so the diffuse colour can be there
    // even where the factor alone leaves none.
    let metallic_texture = tex(store, metallic_texture, metallic > 0.0 && colour.max_element() > 0.0, false)?;
    let albedo = match &metallic_texture {
        Some(t) => {
            let least = store.images[t.image].pixels.iter().map(|p| p[2]).fold(1.0f32, f32::min);
            colour * (1.0 - metallic * least.clamp(0.0, 1.0))
        }
        None => albedo,
    };
    let albedo_texture = tex(store, base_texture, albedo.max_element() > 0.0 || mask, true)?;
    let emission_texture = tex(store, m.emissive_texture(), emission.max_element() > 0.0, true)?;
    let transmission = m.transmission().map_or(0.0, |t| t.transmission_factor());
    if !transmission.is_finite() {
        return Err(err(path, format!("material {idx} has an invalid transmission factor {transmission}")));
    }
    let transmission = transmission.clamp(0.0, 1.0);
    // Without a base colour nothing passes, whatever the factor.
    let transmission_texture = tex(
        store,
        m.transmission().and_then(|t| t.transmission_texture()),
        transmission > 0.0 && albedo.max_element() > 0.0,
        false,
    )?;
    let name = unique_name(m.name().unwrap_or(&format!("material{idx}")), used);
    Ok(Material {
        gltf_index: m.index(),
        name,
        albedo,
        albedo_texture,
        emission,
        emission_texture,
        double_sided: m.double_sided(),
        alpha: match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => Alpha::Opaque,
            gltf::material::AlphaMode::Mask => Alpha::Mask(m.alpha_cutoff().unwrap_or(0.5)),
            gltf::material::AlphaMode::Blend => Alpha::Blend,
        },
        alpha_factor: bc[3],
        metallic: metallic_texture.filter(|_| albedo.max_element() > 0.0).map(|t| (colour, metallic, t)),
        transmission,
        transmission_texture,
        normal_map: m.normal_texture().is_some(),
        normal_texture,
    })
}

fn read_vec(buffers: &[Vec<u8>], acc: &gltf::Accessor, n: usize, what: &str) -> Result<Vec<f32>, String> {
    let raw: RawAccessor = read_raw(buffers, acc).map_err(|e| format!("{what}: {e}"))?;
    if raw.components() != n {
        return Err(format!("{what} has {} components, expected {n}", raw.components()));
    }
    Ok(raw.to_f32())
}

/// A primitive's indices as a triangle list: strips and fans expanded (every other strip
/// triangle wound back as the spec says), points and lines none.
fn triangle_list(mode: gltf::mesh::Mode, raw_indices: &[u32]) -> Vec<u32> {
    use gltf::mesh::Mode;
    match mode {
        Mode::Triangles => raw_indices[..raw_indices.len() / 3 * 3].to_vec(),
        Mode::TriangleStrip => {
            let mut out = Vec::new();
            for i in 2..raw_indices.len() {
                let (a, b, c) = (raw_indices[i - 2], raw_indices[i - 1], raw_indices[i]);
                // Every other strip triangle is wound backwards; the spec fixes the order like this.
                if i % 2 == 0 {
                    out.extend([a, b, c])
                } else {
                    out.extend([b, a, c])
                }
            }
            out
        }
        Mode::TriangleFan => {
            let mut out = Vec::new();
            for i in 2..raw_indices.len() {
                out.extend([raw_indices[i - 1], raw_indices[i], raw_indices[0]]);
            }
            out
        }
        _ => Vec::new(),
    }
}

fn load_primitive(
    buffers: &[Vec<u8>],
    node: &gltf::Node,
    mesh: &gltf::Mesh,
    prim: &gltf::Primitive,
    world: Mat4,
    material: usize,
) -> Result<Instance, String> {
    use gltf::mesh::Semantic;
    let pos_acc = prim.get(&Semantic::Positions).ok_or("has no POSITION attribute")?;
    let pos = read_vec(buffers, &pos_acc, 3, "POSITION")?;
    let count = pos_acc.count();
    if let Some(i) = pos.iter().position(|v| !v.is_finite()) {
        return Err(format!("POSITION of vertex {} is not finite ({})", i / 3, pos[i]));
    }
    let positions: Vec<Vec3> =
        pos.chunks_exact(3).map(|p| world.transform_point3(Vec3::new(p[0], p[1], p[2]))).collect();
    let normal_from_local = glam::Mat3::from_mat4(world).inverse().transpose();
    let normals = match prim.get(&Semantic::Normals) {
        Some(acc) if acc.count() == count => {
            let n = read_vec(buffers, &acc, 3, "NORMAL")?;
            Some(
                n.chunks_exact(3)
                    .map(|v| {
                        let w = normal_from_local * Vec3::new(v[0], v[1], v[2]);
                        if w.is_finite() {
                            w.normalize_or_zero()
                        } else {
                            Vec3::ZERO
                        }
                    })
                    .collect(),
            )
        }
        _ => None,
    };
    let mut texcoords = Vec::new();
    for set in 0.. {
        let Some(acc) = prim.get(&Semantic::TexCoords(set)) else {
            break;
        };
        if acc.count() != count {
            return Err(format!("TEXCOORD_{set} has {} elements but POSITION has {count}", acc.count()));
        }
        let t = read_vec(buffers, &acc, 2, &format!("TEXCOORD_{set}"))?;
        texcoords.push(
            t.chunks_exact(2)
                .map(|v| if v[0].is_finite() && v[1].is_finite() { Vec2::new(v[0], v[1]) } else { Vec2::ZERO })
                .collect(),
        );
    }
    let raw_indices: Vec<u32> = match prim.indices() {
        Some(acc) => read_raw(buffers, &acc).map_err(|e| format!("indices: {e}"))?.to_u32()?,
        None => (0..count as u32).collect(),
    };
    if let Some(&bad) = raw_indices.iter().find(|&&i| i as usize >= count) {
        return Err(format!("index {bad} is out of range: the primitive has {count} vertices"));
    }
    let indices = triangle_list(prim.mode(), &raw_indices);
    // Each triangle starts at its lowest vertex index (winding kept): the same triangles give the
    // same bake whichever corner a file lists first (meshopt's index codec rotates them).
    let mut indices = indices;
    let mut turned = Vec::with_capacity(indices.len() / 3);
    for t in indices.chunks_exact_mut(3) {
        let first = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
        t.rotate_left(first);
        turned.push(first as u8);
    }
    Ok(Instance {
        node: node.index(),
        mesh: mesh.index(),
        primitive: prim.index(),
        material,
        positions,
        normals,
        texcoords,
        indices,
        mirrored: world.determinant() < 0.0,
        turned,
        cut: None,
    })
}

/// The encoded bytes of an image: a data URI, a file next to the glTF, or a buffer view.
fn image_bytes(image: &gltf::Image, base: &Path, buffers: &[Vec<u8>]) -> Result<Vec<u8>, String> {
    use base64::Engine;
    match image.source() {
        gltf::image::Source::Uri { uri, .. } => {
            if let Some(rest) = uri.strip_prefix("data:") {
                let (_, payload) = rest.split_once(";base64,").ok_or("data URI is not base64")?;
                base64::engine::general_purpose::STANDARD.decode(payload).map_err(|e| format!("bad base64: {e}"))
            } else {
                let rel = urlencoding::decode(uri).map_err(|e| format!("bad URI {uri}: {e}"))?;
                std::fs::read(base.join(&*rel)).map_err(|e| format!("{rel}: {e}"))
            }
        }
        gltf::image::Source::View { view, .. } => {
            let b = buffers.get(view.buffer().index()).ok_or("missing buffer")?;
            b.get(view.offset()..view.offset() + view.length())
                .map(<[u8]>::to_vec)
                .ok_or_else(|| "bufferView runs past its buffer".into())
        }
    }
}

fn decode_image(
    image: &gltf::Image,
    base: &Path,
    buffers: &[Vec<u8>],
    decoded: &mut crate::decode::Decoded,
) -> Result<image::RgbaImage, String> {
    let bytes = image_bytes(image, base, buffers)?;
    match crate::decode::image_format(&bytes) {
        "KTX2" => decoded.ktx2_images += 1,
        "WebP" => decoded.webp_images += 1,
        _ => {}
    }
    crate::decode::decode_image_bytes(&bytes)
}

/// Every `.gltf` and `.glb` file under `dir`, recursively, in sorted order (unreadable folders are
/// skipped).
pub fn gltf_files(dir: &Path) -> Vec<PathBuf> {
    let mut entries: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => return Vec::new(),
    };
    entries.sort();
    let mut out = Vec::new();
    for p in entries {
        if p.is_dir() {
            out.extend(gltf_files(&p));
        } else if matches!(p.extension().and_then(|e| e.to_str()), Some("gltf" | "glb")) {
            out.push(p);
        }
    }
    out
}
