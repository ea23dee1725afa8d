//! Renders a bake in Bevy, headless, as preview.png shows it: from report.json's preview camera,
//! at its exposure, the lightmaps alone (no ambient light, no tone curve), 2×2 samples a pixel
//! averaged in linear light, then sRGB.
//!
//!   bake-bevy BAKED.gltf OUT.png [--lights] [--exposure E] [--sphere X,Y,Z]
//!
//! `--lights` also spawns the file's KHR_lights_punctual lights (Bevy's own direct light, with
//! shadows): a light baked `indirect` then looks as one baked `all` does without it. `--exposure`
//! takes another exposure than the preview's (to compare two bakes at one). `--sphere` places a
//! grey sphere (reflectance 0.8, radius a twelfth of the volume's least side) at X,Y,Z lit by the
//! bake's probes as Bevy's `IrradianceVolume`
//! (probes.ktx2, placed by probes.json's `grid.bevy`).

use bake_bevy::MozLightmapPlugin;
use bevy::app::{AppExit, ScheduleRunnerPlugin};
use bevy::asset::RenderAssetUsages;
use bevy::camera::{Exposure, Hdr, RenderTarget};
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::gltf::GltfLoaderSettings;
use bevy::light::{GlobalAmbientLight, IrradianceVolume, LightProbe};
use bevy::prelude::*;
use bevy::render::gpu_readback::{Readback, ReadbackComplete};
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat, TextureUsages};
use bevy::render::view::Msaa;
use bevy::window::ExitCondition;
use bevy::world_serialization::{WorldAsset, WorldAssetRoot};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What the render is told.
#[derive(Resource, Clone)]
struct Job {
    gltf: String,
    out: PathBuf,
    view: View,
    exposure: f32,
    sky: [f32; 3],
    lights: bool,
    /// `--sphere`: where, and the volume's translation and scale from probes.json.
    sphere: Option<(Vec3, Vec3, Vec3)>,
}

/// report.json's preview camera.
#[derive(Clone)]
struct View {
    position: Vec3,
    up: Vec3,
    back: Vec3,
    yfov: f32,
    width: u32,
    height: u32,
}

/// How far the render is: frames since everything loaded, the last frame read back.
#[derive(Resource, Default)]
struct Progress {
    target: Handle<Image>,
    scene: Handle<WorldAsset>,
    loaded_frames: u32,
    frames: u32,
    last: Option<Vec<u8>>,
    readbacks: u32,
    done: bool,
    volume: Option<Handle<Image>>,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(gltf), Some(out)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: bake-bevy BAKED.gltf OUT.png [--lights] [--exposure E] [--sphere X,Y,Z]");
        std::process::exit(2);
    };
    let exposure = args.iter().position(|a| a == "--exposure").and_then(|i| args.get(i + 1)?.parse::<f32>().ok());
    let sphere = args.iter().position(|a| a == "--sphere").and_then(|i| args.get(i + 1)).map(|v| {
        let c: Vec<f32> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        Vec3::new(c.first().copied().unwrap_or(0.0), c.get(1).copied().unwrap_or(0.0), c.get(2).copied().unwrap_or(0.0))
    });
    let job = match job(Path::new(gltf), Path::new(out), args.iter().any(|a| a == "--lights")).and_then(|j| {
        let placed = sphere.map(|at| volume(Path::new(gltf)).map(|(t, s)| (at, t, s))).transpose()?;
        Ok(Job { sphere: placed, ..j })
    }) {
        Ok(j) => Job { exposure: exposure.unwrap_or(j.exposure), ..j },
        Err(e) => {
            eprintln!("bake-bevy: {gltf}: {e}");
            std::process::exit(1);
        }
    };
    let root = Path::new(gltf).parent().map(Path::to_path_buf).unwrap_or_default();
    let root = std::fs::canonicalize(&root).unwrap_or(root);
    let exit = App::new()
        .add_plugins(
            DefaultPlugins
                .set(WindowPlugin { primary_window: None, exit_condition: ExitCondition::DontExit, ..default() })
                .set(AssetPlugin { file_path: root.to_string_lossy().into_owned(), ..default() }),
        )
        .add_plugins(ScheduleRunnerPlugin::run_loop(Duration::from_millis(1)))
        .add_plugins(MozLightmapPlugin)
        .insert_resource(ClearColor(Color::LinearRgba(LinearRgba::rgb(job.sky[0], job.sky[1], job.sky[2]))))
        .insert_resource(GlobalAmbientLight { brightness: 0.0, ..default() })
        .insert_resource(job)
        .init_resource::<Progress>()
        .add_systems(Startup, setup)
        .add_systems(Update, wait_and_read)
        .run();
    if let AppExit::Error(code) = exit {
        std::process::exit(code.get() as i32);
    }
}

/// The job from the bake's report.json beside `gltf`.
fn job(gltf: &Path, out: &Path, lights: bool) -> Result<Job, String> {
    let report = gltf.with_file_name("report.json");
    let text = std::fs::read_to_string(&report).map_err(|e| format!("{}: {e}", report.display()))?;
    let r: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", report.display()))?;
    let p = &r["pictures"]["preview"];
    let v = &p["view"];
    let vec3 = |x: &serde_json::Value| -> Result<Vec3, String> {
        let a: Vec<f32> = x
            .as_array()
            .ok_or("no preview view in report.json")?
            .iter()
            .filter_map(|c| c.as_f64())
            .map(|c| c as f32)
            .collect();
        (a.len() == 3)
            .then(|| Vec3::new(a[0], a[1], a[2]))
            .ok_or_else(|| "a preview vector is not three numbers".into())
    };
    let yfov = v["projection"]["perspective"]["yfov"].as_f64().ok_or("the preview camera is not a perspective one")?;
    let num = |x: &serde_json::Value| x.as_f64().unwrap_or(0.0) as f32;
    let sky = &r["settings"]["sky"];
    Ok(Job {
        gltf: gltf.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        out: out.to_path_buf(),
        view: View {
            position: vec3(&v["position"])?,
            up: vec3(&v["up"])?,
            back: vec3(&v["back"])?,
            yfov: yfov as f32,
            width: v["width"].as_u64().unwrap_or(640) as u32,
            height: v["height"].as_u64().unwrap_or(360) as u32,
        },
        exposure: num(&p["exposure"]),
        sky: [num(&sky[0]), num(&sky[1]), num(&sky[2])],
        lights,
        sphere: None,
    })
}

/// probes.json's `grid.bevy` beside `gltf`: the volume's translation and scale.
fn volume(gltf: &Path) -> Result<(Vec3, Vec3), String> {
    let file = gltf.with_file_name("probes.json");
    let text = std::fs::read_to_string(&file).map_err(|e| format!("{}: {e} (bake with --probes)", file.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", file.display()))?;
    let b = &v["grid"]["bevy"];
    let vec3 = |x: &serde_json::Value| -> Option<Vec3> {
        Some(Vec3::new(x[0].as_f64()? as f32, x[1].as_f64()? as f32, x[2].as_f64()? as f32))
    };
    match (vec3(&b["translation"]), vec3(&b["scale"])) {
        (Some(t), Some(s)) => Ok((t, s)),
        _ => Err(format!("{}: no grid (bake with --probes auto or a spacing)", file.display())),
    }
}

/// The camera on a linear float target twice the preview's size, and the scene.
fn setup(
    mut commands: Commands,
    job: Res<Job>,
    assets: Res<AssetServer>,
    mut images: ResMut<Assets<Image>>,
    (mut meshes, mut materials): (ResMut<Assets<Mesh>>, ResMut<Assets<StandardMaterial>>),
    mut progress: ResMut<Progress>,
) {
    let v = &job.view;
    let size = Extent3d { width: v.width * 2, height: v.height * 2, depth_or_array_layers: 1 };
    let mut target =
        Image::new_fill(size, TextureDimension::D2, &[0; 8], TextureFormat::Rgba16Float, RenderAssetUsages::default());
    target.texture_descriptor.usage |=
        TextureUsages::COPY_SRC | TextureUsages::RENDER_ATTACHMENT | TextureUsages::TEXTURE_BINDING;
    let target = images.add(target);
    let extent = v.position.length().max(1.0);
    commands.spawn((
        Camera3d::default(),
        RenderTarget::from(target.clone()),
        Hdr,
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
        // Bevy's exposure 1: the preview's is applied when the picture is written.
        Exposure { ev100: -(1.2f32.log2()) },
        Projection::Perspective(PerspectiveProjection { fov: v.yfov, near: extent * 1e-5, ..default() }),
        Transform::from_translation(v.position).looking_to(-v.back, v.up),
    ));
    let lights = job.lights;
    let scene = assets
        .load_builder()
        .with_settings(move |s: &mut GltfLoaderSettings| {
            s.load_lights = lights;
            s.load_cameras = false;
        })
        .load(GltfAssetLabel::Scene(0).from_asset(job.gltf.clone()));
    commands.spawn(WorldAssetRoot(scene.clone()));
    if let Some((at, translation, scale)) = job.sphere {
        let voxels: Handle<Image> = assets.load("probes.ktx2");
        commands.spawn((
            LightProbe::default(),
            IrradianceVolume { voxels: voxels.clone(), intensity: 1.0, affects_lightmapped_meshes: false },
            Transform::from_translation(translation).with_scale(scale),
        ));
        let radius = scale.min_element().max(1e-3) / 12.0;
        commands.spawn((
            Mesh3d(meshes.add(Sphere::new(radius).mesh().uv(64, 32))),
            MeshMaterial3d(materials.add(StandardMaterial {
                base_color: Color::LinearRgba(LinearRgba::rgb(0.8, 0.8, 0.8)),
                perceptual_roughness: 1.0,
                metallic: 0.0,
                reflectance: 0.0,
                ..default()
            })),
            Transform::from_translation(at),
        ));
        progress.volume = Some(voxels);
    }
    progress.target = target;
    progress.scene = scene;
}

/// Once the scene and its images are loaded, reads frames back until two in a row agree (every
/// pipeline compiled), then writes the picture and exits.
fn wait_and_read(
    mut commands: Commands,
    assets: Res<AssetServer>,
    mut progress: ResMut<Progress>,
    lightmaps: Query<&bevy::pbr::Lightmap>,
    mut exit: MessageWriter<AppExit>,
) {
    progress.frames += 1;
    if progress.frames > 20_000 {
        eprintln!("bake-bevy: the scene did not finish loading and rendering");
        exit.write(AppExit::error());
        return;
    }
    let loaded = assets.is_loaded_with_dependencies(&progress.scene)
        && !lightmaps.is_empty()
        && lightmaps.iter().all(|l| assets.is_loaded_with_dependencies(&l.image))
        && progress.volume.as_ref().is_none_or(|v| assets.is_loaded_with_dependencies(v));
    if !loaded || progress.done {
        return;
    }
    progress.loaded_frames += 1;
    // An irradiance volume reaches the GPU some frames after its image loads, and until then the
    // frames agree with each other without it: wait longer before reading back.
    let wait = if progress.volume.is_some() { 200 } else { 10 };
    if progress.loaded_frames == wait {
        commands.spawn(Readback::texture(progress.target.clone())).observe(read_back);
    }
}

/// Keeps each frame read back; writes the picture once two in a row are the same.
fn read_back(
    event: On<ReadbackComplete>,
    mut progress: ResMut<Progress>,
    job: Res<Job>,
    mut exit: MessageWriter<AppExit>,
) {
    if progress.done {
        return;
    }
    let data = event.event().data.clone();
    progress.readbacks += 1;
    // Pipelines compile while frames go on: a frame of the clear colour alone is not the picture
    // (unless nothing else shows after many).
    let background = clear_pixel(&job.sky);
    let drawn = data.chunks_exact(8).any(|p| p != background && p != [0; 8]);
    let settled = progress.last.as_ref() == Some(&data) && (drawn || progress.readbacks > 600);
    if !settled {
        progress.last = Some(data);
        return;
    }
    progress.done = true;
    match write_picture(&data, &job) {
        Ok(()) => {
            exit.write(AppExit::Success);
        }
        Err(e) => {
            eprintln!("bake-bevy: {}: {e}", job.out.display());
            exit.write(AppExit::error());
        }
    }
}

/// The clear colour as the target's Rgba16Float bytes.
fn clear_pixel(sky: &[f32; 3]) -> [u8; 8] {
    let mut p = [0u8; 8];
    for (k, v) in [sky[0], sky[1], sky[2], 1.0].into_iter().enumerate() {
        p[2 * k..2 * k + 2].copy_from_slice(&half::f16::from_f32(v).to_le_bytes());
    }
    p
}

/// Box-filters the 2×2 samples of each pixel in linear light, applies the preview's exposure
/// and writes 8-bit sRGB, as preview.png is written.
fn write_picture(data: &[u8], job: &Job) -> Result<(), String> {
    let (w, h) = (job.view.width as usize, job.view.height as usize);
    let stride = data.len() / (2 * h);
    let at = |x: usize, y: usize, c: usize| {
        let i = y * stride + (x * 4 + c) * 2;
        half::f16::from_le_bytes([data[i], data[i + 1]]).to_f32()
    };
    let mut img = image::RgbImage::new(w as u32, h as u32);
    for (px, py, p) in img.enumerate_pixels_mut() {
        let (x, y) = (px as usize * 2, py as usize * 2);
        for c in 0..3 {
            let mean = (at(x, y, c) + at(x + 1, y, c) + at(x, y + 1, c) + at(x + 1, y + 1, c)) * 0.25;
            p.0[c] = encode_8bit(mean * job.exposure);
        }
    }
    img.save(&job.out).map_err(|e| e.to_string())
}

/// One 8-bit sRGB value from a linear one (clipped to [0, 1]), as bake's preview writes it.
fn encode_8bit(c: f32) -> u8 {
    let c = if c.is_finite() { c.clamp(0.0, 1.0) } else { 0.0 };
    let s = if c <= 0.003_130_8 { c * 12.92 } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0).round() as u8
}
