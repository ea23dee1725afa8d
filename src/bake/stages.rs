//! Each stage's glue, from loading to the solve: what it reads, what it runs, what it hands on.

use super::memo::CacheState;
use super::{Observer, Run};
use crate::error::Error;
use crate::formfactor::{self, FormFactorSettings, Rows};
use crate::hemicube::Hemicube;
use crate::lights;
use crate::plan::{self, Plan};
use crate::raster::{self, Texels};
use crate::scene::{self, Scene};
use crate::settings::{EmitterSampling, LightBake, Settings};
use crate::solve::{self, Solution};
use crate::trace::Tracer;
use crate::unwrap::{self, Unwrap};
use glam::Vec3;
use std::path::Path;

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

pub(super) fn nothing_to_bake(input: &Path, message: String) -> Error {
    Error::NothingToBake { path: input.to_path_buf(), message }
}

/// What lights the scene, once loaded: the sky, and the plan of what emits and what runs.
pub(super) struct Lighting {
    /// What the scene calls for.
    pub(super) plan: Plan,
    /// The uniform sky.
    pub(super) sky: Vec3,
    /// The sky map, where there is one.
    pub(super) sky_map: Option<std::sync::Arc<crate::sky::EnvMap>>,
    /// Some sky shines.
    pub(super) has_sky: bool,
    /// Some punctual light shines.
    pub(super) lit: bool,
    /// How each light is baked.
    pub(super) modes: LightModes,
}

/// The plan and the sky for `scene`, or why there is nothing to bake.
pub(super) fn lighting(scene: &Scene, run: &Run, modes: LightModes) -> Result<Lighting, Error> {
    let (input, settings) = (run.input, run.settings);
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
        let left_out = modes.all.len() - scene.lights.len();
        let dark_lights = match (scene.lights.len(), left_out) {
            (0, 0) => String::new(),
            (0, n) => format!(" ({n} KHR_lights_punctual light(s) baked \"none\": the engine draws them)"),
            (n, _) => format!(" ({n} KHR_lights_punctual light(s) have zero intensity)"),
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
    Ok(Lighting { plan, sky, sky_map, has_sky, lit, modes })
}

/// How each light is baked (see [`lights::bake_modes`]): the lights baked `none` leave the scene
/// the stages see; every light keeps its line in the plan and the report.
pub(super) struct LightModes {
    /// Every light of the file, as placed.
    pub(super) all: Vec<lights::LightMode>,
}

impl LightModes {
    /// Per light the stages see (`scene.lights` after those baked `none` left), its bake.
    pub(super) fn bake(&self) -> Vec<LightBake> {
        self.all.iter().map(|m| m.bake).filter(|b| *b != LightBake::None).collect()
    }

    /// The lights that take a shadow-mask channel, in channel order.
    pub(super) fn shadowmask_lights<'a>(&self, scene: &'a Scene) -> Vec<&'a scene::PunctualLight> {
        let baked = self.all.iter().filter(|m| m.bake != LightBake::None);
        baked.zip(&scene.lights).filter(|(m, _)| m.shadowmask_channel.is_some()).map(|(_, l)| l).collect()
    }

    /// The lights whose direct light the lightmaps hold.
    pub(super) fn written(&self, scene: &Scene) -> Vec<scene::PunctualLight> {
        scene.lights.iter().zip(self.bake()).filter(|(_, b)| *b == LightBake::All).map(|(l, _)| l.clone()).collect()
    }
}

/// Each light's bake mode; the scene without the lights baked `none`.
pub(super) fn light_modes(mut scene: Scene, run: &Run) -> Result<(Scene, LightModes), Error> {
    let s = run.settings;
    let all = lights::bake_modes(&scene, s.lights_bake, s.shadowmask)
        .map_err(|message| Error::Input { path: run.input.to_path_buf(), message })?;
    let mut kept = all.iter().map(|m| m.bake != LightBake::None);
    scene.lights.retain(|_| kept.next().unwrap_or(true));
    Ok((scene, LightModes { all }))
}

/// Loads the scene, decoding normal maps where the preview shades with direction maps.
pub(super) fn load(run: &Run) -> Result<Scene, Error> {
    run.obs.stage("load", 0);
    load_scene_for(run.input, run.settings)
}

/// The scene as a bake with `settings` sees it: read ([`load_scene_with`]) and cut along its
/// contacts ([`crate::cut`]).
pub fn load_scene_for(path: &Path, settings: &Settings) -> Result<Scene, Error> {
    let mut scene = load_scene_with(path, settings.shades_normal_maps())?;
    crate::cut::cut_contacts(&mut scene, &settings.unwrap);
    Ok(scene)
}

/// What the later stages make besides the lightmaps, as the plan says.
pub(super) struct Wanted {
    /// With `--light-groups`, the groups.
    pub(super) groups: Option<Vec<crate::groups::Group>>,
    /// Per scene material, whether it gets a direction map.
    pub(super) directions: Vec<bool>,
}

/// The plan's lines that need the cache opened: the cache's, the light groups' and the direction
/// maps'; returns what they decided.
pub(super) fn plan_the_rest(
    scene: &Scene,
    settings: &Settings,
    light: &mut Lighting,
    cache: Option<&CacheState>,
    io: Option<&super::memo::CacheIo>,
) -> Wanted {
    if !light.modes.all.is_empty() {
        light.plan.effects.push(lights::plan_effect(&light.modes.all));
    }
    if let (Some(c), Some(io)) = (cache, io) {
        light.plan.effects.push(crate::cache::plan_effect(c.opened.state, &c.opened.why, &io.read));
    }
    let groups = settings.light_groups.then(|| crate::groups::groups(scene, light.has_sky));
    light.plan.effects.push(crate::groups::plan_effect(groups.as_deref()));
    let directions = crate::direction::wanted(scene, settings.directional);
    light.plan.effects.push(crate::direction::plan_effect(scene, settings.directional, &directions));
    light.plan.effects.push(crate::probes::plan_effect(settings.probes, crate::probes::probe_nodes(scene).len()));
    Wanted { groups, directions }
}

/// Lightmap UVs: the cache's, with its texels, on a hit; otherwise the unwrap's.
pub(super) fn unwrap(
    scene: &Scene,
    run: &Run,
    cache: Option<&mut CacheState>,
) -> Result<(Unwrap, Option<Texels>), Error> {
    run.obs.stage("unwrap", 0);
    if let Some(g) = cache.and_then(|c| c.opened.geometry.take()) {
        return Ok((g.unwrap, Some(g.texels)));
    }
    let unwrap = unwrap::unwrap(scene, &run.settings.unwrap)
        .map_err(|m| Error::Input { path: run.input.to_path_buf(), message: m })?;
    Ok((unwrap, None))
}

/// The texels: the cache's, prepared for the gather, taking this bake's materials where their
/// surfaces were read (and `true`: prepared); otherwise the unwrap rasterized.
pub(super) fn texels(
    scene: &Scene,
    unwrap: &Unwrap,
    cached: Option<Texels>,
    run: &Run,
    cache: Option<&mut CacheState>,
) -> (Texels, bool) {
    run.obs.stage("texels", 0);
    let resampled = cached.and_then(|mut t| raster::resample(&mut t, scene, unwrap).then_some(t));
    let (texels, prepared) = match resampled {
        Some(t) => (t, true),
        None => {
            if let Some(c) = cache.filter(|c| c.opened.state == "hit") {
                // The cache's texels are not this unwrap's: nothing in it can be trusted.
                c.opened = crate::cache::Opened::miss("its texels do not match its unwrap (corrupt); rebuilt".into());
            }
            (raster::build(scene, unwrap, run.settings.patch_size), false)
        }
    };
    if texels.elements.len() >= crate::memory::LARGE_BAKE_TEXELS {
        crate::memory::large_buffers_to_system();
    }
    (texels, prepared)
}

/// Nothing to bake where no sky, no punctual light and no emissive texel shines.
pub(super) fn something_emits(light: &Lighting, texels: &Texels, input: &Path) -> Result<(), Error> {
    if !light.has_sky && !light.lit && !texels.elements.iter().any(|e| e.emission.max_element() > 0.0) {
        let why = "the emissive surfaces cover no lightmap texel (all-black emissive texture or zero area)";
        return Err(nothing_to_bake(input, why.into()));
    }
    Ok(())
}

/// The BVH, the form-factor settings it implies, and the texels made ready for the gather (those
/// partly inside geometry relocated, those under another surface marked).
/// Texels the cache `prepared` stay as they are; the cache, where one is written, gets the
/// unwrap and the texels.
pub(super) fn bvh(
    scene: &Scene,
    unwrap: &Unwrap,
    texels: &mut Texels,
    run: &Run,
    light: &Lighting,
    prepared: bool,
    cache: Option<&mut CacheState>,
) -> (Tracer, FormFactorSettings) {
    run.obs.stage("bvh", 0);
    let tracer = Tracer::build(scene);
    let mut ff = form_factor_settings(scene, run.settings);
    ff.sky = light.sky_map.clone();
    if !prepared {
        raster::prepare_for_gather(texels, scene, unwrap, &tracer, ff.offset);
    }
    if let Some(c) = cache {
        c.write_geometry(unwrap, texels);
    }
    if run.settings.split.is_none() {
        // Written into the cache (a shard writes its geometry when its pass is done).
        texels.samples = Vec::new();
    }
    (tracer, ff)
}

/// Direct light from the punctual lights, the part of lights baked `indirect` apart.
pub(super) fn direct_light(
    scene: &Scene,
    light: &Lighting,
    texels: &Texels,
    (tracer, ff): (&Tracer, &FormFactorSettings),
    obs: &dyn Observer,
) -> lights::Direct {
    if !scene.lights.is_empty() {
        obs.stage("lights", 0);
    }
    lights::direct_by_mode(&scene.lights, &light.modes.bake(), texels, tracer, ff.offset)
}

/// Whether the hemicube gather runs: it carries light from emissive surfaces and the sky, and every
/// bounce. With none of them (only punctual lights, on black surfaces) direct light is the whole
/// answer.
pub(super) fn gathers(light: &Lighting, texels: &Texels, direct: &[Vec3]) -> bool {
    let emissive_texels = texels.elements.iter().any(|e| e.emission.max_element() > 0.0);
    let reflects = texels.elements.iter().any(|e| e.albedo.max_element() > 0.0);
    let directly_lit = direct.iter().any(|h| h.max_element() > 0.0);
    light.plan.gather && (emissive_texels || light.has_sky || (reflects && directly_lit))
}

/// The hemicubes a bake casts: the gathering one, and where interpolation's refinement casts
/// another, that one with the first lattice's texels (which keep the gathering one).
pub(super) struct Cubes {
    cube: Hemicube,
    refine: Option<(Hemicube, Vec<bool>)>,
    /// Where the sky's slivers are looked for (an outline to cast them with, a first lattice to
    /// decide them by; [`Settings::sky_slivers`]): the first lattice's texels and its stride.
    slivers: Option<(Vec<bool>, u32)>,
}

impl Cubes {
    /// The hemicubes of a scene's texels; a bake without a gather casts none.
    /// Under a sky (`sky`) both resolve the sky's outline ([`Settings::sky_outline`]).
    pub(super) fn new(settings: &Settings, texels: &Texels, unwrap: &Unwrap, (gather, sky): (bool, bool)) -> Cubes {
        let outline = if sky { settings.sky_outline } else { 0 };
        let cube = Hemicube::new(if gather { settings.hemicube_for(unwrap.level) } else { 2 }).with_outline(outline);
        let refine = Hemicube::new(settings.refine_hemicube_for(unwrap.level));
        let interpolation = settings.interpolation_for(unwrap.level);
        let rounds = gather && interpolation.spread > 0.0;
        let with_slivers = rounds && settings.sky_slivers && cube.outline.is_some();
        // The first lattice, once: the refinement's hemicube and the slivers both read it.
        let with_refine = rounds && refine.resolution != cube.resolution;
        let first =
            (with_refine || with_slivers).then(|| formfactor::first_round(texels, unwrap, interpolation.stride));
        // The outline's parts and neighbours only for a refinement that casts.
        let refine = with_refine.then(|| (refine.with_outline(outline), first.clone().unwrap_or_default()));
        let slivers = with_slivers.then(|| (first.unwrap_or_default(), interpolation.stride));
        Cubes { cube, refine, slivers }
    }
}

/// The form-factor pass's caster over the texels, reading rows from the cache where it is open.
pub(super) fn caster<'a>(
    scene: &'a Scene,
    texels: &'a Texels,
    unwrap: &'a Unwrap,
    tracer: &'a Tracer,
    cubes: &'a Cubes,
    ff: &'a FormFactorSettings,
    cache: Option<&'a CacheState>,
) -> formfactor::Caster<'a> {
    let mut caster = formfactor::Caster::new(scene, texels, unwrap, tracer, &cubes.cube, ff);
    caster.refine = cubes.refine.as_ref().map(|(cube, first)| (cube, &first[..]));
    if let Some(c) = cache.filter(|c| c.opened.state != "off") {
        caster.memo = Some(&c.opened.memo);
    }
    caster.slivers = cubes
        .slivers
        .as_ref()
        .map(|(first, stride)| std::sync::Arc::new(formfactor::Slivers::new(first.clone(), *stride)));
    caster
}

/// What the form-factor pass returns.
pub(super) struct Pass {
    /// The rows.
    pub(super) rows: Rows,
    /// Where a shard's pass stopped.
    pub(super) stopped: Option<formfactor::Stopped>,
    /// The judged light's hash ([`crate::shard::lighting`]).
    pub(super) lighting: String,
    /// Whether interpolation's estimate was read from the cache.
    pub(super) reused: bool,
    /// Bytes the rows were allowed under `--max-memory`.
    pub(super) budget: Option<usize>,
}

/// The form-factor pass: every element's hemicube (or its interpolation) under the light
/// interpolation judges, reading interpolation's estimate from the cache where it was made under
/// the same judged light; a split bake's shards must all have been cast under it.
pub(super) fn form_factors(
    caster: &formfactor::Caster,
    light: &Lighting,
    direct: &[Vec3],
    gather: bool,
    cache: Option<&CacheState>,
    run: &Run,
    shards: Option<&Path>,
) -> Result<Pass, Error> {
    let settings = run.settings;
    let budget = settings.max_memory.map(|m| rows_budget(m, caster.texels.elements.len()));
    // The light interpolation judges by, once: the pass reads it, its hash keys the estimate.
    let judged = formfactor::judged(caster.texels, direct, Vec3::from(settings.sky), light.sky_map.as_deref());
    let lighting = crate::shard::lighting(&judged, settings, caster.unwrap.level);
    if let (Some((theirs, first)), Some(_)) = (cache.and_then(|c| c.lighting.as_ref()), settings.split) {
        if *theirs != lighting {
            let why = "was cast under other light or interpolation settings than this run";
            return Err(Error::Input { path: first.into(), message: why.into() });
        }
    }
    // The estimate the cache holds serves a bake of the same judged light (not a shard's: its
    // rounds replay what earlier shards cast).
    let reuse = cache
        .and_then(|c| c.opened.estimate.as_ref())
        .filter(|(l, _)| *l == lighting && settings.split.is_none())
        .map(|(_, e)| e);
    let (rows, stopped) = cast(caster, &judged, gather, budget, settings, reuse, run.obs)
        .map_err(|message| Error::Input { path: shards.unwrap_or(run.input).to_path_buf(), message })?;
    Ok(Pass { rows, stopped, lighting, reused: reuse.is_some(), budget })
}

/// The form-factor rows: every element's hemicube (or its interpolation), when there is a gather.
pub(super) fn cast(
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

/// The solve (from the rows decoded for the sweeps where they fit, not under `--max-memory`: its
/// budget went to keeping rows), or direct light alone where there is no gather.
pub(super) fn solve(
    caster: &formfactor::Caster,
    rows: &mut Rows,
    light: &Lighting,
    direct: &[Vec3],
    gather: bool,
    settings: &Settings,
    obs: &dyn Observer,
) -> Solution {
    obs.stage("solve", 0);
    if gather && settings.max_memory.is_none() {
        rows.decode(settings.decoded_rows_max);
    }
    let rows = &*rows;
    let incident = |i: usize| sky_incident(rows, light, i) + direct[i];
    if gather {
        solve::solve(caster.texels, &|pb| caster.gather_all(rows, pb), &incident, &settings.solve)
    } else {
        solve::direct_only(caster.texels, &incident)
    }
}

/// Irradiance from the sky at element `i`. A uniform sky of radiance L gives irradiance π·L through
/// the whole hemisphere, so π·L times the escaping fraction through the element's hemicube.
/// Through transmissive surfaces the sky is seen dimmed by their transmittance, per channel.
pub(super) fn sky_incident(rows: &Rows, light: &Lighting, i: usize) -> Vec3 {
    match rows.sky.get(i) {
        Some(&l) if light.sky_map.is_some() => l * std::f32::consts::PI,
        _ => light.sky * (std::f32::consts::PI * (rows.escaped[i] + rows.escaped_through(i))),
    }
}

pub(super) fn emitters_report(caster: &formfactor::Caster, gather: bool) -> crate::report::EmittersReport {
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
pub(super) fn rows_budget(max_mib: u64, elements: usize) -> usize {
    let now = crate::memory::current_memory_mib().unwrap_or(0.0);
    let left = (max_mib as f64 - now - FIXED_RESERVE_MIB) * 1048576.0 - elements as f64 * ROWS_RESERVE;
    left.max(0.0) as usize
}
