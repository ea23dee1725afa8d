//! The `bake` command line: flags → settings → [`bake::bake`] → exit code.
#![warn(clippy::too_many_lines)]

use bake::unwrap::UnwrapMode;
use clap::Parser;
use std::path::{Path, PathBuf};

/// Bake diffuse global illumination (hemicube radiosity) into lightmaps for a glTF 2.0 scene.
///
/// Writes OUT/<stem>.gltf + .bin with lightmap UVs in TEXCOORD_1 and MOZ_lightmap on every baked
/// material, OUT/lightmaps/<material>.exr (linear irradiance), OUT/preview.png (the baked scene
/// from its first camera), OUT/lightmaps.png (every lightmap on one sheet) and OUT/report.json.
#[derive(Parser, Debug)]
#[command(version, about, long_about, after_help = AFTER_HELP)]
struct Args {
    /// Input scene (.gltf or .glb). It is never modified.
    input: PathBuf,
    /// Output folder; replaced as a whole once the bake has succeeded.
    #[arg(long, short, default_value = "baked")]
    out: PathBuf,
    /// Quality preset: sets --texel-budget, --hemicube, --patch-size, --tolerance and --interpolate
    /// together (each flag given explicitly wins). Measured against an independent reference
    /// (tools/curve/README.md); mean error and time on the Cornell box at 2 cores:
    /// draft (2048 texels, hemicube 16, patch 4, tolerance 1e-3, interpolate 0.3): 2.2 %, 0.10 s;
    /// medium (16384, 16, 4, 1e-4, 0.1): 0.66 %, 0.77 s;
    /// high (32768, 24, 4, 1e-4, 0.1): 0.53 %, 2.7 s;
    /// ultra (65536, 24, 4, 1e-5, 0.1): 0.49 %, 5.8 s.
    #[arg(long, value_enum, default_value_t = bake::Quality::Medium)]
    quality: bake::Quality,
    /// Lightmap texels for the whole scene, spread evenly over its surface area (independent of the
    /// scene's units). A level (over 4096 m² of surface in more than 4096 triangles; glTF lengths
    /// are metres) gets the preset's level density instead: 3.2 texels per metre at medium (31 cm
    /// texels; 1.13 at draft, 4.53 at high, 6.4 at ultra), up to 48 times the preset's budget.
    /// Given explicitly, the budget is spread over a level too. Default from --quality: 16384 at
    /// medium.
    #[arg(long)]
    texel_budget: Option<u32>,
    /// Fixed texel density in texels per world unit; overrides --texel-budget.
    #[arg(long)]
    texels_per_unit: Option<f32>,
    /// Largest lightmap side in texels; the density is lowered until every atlas fits.
    #[arg(long, default_value_t = 1024)]
    max_resolution: u32,
    /// Texels added round every chart's footprint. 0: charts sit side by side, each read by
    /// bilinear filtering from its own texels only; 2 or more for mipmapped lightmaps.
    #[arg(long, default_value_t = 0)]
    padding: u32,
    /// `per-material`: one lightmap per material, lightmaps/<material>.exr. `shared`: every
    /// material's charts packed together into as few pages of --max-resolution as hold them,
    /// lightmaps/page_<n>.exr, each material's MOZ_lightmap naming its page (report.json's `pages`
    /// lists which materials use which); a material never spans two pages.
    #[arg(long, value_enum, default_value_t = bake::unwrap::AtlasMode::PerMaterial)]
    atlas: bake::unwrap::AtlasMode,
    /// `feet`: a floor that runs under walls is cut along their feet (and across openings up to
    /// 2 texels wide), so that the light of one side does not show as a line along the other.
    /// `through`: the cut also runs on through the floor where a wall ends in the open (every
    /// room its own chart; seams across the floor). `off`: no cut.
    #[arg(long, value_enum, default_value_t = bake::settings::ContactCuts::Feet)]
    contact_cuts: bake::settings::ContactCuts,
    /// `auto` keeps a valid TEXCOORD_1 lightmap layout from the input; `always` unwraps anew.
    #[arg(long, value_enum, default_value_t = UnwrapMode::Auto)]
    unwrap: UnwrapMode,
    /// Hemicube resolution N (N×N top face; 3·N² rays per texel). Higher is smoother and slower.
    /// Default from --quality: 16 at medium; a level (over 4096 m² in more than 4096 triangles, at
    /// any budget) casts three quarters of the preset's, 12 at medium, where its error is the
    /// texels' footprint: on the shared level pandora 57 % of the rays for 0.7 % more error at 3.9
    /// texels per metre. Given explicitly, it holds everywhere.
    #[arg(long)]
    hemicube: Option<u32>,
    /// Hemicube resolution of the texels interpolation's refinement casts (every texel after the
    /// first lattice's corners and the texels that never interpolate). Default: --hemicube's, or
    /// in a level whose hemicube the preset set five sixths of it (10 under 12): the first
    /// lattice's corners anchor whole cells, a refinement texel only itself; on the shared level
    /// pandora at 3.9 texels per metre 156 M rays instead of 186 M for 4.65 % error instead of 4.57 %.
    #[arg(long, value_name = "N")]
    refine_hemicube: Option<u32>,
    /// Under a sky, hemicube cells beside the sky's outline (where their neighbours see both sky
    /// and surfaces) are cast again as N × N finer rays: small openings such as skylights are
    /// seen more evenly from texel to texel, so floors under them mottle less; so are the cells through which the texels beside one, of the first interpolation lattice, saw slivers of sky that its neighbouring cells hide. 0 turns both off.
    #[arg(long, value_name = "N", default_value_t = bake::settings::SKY_OUTLINE)]
    sky_outline: u32,
    /// Direction maps (`lightmaps/<material>.dir.exr`: per texel the irradiance-weighted mean
    /// direction light arrives from, (d + 1) / 2): auto bakes one for materials with a
    /// normalTexture, on for every material, off for none. The irradiance lightmaps are the same
    /// bytes either way.
    #[arg(long, value_enum, default_value_t = bake::direction::Directional::Auto)]
    directional: bake::direction::Directional,
    /// Patch side in texels: texels receive light individually, patches of N×N texels send it.
    /// Default from --quality: 4 at medium.
    #[arg(long)]
    patch_size: Option<u32>,
    /// Stop the solve when the estimated remaining relative error falls below this. Default from
    /// --quality: 1e-4 at medium.
    #[arg(long)]
    tolerance: Option<f64>,
    /// Hemicube interpolation: each chart's lattice cells (see --interpolate-stride) cast at their
    /// corners first; a cell whose corners' estimated irradiance (all the light they gather, from
    /// a few sweeps on the first casts' rows) agrees within this relative spread gives the texels
    /// inside it their bilinear blend instead of a hemicube of their own; 0 casts every texel.
    /// Default from --quality: 0.1 at medium; a level (as for --hemicube) takes 2.5 times the
    /// preset's spread on cells of twice its stride (0.25 on cells of 4 at medium): on the shared
    /// level pandora at 3.9 texels per metre 186 M rays instead of 387 M for 4.60 % error instead
    /// of 4.47 %. Given explicitly, this or --interpolate-stride holds everywhere.
    #[arg(long, value_name = "SPREAD", value_parser = parse_spread)]
    interpolate: Option<f32>,
    /// The side in texels of the coarsest interpolation cells: their corners cast first, and a cell
    /// whose corners agree (see --interpolate) blends them into every texel inside it; one that
    /// does not is split in four, down to adjacent texels. Default 2; 4 in a level (see
    /// --interpolate).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    interpolate_stride: Option<u32>,
    /// Peak memory limit in MiB. Form-factor rows that do not fit are not kept but cast again at
    /// every sweep of the solve, through the same encoding: slower, bit-identical lightmaps.
    /// report.json's `rows` tells how many were kept. Default: no limit.
    #[arg(long, value_name = "MIB")]
    max_memory: Option<u64>,
    /// How emissive surfaces are gathered. auto: a shadow ray from every texel to each texel of
    /// the emitting patches where those are few (no more than a hemicube's rays or 2048, and an
    /// eighth of all texels), which removes the hemicube's aliasing of small bright emitters; the
    /// hemicube otherwise. off: always the hemicube.
    #[arg(long, value_enum, default_value_t = bake::EmitterSampling::Auto)]
    emitter_sampling: bake::EmitterSampling,
    /// Keep the form-factor rows between bakes in DIR instead of OUT/.cache. A re-bake whose
    /// geometry and unwrap and form-factor settings match reads them instead of casting them (a
    /// change of light, emission, colour or sky re-bakes in a fraction of the time, to the same
    /// bytes); one that does not says why and rebuilds it.
    #[arg(long, value_name = "DIR", conflicts_with = "no_cache")]
    cache: Option<PathBuf>,
    /// Neither read nor write a bake cache.
    #[arg(long)]
    no_cache: bool,
    /// Also write one lightmap per material and light group (lightmaps/<material>.<group>.exr),
    /// from the same form factors: by default each KHR_lights_punctual light, each emissive
    /// material and the sky is a group, and a node's or material's extras.bake_group string merges
    /// sources under one name. A material's groups sum to its full lightmap; an engine mixes them.
    #[arg(long)]
    light_groups: bool,
    /// What the lightmaps hold of a KHR_lights_punctual light whose extras.bake (on its node or on
    /// the light: "all", "indirect" or "none") says nothing: all its light; only the light its
    /// surfaces bounce (indirect: the engine draws its direct light, as Godot's "Dynamic" and
    /// Unity's "Baked Indirect" lights do); or none of it. Emissive surfaces and the sky are
    /// always baked whole.
    #[arg(long, value_enum, default_value = "all")]
    lights_bake: bake::settings::LightBake,
    /// Also write lightmaps/<material>.shadowmask.png (RGBA8, the lightmap's layout): per texel the
    /// unoccluded share of each of the first four lights baked "indirect", one channel each, as
    /// Unity's and Godot's shadowmask modes read it; report.json's lights say which light owns
    /// which channel.
    #[arg(long)]
    shadowmask: bool,
    /// Irradiance probes for what moves through the baked light, written to probes.json (SH L2 of
    /// incident radiance, three.js's order): a grid over the scene's open space every SPACING
    /// units, or at a spacing picked from the bake's size (auto: one probe per 256 texels), or
    /// none on a grid (off). A node whose extras.bake is "probe" always gets one.
    #[arg(long, value_name = "auto|off|SPACING", default_value = "off", value_parser = parse_probes)]
    probes: bake::settings::ProbeSpacing,
    /// Cast shard I of N of one round of a bake split across machines, into OUT/shards/ (rows
    /// only; nothing else of OUT is touched), then stop. Every shard of a round runs the same
    /// command with its own I; `--merge` then writes the bake. See the crate docs, "Baking on a cluster".
    #[arg(long, value_name = "I/N", value_parser = parse_shard, conflicts_with_all = ["merge", "max_memory", "plan"])]
    shard: Option<(u32, u32)>,
    /// The split bake's first job: load, unwrap and rasterize once, write OUT/shards/geometry/
    /// for every shard and the merge to read instead of unwrapping again, then stop. Run it before
    /// round 0 (without it, every round-0 shard unwraps and shard 1 writes the geometry).
    #[arg(long, conflicts_with_all = ["shard", "merge", "max_memory", "plan", "shard_rounds"])]
    shard_prepare: bool,
    /// The round a --shard casts (from 0): each round's texels are decided by the rows of the rounds
    /// before, so round R runs once every shard of round R−1 is done. --shard-rounds says how many.
    #[arg(long, default_value_t = 0, requires = "shard")]
    round: u32,
    /// Print how many rounds of shards these settings can take (rounds past the scene's last cast
    /// nothing), then stop.
    #[arg(long, conflicts_with_all = ["shard", "merge"])]
    shard_rounds: bool,
    /// Merge the shards in OUT/shards/ (every round, all N of each, checked against each other and
    /// the input): solve and write the bake, byte for byte a single-machine bake's. The shards are
    /// replaced with the output (OUT/.cache keeps their rows).
    #[arg(long, conflicts_with_all = ["max_memory", "plan"])]
    merge: bool,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Uniform sky radiance R,G,B seen by rays that leave the scene (for open and outdoor scenes;
    /// off by default since glTF has no sky). Example: --sky 1,1,1
    #[arg(long, value_parser = parse_rgb, conflicts_with = "sky_exr")]
    sky: Option<[f32; 3]>,
    /// An equirectangular EXR (linear radiance, top row straight up +Y, centre column looking
    /// along −Z) seen by rays that leave the scene, instead of a uniform --sky.
    #[arg(long)]
    sky_exr: Option<PathBuf>,
    /// Write OUT/<stem>.glb (JSON and buffer in one file) instead of .gltf + .bin; the EXR lightmaps
    /// stay files beside it, referenced by relative uri.
    #[arg(long)]
    glb: bool,
    /// What the lightmaps hold: `irradiance` (lux; three.js/Hubs MOZ_lightmap, intensity 1) or
    /// `radiance` (irradiance/π; Bevy's Lightmap, Blender bakes; MOZ_lightmap intensity π).
    #[arg(long, value_enum, default_value_t = bake::Units::Irradiance)]
    units: bake::Units,
    /// Do not write OUT/preview.png (the picture costs about a second per megapixel).
    #[arg(long)]
    no_preview: bool,
    /// Width of OUT/preview.png in pixels; the height follows the camera's aspect ratio (16:9 for
    /// the automatic camera used when the scene has none).
    #[arg(long, default_value_t = 640, value_parser = clap::value_parser!(u32).range(16..=8192))]
    preview_width: u32,
    /// Also write OUT/<stem>.web.gltf (or .web.glb) for viewers that cannot decode EXR: 8-bit sRGB
    /// PNG lightmaps (OUT/lightmaps/<material>.png), each scaled by its largest value, which its
    /// MOZ_lightmap intensity carries.
    #[arg(long)]
    web: bool,
    /// Print the plan (what the scene calls for and what a bake would run, each with its reason)
    /// and stop without baking.
    #[arg(long)]
    plan: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
    /// Also print a summary per stage (time, what it produced), the solver's outcome and the
    /// energy audit.
    #[arg(long, short, conflicts_with = "quiet")]
    verbose: bool,
}

fn main() {
    let args = Args::parse();
    if let Some(n) = args.threads {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    }
    let s = args.settings();
    if args.plan {
        match bake::load_scene_for(&args.input, &s) {
            Ok(scene) => {
                let mut plan = bake::plan::analyse(&scene, &s);
                let dir = match &s.cache {
                    bake::cache::Location::Beside => Some(args.out.join(".cache")),
                    bake::cache::Location::Dir(d) => Some(d.clone()),
                    bake::cache::Location::Off => None,
                };
                let cache = match (&dir, bake::cache::key(&scene, &s)) {
                    (None, _) => bake::cache::plan_effect("off", "--no-cache", Path::new("")),
                    (Some(d), Ok(key)) => match bake::cache::peek(d, &key, &args.input) {
                        Ok(holds) => bake::cache::plan_effect("hit", &holds, d),
                        Err(why) => bake::cache::plan_effect("miss", &why, d),
                    },
                    (Some(d), Err(why)) => bake::cache::plan_effect("miss", &why, d),
                };
                plan.effects.push(cache);
                let groups = s.light_groups.then(|| bake::groups::groups(&scene, s.has_sky()));
                plan.effects.push(bake::groups::plan_effect(groups.as_deref()));
                plan.effects.push(bake::probes::plan_effect(s.probes, bake::probes::probe_nodes(&scene).len()));
                for line in plan.lines(&args.input.display().to_string()) {
                    println!("{line}");
                }
                return;
            }
            Err(e) => fail(e),
        }
    }
    if args.shard_rounds {
        let strides = [s.interpolation_for(false), s.interpolation_for(true)]
            .map(|i| (i.spread > 0.0).then_some(i.stride))
            .map(bake::formfactor::max_rounds);
        println!("{}", strides.into_iter().max().unwrap_or(1));
        return;
    }
    let mut bars = Bars::new(args.input.display().to_string(), args.quiet);
    // A split bake's prepare job and shards, one of many alike, print the plan with --verbose only.
    bars.no_plan = (args.shard_prepare || args.shard.is_some()) && !args.verbose;
    if args.shard_prepare {
        return finish(&args, &bars, bake::prepare(&args.input, &args.out, &s, &bars), print_prepared);
    }
    if args.shard.is_some() {
        return finish(&args, &bars, bake::shard(&args.input, &args.out, &s, &bars), print_shard);
    }
    let result = bake::bake_with(&args.input, &args.out, &s, &bars);
    finish(&args, &bars, result, print_summary);
}

/// A run's end: the bars closed, then its summary (unless --quiet) or its error.
fn finish<R>(args: &Args, bars: &Bars, result: Result<R, bake::Error>, print: fn(&Args, &R)) {
    bars.finish();
    match result {
        Ok(r) if !args.quiet => print(args, &r),
        Ok(_) => {}
        Err(e) => fail(e),
    }
}

fn print_prepared(args: &Args, r: &bake::shard::PrepareReport) {
    let t = &r.timings;
    println!(
        "prepared {} texels of {} → {} ({:.1} MB), {:.2} s",
        r.elements,
        args.input.display(),
        r.dir.display(),
        r.bytes as f64 / 1e6,
        t.load + t.unwrap + t.texels + t.bvh
    );
}

fn print_shard(args: &Args, r: &bake::shard::ShardReport) {
    let t = &r.timings;
    let secs = t.load + t.unwrap + t.texels + t.bvh + t.lights + t.form_factors;
    let what = if r.cast == 0 && r.round + 1 > r.rounds {
        format!("nothing to cast (the pass took {} round(s))", r.rounds)
    } else {
        let emitters =
            if r.emitter_rows > 0 { format!(" and {} emitter row(s)", r.emitter_rows) } else { String::new() };
        format!("{} of the round's {} hemicubes{emitters} cast", r.cast, r.of)
    };
    println!(
        "shard {}/{} of round {} of {}: {what} → {} ({:.1} MB), {secs:.2} s",
        r.index,
        r.count,
        r.round,
        args.input.display(),
        r.dir.display(),
        r.bytes as f64 / 1e6
    );
}

fn fail(e: bake::Error) -> ! {
    eprintln!("bake: {e}");
    std::process::exit(e.exit_code());
}

impl Args {
    /// The preset's settings with the flags given on top.
    fn settings(&self) -> bake::Settings {
        let args = self;
        let mut s = args.quality.settings();
        if let Some(v) = args.texel_budget {
            s.unwrap.texel_budget = v;
            s.unwrap.level_density = None;
        }
        if let Some(v) = args.hemicube {
            s.hemicube_resolution = v;
            s.level_hemicube = None;
        }
        s.refine_hemicube = args.refine_hemicube;
        s.sky_outline = args.sky_outline;
        s.directional = args.directional;
        if let Some(v) = args.patch_size {
            s.patch_size = v;
        }
        if let Some(v) = args.tolerance {
            s.solve.tolerance = v;
        }
        s.unwrap.texels_per_unit = args.texels_per_unit;
        s.unwrap.max_resolution = args.max_resolution;
        s.unwrap.padding = args.padding;
        s.unwrap.atlas = args.atlas;
        s.unwrap.mode = args.unwrap;
        s.unwrap.contact_cuts = args.contact_cuts;
        s.glb = args.glb;
        if let Some(sky) = args.sky {
            s.sky = sky;
        }
        s.sky_map = args.sky_exr.clone();
        s.units = args.units;
        s.max_memory = args.max_memory;
        s.light_groups = args.light_groups;
        s.lights_bake = args.lights_bake;
        s.shadowmask = args.shadowmask;
        s.probes = args.probes;
        s.split = match args.shard {
            Some((index, count)) => Some(bake::formfactor::Split::Shard { round: args.round, index, count }),
            None => args.merge.then_some(bake::formfactor::Split::Merge),
        };
        s.cache = match (&args.cache, args.no_cache) {
            (_, true) => bake::cache::Location::Off,
            (Some(d), false) => bake::cache::Location::Dir(d.clone()),
            (None, false) => bake::cache::Location::Beside,
        };
        s.emitter_sampling = args.emitter_sampling;
        if let Some(v) = args.interpolate {
            s.interpolate = v;
            s.level_interpolation = None;
        }
        if let Some(v) = args.interpolate_stride {
            s.interpolate_stride = v;
            s.level_interpolation = None;
        }
        s.preview = !args.no_preview;
        s.preview_width = args.preview_width;
        s.web = args.web;
        s
    }
}

/// The warnings (what asks for action), the decisions and notes, and the summary line (with
/// --verbose, every stage).
fn print_summary(args: &Args, r: &bake::report::Report) {
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    for n in &r.notes {
        println!("  {:<18}      {n}", "texels");
    }
    if let Some(o) = &r.plan.openness {
        println!("  {:<18}      {o}", "openness");
    }
    if r.level {
        // The hemicube and interpolation asked for (the preset's or the flags') against the
        // level's.
        let s = args.settings();
        let asked = s.hemicube_resolution;
        let why = if r.hemicube_resolution < asked {
            format!(
                "instead of {asked}: a level's error is its texels' footprint (--hemicube {asked} for a final bake: surfaces that see the sky through small openings mottle less)"
            )
        } else {
            "as asked".to_string()
        };
        let i = r.interpolation;
        let interpolation = if (i.spread, i.stride) != (s.interpolate, s.interpolate_stride) {
            format!(
                "interpolation {} on cells of {} instead of {} on {}: its light varies slowly along a wall",
                i.spread, i.stride, s.interpolate, s.interpolate_stride
            )
        } else {
            format!("interpolation {} on cells of {} as asked", i.spread, i.stride)
        };
        let refine = if r.refine_hemicube_resolution != r.hemicube_resolution {
            format!(
                "; the refinement casts hemicube {}: a refinement texel serves itself alone",
                r.refine_hemicube_resolution
            )
        } else {
            String::new()
        };
        println!(
            "  {:<18}      {:.2} texels per metre, hemicube {} {why}; {interpolation}{refine}",
            "level", r.texels_per_unit, r.hemicube_resolution
        );
    }
    println!("  {:<18}      {}", "emitters", r.emitters.decision);
    println!("  {:<18}      {}", "form-factor rows", r.rows.decision);
    println!("  {:<18}      {}: {}", "cache", r.cache.state, r.cache.why);
    if !r.light_groups.is_empty() {
        let names: Vec<String> =
            r.light_groups.iter().map(|g| format!("{} ({})", g.name, g.sources.join(", "))).collect();
        println!("  {:<18}      {}", "light groups", names.join("; "));
    }
    if args.verbose {
        print_stages(r);
    }
    let t = &r.timings;
    let total = t.load + t.unwrap + t.texels + t.bvh + t.lights + t.form_factors + t.solve + t.light_groups + t.write;
    println!(
        "baked {} → {}: {} texels ({:.3} per unit), {} rays, {} sweeps, {:.2} s, cache {}, energy balance {:.2} %",
        args.input.display(),
        args.out.display(),
        r.elements,
        r.texels_per_unit,
        r.rays,
        r.solver.sweeps,
        total,
        r.cache.state,
        100.0 * r.energy.balance_error
    );
}

/// The plan on stdout and a progress bar per stage on stderr; the bars only when stderr is a
/// terminal, nothing at all with --quiet.
struct Bars {
    input: String,
    quiet: bool,
    /// Leave the plan out (a shard, one of many alike, prints it with --verbose only).
    no_plan: bool,
    draw: bool,
    current: std::sync::Mutex<Option<indicatif::ProgressBar>>,
}

impl Bars {
    fn new(input: String, quiet: bool) -> Bars {
        use std::io::IsTerminal;
        let draw = !quiet && std::io::stderr().is_terminal() && std::io::stdout().is_terminal();
        Bars { input, quiet, no_plan: false, draw, current: std::sync::Mutex::new(None) }
    }

    fn finish(&self) {
        if let Some(b) = self.current.lock().unwrap().take() {
            b.finish_and_clear();
        }
    }
}

impl bake::Observer for Bars {
    fn plan(&self, plan: &bake::plan::Plan) {
        if self.quiet || self.no_plan {
            return;
        }
        let print = || {
            for line in plan.lines(&self.input) {
                println!("{line}");
            }
        };
        match self.current.lock().unwrap().as_ref() {
            Some(b) => b.suspend(print),
            None => print(),
        }
    }

    fn stage(&self, name: &'static str, total: u64) {
        if !self.draw {
            return;
        }
        use indicatif::{ProgressBar, ProgressStyle};
        let bar = if total > 0 {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template("{prefix:>13} [{bar:32}] {pos}/{len} texels, {elapsed} (ETA {eta})")
                    .unwrap()
                    .progress_chars("=> "),
            );
            b
        } else {
            let b = ProgressBar::new_spinner();
            b.set_style(ProgressStyle::with_template("{prefix:>13} {spinner} {elapsed}").unwrap());
            b.enable_steady_tick(std::time::Duration::from_millis(120));
            b
        };
        bar.set_prefix(name);
        if let Some(old) = self.current.lock().unwrap().replace(bar) {
            old.finish_and_clear();
        }
    }

    fn advance(&self, n: u64) {
        if !self.draw {
            return;
        }
        if let Some(b) = self.current.lock().unwrap().as_ref() {
            b.inc(n);
        }
    }
}

fn print_stages(r: &bake::report::Report) {
    let t = &r.timings;
    println!("  load          {:>8.3} s  {} triangles in {} node primitives", t.load, r.triangles, r.instances);
    let atlases: Vec<String> = r.materials.iter().map(|m| format!("{}×{}", m.width, m.height)).collect();
    println!(
        "  unwrap        {:>8.3} s  {} atlases ({}), {:.4} texels per unit",
        t.unwrap,
        atlases.len(),
        atlases.join(", "),
        r.texels_per_unit
    );
    println!("  texels        {:>8.3} s  {} elements in {} patches", t.texels, r.elements, r.patches);
    println!("  bvh           {:>8.3} s  (with patch visibility and texel validity rays)", t.bvh);
    println!("  lights        {:>8.3} s  {} shadow rays", t.lights, r.counters.shadow_rays);
    println!(
        "  form factors  {:>8.3} s  {} rays, {} form factors, {:.1} % escaped",
        t.form_factors,
        r.rays,
        r.form_factors,
        100.0 * r.escaped_fraction
    );
    let s = &r.solver;
    println!(
        "  solve         {:>8.3} s  {} sweeps, remaining error {:.2e}, {}",
        t.solve,
        s.sweeps,
        s.residual,
        if s.converged { "converged" } else { "NOT converged" }
    );
    if !r.light_groups.is_empty() {
        println!(
            "  light groups  {:>8.3} s  {} groups, each through the solve's {} sweeps",
            t.light_groups,
            r.light_groups.len(),
            s.sweeps
        );
    }
    println!("  write         {:>8.3} s  (pictures {:.3} s)", t.write, t.preview);
    let sum = |x: [f64; 3]| x.iter().sum::<f64>();
    let e = &r.energy;
    println!(
        "  energy        emitted {:.4e} + sky {:.4e} + lights {:.4e} = absorbed {:.4e} + escaped {:.4e} + back faces {:.4e}",
        sum(e.emitted),
        sum(e.sky),
        sum(e.lights),
        sum(e.absorbed),
        sum(e.escaped),
        sum(e.absorbed_back_faces)
    );
    if sum(e.passed_on) > 0.0 {
        println!(
            "                passed on through transmissive surfaces {:.4e} (counted again where it lands)",
            sum(e.passed_on)
        );
    }
}

const AFTER_HELP: &str = "\
Examples:
  bake fixtures/cornell_box/CornellBox.glb --out baked/
  bake room.gltf --out baked/ --texel-budget 65536 --hemicube 64     (finer, slower)
  bake yard.glb --out baked/ --sky 0.8,0.9,1.0 --units radiance --web
  bake room.gltf --plan                                            (what would run, and why)
  bake level.gltf --out baked/ --shard-prepare                     (a split bake's first job)
  bake level.gltf --out baked/ --shard 2/8 --round 0               (one shard of a split bake)

Exit codes:
  0  baked
  1  the input cannot be used (unreadable, malformed, unsupported required extension, bad values),
     or a split bake's shard cannot (missing, mixed, foreign, corrupt)
  2  bad command line
  3  nothing to bake (no triangles, or nothing emits light)
  4  the output folder cannot be written (an existing one is left as it was)";

fn parse_spread(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err("expected a non-negative number (0 turns interpolation off)".into()),
    }
}

fn parse_probes(s: &str) -> Result<bake::settings::ProbeSpacing, String> {
    use bake::settings::ProbeSpacing;
    match s {
        "off" => Ok(ProbeSpacing::Off),
        "auto" => Ok(ProbeSpacing::Auto),
        _ => match s.parse::<f32>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(ProbeSpacing::Every(v)),
            _ => Err("expected auto, off or a positive spacing in the scene's units".into()),
        },
    }
}

fn parse_shard(v: &str) -> Result<(u32, u32), String> {
    let bad = || format!("expected I/N with 1 ≤ I ≤ N (e.g. 2/4), got {v:?}");
    let (i, n) = v.split_once('/').ok_or_else(bad)?;
    let (i, n): (u32, u32) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> =
        s.split(',').map(|x| x.trim().parse::<f32>().map_err(|e| format!("{x:?}: {e}"))).collect::<Result<_, _>>()?;
    match v[..] {
        [r, g, b] if v.iter().all(|x| x.is_finite() && *x >= 0.0) => Ok([r, g, b]),
        [x] if x.is_finite() && x >= 0.0 => Ok([x; 3]),
        _ => Err("expected R,G,B (three non-negative numbers) or one number".into()),
    }
}
