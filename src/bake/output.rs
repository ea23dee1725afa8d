//! The output folder: the checks before a bake, the folder written beside and swapped into
//! place, the tidying after killed bakes, and the files written into it.

use super::Baked;
use crate::error::Error;
use crate::lightmap::{self, Lightmap};
use crate::settings::Settings;
use glam::Vec3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub(super) fn out_err(out: &Path, message: String) -> Error {
    Error::Output { path: out.to_path_buf(), message }
}

/// `out` made absolute, where the input can be read and does not lie inside it.
pub(super) fn output_folder(input: &Path, out: &Path) -> Result<PathBuf, Error> {
    let input_abs = std::fs::canonicalize(input)
        .map_err(|e| Error::Input { path: input.to_path_buf(), message: format!("cannot read: {e}") })?;
    let out_abs = absolute(out);
    if input_abs.starts_with(&out_abs) {
        let why = format!(
            "is or contains the input's folder; choose another --out so {} is never overwritten",
            input.display()
        );
        return Err(out_err(out, why));
    }
    Ok(out_abs)
}

/// The folder a bake writes into, beside its target, and the target.
pub(super) struct Folder {
    /// The target as given.
    out: PathBuf,
    /// The target made absolute.
    pub(super) out_abs: PathBuf,
    /// The target's parent.
    parent: PathBuf,
    /// The target's name.
    name: String,
    /// Where the bake is written (`.<name>.tmp-<pid>` beside the target).
    pub(super) tmp: PathBuf,
}

impl Folder {
    /// Checks `out` against the input and the cache, tidies what killed bakes into it left, and
    /// names the folder this bake writes.
    pub(super) fn prepare(input: &Path, out: &Path, settings: &Settings) -> Result<Folder, Error> {
        let out_abs = output_folder(input, out)?;
        if let crate::cache::Location::Dir(d) = &settings.cache {
            let d = absolute(d);
            if d.starts_with(&out_abs) || out_abs.starts_with(&d) {
                let why = "--cache must lie outside the output folder (its default, OUT/.cache, moves with the output)";
                return Err(out_err(out, format!("{why}; {} does not", d.display())));
            }
        }
        let parent = out_abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
        std::fs::create_dir_all(&parent)
            .map_err(|e| out_err(out, format!("cannot create {}: {e}", parent.display())))?;
        let name = out_abs.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "baked".into());
        tidy_after_killed_bakes(&parent, &name, &out_abs);
        let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        Ok(Folder { out: out.to_path_buf(), out_abs, parent, name, tmp })
    }

    /// Removes what this bake wrote.
    pub(super) fn discard(&self) {
        let _ = std::fs::remove_dir_all(&self.tmp);
    }

    /// Moves the written folder into place.
    pub(super) fn swap_in(&self) -> Result<(), Error> {
        let old = self.parent.join(format!(".{}.old-{}", self.name, std::process::id()));
        swap_into_place(&self.tmp, &self.out_abs, &old).map_err(|e| {
            self.discard();
            out_err(&self.out, format!("cannot move the bake into place: {e}"))
        })
    }
}

/// Whether the light comes from within the scene: emitters and punctual lights bring at least
/// [`WITHIN_SHARE`] of the power that arrives, the sky the rest (a building lit from inside, its
/// windows and doors open), and why in words; `None` otherwise.
fn lit_from_within(e: &crate::report::Energy) -> Option<String> {
    let sum = |x: [f64; 3]| x.iter().sum::<f64>();
    let (inside, sky) = (sum(e.emitted) + sum(e.lights), sum(e.sky));
    (inside > 0.0 && inside >= WITHIN_SHARE * (inside + sky)).then(|| {
        format!(
            "its light comes from within (emitters and lights {:.0} % of the power in, the sky the rest)",
            100.0 * inside / (inside + sky)
        )
    })
}

/// The least share of the power in that emitters and lights bring for a scene to count as lit
/// from within.
const WITHIN_SHARE: f64 = 0.8;

/// The preview picture (linear) from the scene's camera, `settings.preview_width` wide: inside a
/// closed scene where the automatic camera would see it from outside, and inside a scene lit from
/// within whose outside view is dark (its mean pixel under [`DARK_OUTSIDE`]).
pub(super) fn preview(baked: &Baked, settings: &Settings) -> (crate::preview::View, crate::preview::Picture) {
    let view = crate::preview::view(&baked.scene, settings.preview_width);
    if view.source != "automatic" {
        return (view.clone(), draw(baked, settings, &view));
    }
    if let Some(inside) = crate::preview::inside_view(&baked.scene, &baked.tracer, &view, None) {
        return (inside.clone(), draw(baked, settings, &inside));
    }
    let outside = draw(baked, settings, &view);
    let Some(why) = lit_from_within(&baked.report.energy) else {
        return (view, outside);
    };
    let mean = mean_value(&outside.to_image());
    if mean >= DARK_OUTSIDE {
        return (view, outside);
    }
    let why = format!("{why} and its outside view is dark (mean pixel {mean:.1} of 255)");
    match crate::preview::inside_view(&baked.scene, &baked.tracer, &view, Some(&why)) {
        Some(inside) => (inside.clone(), draw(baked, settings, &inside)),
        None => (view, outside),
    }
}

/// The mean 8-bit value of a picture's pixels' channels.
fn mean_value(img: &image::RgbImage) -> f64 {
    img.as_raw().iter().map(|&b| b as f64).sum::<f64>() / img.as_raw().len().max(1) as f64
}

/// The mean 8-bit pixel under which an automatic outside view of a scene lit from within counts
/// as dark: its light is inside, the camera goes there.
const DARK_OUTSIDE: f64 = 24.0;

/// The preview from `view`: lighting-only (a grey of [`crate::preview::LIGHTING_ONLY_GREY`],
/// saying why) where the materials reflect almost nothing.
fn draw(baked: &Baked, settings: &Settings, view: &crate::preview::View) -> crate::preview::Picture {
    let inputs = crate::preview::Inputs {
        scene: &baked.scene,
        unwrap: &baked.unwrap,
        lightmaps: &baked.lightmaps,
        intensity: baked.report.units.intensity() as f32,
        tracer: &baked.tracer,
        sky: Vec3::from(settings.sky),
        sky_map: baked.sky_map.as_deref(),
        offset: baked.offset,
        directions: if settings.shades_normal_maps() {
            baked.directions.iter().map(Option::as_ref).collect()
        } else {
            Vec::new()
        },
        grey: None,
    };
    let reflectance = baked.report.plan.mean_reflectance;
    if reflectance >= crate::preview::LIGHTING_ONLY_BELOW {
        return crate::preview::render(&inputs, view);
    }
    let grey = crate::preview::LIGHTING_ONLY_GREY;
    let mut picture = crate::preview::render(&crate::preview::Inputs { grey: Some(grey), ..inputs }, view);
    picture.lighting_only = Some(format!(
        "the materials reflect almost nothing (mean reflectance {reflectance:.3}, under {}): every surface is drawn as a grey of reflectance {grey} to show the lighting",
        crate::preview::LIGHTING_ONLY_BELOW
    ));
    picture
}

/// Moves the finished folder `tmp` to `out`. Where `out` exists, Linux swaps the two in one step
/// (renameat2 with RENAME_EXCHANGE), so `out` is at every moment either the old bake or the new one,
/// whenever the process is killed; elsewhere the old folder is first renamed to `old`, which a later
/// bake puts back if the process died in between.
pub(super) fn swap_into_place(tmp: &Path, out: &Path, old: &Path) -> std::io::Result<()> {
    if !out.exists() {
        return std::fs::rename(tmp, out);
    }
    #[cfg(target_os = "linux")]
    if exchange(tmp, out).is_ok() {
        // `tmp` now holds the previous bake.
        let _ = std::fs::remove_dir_all(tmp);
        return Ok(());
    }
    std::fs::rename(out, old)?;
    if let Err(e) = std::fs::rename(tmp, out) {
        let _ = std::fs::rename(old, out);
        return Err(e);
    }
    let _ = std::fs::remove_dir_all(old);
    Ok(())
}

#[cfg(target_os = "linux")]
pub(super) fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: both paths are NUL-terminated and outlive the call.
    let r = unsafe { libc::renameat2(libc::AT_FDCWD, a.as_ptr(), libc::AT_FDCWD, b.as_ptr(), libc::RENAME_EXCHANGE) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Leftovers of bakes into `out` that were killed: a half-written `.NAME.tmp-PID` is deleted, and a
/// `.NAME.old-PID` whose replacement never arrived is put back. Only folders of processes that no
/// longer run are touched (known on Linux through /proc; elsewhere nothing is touched).
pub(super) fn tidy_after_killed_bakes(parent: &Path, name: &str, out: &Path) {
    let Ok(entries) = std::fs::read_dir(parent) else { return };
    let mut names: Vec<String> = entries.flatten().map(|e| e.file_name().to_string_lossy().to_string()).collect();
    names.sort();
    for n in names {
        let Some(rest) = n.strip_prefix(&format!(".{name}.")) else { continue };
        let Some((kind, pid)) = rest.split_once('-') else { continue };
        let Ok(pid) = pid.parse::<u32>() else { continue };
        let gone = cfg!(target_os = "linux") && !Path::new("/proc").join(pid.to_string()).exists();
        if !gone || pid == std::process::id() {
            continue;
        }
        let path = parent.join(&n);
        match kind {
            "tmp" => {
                let _ = std::fs::remove_dir_all(&path);
            }
            "old" if !out.exists() => {
                let _ = std::fs::rename(&path, out);
            }
            "old" => {
                let _ = std::fs::remove_dir_all(&path);
            }
            _ => {}
        }
    }
}

pub(super) fn absolute(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    // Resolve what exists (symlinks, ..) so the input-inside-output check cannot be fooled.
    std::fs::canonicalize(&abs).unwrap_or(abs)
}

pub(super) fn write_all(baked: &mut Baked, dir: &Path, settings: &Settings, t: Instant) -> Result<(), String> {
    std::fs::create_dir_all(dir.join("lightmaps")).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let stem = baked.scene.path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "scene".into());
    let intensity = baked.report.units.intensity();
    let plan = crate::export::ExportPlan {
        unwrap: &baked.unwrap,
        lightmap_files: &baked.lightmap_files,
        stem: &stem,
        glb: settings.glb,
        intensity: vec![intensity; baked.lightmaps.len()],
        direction_files: &baked.direction_files,
    };
    crate::export::write(&baked.scene, &plan, dir)?;
    // After the document: a re-baked input's old lightmaps are copied with it and must be replaced.
    // Every file is encoded on its own (a level has hundreds): in parallel, the same bytes.
    let files: Vec<(&Lightmap, &String)> = baked
        .lightmaps
        .iter()
        .zip(&baked.lightmap_files)
        .chain(baked.groups.iter().flat_map(|g| g.lightmaps.iter().zip(&g.files)))
        .collect();
    let directions: Vec<(&Lightmap, &String)> = baked
        .directions
        .iter()
        .zip(&baked.direction_files)
        .filter_map(|(m, f)| Some((m.as_ref()?, f.as_ref()?)))
        .collect();
    // The pictures are drawn while the lightmaps are encoded.
    let (written, (pictures, preview_time)) = rayon::join(
        || -> Result<(), String> {
            files.par_iter().try_for_each(|(lm, file)| lightmap::write_exr(lm, &dir.join(file)))?;
            directions.par_iter().try_for_each(|(lm, file)| lightmap::write_exr_half(lm, &dir.join(file)))?;
            let masks = baked.shadowmasks.iter().zip(&baked.shadowmask_files);
            masks
                .filter_map(|(m, f)| Some((m.as_ref()?, f.as_ref()?)))
                .try_for_each(|(m, f)| m.save(dir.join(f)).map_err(|e| format!("cannot write {f}: {e}")))
        },
        || {
            let tp = Instant::now();
            (write_pictures(baked, dir, settings), tp.elapsed().as_secs_f64())
        },
    );
    written?;
    if let Some(probes) = &baked.probes {
        let text = serde_json::to_string(probes).map_err(|e| e.to_string())?;
        std::fs::write(dir.join("probes.json"), text).map_err(|e| format!("cannot write probes.json: {e}"))?;
        if let Some(([w, h, d], texels)) = crate::probes::ambient_cubes(probes) {
            let file = crate::probes::BEVY_VOLUME;
            std::fs::write(dir.join(file), crate::ktx2::rgba16f(w, h, d, &texels))
                .map_err(|e| format!("cannot write {file}: {e}"))?;
        }
    }
    let pictures = pictures?;
    if settings.web {
        baked.report.web = Some(write_web(baked, dir, &stem, settings.glb)?);
    }
    baked.report.pictures = Some(pictures);
    baked.report.timings.preview = preview_time;
    baked.report.timings.write = t.elapsed().as_secs_f64();
    baked.report.peak_memory_mib = crate::memory::peak_memory_mib();
    baked.report.stage_peak_mib.write = baked.report.peak_memory_mib;
    if let (Some(limit), Some(peak)) = (settings.max_memory, baked.report.peak_memory_mib) {
        if peak > limit as f64 {
            baked.report.warnings.push(format!(
                "peak memory {peak:.1} MiB is over --max-memory {limit}: the scene, its BVH and texels alone need more than the limit (form-factor rows: {})",
                baked.report.rows.decision
            ));
        }
    }
    let text = serde_json::to_string_pretty(&baked.report).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("report.json"), text).map_err(|e| format!("cannot write report.json: {e}"))?;
    Ok(())
}

/// `<stem>.web.gltf` (or `.web.glb`) with one 8-bit sRGB PNG per lightmap, each scaled by its
/// largest value, which its material's MOZ_lightmap `intensity` carries.
pub(super) fn write_web(baked: &Baked, dir: &Path, stem: &str, glb: bool) -> Result<crate::report::WebReport, String> {
    let units = baked.report.units.intensity();
    let mut files = Vec::new();
    let mut intensities = Vec::new();
    for (lm, exr) in baked.lightmaps.iter().zip(&baked.lightmap_files) {
        let (img, scale) = crate::preview::lightmap_png(lm);
        let file = format!("{}.png", exr.strip_suffix(".exr").unwrap_or(exr));
        img.save(dir.join(&file)).map_err(|e| format!("cannot write {file}: {e}"))?;
        files.push(file);
        intensities.push(scale as f64 * units);
    }
    let web_stem = format!("{stem}.web");
    let plan = crate::export::ExportPlan {
        unwrap: &baked.unwrap,
        lightmap_files: &files,
        stem: &web_stem,
        glb,
        intensity: intensities.clone(),
        direction_files: &[],
    };
    crate::export::write(&baked.scene, &plan, dir)?;
    let file = format!("{web_stem}.{}", if glb { "glb" } else { "gltf" });
    Ok(crate::report::WebReport { file, lightmaps: files.into_iter().zip(intensities).collect() })
}

/// `preview.png` (unless turned off) and `lightmaps.png`.
pub(super) fn write_pictures(
    baked: &Baked,
    dir: &Path,
    settings: &Settings,
) -> Result<crate::report::Pictures, String> {
    use crate::report::{PreviewReport, SheetReport};
    let preview = if settings.preview {
        let (view, picture) = baked.preview(settings);
        let img = picture.to_image();
        let mean_value = mean_value(&img);
        img.save(dir.join("preview.png")).map_err(|e| format!("cannot write preview.png: {e}"))?;
        let lighting_only = picture.lighting_only;
        Some(PreviewReport { file: "preview.png".into(), view, exposure: picture.exposure, mean_value, lighting_only })
    } else {
        None
    };
    let sheet = crate::preview::contact_sheet(&baked.lightmaps, &baked.lightmap_files);
    sheet.image.save(dir.join("lightmaps.png")).map_err(|e| format!("cannot write lightmaps.png: {e}"))?;
    Ok(crate::report::Pictures {
        preview,
        sheet: SheetReport { file: "lightmaps.png".into(), exposure: sheet.exposure, tiles: sheet.tiles },
    })
}
