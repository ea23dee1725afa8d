//! The whole bake: the stages in order, the energy audit, and the atomic write of `baked/`.

use crate::formfactor::{self, FormFactorSettings, Rows};
use crate::hemicube::Hemicube;
use crate::lightmap::{self, Lightmap};
use crate::lights;
use crate::plan::{self, Plan};
use crate::raster::{self, Texels};
use crate::report::{Counters, Energy, MaterialReport, Report, RowsReport, SolverReport, Timings};
use crate::scene::{self, Scene};
use crate::solve::{self, Solution};
use crate::trace::Tracer;
use crate::settings::{EmitterSampling, Settings};
use crate::unwrap::{self, Unwrap};
use crate::error::Error;
use glam::{DVec3, Vec3};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// The scene's BVH.
    pub tracer: Tracer,
    /// The sky map, when there is one.
    pub sky_map: Option<std::sync::Arc<crate::sky::EnvMap>>,
    /// The ray offset used (world units).
    pub offset: f32,
    /// With `--light-groups`, each group's lightmaps (same atlases as `lightmaps`).
    pub groups: Vec<GroupLightmaps>,
    /// Per atlas, its direction map ((d + 1) / 2 per texel, see [`crate::direction`]) where it
    /// holds a material that gets one.
    pub directions: Vec<Option<Lightmap>>,
    /// Per atlas, its direction map's file, where it has one.
    pub direction_files: Vec<Option<String>>,
    /// Per element, d (zero for elements of materials without a direction map); empty when no
    /// material gets one.
    pub direction: Vec<Vec3>,
    /// With [`Settings::direction_study`], what each direction encoding loses, per tilt.
    pub direction_study: Vec<crate::direction::Study>,
}

/// One light group's lightmaps.
pub struct GroupLightmaps {
    /// The group.
    pub group: crate::groups::Group,
    /// One per atlas, as [`Baked::lightmaps`].
    pub lightmaps: Vec<Lightmap>,
    /// File per atlas, relative to the output folder (`lightmaps/<material>.<group>.exr`).
    pub files: Vec<String>,
}

impl Baked {
    /// Lets go of what only the solve needs (form-factor rows, elements, per-element radiosity):
    /// the lightmaps, the scene, the report and the BVH stay, which is all that writing reads.
    pub fn release_solve_data(&mut self) {
        self.rows.release_rows();
        self.texels = Texels::default();
        self.solution.radiosity = Vec::new();
        self.solution.irradiance = Vec::new();
    }

    /// The preview picture (linear) from the scene's camera, `settings.preview_width` wide.
    pub fn preview(&self, settings: &Settings) -> (crate::preview::View, crate::preview::Picture) {
        let mut view = crate::preview::view(&self.scene, settings.preview_width);
        if view.source == "automatic" {
            if let Some(inside) = crate::preview::inside_view(&self.scene, &self.tracer, &view) {
                view = inside;
            }
        }
        let inputs = crate::preview::Inputs {
            scene: &self.scene,
            unwrap: &self.unwrap,
            lightmaps: &self.lightmaps,
            intensity: self.report.units.intensity() as f32,
            tracer: &self.tracer,
            sky: Vec3::from(settings.sky),
            sky_map: self.sky_map.as_deref(),
            offset: self.offset,
            directions: if settings.shades_normal_maps() {
                self.directions.iter().map(Option::as_ref).collect()
            } else {
                Vec::new()
            },
        };
        let picture = crate::preview::render(&inputs, &view);
        (view, picture)
    }
}

/// Loads a scene as a bake does: a panic deep inside the gltf crate on hostile input is reported as
/// a malformed file, not a crash.
pub fn load_scene(path: &Path) -> Result<Scene, Error> {
    load_scene_with(path, false)
}

/// [`load_scene`], decoding normal maps too where `normal_maps` ([`scene::load_with`]: the
/// preview shades normal-mapped materials with their direction maps).
pub fn load_scene_with(path: &Path, normal_maps: bool) -> Result<Scene, Error> {
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = std::panic::catch_unwind(|| scene::load_with(path, normal_maps));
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
    FormFactorSettings {
        offset,
        rotate: settings.rotate_hemicubes,
        sky: None,
        sample_emitters: settings.emitter_sampling == EmitterSampling::Auto,
    }
}

/// What a caller sees of a bake while it runs: the plan before any heavy work, then each stage
/// with its amount of work (0 when unknown) and its progress. Every method defaults to nothing;
/// `()` observes nothing.
pub trait Observer: Sync {
    /// The plan, once the scene is loaded and there is something to bake.
    fn plan(&self, _plan: &Plan) {}
    /// A stage begins (`total` units of work, 0 when not known in advance).
    fn stage(&self, _name: &'static str, _total: u64) {}
    /// `n` more units of the current stage are done.
    fn advance(&self, _n: u64) {}
}

impl Observer for () {}

/// Runs every stage except writing.
pub fn bake_in_memory(input: &Path, settings: &Settings) -> Result<Baked, Error> {
    bake_in_memory_with(input, settings, &())
}

/// [`bake_in_memory`], reporting the plan and each stage to `obs`.
pub fn bake_in_memory_with(input: &Path, settings: &Settings, obs: &dyn Observer) -> Result<Baked, Error> {
    let crate::cache::Location::Dir(dir) = &settings.cache else {
        return bake_stages(input, settings, obs, true, None, None).map(Stages::baked);
    };
    let dir = absolute(dir);
    let io = CacheIo { read: dir.clone(), write: sibling(&dir, "tmp") };
    let baked = bake_stages(input, settings, obs, true, Some(&io), None).map(Stages::baked);
    finish_cache(&io, &dir, baked.is_ok()).map_err(|m| out_err(&dir, m))?;
    baked
}

/// `.<name>.<what>-<pid>` beside `path`.
fn sibling(path: &Path, what: &str) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "cache".into());
    path.with_file_name(format!(".{name}.{what}-{}", std::process::id()))
}

/// Moves a `--cache DIR` written beside it into place once the bake succeeded (and the cache was
/// written), or removes it.
fn finish_cache(io: &CacheIo, dir: &Path, ok: bool) -> Result<(), String> {
    if ok && io.write.join("manifest.json").exists() {
        return swap_into_place(&io.write, dir, &sibling(dir, "old"))
            .map_err(|e| format!("cannot move the cache into place: {e}"));
    }
    let _ = std::fs::remove_dir_all(&io.write);
    Ok(())
}

/// The bake's stages in the order of the crate's pipeline table, each a function taking the
/// previous stages' output; without `keep_rows` the encoded form-factor rows are let go as soon as
/// the solve is done (the lightmaps and the writer then do not add to their peak).
fn bake_stages(
    input: &Path,
    settings: &Settings,
    obs: &dyn Observer,
    keep_rows: bool,
    cache_io: Option<&CacheIo>,
    shards: Option<&Path>,
) -> Result<Stages, Error> {
    let mut clock = Clock::start();
    obs.stage("load", 0);
    let scene = load_scene_with(input, settings.shades_normal_maps())?;
    (clock.timings.load, clock.peaks.load) = clock.lap();
    let mut light = lighting(&scene, input, settings)?;
    // Reading the cache counts as the unwrap's time: on a hit it is what the unwrap becomes.
    clock.restart();
    let mut cache = match (settings.split, shards) {
        (Some(split), Some(dir)) => Some(open_shards(&scene, input, settings, split, dir, cache_io)?),
        _ => open_cache(&scene, input, settings, cache_io)?,
    };
    if let (Some(c), Some(io)) = (&cache, cache_io) {
        light.plan.effects.push(crate::cache::plan_effect(c.opened.state, &c.opened.why, &io.read));
    }
    let groups = settings.light_groups.then(|| crate::groups::groups(&scene, light.has_sky));
    light.plan.effects.push(crate::groups::plan_effect(groups.as_deref()));
    let want_materials = crate::direction::wanted(&scene, settings.directional);
    light.plan.effects.push(crate::direction::plan_effect(&scene, settings.directional, &want_materials));
    obs.plan(&light.plan);

    obs.stage("unwrap", 0);
    let cached = cache.as_mut().and_then(|c| c.opened.geometry.take());
    let (unwrap, cached_texels) = match cached {
        Some(g) => (g.unwrap, Some(g.texels)),
        None => (
            unwrap::unwrap(&scene, &settings.unwrap)
                .map_err(|m| Error::Input { path: input.to_path_buf(), message: m })?,
            None,
        ),
    };
    (clock.timings.unwrap, clock.peaks.unwrap) = clock.lap();

    obs.stage("texels", 0);
    // The cache's texels, prepared for the gather, take this bake's materials where their
    // surfaces were read; otherwise the unwrap is rasterized.
    let resampled = cached_texels.and_then(|mut t| raster::resample(&mut t, &scene, &unwrap).then_some(t));
    let (mut texels, prepared) = match resampled {
        Some(t) => (t, true),
        None => {
            if let Some(c) = cache.as_mut().filter(|c| c.opened.state == "hit") {
                // The cache's texels are not this unwrap's: nothing in it can be trusted.
                c.opened = crate::cache::Opened::miss("its texels do not match its unwrap (corrupt); rebuilt".into());
            }
            (raster::build(&scene, &unwrap, settings.patch_size), false)
        }
    };
    (clock.timings.texels, clock.peaks.texels) = clock.lap();
    if texels.elements.len() >= crate::report::LARGE_BAKE_TEXELS {
        crate::report::large_buffers_to_system();
    }
    if !light.has_sky && !light.lit && !texels.elements.iter().any(|e| e.emission.max_element() > 0.0) {
        let why = "the emissive surfaces cover no lightmap texel (all-black emissive texture or zero area)";
        return Err(nothing_to_bake(input, why.into()));
    }

    obs.stage("bvh", 0);
    let (tracer, ff) = bvh(&scene, &unwrap, &mut texels, settings, &light, prepared);
    if let Some(c) = cache.as_mut() {
        c.write_geometry(&unwrap, &texels);
    }
    if settings.split.is_none() {
        // Written into the cache (a shard writes its geometry when its pass is done).
        texels.samples = Vec::new();
    }
    (clock.timings.bvh, clock.peaks.bvh) = clock.lap();

    if !scene.lights.is_empty() {
        obs.stage("lights", 0);
    }
    let (direct, shadow_rays) = lights::direct(&scene.lights, &texels, &tracer, ff.offset);
    (clock.timings.lights, clock.peaks.lights) = clock.lap();

    let gather = gathers(&light, &texels, &direct);
    let cube = Hemicube::new(if gather { settings.hemicube_for(unwrap.level) } else { 2 });
    if let Some(c) = cache.as_mut().filter(|_| !gather) {
        c.turn_off("no hemicube gather runs (see the plan): there are no form factors to keep");
    }
    let writer = cache.as_mut().and_then(|c| c.writer.take());
    let mut caster = formfactor::Caster::new(&texels, &unwrap, &tracer, &cube, &ff);
    let interpolation = settings.interpolation_for(unwrap.level);
    let refine_cube = Hemicube::new(settings.refine_hemicube_for(unwrap.level));
    if gather && interpolation.spread > 0.0 && refine_cube.resolution != cube.resolution {
        caster.refine = Some((&refine_cube, formfactor::first_round(&texels, &unwrap, interpolation.stride)));
    }
    if let Some(c) = cache.as_ref().filter(|c| c.opened.state != "off") {
        caster.memo = Some(&c.opened.memo);
    }
    let budget = settings.max_memory.map(|m| rows_budget(m, texels.elements.len()));
    // The light interpolation judges by, once: the pass reads it, its hash keys the estimate.
    let judged = formfactor::judged(&texels, &direct, Vec3::from(settings.sky), light.sky_map.as_deref());
    let lighting = crate::shard::lighting(&judged, settings, unwrap.level);
    if let (Some((theirs, first)), Some(_)) = (cache.as_ref().and_then(|c| c.lighting.as_ref()), settings.split) {
        if *theirs != lighting {
            let why = "was cast under other light or interpolation settings than this run";
            return Err(Error::Input { path: PathBuf::from(first), message: why.into() });
        }
    }
    // The estimate the cache holds serves a bake of the same judged light (not a shard's: its
    // rounds replay what earlier shards cast).
    let reuse = cache
        .as_ref()
        .and_then(|c| c.opened.estimate.as_ref())
        .filter(|(l, _)| *l == lighting && settings.split.is_none())
        .map(|(_, e)| e);
    let reused = reuse.is_some();
    let (mut rows, stopped) = form_factors(&caster, &judged, gather, budget, settings, reuse, obs)
        .map_err(|message| Error::Input { path: shards.map_or(input.to_path_buf(), Path::to_path_buf), message })?;
    if let (Some(stopped), Some(dir), Some(c), Some(formfactor::Split::Shard { index, count, .. })) =
        (stopped, shards, cache.as_ref(), settings.split)
    {
        let geometry = (stopped.round == 0).then_some((&unwrap, &texels));
        let out = crate::shard::Written { dir, key: &c.key, input, lighting: &lighting, geometry, index, count };
        (clock.timings.form_factors, clock.peaks.form_factors) = clock.lap();
        let report =
            crate::shard::write(&out, &c.opened.memo, &rows, &stopped, &clock.timings).map_err(|m| out_err(dir, m))?;
        return Ok(Stages::Shard(report));
    }
    let (cache_report, cache_warning) = match cache.as_ref() {
        Some(c) => c.write_rows(writer, &rows, texels.elements.len(), input, &lighting, reused),
        None => (crate::report::CacheReport { state: "off".into(), why: "--no-cache".into(), bytes: 0 }, None),
    };
    (clock.timings.form_factors, clock.peaks.form_factors) = clock.lap();
    // The pass's own buffers are gone: their pages go back before the solve allocates its vectors.
    crate::report::return_free_memory();

    obs.stage("solve", 0);
    clock.restart();
    // Small bakes' rows are decoded once for the sweeps (not under --max-memory: its budget went
    // to keeping rows).
    if gather && settings.max_memory.is_none() {
        rows.decode(settings.decoded_rows_max);
    }
    let incident = |i: usize| sky_incident(&rows, &light, i) + direct[i];
    let solution = if gather {
        solve::solve(&texels, &|pb| caster.gather_all(&rows, pb), &incident, &settings.solve)
    } else {
        solve::direct_only(&texels, &incident)
    };
    (clock.timings.solve, clock.peaks.solve) = clock.lap();
    let group_irradiance: Vec<(crate::groups::Group, Vec<Vec3>)> = if let Some(groups) = groups {
        obs.stage("light groups", 0);
        let g = GroupInputs { scene: &scene, texels: &texels, rows: &rows, light: &light, caster: &caster, gather };
        // Groups go through the sweeps together, as many at a time as 256 MiB of their vectors
        // allow (three f64 vectors and an f32 one per texel each), each row decoded once a sweep.
        let per_group = texels.elements.len().max(1) * 84;
        let batch = ((256usize << 20) / per_group).clamp(1, 16);
        let mut out = Vec::new();
        for chunk in groups.chunks(batch) {
            let h = g.irradiance(chunk, &solution.schedule);
            out.extend(chunk.iter().cloned().zip(h));
        }
        out
    } else {
        Vec::new()
    };
    (clock.timings.light_groups, clock.peaks.light_groups) = clock.lap();
    let want: Vec<bool> =
        texels.elements.iter().map(|e| want_materials[scene.instances[e.instance as usize].material]).collect();
    let mut study = Vec::new();
    let (directions, direction_rays) = if want.iter().any(|&w| w) {
        obs.stage("directions", 0);
        let inputs = crate::direction::Inputs {
            caster: &caster,
            rows: &rows,
            radiosity: &solution.radiosity,
            lights: &scene.lights,
            sky: Vec3::from(settings.sky),
            sky_map: light.sky_map.is_some(),
            gather,
        };
        let (d, rays) = crate::direction::gather(&inputs, &want);
        if settings.direction_study {
            study = crate::direction::STUDY_TILTS
                .iter()
                .map(|&tilt| crate::direction::study(&inputs, &want, tilt, crate::direction::STUDY_TEXELS))
                .collect();
        }
        (Some(d), rays)
    } else {
        (None, 0)
    };
    (clock.timings.directions, clock.peaks.directions) = clock.lap();
    let emitters = emitters_report(&caster, gather);
    if !keep_rows {
        rows.release_rows();
        crate::report::return_free_memory();
    }

    let mut warnings = scene.warnings.clone();
    warnings.extend(cache_warning);
    let invalid = check_solution(&solution, &texels, &rows, &mut warnings);
    let (lightmaps, lightmap_files) = lightmaps(&scene, &unwrap, &texels, &solution, &invalid, settings);
    let groups: Vec<GroupLightmaps> = group_irradiance
        .into_iter()
        .map(|(group, irradiance)| {
            let s = Solution { irradiance, radiosity: Vec::new(), schedule: Vec::new(), ..solution.clone_stats() };
            let (maps, _) = self::lightmaps(&scene, &unwrap, &texels, &s, &invalid, settings);
            let files = lightmap_files.iter().map(|f| crate::groups::file_of(f, &group.name)).collect();
            GroupLightmaps { group, lightmaps: maps, files }
        })
        .collect();
    let (direction_maps, direction_files) =
        direction_maps(&unwrap, &texels, directions.as_deref(), &want_materials, &invalid, &lightmap_files, settings);
    let MaterialReports { mut materials, report_of, pages } = material_reports(&scene, &unwrap, &lightmap_files);
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        for &mi in &a.materials {
            if let (Some(file), Some(m)) = (&direction_files[ai], materials.get_mut(report_of[mi])) {
                m.direction = want_materials[mi].then(|| file.clone());
            }
        }
    }
    let inputs = AuditInputs {
        scene: &scene,
        texels: &texels,
        rows: &rows,
        solution: &solution,
        lightmaps: &lightmaps,
        light: &light,
        direct: &direct,
        report_of: &report_of,
    };
    let audit = Audit::of(&inputs, &mut materials);
    if audit.hidden > 0 {
        warnings.push(format!(
            "{} texel(s) lie under another surface (coplanar duplicates or touching faces); they are left out of the energy audit",
            audit.hidden
        ));
    }
    let mut plan = light.plan.clone();
    plan.note_openness(audit.escaped_fraction, gather, light.has_sky);
    let report = report(ReportInputs {
        input,
        settings,
        scene: &scene,
        unwrap: &unwrap,
        texels: &texels,
        rows: &rows,
        solution: &solution,
        tracer: &tracer,
        rows_report: RowsReport::new(&rows, texels.elements.len(), settings, unwrap.level, budget),
        cache: cache_report,
        emitters,
        shadow_rays,
        clock,
        audit,
        plan,
        materials,
        pages,
        warnings,
    });
    let (sky_map, offset) = (light.sky_map, ff.offset);
    let mut report = report;
    report.counters.direction_rays = direction_rays;
    for (page, file) in report.pages.iter_mut().zip(&direction_files) {
        page.direction = file.clone();
    }
    report.light_groups = groups
        .iter()
        .map(|g| crate::report::LightGroupReport {
            name: g.group.name.clone(),
            sources: g.group.sources.clone(),
            files: g.files.clone(),
        })
        .collect();
    Ok(Stages::Baked(Box::new(Baked {
        scene,
        unwrap,
        texels,
        rows,
        solution,
        lightmaps,
        lightmap_files,
        report,
        tracer,
        sky_map,
        offset,
        groups,
        directions: direction_maps,
        direction_files,
        direction: directions.unwrap_or_default(),
        direction_study: study,
    })))
}

/// What [`bake_stages`] ends with: a bake, or a shard's rows written.
enum Stages {
    Baked(Box<Baked>),
    Shard(crate::shard::ShardReport),
}

impl Stages {
    fn baked(self) -> Baked {
        match self {
            Stages::Baked(b) => *b,
            Stages::Shard(_) => unreachable!("only a shard run stops after its rows"),
        }
    }
}

/// What a light group's solve reads.
struct GroupInputs<'a> {
    scene: &'a Scene,
    texels: &'a Texels,
    rows: &'a Rows,
    light: &'a Lighting,
    caster: &'a formfactor::Caster<'a>,
    gather: bool,
}

impl GroupInputs<'_> {
    /// The irradiance of each group of `gs` alone: its emissive materials' exitance, its lights'
    /// direct light and (if it holds the sky) the sky's, through the full solve's own steps.
    fn irradiance(&self, gs: &[crate::groups::Group], schedule: &[crate::solve::Step]) -> Vec<Vec<Vec3>> {
        let (scene, texels) = (self.scene, self.texels);
        let direct: Vec<Vec<Vec3>> = gs
            .iter()
            .map(|g| {
                let lights: Vec<_> = g.lights.iter().map(|&i| scene.lights[i].clone()).collect();
                lights::direct(&lights, texels, self.caster.tracer, self.caster.settings.offset).0
            })
            .collect();
        let exitance: Vec<Box<dyn Fn(usize) -> DVec3 + Sync>> = gs
            .iter()
            .map(|g| {
                Box::new(move |k: usize| {
                    let e = &texels.elements[k];
                    if g.materials[scene.instances[e.instance as usize].material] {
                        (e.emission * std::f32::consts::PI).as_dvec3()
                    } else {
                        DVec3::ZERO
                    }
                }) as Box<dyn Fn(usize) -> DVec3 + Sync>
            })
            .collect();
        let incident: Vec<Box<dyn Fn(usize) -> Vec3 + Sync>> = gs
            .iter()
            .zip(&direct)
            .map(|(g, direct)| {
                Box::new(move |k: usize| {
                    (if g.sky { sky_incident(self.rows, self.light, k) } else { Vec3::ZERO }) + direct[k]
                }) as Box<dyn Fn(usize) -> Vec3 + Sync>
            })
            .collect();
        let sides: Vec<crate::solve::Side> = exitance
            .iter()
            .zip(&incident)
            .map(|(e, i)| crate::solve::Side { exitance: e.as_ref(), incident: i.as_ref() })
            .collect();
        let schedule = if self.gather { schedule } else { &[] };
        crate::solve::replay(texels, &|pb| self.caster.gather_all_many(self.rows, pb), &sides, schedule)
    }
}

/// Where a bake reads its cache and where it writes the next one (a folder of its own, moved into
/// place by the caller).
pub struct CacheIo {
    /// The cache to read.
    pub read: PathBuf,
    /// Where the new cache is written.
    pub write: PathBuf,
}

/// The bake cache for this scene and these settings: read where its key matches, a miss saying why
/// where it does not, off where the rows could not all be kept.
fn open_cache(
    scene: &Scene,
    input: &Path,
    settings: &Settings,
    io: Option<&CacheIo>,
) -> Result<Option<CacheState>, Error> {
    let Some(io) = io else { return Ok(None) };
    let key =
        crate::cache::key(scene, settings).map_err(|message| Error::Input { path: input.to_path_buf(), message })?;
    if settings.max_memory.is_some() {
        let why = "--max-memory bounds what the rows may take, and the cache would hold them all";
        return Ok(Some(CacheState {
            opened: crate::cache::Opened::off(why),
            key,
            writer: None,
            dir: io.write.clone(),
            unwritten: None,
            lighting: None,
        }));
    }
    let opened = crate::cache::open(&io.read, &key, input);
    let (writer, unwritten) = match crate::cache::Writer::new(&io.write) {
        Ok(w) => (Some(w), None),
        Err(m) => (None, Some(m)),
    };
    Ok(Some(CacheState { opened, key, writer, dir: io.write.clone(), unwritten, lighting: None }))
}

/// A split bake's rows so far, in place of the cache: none for round 0's shards; the rounds
/// before its own for a later shard (which writes no cache); every round for the merge (which
/// writes the bake cache of them all, unless `--no-cache`). A missing, foreign or corrupt shard
/// is an error naming it.
fn open_shards(
    scene: &Scene,
    input: &Path,
    settings: &Settings,
    split: formfactor::Split,
    dir: &Path,
    io: Option<&CacheIo>,
) -> Result<CacheState, Error> {
    let key =
        crate::cache::key(scene, settings).map_err(|message| Error::Input { path: input.to_path_buf(), message })?;
    let fail = |message: String| Error::Input { path: dir.to_path_buf(), message };
    let (count, upto) = match split {
        formfactor::Split::Shard { round, count, .. } => (Some(count), Some(round)),
        formfactor::Split::Merge => (None, None),
    };
    let (opened, lighting) = if upto == Some(0) {
        (crate::cache::Opened::miss("round 0 reads no shard".into()), None)
    } else {
        let shards = crate::cache::read_shards(dir, &key, input, count, upto).map_err(fail)?;
        if shards.rounds == 0 {
            return Err(fail("holds no shard: run the shards first (bake --shard I/N)".into()));
        }
        (shards.opened, shards.lighting)
    };
    let (writer, unwritten, write_dir) = match (split, io) {
        (formfactor::Split::Merge, Some(io)) => match crate::cache::Writer::new(&io.write) {
            Ok(w) => (Some(w), None, io.write.clone()),
            Err(m) => (None, Some(m), io.write.clone()),
        },
        // Nothing to write (and nothing to remove where the cache is turned off).
        _ => (None, None, PathBuf::new()),
    };
    Ok(CacheState { opened, key, writer, dir: write_dir, unwritten, lighting })
}

/// The cache as read, and the one being written.
struct CacheState {
    opened: crate::cache::Opened,
    key: crate::cache::Key,
    writer: Option<crate::cache::Writer>,
    /// Where it is written.
    dir: PathBuf,
    /// Why it could not be written.
    unwritten: Option<String>,
    /// With a split bake's shards: what they were cast under, and the first shard's folder.
    lighting: Option<(String, String)>,
}

impl CacheState {
    /// Nothing is read or written, for `why`.
    fn turn_off(&mut self, why: &str) {
        self.opened = crate::cache::Opened::off(why);
        self.writer = None;
        let _ = std::fs::remove_dir_all(&self.dir);
    }

    /// Writes the unwrap and the prepared texels; a cache that cannot be written is not a failed
    /// bake: it is left out, and the report says why.
    fn write_geometry(&mut self, unwrap: &crate::unwrap::Unwrap, texels: &Texels) {
        let Some(w) = self.writer.as_mut() else { return };
        if let Err(m) = w.geometry(&self.opened, unwrap, texels) {
            self.writer = None;
            let _ = std::fs::remove_dir_all(&self.dir);
            self.unwritten = Some(m);
        }
    }

    /// Writes the rows and the manifest, lets go of the rows read, and reports.
    fn write_rows(
        &self,
        writer: Option<crate::cache::Writer>,
        rows: &Rows,
        elements: usize,
        input: &Path,
        lighting: &str,
        reused: bool,
    ) -> (crate::report::CacheReport, Option<String>) {
        use crate::formfactor::memo::Kind;
        let memo = &self.opened.memo;
        let (h, e) = (memo.added_len(Kind::Hemicube), memo.added_len(Kind::Emitters));
        let why = match self.opened.state {
            "hit" if h + e > 0 => format!(
                "{}; {h} hemicube and {e} emitter row(s) cast and added (this light refines interpolation elsewhere)",
                self.opened.why
            ),
            "hit" => format!("{}; nothing cast", self.opened.why),
            _ => self.opened.why.clone(),
        };
        let why = if reused { format!("{why}; interpolation's estimate read (the same judged light)") } else { why };
        let mut bytes = 0;
        let mut unwritten = self.unwritten.clone();
        if let Some(mut w) = writer {
            let written = w
                .rows(&self.opened, elements, &|kind, e, len| rows.raw(kind, e, len))
                .and_then(|()| match &rows.estimated {
                    Some(est) => w.estimate(&self.opened, lighting, est, elements),
                    None => Ok(()),
                })
                .and_then(|()| w.finish(&self.key, input, elements));
            match written {
                Ok(b) => bytes = b,
                Err(m) => {
                    let _ = std::fs::remove_dir_all(&self.dir);
                    unwritten = Some(m);
                }
            }
        }
        self.opened.memo.release();
        let why = match &unwritten {
            Some(m) => format!("{why}; no cache written ({m})"),
            None => why,
        };
        let warning = unwritten.map(|m| format!("the bake cache was not written: {m}"));
        (crate::report::CacheReport { state: self.opened.state.into(), why, bytes }, warning)
    }
}

/// What the report is made of: the stages' output and what the bake decided and measured.
struct ReportInputs<'a> {
    input: &'a Path,
    settings: &'a Settings,
    scene: &'a Scene,
    unwrap: &'a Unwrap,
    texels: &'a Texels,
    rows: &'a Rows,
    solution: &'a Solution,
    tracer: &'a Tracer,
    rows_report: RowsReport,
    cache: crate::report::CacheReport,
    emitters: crate::report::EmittersReport,
    shadow_rays: u64,
    clock: Clock,
    audit: Audit,
    plan: Plan,
    materials: Vec<MaterialReport>,
    pages: Vec<crate::report::PageReport>,
    warnings: Vec<String>,
}

fn report(r: ReportInputs) -> Report {
    let (rows, solution) = (r.rows, r.solution);
    Report {
        version: env!("CARGO_PKG_VERSION").into(),
        input: r.input.display().to_string(),
        settings: serde_json::to_value(r.settings).unwrap_or_default(),
        triangles: r.scene.instances.iter().map(|i| i.triangle_count()).sum(),
        instances: r.scene.instances.len(),
        texels_per_unit: r.unwrap.texels_per_unit,
        level: r.unwrap.level,
        hemicube_resolution: r.settings.hemicube_for(r.unwrap.level),
        refine_hemicube_resolution: if r.settings.interpolation_for(r.unwrap.level).spread > 0.0 {
            r.settings.refine_hemicube_for(r.unwrap.level)
        } else {
            r.settings.hemicube_for(r.unwrap.level)
        },
        interpolation: r.settings.interpolation_for(r.unwrap.level),
        elements: r.texels.elements.len(),
        patches: r.texels.patch_area.len(),
        form_factors: rows.entries,
        rows: r.rows_report,
        cache: r.cache,
        emitters: r.emitters,
        rays: rows.rays,
        escaped_fraction: r.audit.escaped_fraction,
        timings: r.clock.timings,
        stage_peak_mib: r.clock.peaks,
        solver: SolverReport {
            sweeps: solution.sweeps,
            last_change: solution.last_change,
            residual: solution.residual,
            converged: solution.converged,
        },
        energy: r.audit.energy,
        units: r.settings.units,
        plan: r.plan,
        counters: Counters {
            hemicube_rays: rows.rays,
            shadow_rays: r.shadow_rays,
            direction_rays: 0,
            emitter_rays: rows.emitter_rays,
            textures_decoded: r.scene.images.len(),
            solver_sweeps: solution.sweeps,
            bounce_sweeps: solution.sweeps.saturating_sub(1),
            alpha_tests: r.tracer.alpha_tests(),
        },
        materials: r.materials,
        pages: r.pages,
        light_groups: Vec::new(),
        warnings: r.warnings,
        peak_memory_mib: crate::report::peak_memory_mib(),
        pictures: None,
        web: None,
    }
}

/// Each stage's time and the peak memory after it.
struct Clock {
    since: Instant,
    timings: Timings,
    peaks: crate::report::StagePeaks,
}

impl Clock {
    fn start() -> Clock {
        Clock { since: Instant::now(), timings: Timings::default(), peaks: Default::default() }
    }

    /// Seconds since the last lap (or restart) and the peak memory so far; starts the next lap.
    fn lap(&mut self) -> (f64, Option<f64>) {
        let secs = self.since.elapsed().as_secs_f64();
        self.since = Instant::now();
        (secs, crate::report::peak_memory_mib())
    }

    /// Starts the next lap without counting the time since the last one.
    fn restart(&mut self) {
        self.since = Instant::now();
    }
}

fn nothing_to_bake(input: &Path, message: String) -> Error {
    Error::NothingToBake { path: input.to_path_buf(), message }
}

/// What lights the scene, once loaded: the sky, and the plan of what emits and what runs.
struct Lighting {
    plan: Plan,
    sky: Vec3,
    sky_map: Option<std::sync::Arc<crate::sky::EnvMap>>,
    has_sky: bool,
    /// Some punctual light shines.
    lit: bool,
}

/// The plan and the sky for `scene`, or why there is nothing to bake.
fn lighting(scene: &Scene, input: &Path, settings: &Settings) -> Result<Lighting, Error> {
    if scene.instances.is_empty() {
        return Err(nothing_to_bake(input, "has no triangles to bake".into()));
    }
    let sky = Vec3::from(settings.sky);
    if !sky.is_finite() || sky.min_element() < 0.0 {
        return Err(Error::Input {
            path: input.to_path_buf(),
            message: format!("--sky {sky:?} is not a valid radiance"),
        });
    }
    let sky_map = match &settings.sky_map {
        Some(p) => Some(std::sync::Arc::new(
            crate::sky::EnvMap::load(p, settings.hemicube_resolution)
                .map_err(|message| Error::Input { path: p.clone(), message })?,
        )),
        None => None,
    };
    // The plan decides what emits and what runs; the stages follow it.
    let plan = plan::analyse(scene, settings);
    if !plan.emits {
        let dark_lights = match scene.lights.len() {
            0 => String::new(),
            n => format!(" ({n} KHR_lights_punctual light(s) have zero intensity)"),
        };
        return Err(nothing_to_bake(
            input,
            format!(
                "nothing in the scene emits light: no material has an emissive factor, no KHR_lights_punctual light shines and there is no --sky{dark_lights}"
            ),
        ));
    }
    let has_sky = sky.max_element() > 0.0 || sky_map.is_some();
    let lit = plan.lights.iter().sum::<usize>() > 0;
    Ok(Lighting { plan, sky, sky_map, has_sky, lit })
}

/// The BVH, the form-factor settings it implies, and the texels made ready for the gather (those
/// partly inside geometry relocated, those under another surface marked).
/// With `cached` (the cache's prepared texels), they are taken instead, with this bake's materials.
fn bvh(
    scene: &Scene,
    unwrap: &Unwrap,
    texels: &mut Texels,
    settings: &Settings,
    light: &Lighting,
    prepared: bool,
) -> (Tracer, FormFactorSettings) {
    let tracer = Tracer::build(scene);
    let mut ff = form_factor_settings(scene, settings);
    ff.sky = light.sky_map.clone();
    if !prepared {
        raster::prepare_for_gather(texels, scene, unwrap, &tracer, ff.offset);
    }
    (tracer, ff)
}

/// Whether the hemicube gather runs: it carries light from emissive surfaces and the sky, and every
/// bounce. With none of them (only punctual lights, on black surfaces) direct light is the whole
/// answer.
fn gathers(light: &Lighting, texels: &Texels, direct: &[Vec3]) -> bool {
    let emissive_texels = texels.elements.iter().any(|e| e.emission.max_element() > 0.0);
    let reflects = texels.elements.iter().any(|e| e.albedo.max_element() > 0.0);
    let directly_lit = direct.iter().any(|h| h.max_element() > 0.0);
    light.plan.gather && (emissive_texels || light.has_sky || (reflects && directly_lit))
}

/// The form-factor rows: every element's hemicube (or its interpolation), when there is a gather.
fn form_factors(
    caster: &formfactor::Caster,
    j: &formfactor::Judged,
    gather: bool,
    budget: Option<usize>,
    settings: &Settings,
    reuse: Option<&formfactor::Estimated>,
    obs: &dyn Observer,
) -> Result<(Rows, Option<formfactor::Stopped>), String> {
    let texels = caster.texels;
    if !gather {
        if settings.split.is_some() {
            return Err("no hemicube gather runs (see the plan): there is nothing to split".into());
        }
        return Ok((Rows::empty(texels.elements.len()), None));
    }
    obs.stage("form factors", texels.elements.len() as u64);
    let i = settings.interpolation_for(caster.unwrap.level);
    let interp = formfactor::Interpolate {
        threshold: i.spread,
        stride: i.stride,
        b0: &j.b0,
        sky: j.sky,
        map_scale: j.map_scale,
        reuse,
    };
    let interp = (i.spread > 0.0).then_some(&interp);
    formfactor::compute_split(caster, budget, interp, &|n| obs.advance(n), settings.split)
}

/// Irradiance from the sky at element `i`. A uniform sky of radiance L gives irradiance π·L through
/// the whole hemisphere, so π·L times the escaping fraction through the element's hemicube.
/// Through transmissive surfaces the sky is seen dimmed by their transmittance, per channel.
fn sky_incident(rows: &Rows, light: &Lighting, i: usize) -> Vec3 {
    match rows.sky.get(i) {
        Some(&l) if light.sky_map.is_some() => l * std::f32::consts::PI,
        _ => light.sky * (std::f32::consts::PI * (rows.escaped[i] + rows.escaped_through(i))),
    }
}

fn emitters_report(caster: &formfactor::Caster, gather: bool) -> crate::report::EmittersReport {
    if gather {
        crate::report::EmittersReport {
            sampled_patches: caster.emitters.patches,
            sampled_texels: caster.emitters.texels(),
            decision: caster.emitters.decision.clone(),
        }
    } else {
        crate::report::EmittersReport {
            decision: "no hemicube gather runs (see the plan): nothing to sample".into(),
            ..Default::default()
        }
    }
}

/// Warnings about the solve and the texels; returns which texels sample inside geometry (see
/// [`inside`]), which the lightmaps fill from their neighbours.
fn check_solution(solution: &Solution, texels: &Texels, rows: &Rows, warnings: &mut Vec<String>) -> Vec<bool> {
    if !solution.converged {
        warnings.push(format!(
            "the solve did not converge in {} sweeps ({}; estimated remaining error {:.3e}); values are finite but not final",
            solution.sweeps,
            solution.note.as_deref().unwrap_or("unknown reason"),
            solution.residual
        ));
    }
    if texels.relocated > 0 {
        warnings.push(format!(
            "{} texel(s) lie partly inside geometry (under a standing or touching object): each samples and counts only its visible part",
            texels.relocated
        ));
    }
    let invalid: Vec<bool> = rows.absorbed_unmapped.iter().zip(&rows.escaped).map(|(&f, &e)| inside(f, e)).collect();
    let n_invalid = invalid.iter().filter(|&&x| x).count();
    if n_invalid > 0 {
        warnings
            .push(format!("{n_invalid} texel(s) sample inside geometry; they are filled from their valid neighbours"));
    }
    invalid
}

/// Whether a texel whose hemicube lost `lost` to back faces and saw `escaped` of it leave the scene
/// samples inside geometry: most of it meets back faces and hardly any leaves. A texel that sees
/// the sky past backs (the ground outside a level's shell, whose walls face in) is outside
/// everything and keeps its own gather.
pub fn inside(lost: f32, escaped: f32) -> bool {
    lost > 0.5 && escaped < 0.01
}

/// One lightmap per atlas in the settings' units, and its file name in the output folder.
fn lightmaps(
    scene: &Scene,
    unwrap: &Unwrap,
    texels: &Texels,
    solution: &Solution,
    invalid: &[bool],
    settings: &Settings,
) -> (Vec<Lightmap>, Vec<String>) {
    let scale = (1.0 / settings.units.intensity()) as f32;
    let maps = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| {
            let mut lm = lightmap::build(ai, a, texels, &solution.irradiance, invalid, settings.dilate);
            if scale != 1.0 {
                lm.texels.iter_mut().flatten().for_each(|x| *x *= scale);
            }
            lm
        })
        .collect();
    let shared = settings.unwrap.atlas == unwrap::AtlasMode::Shared;
    let files = unwrap
        .atlases
        .iter()
        .enumerate()
        .map(|(ai, a)| match (shared, &a.materials[..]) {
            (false, [one]) => format!("lightmaps/{}.exr", scene.materials[*one].name),
            _ => format!("lightmaps/page_{ai}.exr"),
        })
        .collect();
    (maps, files)
}

/// Per atlas holding a material that gets one, the direction map ((d + 1) / 2 per texel, dilated
/// as the lightmap is) and its file name beside the lightmap's (`<x>.exr` → `<x>.dir.exr`).
fn direction_maps(
    unwrap: &Unwrap,
    texels: &Texels,
    directions: Option<&[Vec3]>,
    want_materials: &[bool],
    invalid: &[bool],
    lightmap_files: &[String],
    settings: &Settings,
) -> (Vec<Option<Lightmap>>, Vec<Option<String>>) {
    let Some(d) = directions else {
        return (vec![None; unwrap.atlases.len()], vec![None; unwrap.atlases.len()]);
    };
    let encoded: Vec<Vec3> = d.iter().map(|v| (*v + Vec3::ONE) * 0.5).collect();
    let mut maps = Vec::new();
    let mut files = Vec::new();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        if !a.materials.iter().any(|&m| want_materials[m]) {
            maps.push(None);
            files.push(None);
            continue;
        }
        let f = &lightmap_files[ai];
        maps.push(Some(lightmap::build(ai, a, texels, &encoded, invalid, settings.dilate)));
        files.push(Some(format!("{}.dir.exr", f.strip_suffix(".exr").unwrap_or(f))));
    }
    (maps, files)
}

/// One report per baked material, with its texel sums still zero (the audit adds them), and one
/// per lightmap page.
fn material_reports(scene: &Scene, unwrap: &Unwrap, lightmap_files: &[String]) -> MaterialReports {
    let sets = crate::export::lightmap_sets(scene, unwrap);
    let mut materials: Vec<(usize, MaterialReport)> = Vec::new();
    let mut pages = Vec::new();
    for (ai, a) in unwrap.atlases.iter().enumerate() {
        for (k, &mi) in a.materials.iter().enumerate() {
            let m = &scene.materials[mi];
            materials.push((
                mi,
                MaterialReport {
                    name: m.name.clone(),
                    gltf_index: m.gltf_index,
                    lightmap: lightmap_files[ai].clone(),
                    direction: None,
                    width: a.width,
                    height: a.height,
                    tex_coord: sets[mi],
                    kept_existing_uvs: a.kept_existing_uvs,
                    unwrap_note: a.note.clone(),
                    atlas: a.material_stats.get(k).cloned(),
                    texels: 0,
                    area: 0.0,
                    texel_sum: [0.0; 3],
                    energy: [0.0; 3],
                },
            ));
        }
        pages.push(crate::report::PageReport {
            lightmap: lightmap_files[ai].clone(),
            direction: None,
            width: a.width,
            height: a.height,
            materials: a.materials.iter().map(|&mi| scene.materials[mi].name.clone()).collect(),
            kept_existing_uvs: a.kept_existing_uvs,
            atlas: a.stats.clone(),
        });
    }
    materials.sort_by_key(|(mi, _)| *mi);
    let mut report_of = vec![usize::MAX; scene.materials.len()];
    for (k, (mi, _)) in materials.iter().enumerate() {
        report_of[*mi] = k;
    }
    MaterialReports { materials: materials.into_iter().map(|(_, m)| m).collect(), report_of, pages }
}

/// The material and page reports.
struct MaterialReports {
    /// One per baked material, in material order.
    materials: Vec<MaterialReport>,
    /// Scene material → its entry in `materials`.
    report_of: Vec<usize>,
    /// One per lightmap page.
    pages: Vec<crate::report::PageReport>,
}

/// What the energy audit reads.
struct AuditInputs<'a> {
    scene: &'a Scene,
    texels: &'a Texels,
    rows: &'a Rows,
    solution: &'a Solution,
    lightmaps: &'a [Lightmap],
    light: &'a Lighting,
    direct: &'a [Vec3],
    /// Scene material → its entry in the material reports.
    report_of: &'a [usize],
}

/// The energy audit: power in (emission, sky, punctual lights) against power out (absorbed,
/// escaped, absorbed on back faces) over the visible texels.
struct Audit {
    energy: Energy,
    /// Texels under another surface, left out.
    hidden: usize,
    /// Area-weighted share of hemicube rays that escape the scene.
    escaped_fraction: f64,
}

impl Audit {
    /// The audit, adding each material's texel count, area, texel sum and energy to `materials`
    /// (one per baked material, in material order).
    fn of(a: &AuditInputs, materials: &mut [MaterialReport]) -> Audit {
        let mut energy = Energy::default();
        let mut hidden = 0usize;
        let (mut esc_w, mut area_total) = (0.0f64, 0.0f64);
        let add = |acc: &mut [f64; 3], v: DVec3| {
            acc[0] += v.x;
            acc[1] += v.y;
            acc[2] += v.z;
        };
        let rows = a.rows;
        for (i, e) in a.texels.elements.iter().enumerate() {
            let area = e.area as f64;
            let h = a.solution.irradiance[i].as_dvec3();
            let b = a.solution.radiosity[i].as_dvec3();
            let m = &mut materials[a.report_of[a.scene.instances[e.instance as usize].material]];
            m.texels += 1;
            // What an image viewer sums: the texel as written (an invalid texel holds its
            // neighbours' fill there, not its own gather).
            let lm = &a.lightmaps[e.atlas as usize];
            add(&mut m.texel_sum, DVec3::from(lm.texels[(e.y * lm.width + e.x) as usize].map(f64::from)));
            if e.hidden {
                // Covered by another surface: what arrives there lands on the cover.
                hidden += 1;
                continue;
            }
            m.area += area;
            add(&mut m.energy, h * area);
            add(&mut energy.emitted, (e.emission * std::f32::consts::PI).as_dvec3() * area);
            let tau = a.texels.transmittance.get(i).copied().unwrap_or(Vec3::ZERO).as_dvec3();
            let sky = sky_incident(rows, a.light, i).as_dvec3();
            add(&mut energy.sky, sky * area);
            add(&mut energy.lights, a.direct[i].as_dvec3() * area);
            add(&mut energy.absorbed, ((Vec3::ONE - e.albedo).as_dvec3() - tau) * h * area);
            add(&mut energy.escaped, b * area * (rows.escaped[i] as f64 + rows.escaped_through(i).as_dvec3()));
            add(
                &mut energy.absorbed_back_faces,
                b * area * (rows.absorbed_unmapped[i] as f64 + rows.lost_through(i).as_dvec3()),
            );
            add(&mut energy.passed_on, tau * (sky + a.direct[i].as_dvec3()) * area);
            esc_w += rows.escaped[i] as f64 * area;
            area_total += area;
        }
        let sum3 = |x: [f64; 3]| x[0] + x[1] + x[2];
        let out =
            sum3(energy.absorbed) + sum3(energy.escaped) + sum3(energy.absorbed_back_faces) + sum3(energy.passed_on);
        let power_in = sum3(energy.emitted) + sum3(energy.sky) + sum3(energy.lights);
        energy.balance_error = (power_in - out).abs() / power_in.max(f64::MIN_POSITIVE);
        Audit { energy, hidden, escaped_fraction: esc_w / area_total.max(f64::MIN_POSITIVE) }
    }
}

/// Bytes per element held beside the kept rows while they are (the pass's own buffers, about 70
/// bytes; the solve's three f64 vectors, the Chebyshev semi-iteration's previous iterate among
/// them, and its f32 radiosity, 84; the lightmaps and the writer come after the rows are let go).
const ROWS_RESERVE: f64 = 160.0;

/// MiB held back besides [`ROWS_RESERVE`] for what grows after the rows are decided whatever the
/// scene: the code and libraries the later stages fault in, thread stacks, the allocator's slack.
/// The process's own resident pages vary by 0.3 MiB between identical bakes (the Cornell box's
/// load stage peaked at 5.95–6.21 MiB); without it, two of six bakes of the Cornell box under
/// `--max-memory 15` peaked 0.01–0.03 MiB over the limit.
const FIXED_RESERVE_MIB: f64 = 0.5;

/// Bytes the kept form-factor rows may take under a peak limit of `max_mib`: what is left after the
/// memory in use now, [`FIXED_RESERVE_MIB`] and [`ROWS_RESERVE`] per element.
fn rows_budget(max_mib: u64, elements: usize) -> usize {
    let now = crate::report::current_memory_mib().unwrap_or(0.0);
    let left = (max_mib as f64 - now - FIXED_RESERVE_MIB) * 1048576.0 - elements as f64 * ROWS_RESERVE;
    left.max(0.0) as usize
}

impl crate::report::RowsReport {
    fn new(rows: &Rows, elements: usize, settings: &Settings, level: bool, budget: Option<usize>) -> RowsReport {
        let mib = rows.bytes as f64 / 1048576.0;
        let cast = elements - rows.interpolated;
        let kept = cast - rows.recast;
        let mut decision = match settings.max_memory {
            _ if rows.rays == 0 => "no hemicube was cast".to_string(),
            Some(m) if rows.recast > 0 => format!(
                "{kept} of {cast} rows kept ({mib:.1} MiB, {:.1} MiB allowed under --max-memory {m}); {} cast again at every sweep",
                budget.unwrap_or(0) as f64 / 1048576.0,
                rows.recast
            ),
            _ => format!(
                "all {cast} rows kept: {mib:.1} MiB, {:.1} bytes per texel, {:.2} bytes per form factor",
                rows.bytes as f64 / elements.max(1) as f64,
                rows.bytes as f64 / rows.entries.max(1) as f64
            ),
        };
        if rows.rays > 0 && settings.max_memory.is_none() {
            let mib = |b: usize| b as f64 / 1048576.0;
            decision += &if rows.decoded > 0 {
                format!("; decoded for the sweeps ({:.1} MiB more)", mib(rows.decoded))
            } else {
                format!(
                    "; read encoded at every sweep (decoded they would take {:.1} MiB, over the {:.0} MiB a bake decodes)",
                    mib(rows.decoded_size()),
                    mib(settings.decoded_rows_max)
                )
            };
        }
        if rows.emitter_recast > 0 {
            decision +=
                &format!("; {} texels' rows to the sampled emitters sampled again at every sweep", rows.emitter_recast);
        }
        let i = settings.interpolation_for(level);
        if i.spread > 0.0 && rows.rays > 0 {
            decision += &format!(
                "; {} of {elements} texels ({:.0} %) interpolated from their neighbours' hemicubes (--interpolate {} --interpolate-stride {})",
                rows.interpolated,
                100.0 * rows.interpolated as f64 / elements.max(1) as f64,
                i.spread,
                i.stride
            );
        }
        RowsReport {
            kept,
            recast: rows.recast,
            interpolated: rows.interpolated,
            mib,
            decoded_mib: (rows.decoded > 0).then(|| rows.decoded as f64 / 1048576.0),
            budget_mib: budget.map(|b| b as f64 / 1048576.0),
            decision,
        }
    }
}

fn out_err(out: &Path, message: String) -> Error {
    Error::Output { path: out.to_path_buf(), message }
}

/// Shard `index` of `count` of round `round` of a bake of `input` split across machines: the
/// front half (load, unwrap, texels, BVH, the same on every machine), then its share of the
/// round's hemicubes, written into `out/shards/` (see [`mod@crate::shard`]); nothing else of `out` is
/// touched. The rounds before must be there.
pub fn shard(
    input: &Path,
    out: &Path,
    settings: &Settings,
    obs: &dyn Observer,
) -> Result<crate::shard::ShardReport, Error> {
    if !matches!(settings.split, Some(formfactor::Split::Shard { .. })) {
        return Err(out_err(out, "a shard run needs --shard I/N".into()));
    }
    let dir = output_folder(input, out)?.join(crate::shard::DIR);
    std::fs::create_dir_all(&dir).map_err(|e| out_err(&dir, format!("cannot create: {e}")))?;
    match bake_stages(input, settings, obs, false, None, Some(&dir))? {
        Stages::Shard(r) => Ok(r),
        Stages::Baked(_) => unreachable!("a shard run stops after its rows"),
    }
}

/// `out` made absolute, where the input can be read and does not lie inside it.
fn output_folder(input: &Path, out: &Path) -> Result<PathBuf, Error> {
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

/// Bakes `input` and writes the result into the folder `out`, replacing it only once everything
/// has been written (a failed or interrupted bake leaves an existing `out` as it was).
pub fn bake(input: &Path, out: &Path, settings: &Settings) -> Result<Report, Error> {
    bake_with(input, out, settings, &())
}

/// [`bake`], reporting the plan and each stage to `obs`.
pub fn bake_with(input: &Path, out: &Path, settings: &Settings, obs: &dyn Observer) -> Result<Report, Error> {
    let out_abs = output_folder(input, out)?;
    if let crate::cache::Location::Dir(d) = &settings.cache {
        let d = absolute(d);
        if d.starts_with(&out_abs) || out_abs.starts_with(&d) {
            let why = "--cache must lie outside the output folder (its default, OUT/.cache, moves with the output)";
            return Err(out_err(out, format!("{why}; {} does not", d.display())));
        }
    }
    let parent = out_abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&parent).map_err(|e| out_err(out, format!("cannot create {}: {e}", parent.display())))?;
    let name = out_abs.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "baked".into());
    tidy_after_killed_bakes(&parent, &name, &out_abs);
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    // The cache is read from the output folder (or `--cache DIR`) and written into the new one as
    // the bake goes (or beside DIR), moved into place with it.
    let cache_io = match &settings.cache {
        crate::cache::Location::Beside => Some(CacheIo { read: out_abs.join(".cache"), write: tmp.join(".cache") }),
        crate::cache::Location::Dir(d) => {
            let d = absolute(d);
            if let (Some(p), Some(n)) = (d.parent(), d.file_name()) {
                tidy_after_killed_bakes(p, &n.to_string_lossy(), &d);
            }
            Some(CacheIo { read: d.clone(), write: sibling(&d, "tmp") })
        }
        crate::cache::Location::Off => None,
    };
    let fail = |e: Error| {
        let _ = std::fs::remove_dir_all(&tmp);
        if let Some(io) = &cache_io {
            let _ = std::fs::remove_dir_all(&io.write);
        }
        e
    };
    let shards = settings.split.map(|_| out_abs.join(crate::shard::DIR));
    let mut baked =
        bake_stages(input, settings, obs, false, cache_io.as_ref(), shards.as_deref()).map_err(fail)?.baked();
    // Writing reads the lightmaps, the scene and its BVH: the rows and the per-texel solution are
    // let go first, so the pictures and encoders do not add to the solve's peak.
    baked.release_solve_data();
    crate::report::return_free_memory();
    obs.stage("write", 0);
    let t = Instant::now();
    if let Err(m) = write_all(&mut baked, &tmp, settings, t) {
        return Err(fail(out_err(out, m)));
    }
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if let Err(e) = swap_into_place(&tmp, &out_abs, &old) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(fail(out_err(out, format!("cannot move the bake into place: {e}"))));
    }
    if let (crate::cache::Location::Dir(d), Some(io)) = (&settings.cache, &cache_io) {
        finish_cache(io, &absolute(d), true).map_err(|m| out_err(d, m))?;
    }
    Ok(baked.report)
}

/// Moves the finished folder `tmp` to `out`. Where `out` exists, Linux swaps the two in one step
/// (renameat2 with RENAME_EXCHANGE), so `out` is at every moment either the old bake or the new one,
/// whenever the process is killed; elsewhere the old folder is first renamed to `old`, which a later
/// bake puts back if the process died in between.
fn swap_into_place(tmp: &Path, out: &Path, old: &Path) -> std::io::Result<()> {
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
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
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
fn tidy_after_killed_bakes(parent: &Path, name: &str, out: &Path) {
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

fn absolute(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    // Resolve what exists (symlinks, ..) so the input-inside-output check cannot be fooled.
    std::fs::canonicalize(&abs).unwrap_or(abs)
}

fn write_all(baked: &mut Baked, dir: &Path, settings: &Settings, t: Instant) -> Result<(), String> {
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
            directions.par_iter().try_for_each(|(lm, file)| lightmap::write_exr_half(lm, &dir.join(file)))
        },
        || {
            let tp = Instant::now();
            (write_pictures(baked, dir, settings), tp.elapsed().as_secs_f64())
        },
    );
    written?;
    let pictures = pictures?;
    if settings.web {
        baked.report.web = Some(write_web(baked, dir, &stem, settings.glb)?);
    }
    baked.report.pictures = Some(pictures);
    baked.report.timings.preview = preview_time;
    baked.report.timings.write = t.elapsed().as_secs_f64();
    baked.report.peak_memory_mib = crate::report::peak_memory_mib();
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
fn write_web(baked: &Baked, dir: &Path, stem: &str, glb: bool) -> Result<crate::report::WebReport, String> {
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
fn write_pictures(baked: &Baked, dir: &Path, settings: &Settings) -> Result<crate::report::Pictures, String> {
    use crate::report::{PreviewReport, SheetReport};
    let preview = if settings.preview {
        let (view, picture) = baked.preview(settings);
        let img = picture.to_image();
        let mean_value = img.as_raw().iter().map(|&b| b as f64).sum::<f64>() / img.as_raw().len().max(1) as f64;
        img.save(dir.join("preview.png")).map_err(|e| format!("cannot write preview.png: {e}"))?;
        Some(PreviewReport { file: "preview.png".into(), view, exposure: picture.exposure, mean_value })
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
