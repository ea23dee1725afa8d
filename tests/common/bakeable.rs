//! The scenes every end-to-end check runs on: every corpus scene that bakes (emitter-less ones
//! under a uniform sky), the fixture, a generated scene with an instanced mesh and a
//! material-less primitive, and one seen through a tinted pane.

use super::{corpus_files, fixtures, is_broken, Mat, SceneBuilder};
use bake::Settings;
use glam::Vec3;
use std::path::{Path, PathBuf};

/// The end-to-end checks take every scene up to this size: all that bake, the 1M-triangle
/// MetalRoughSpheres included.
pub const MAX_TRIANGLES: usize = 2_000_000;

/// Cheap settings with a sky: the checks are about structure, not accuracy.
pub fn quick() -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 2048;
    s.hemicube_resolution = 8;
    s.sky = [1.0; 3];
    s
}

/// A 4 × 4 floor of reflectance 0.5 (mesh 0, material 0) under a 1 × 1 emitter of 5 at height 2
/// (mesh 1, material 1).
pub fn lit_floor() -> SceneBuilder {
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.5));
    let light = sb.material(Mat::emitter(5.0, 0.0));
    sb.quad([Vec3::new(-2., 0., -2.), Vec3::new(-2., 0., 2.), Vec3::new(2., 0., 2.), Vec3::new(2., 0., -2.)], floor, 2);
    sb.quad(
        [Vec3::new(-0.5, 2., -0.5), Vec3::new(0.5, 2., -0.5), Vec3::new(0.5, 2., 0.5), Vec3::new(-0.5, 2., 0.5)],
        light,
        1,
    );
    sb
}

/// A lit floor, and a material-less tile shown by two nodes (node 2 and node 3), written to
/// `dir/instanced.gltf`.
pub fn instanced_scene(dir: &Path) -> PathBuf {
    let mut sb = lit_floor();
    sb.quad_with(
        [Vec3::new(0., 0.5, 0.), Vec3::new(0., 0.5, 0.3), Vec3::new(0.3, 0.5, 0.3), Vec3::new(0.3, 0.5, 0.)],
        None,
        1,
    );
    sb.instance(2, Vec3::new(-1.0, 0.0, 0.0));
    sb.write(dir, "instanced.gltf")
}

/// A lit floor seen by its camera through a single-sided tinted pane between it and the light
/// (`KHR_materials_transmission` 0.8 over base colour (1, 0.5, 0.25), facing the camera),
/// written to `dir/glass.gltf`.
pub fn glass_scene(dir: &Path) -> PathBuf {
    let mut sb = lit_floor();
    let glass = sb.material(Mat { albedo: [1.0, 0.5, 0.25], emission: [0.0; 3], strength: 1.0 });
    sb.transmission(glass, 0.8);
    let v = Vec3::new;
    // Tilted towards the camera, over half the floor.
    sb.quad([v(-1.7, 0.4, -1.9), v(-1.7, 0.4, 1.9), v(0.3, 1.6, 1.9), v(0.3, 1.6, -1.9)], glass, 1);
    let cam =
        serde_json::json!({"type": "perspective", "perspective": {"yfov": 0.9, "aspectRatio": 1.5, "znear": 0.01}});
    // At (−4, 3, 0) looking at the floor's centre: turned −90° about Y, then pitched down 36.87°.
    let r = glam::Quat::from_rotation_y(-std::f32::consts::FRAC_PI_2) * glam::Quat::from_rotation_x(-0.6435);
    sb.camera(cam, v(-4.0, 3.0, 0.0), r);
    sb.write(dir, "glass.gltf")
}

/// Writes the generated scenes into `dir` and returns all inputs of up to `max_triangles`.
pub fn inputs(dir: &Path, max_triangles: usize) -> Vec<PathBuf> {
    let mut v = vec![
        fixtures().join("cornell_box/CornellBox.glb"),
        fixtures().join("bumps/bumps.gltf"),
        instanced_scene(dir),
        glass_scene(dir),
    ];
    for p in corpus_files() {
        if is_broken(&p) {
            continue;
        }
        let Ok(s) = bake::scene::load(&p) else { continue };
        let tris: usize = s.instances.iter().map(|i| i.triangle_count()).sum();
        if tris > 0 && tris <= max_triangles {
            v.push(p);
        }
    }
    v
}

/// Bakes `input` into `dir/out<i>` and returns the output glTF path.
pub fn bake_into(input: &Path, dir: &Path, i: usize) -> PathBuf {
    let out = dir.join(format!("out{i}"));
    bake::bake(input, &out, &quick()).unwrap_or_else(|e| panic!("{e}"));
    out.join(format!("{}.gltf", input.file_stem().unwrap().to_string_lossy()))
}
