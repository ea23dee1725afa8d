//! The whole bake: the stages of the crate's pipeline table in order ([`bake_stages`]), each a
//! function from plain data to plain data, and the output folder written beside and moved into
//! place.
//!
//! | file | what it holds |
//! |---|---|
//! | `mod.rs` | the entry points and the stage calls |
//! | `stages.rs` | the stages up to the solve: what each reads, runs and returns |
//! | `maps.rs` | the stages after the solve: the light groups' and direction gathers, the images |
//! | `memo.rs` | the bake cache and a split bake's shards, opened, read and written for a bake |
//! | `audit.rs` | the energy audit |
//! | `summary.rs` | `report.json`'s assembly from what the stages returned |
//! | `output.rs` | the output folder: its checks, the atomic swap, the tidying after killed bakes, the files |

mod audit;
mod maps;
mod memo;
mod output;
mod stages;
mod summary;

use crate::error::Error;
use crate::formfactor::Rows;
use crate::lightmap::Lightmap;
use crate::plan::Plan;
use crate::raster::Texels;
use crate::report::{Report, StagePeaks, Timings};
use crate::scene::Scene;
use crate::settings::Settings;
use crate::solve::Solution;
use crate::trace::Tracer;
use crate::unwrap::Unwrap;
use glam::Vec3;
use memo::CacheIo;
use std::path::Path;
use std::time::Instant;

pub use maps::filled_texels;
pub use stages::{form_factor_settings, load_scene, load_scene_for, load_scene_with};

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
    /// Per atlas, its shadow mask (RGBA8, a channel per light baked `indirect`, see
    /// [`crate::lights::shadowmask`]), with `--shadowmask`.
    pub shadowmasks: Vec<Option<image::RgbaImage>>,
    /// Per atlas, its shadow mask's file, where it has one.
    pub shadowmask_files: Vec<Option<String>>,
    /// Per element, d (zero for elements of materials without a direction map); empty when no
    /// material gets one.
    pub direction: Vec<Vec3>,
    /// With [`Settings::direction_study`], what each direction encoding loses, per tilt.
    pub direction_study: Vec<crate::direction::Study>,
    /// The irradiance probes, where any were asked for (written to `probes.json`).
    pub probes: Option<crate::probes::ProbeSet>,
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
        output::preview(self, settings)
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
    let Some((io, dir)) = memo::own_cache(settings) else {
        return bake_stages(input, settings, obs, true, None, None).map(Stages::baked);
    };
    let baked = bake_stages(input, settings, obs, true, Some(&io), None).map(Stages::baked);
    memo::finish_cache(&io, &dir, baked.is_ok()).map_err(|m| output::out_err(&dir, m))?;
    baked
}

/// Bakes `input` and writes the result into the folder `out`, replacing it only once everything
/// has been written (a failed or interrupted bake leaves an existing `out` as it was).
pub fn bake(input: &Path, out: &Path, settings: &Settings) -> Result<Report, Error> {
    bake_with(input, out, settings, &())
}

/// [`bake`], reporting the plan and each stage to `obs`.
pub fn bake_with(input: &Path, out: &Path, settings: &Settings, obs: &dyn Observer) -> Result<Report, Error> {
    let folder = output::Folder::prepare(input, out, settings)?;
    let cache_io = memo::io(settings, &folder);
    let fail = |e: Error| {
        folder.discard();
        if let Some(io) = &cache_io {
            let _ = std::fs::remove_dir_all(&io.write);
        }
        e
    };
    let shards = settings.split.map(|_| folder.out_abs.join(crate::shard::DIR));
    let mut baked =
        bake_stages(input, settings, obs, false, cache_io.as_ref(), shards.as_deref()).map_err(fail)?.baked();
    // Writing reads the lightmaps, the scene and its BVH: the rows and the per-texel solution are
    // let go first, so the pictures and encoders do not add to the solve's peak.
    baked.release_solve_data();
    crate::memory::return_free_memory();
    obs.stage("write", 0);
    output::write_all(&mut baked, &folder.tmp, settings, Instant::now()).map_err(|m| fail(output::out_err(out, m)))?;
    folder.swap_in().map_err(fail)?;
    if let (crate::cache::Location::Dir(d), Some(io)) = (&settings.cache, &cache_io) {
        memo::finish_cache(io, &output::absolute(d), true).map_err(|m| output::out_err(d, m))?;
    }
    Ok(baked.report)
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
    if !matches!(settings.split, Some(crate::formfactor::Split::Shard { .. })) {
        return Err(output::out_err(out, "a shard run needs --shard I/N".into()));
    }
    match split_run(input, out, settings, obs)? {
        Stages::Shard(r) => Ok(r),
        _ => unreachable!("a shard run stops after its rows"),
    }
}

/// The first job of a bake split across machines: the front half (load, unwrap, texels, BVH)
/// once, its unwrap and prepared texels written into `out/shards/geometry/` for every shard and
/// the merge to read instead of unwrapping again (see [`mod@crate::shard`]); nothing else of `out`
/// is touched.
pub fn prepare(
    input: &Path,
    out: &Path,
    settings: &Settings,
    obs: &dyn Observer,
) -> Result<crate::shard::PrepareReport, Error> {
    let settings = Settings { split: Some(crate::formfactor::Split::Prepare), ..settings.clone() };
    match split_run(input, out, &settings, obs)? {
        Stages::Prepared(r) => Ok(r),
        _ => unreachable!("the prepare job stops after the front half"),
    }
}

/// A shard's or the prepare job's run, into `out/shards/` (created).
fn split_run(input: &Path, out: &Path, settings: &Settings, obs: &dyn Observer) -> Result<Stages, Error> {
    let dir = output::output_folder(input, out)?.join(crate::shard::DIR);
    std::fs::create_dir_all(&dir).map_err(|e| output::out_err(&dir, format!("cannot create: {e}")))?;
    bake_stages(input, settings, obs, false, None, Some(&dir))
}

/// What every stage is told: the input, the settings, and who watches.
struct Run<'a> {
    input: &'a Path,
    settings: &'a Settings,
    obs: &'a dyn Observer,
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
    let (run, mut clock) = (Run { input, settings, obs }, Clock::start());
    let (scene, modes) = stages::light_modes(stages::load(&run)?, &run)?;
    clock.lap(Lap::Load);
    let mut light = stages::lighting(&scene, &run, modes)?;
    // Reading the cache counts as the unwrap's time: on a hit it is what the unwrap becomes.
    clock.restart();
    let mut cache = memo::open(&scene, input, settings, cache_io, shards)?;
    let wanted = stages::plan_the_rest(&scene, settings, &mut light, cache.as_ref(), cache_io);
    obs.plan(&light.plan);
    let (unwrap, cached) = stages::unwrap(&scene, &run, cache.as_mut())?;
    clock.lap(Lap::Unwrap);
    let (mut texels, prepared) = stages::texels(&scene, &unwrap, cached, &run, cache.as_mut());
    clock.lap(Lap::Texels);
    stages::something_emits(&light, &texels, input)?;
    let (tracer, ff) = stages::bvh(&scene, &unwrap, &mut texels, &run, &light, prepared, cache.as_mut());
    clock.lap(Lap::Bvh);
    if let Some(r) = memo::write_prepared(settings, shards, cache.as_ref(), (&unwrap, &texels), input, &clock)? {
        return Ok(Stages::Prepared(r));
    }
    let lit = stages::direct_light(&scene, &light, &texels, (&tracer, &ff), obs);
    let (direct, shadow_rays) = (&lit.total[..], lit.rays);
    clock.lap(Lap::Lights);
    let gather = stages::gathers(&light, &texels, direct);
    let writer = memo::writer_for_the_pass(cache.as_mut(), gather);
    let cubes = stages::Cubes::new(settings, &texels, &unwrap, (gather, light.has_sky));
    let caster = stages::caster(&scene, &texels, &unwrap, &tracer, &cubes, &ff, cache.as_ref());
    let pass = stages::form_factors(&caster, &light, direct, gather, cache.as_ref(), &run, shards)?;
    let front = (&unwrap, &texels);
    if let Some(shard) = memo::write_shard(&pass, shards, cache.as_ref(), settings, front, input, &mut clock)? {
        return Ok(Stages::Shard(shard));
    }
    let cached_rows = memo::write_rows(cache.as_ref(), writer, &pass, texels.elements.len(), input);
    clock.lap(Lap::FormFactors);
    // The pass's own buffers are gone: their pages go back before the solve allocates its vectors.
    crate::memory::return_free_memory();
    let (mut rows, budget) = (pass.rows, pass.budget);
    clock.restart();
    let solution = stages::solve(&caster, &mut rows, &light, direct, gather, settings, obs);
    clock.lap(Lap::Solve);
    let sources = maps::with_rows(|rows| maps::Sources {
        scene: &scene,
        texels: &texels,
        rows,
        light: &light,
        caster: &caster,
        gather,
        lit: &lit,
    });
    let (group_irradiance, directions, probes) = {
        let s = sources(&rows);
        let g = maps::light_groups(&s, wanted.groups, &solution, obs);
        clock.lap(Lap::LightGroups);
        let d = maps::directions(&s, &solution, &wanted.directions, settings, obs);
        clock.lap(Lap::Directions);
        (g, d, maps::probes(&s, &solution, settings, obs))
    };
    let emitters = stages::emitters_report(&caster, gather);
    if !keep_rows {
        rows.release_rows();
        crate::memory::return_free_memory();
    }
    let sources = sources(&rows);
    let maps = maps::maps(&sources, &solution, group_irradiance, &directions, &wanted.directions, settings);
    let wanted = &wanted.directions;
    let inputs = summary::Inputs {
        run: &run,
        sources: &sources,
        solution: &solution,
        maps: &maps,
        directions: &directions,
        wanted,
        budget,
    };
    let measured = summary::Measured { cache: cached_rows, emitters, shadow_rays, clock };
    let mut report = summary::report(&inputs, measured);
    let probes = probes.map(|(set, r)| {
        report.probes = Some(r);
        set
    });
    let front = maps::Front { scene, unwrap, texels, tracer, light, ff };
    Ok(Stages::Baked(Box::new(maps::baked(front, rows, solution, maps, directions, report, probes))))
}

/// What [`bake_stages`] ends with: a bake, or a shard's rows written.
enum Stages {
    Baked(Box<Baked>),
    Shard(crate::shard::ShardReport),
    Prepared(crate::shard::PrepareReport),
}

impl Stages {
    fn baked(self) -> Baked {
        match self {
            Stages::Baked(b) => *b,
            _ => unreachable!("only a shard run or the prepare job stops before the solve"),
        }
    }
}

/// The stages [`Clock`] times, in the order they run.
#[derive(Clone, Copy)]
enum Lap {
    Load,
    Unwrap,
    Texels,
    Bvh,
    Lights,
    FormFactors,
    Solve,
    LightGroups,
    Directions,
}

/// Each stage's time and the peak memory after it.
struct Clock {
    since: Instant,
    timings: Timings,
    peaks: StagePeaks,
}

impl Clock {
    fn start() -> Clock {
        Clock { since: Instant::now(), timings: Timings::default(), peaks: Default::default() }
    }

    /// Books the seconds since the last lap (or restart) and the peak memory so far to `stage`;
    /// starts the next lap.
    fn lap(&mut self, stage: Lap) {
        let secs = self.since.elapsed().as_secs_f64();
        self.since = Instant::now();
        let peak = crate::memory::peak_memory_mib();
        let (t, p) = match stage {
            Lap::Load => (&mut self.timings.load, &mut self.peaks.load),
            Lap::Unwrap => (&mut self.timings.unwrap, &mut self.peaks.unwrap),
            Lap::Texels => (&mut self.timings.texels, &mut self.peaks.texels),
            Lap::Bvh => (&mut self.timings.bvh, &mut self.peaks.bvh),
            Lap::Lights => (&mut self.timings.lights, &mut self.peaks.lights),
            Lap::FormFactors => (&mut self.timings.form_factors, &mut self.peaks.form_factors),
            Lap::Solve => (&mut self.timings.solve, &mut self.peaks.solve),
            Lap::LightGroups => (&mut self.timings.light_groups, &mut self.peaks.light_groups),
            Lap::Directions => (&mut self.timings.directions, &mut self.peaks.directions),
        };
        (*t, *p) = (secs, peak);
    }

    /// Starts the next lap without counting the time since the last one.
    fn restart(&mut self) {
        self.since = Instant::now();
    }
}
