//! The whole bake: the stages in order, the energy audit, and the atomic write of `baked/`.

use crate::formfactor::{self, FormFactorSettings, Rows};
use crate::hemicube::Hemicube;
use crate::lightmap::{self, Lightmap};
use crate::raster::{self, Texels};
use crate::report::{Energy, MaterialReport, Report, SolverReport, Timings};
use crate::scene::{self, Scene};
use crate::solve::{self, Solution, SolveSettings};
use crate::trace::Tracer;
use crate::unwrap::{self, Unwrap, UnwrapMode, UnwrapSettings};
use crate::Error;
use glam::{DVec3, Vec3};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything a bake can be told.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Settings {
    /// Lightmap sizing.
    pub unwrap: UnwrapSettings,
    /// Hemicube top-face resolution (rays per element: 3·N²).
    pub hemicube_resolution: u32,
    /// Patch side in texels (elements receive, patches send).
    pub patch_size: u32,
    /// Solver.
    pub solve: SolveSettings,
    /// Dilation passes around charts.
    pub dilate: u32,
    /// Ray origin offset as a fraction of the scene's diagonal.
    pub ray_offset: f32,
    /// Per-texel hemicube rotation (see `FormFactorSettings::rotate`).
    pub rotate_hemicubes: bool,
    /// Uniform sky radiance seen by rays that escape the scene (zero: no sky, glTF has none).
    pub sky: [f32; 3],
    /// Write `<stem>.glb` instead of `<stem>.gltf` + `.bin` (lightmaps stay EXR files beside it).
    pub glb: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            unwrap: UnwrapSettings {
                texel_budget: 16384,
                texels_per_unit: None,
                max_resolution: 1024,
                padding: 2,
                mode: UnwrapMode::Auto,
            },
            hemicube_resolution: 32,
            patch_size: 2,
            solve: SolveSettings { tolerance: 1e-4, max_sweeps: 10_000 },
            dilate: 4,
            ray_offset: 1e-5,
            rotate_hemicubes: true,
            glb: false,
            sky: [0.0; 3],
        }
    }
}

/// A finished bake in memory, before anything is written.
pub struct Baked {
    /// The loaded scene.
    pub scene: Scene,
    /// Lightmap UVs.
    pub unwrap: Unwrap,
    /// Elements and patches.
    pub texels: Texels,
    /// Form factors.
    pub rows: Rows,
    /// Radiosity and irradiance per element.
    pub solution: Solution,
    /// One lightmap (irradiance) per atlas.
    pub lightmaps: Vec<Lightmap>,
    /// Lightmap file name per atlas, relative to the output folder.
    pub lightmap_files: Vec<String>,
    /// The report (timings of `write` are filled in by [`bake`]).
    pub report: Report,
}

fn load_guarded(path: &Path) -> Result<Scene, Error> {
    // The gltf crate can still panic deep inside on hostile input; that is a bad file, not a crash.
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = std::panic::catch_unwind(|| scene::load(path));
    std::panic::set_hook(prev);
    r.unwrap_or_else(|p| {
        let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
        Err(Error::Input {
            path: path.to_path_buf(),
            message: format!("is malformed ({})", msg.unwrap_or_else(|| "unreadable data".into())),
        })
    })
}

/// The form-factor pass's settings for a scene: the ray offset is relative to the scene's size,
/// and never below the float spacing of its coordinates.
pub fn form_factor_settings(scene: &Scene, settings: &Settings) -> FormFactorSettings {
    let max_coord = scene.bounds.0.abs().max(scene.bounds.1.abs()).max_element();
    let offset = (settings.ray_offset * scene.extent()).max(max_coord * 64.0 * f32::EPSILON);
    FormFactorSettings { offset, rotate: settings.rotate_hemicubes }
}

/// Runs every stage except writing.
pub fn bake_in_memory(input: &Path, settings: &Settings) -> Result<Baked, Error> {
    let mut timings = Timings::default();
    let t0 = Instant::now();
    let scene = load_guarded(input)?;
    timings.load = t0.elapsed().as_secs_f64();
    let nothing = |message: String| Error::NothingToBake { path: input.to_path_buf(), message };
    if scene.instances.is_empty() {
        return Err(nothing("has no triangles to bake".into()));
    }
    let sky = Vec3::from(settings.sky);
    if !sky.is_finite() || sky.min_element() < 0.0 {
        return Err(Error::Input {
            path: input.to_path_buf(),
            message: format!("--sky {sky:?} is not a valid radiance"),
        });
    }
    let emitting = scene.instances.iter().any(|i| scene.materials[i.material].emission.max_element() > 0.0);
    if !emitting && sky.max_element() <= 0.0 {
        let lights = match scene.punctual_lights {
            0 => String::new(),
            n => format!(" ({n} KHR_lights_punctual light(s) are present; bake simulates emissive surfaces only)"),
        };
        return Err(nothing(format!(
            "nothing in the scene emits light: no material has an emissive factor and there is no --sky{lights}"
        )));
    }

    let t = Instant::now();
    let unwrap =
        unwrap::unwrap(&scene, &settings.unwrap).map_err(|m| Error::Input { path: input.to_path_buf(), message: m })?;
    timings.unwrap = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let texels = raster::build(&scene, &unwrap, settings.patch_size);
    timings.texels = t.elapsed().as_secs_f64();
    if sky.max_element() <= 0.0 && !texels.elements.iter().any(|e| e.emission.max_element() > 0.0) {
        return Err(nothing(
            "the emissive surfaces cover no lightmap texel (all-black emissive texture or zero area)".into(),
        ));
    }

    let t = Instant::now();
    let tracer = Tracer::build(&scene);
    let ff = form_factor_settings(&scene, settings);
    let mut texels = texels;
    raster::split_patches_by_visibility(&mut texels, &tracer, ff.offset);
    raster::mark_visibility(&mut texels, &scene, &unwrap, &tracer, ff.offset);
    timings.bvh = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let cube = Hemicube::new(settings.hemicube_resolution);
    let rows = formfactor::compute(&texels, &unwrap, &tracer, &cube, &ff);
    timings.form_factors = t.elapsed().as_secs_f64();

    let t = Instant::now();
    // A uniform sky of radiance L gives irradiance π·L through the whole hemisphere, so π·L times
    // the escaping fraction through each element's hemicube.
    let incident: Vec<Vec3> = rows.escaped.iter().map(|&f| sky * (std::f32::consts::PI * f)).collect();
    let solution = solve::solve(&texels, &rows, &incident, &settings.solve);
    timings.solve = t.elapsed().as_secs_f64();

    let mut warnings = scene.warnings.clone();
    if !solution.converged {
        warnings.push(format!(
            "the solve did not converge in {} sweeps ({}; estimated remaining error {:.3e}); values are finite but not final",
            solution.sweeps,
            solution.note.as_deref().unwrap_or("unknown reason"),
            solution.residual
        ));
    }

    // A texel whose hemicube mostly meets back faces has its sample point inside geometry.
    let invalid: Vec<bool> = rows.absorbed_unmapped.iter().map(|&f| f > 0.5).collect();
    let n_invalid = invalid.iter().filter(|&&x| x).count();
    if n_invalid > 0 {
        warnings
            .push(format!("{n_invalid} texel(s) sample inside geometry; they are filled from their valid neighbours"));
    }
    // Lightmaps and the energy audit.
    let lightmaps: Vec<Lightmap> = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| lightmap::build(ai, a, &texels, &solution.irradiance, &invalid, settings.dilate))
        .collect();
    let lightmap_files: Vec<String> =
        unwrap.atlases.iter().map(|a| format!("lightmaps/{}.exr", scene.materials[a.material].name)).collect();
    let sets = crate::export::lightmap_sets(&scene, &unwrap);
    let mut materials: Vec<MaterialReport> = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| {
            let m = &scene.materials[a.material];
            MaterialReport {
                name: m.name.clone(),
                gltf_index: m.gltf_index,
                lightmap: lightmap_files[ai].clone(),
                width: a.width,
                height: a.height,
                tex_coord: sets[ai],
                kept_existing_uvs: a.kept_existing_uvs,
                unwrap_note: a.note.clone(),
                texels: 0,
                area: 0.0,
                texel_sum: [0.0; 3],
                energy: [0.0; 3],
            }
        })
        .collect();
    let mut energy = Energy::default();
    let mut hidden = 0usize;
    let (mut esc_w, mut area_total) = (0.0f64, 0.0f64);
    let add = |acc: &mut [f64; 3], v: DVec3| {
        acc[0] += v.x;
        acc[1] += v.y;
        acc[2] += v.z;
    };
    for (i, e) in texels.elements.iter().enumerate() {
        let a = e.area as f64;
        let h = solution.irradiance[i].as_dvec3();
        let b = solution.radiosity[i].as_dvec3();
        let m = &mut materials[e.atlas as usize];
        m.texels += 1;
        if e.hidden {
            // Covered by another surface: what arrives there lands on the cover.
            hidden += 1;
            continue;
        }
        m.area += a;
        add(&mut m.energy, h * a);
        add(&mut energy.emitted, (e.emission * std::f32::consts::PI).as_dvec3() * a);
        add(&mut energy.sky, incident[i].as_dvec3() * a);
        add(&mut energy.absorbed, (Vec3::ONE - e.albedo).as_dvec3() * h * a);
        add(&mut energy.escaped, b * a * rows.escaped[i] as f64);
        add(&mut energy.absorbed_back_faces, b * a * rows.absorbed_unmapped[i] as f64);
        esc_w += rows.escaped[i] as f64 * a;
        area_total += a;
    }
    // What an image viewer sums: the covered texels of the written lightmap (invalid texels hold
    // their neighbours' fill there, not their own gather).
    for (m, lm) in materials.iter_mut().zip(&lightmaps) {
        for (px, _) in lm.texels.iter().zip(&lm.covered).filter(|(_, c)| **c) {
            add(&mut m.texel_sum, DVec3::from(px.map(f64::from)));
        }
    }
    if hidden > 0 {
        warnings.push(format!(
            "{hidden} texel(s) lie under another surface (coplanar duplicates or touching faces); they are left out of the energy audit"
        ));
    }
    let sum3 = |x: [f64; 3]| x[0] + x[1] + x[2];
    let out = sum3(energy.absorbed) + sum3(energy.escaped) + sum3(energy.absorbed_back_faces);
    let power_in = sum3(energy.emitted) + sum3(energy.sky);
    energy.balance_error = (power_in - out).abs() / power_in.max(f64::MIN_POSITIVE);

    let report = Report {
        version: env!("CARGO_PKG_VERSION").into(),
        input: input.display().to_string(),
        settings: serde_json::to_value(settings).unwrap_or_default(),
        triangles: scene.instances.iter().map(|i| i.triangle_count()).sum(),
        instances: scene.instances.len(),
        texels_per_unit: unwrap.texels_per_unit,
        elements: texels.elements.len(),
        patches: texels.patch_area.len(),
        form_factors: rows.patch.len(),
        rays: rows.rays,
        escaped_fraction: esc_w / area_total.max(f64::MIN_POSITIVE),
        timings,
        solver: SolverReport {
            sweeps: solution.sweeps,
            last_change: solution.last_change,
            residual: solution.residual,
            converged: solution.converged,
        },
        energy,
        materials,
        warnings,
    };
    Ok(Baked { scene, unwrap, texels, rows, solution, lightmaps, lightmap_files, report })
}

fn out_err(out: &Path, message: String) -> Error {
    Error::Output { path: out.to_path_buf(), message }
}

/// Bakes `input` and writes the result into the folder `out`, replacing it only once everything
/// has been written (a failed or interrupted bake leaves an existing `out` as it was).
pub fn bake(input: &Path, out: &Path, settings: &Settings) -> Result<Report, Error> {
    let input_abs = std::fs::canonicalize(input)
        .map_err(|e| Error::Input { path: input.to_path_buf(), message: format!("cannot read: {e}") })?;
    let out_abs = absolute(out);
    if input_abs.starts_with(&out_abs) {
        return Err(out_err(
            out,
            format!(
                "is or contains the input's folder; choose another --out so {} is never overwritten",
                input.display()
            ),
        ));
    }
    let mut baked = bake_in_memory(input, settings)?;
    let t = Instant::now();
    let parent = out_abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&parent).map_err(|e| out_err(out, format!("cannot create {}: {e}", parent.display())))?;
    let name = out_abs.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "baked".into());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = write_all(&mut baked, &tmp, settings.glb, t);
    if let Err(m) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(out_err(out, m));
    }
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if out_abs.exists() {
        std::fs::rename(&out_abs, &old).map_err(|e| {
            let _ = std::fs::remove_dir_all(&tmp);
            out_err(out, format!("cannot replace the existing folder: {e}"))
        })?;
    }
    if let Err(e) = std::fs::rename(&tmp, &out_abs) {
        let _ = std::fs::rename(&old, &out_abs);
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(out_err(out, format!("cannot move the bake into place: {e}")));
    }
    let _ = std::fs::remove_dir_all(&old);
    Ok(baked.report)
}

fn absolute(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    // Resolve what exists (symlinks, ..) so the input-inside-output check cannot be fooled.
    std::fs::canonicalize(&abs).unwrap_or(abs)
}

fn write_all(baked: &mut Baked, dir: &Path, glb: bool, t: Instant) -> Result<(), String> {
    std::fs::create_dir_all(dir.join("lightmaps")).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let stem = baked.scene.path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "scene".into());
    let plan =
        crate::export::ExportPlan { unwrap: &baked.unwrap, lightmap_files: &baked.lightmap_files, stem: &stem, glb };
    crate::export::write(&baked.scene, &plan, dir)?;
    // After the document: a re-baked input's old lightmaps are copied with it and must be replaced.
    for (lm, file) in baked.lightmaps.iter().zip(&baked.lightmap_files) {
        lightmap::write_exr(lm, &dir.join(file))?;
    }
    baked.report.timings.write = t.elapsed().as_secs_f64();
    let text = serde_json::to_string_pretty(&baked.report).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("report.json"), text).map_err(|e| format!("cannot write report.json: {e}"))?;
    Ok(())
}
