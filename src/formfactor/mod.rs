//! Form factors by ray-cast hemicubes: from each element, one ray per hemicube pixel; the pixel's
//! delta form factor goes to the patch the ray hits ("sum the pixels per patch"). Rows are sparse:
//! an element sees few patches compared with all of them.

use crate::raster::Texels;
pub use crate::rows::{encode_row, FlatRows, RowEntries};
use crate::rows::{RowStore, BLOCK_OVERHEAD};
pub use crate::settings::Split;
use glam::{DVec3, Vec3};
use memo::{Added, Kind};
use rayon::prelude::*;

mod caster;
mod emitters;
mod interpolate;
pub mod memo;
mod slivers;

pub use caster::{Caster, ElementFrame, HitCell, Seen};
pub use emitters::{point_to_polygon, EmitterSampling, MIN_SAMPLED_TEXELS};
use interpolate::Refinement;
pub use interpolate::{first_round, patch_means, Anchors, Interpolate};
pub use slivers::Slivers;

/// Form-factor rows F[element → patch], one per element, each encoded on its own (see
/// [`encode_row`]): per entry an Exp-Golomb gap from the previous patch and a 10-bit weight (16 bits
/// to sampled emitters), 1.65 bytes an entry on the Cornell box instead of 8, kept in blocks of a
/// few elements' rows. A row may be left out to
/// keep under a memory limit; it is then cast again at every sweep ([`Caster::gather_all`]).
#[derive(Clone, Debug, Default)]
pub struct Rows {
    /// Per element: its encoded row, unless it is cast again at every sweep.
    rows: RowStore,
    /// (patch, form factor) entries kept.
    pub entries: usize,
    /// Bytes the kept rows take, allocation overhead included.
    pub bytes: usize,
    /// Elements whose rows were not kept (cast again at every sweep).
    pub recast: usize,
    /// Per element (empty without emitter sampling): its row to the sampled emitters, or `None`
    /// where it is sampled again at every sweep (kept while they fit a quarter of a memory limit's
    /// budget, before any hemicube row; counted in `entries` and `bytes`).
    emitter_rows: RowStore,
    /// Elements whose emitter rows were not kept.
    pub emitter_recast: usize,
    /// Per element (empty without emitter sampling): the share of its hemicube that landed on
    /// sampled emitters and was dropped there (their emitter row carries that light instead).
    pub sampled_share: Vec<f32>,
    /// Elements that cast no hemicube but take the mean of their anchors' (see [`Interpolate`]).
    pub interpolated: usize,
    /// Per element (empty without interpolation): the cast texels whose hemicube gathers it
    /// blends instead of casting its own.
    pub anchors: Vec<Option<Anchors>>,
    /// Per element (empty without interpolation): the irradiance (mean of R, G and B) by which
    /// interpolation judged its hemicube's gather, the estimate of all the light it gathers
    /// ([`Interpolate`]); zero where it cast no hemicube.
    pub estimate: Vec<f32>,
    /// The estimate after the first round, for the bake cache (none without interpolation).
    pub estimated: Option<Estimated>,
    /// Per element: fraction of its hemicube that escapes the scene.
    pub escaped: Vec<f32>,
    /// Per element: fraction that lands on back faces, or on surface the lightmap does not cover;
    /// that light is absorbed there.
    pub absorbed_unmapped: Vec<f32>,
    /// Hemicube rays cast by the form-factor pass (not counting the casts again during the solve).
    pub rays: u64,
    /// Shadow rays cast to directly sampled emitters by the form-factor pass.
    pub emitter_rays: u64,
    /// Per element, with an environment sky: Σ over escaping rays of weight × sky radiance, so the
    /// sky's irradiance is π times it (empty without one).
    pub sky: Vec<Vec3>,
    /// Per element (empty when no surface lets light through): what it sees through transmissive
    /// surfaces, where it sees any.
    pub tinted: Vec<Option<Box<Tinted>>>,
    /// The kept hemicube and emitter rows decoded for the sweeps ([`Rows::decode`]), where they fit.
    flat: Option<Box<(FlatRows, Option<FlatRows>)>>,
    /// Bytes the decoded rows took (0 where they were not decoded); kept once they are let go.
    pub decoded: usize,
}

/// What an element sees through transmissive surfaces (KHR_materials_transmission): form factors
/// with the transmittances along the way multiplied in, per channel, so light through a tinted
/// pane keeps its tint. Kept uncompressed beside the rows (16 bytes an entry) and never left out
/// for a memory limit: only the texels that look through a pane have them.
#[derive(Clone, Debug, Default)]
pub struct Tinted {
    /// (patch, weight per channel) of the hemicube rays, in patch order.
    pub hemicube: Box<[(u32, Vec3)]>,
    /// (patch, form factor × transmittance) of the shadow rays to sampled emitters, in patch order.
    pub emitters: Box<[(u32, Vec3)]>,
    /// Weight per channel of the hemicube that escapes the scene through transmissive surfaces.
    pub escaped: Vec3,
    /// Weight per channel absorbed behind or by the back of transmissive surfaces ([`Seen::lost_through`]).
    pub lost: Vec3,
}

impl Tinted {
    /// Heap bytes it takes (its box, its two lists and their allocator headers).
    fn bytes(&self) -> usize {
        let list = |l: &[(u32, Vec3)]| if l.is_empty() { 0 } else { l.len() * 16 + BLOCK_OVERHEAD };
        std::mem::size_of::<Tinted>() + BLOCK_OVERHEAD + list(&self.hemicube) + list(&self.emitters)
    }
}

/// A tinted list as kept: f32 weights.
fn as_kept(list: &[(u32, DVec3)]) -> Box<[(u32, Vec3)]> {
    list.iter().map(|&(p, w)| (p, w.as_vec3())).collect()
}

impl Rows {
    /// No form factors: every element's hemicube went uncast.
    pub fn empty(elements: usize) -> Rows {
        Rows {
            rows: RowStore::all_empty(elements),
            escaped: vec![0.0; elements],
            absorbed_unmapped: vec![0.0; elements],
            ..Default::default()
        }
    }

    /// Bytes every kept row takes decoded ([`Rows::decode`]): 8 an entry, 4 an element and kind.
    pub fn decoded_size(&self) -> usize {
        let kinds = if self.emitter_rows.is_empty() { 1 } else { 2 };
        // The entries of both kinds, and each kind's starts.
        FlatRows::size(self.entries, self.escaped.len()) + (kinds - 1) * FlatRows::size(0, self.escaped.len())
    }

    /// Decodes every kept row once for the sweeps that follow, where decoded they take at most
    /// `max_bytes`: whether they were. Each gather then reads the same weights, in the same
    /// order, without their bit stream: the same sums (a row not kept is cast again as before).
    pub fn decode(&mut self, max_bytes: usize) -> bool {
        if self.decoded_size() > max_bytes {
            return false;
        }
        let Some(hemicube) = FlatRows::of(&self.rows) else { return false };
        let emitters = if self.emitter_rows.is_empty() {
            None
        } else {
            match FlatRows::of(&self.emitter_rows) {
                Some(f) => Some(f),
                None => return false,
            }
        };
        self.decoded = hemicube.bytes() + emitters.as_ref().map_or(0, FlatRows::bytes);
        self.flat = Some(Box::new((hemicube, emitters)));
        true
    }

    /// `f` folded over element `e`'s hemicube row from `init`, or `None` where it was not kept.
    #[inline]
    pub fn fold_row<T>(&self, e: usize, init: T, f: impl FnMut(T, (u32, f32)) -> T) -> Option<T> {
        match self.flat.as_deref() {
            Some((flat, _)) if self.rows.has(e) => Some(flat.entries(e).fold(init, f)),
            _ => Some(self.rows.get(e)?.fold(init, f)),
        }
    }

    /// `f` folded over element `e`'s emitter row from `init` (`init` without emitter sampling),
    /// or `None` where it was not kept.
    #[inline]
    pub fn fold_emitter_row<T>(&self, e: usize, init: T, f: impl FnMut(T, (u32, f32)) -> T) -> Option<T> {
        match self.flat.as_deref() {
            Some((_, Some(flat))) if self.emitter_rows.has(e) => Some(flat.entries(e).fold(init, f)),
            _ => Some(self.emitter_row(e)?.fold(init, f)),
        }
    }

    /// Element `e`'s row to the sampled emitters (empty without emitter sampling), or `None` where
    /// it was not kept.
    pub fn emitter_row(&self, e: usize) -> Option<RowEntries<'_>> {
        if self.emitter_rows.is_empty() {
            return Some(RowEntries::new(&[0]));
        }
        self.emitter_rows.get(e)
    }

    /// Element `e`'s hemicube row as (patch, form factor) pairs in ascending patch order, or
    /// `None` where the row was not kept.
    pub fn row(&self, e: usize) -> Option<RowEntries<'_>> {
        self.rows.get(e)
    }

    /// What element `e` sees through transmissive surfaces, if anything.
    pub fn tinted(&self, e: usize) -> Option<&Tinted> {
        self.tinted.get(e).and_then(|t| t.as_deref())
    }

    /// Per channel, the share of element `e`'s hemicube that escapes through transmissive surfaces.
    pub fn escaped_through(&self, e: usize) -> Vec3 {
        self.tinted(e).map_or(Vec3::ZERO, |t| t.escaped)
    }

    /// Per channel, the share of element `e`'s hemicube absorbed behind or by the backs of
    /// transmissive surfaces.
    pub fn lost_through(&self, e: usize) -> Vec3 {
        self.tinted(e).map_or(Vec3::ZERO, |t| t.lost)
    }

    /// Element `e`'s gather of `patch_b` through transmissive surfaces by its hemicube.
    pub(crate) fn tinted_gather(&self, e: usize, patch_b: &[DVec3]) -> DVec3 {
        self.tinted(e).map_or(DVec3::ZERO, |t| sum_tinted(&t.hemicube, patch_b))
    }

    /// Element `e`'s gather of `patch_b` through transmissive surfaces by its emitter row.
    pub(crate) fn tinted_emitter_gather(&self, e: usize, patch_b: &[DVec3]) -> DVec3 {
        self.tinted(e).map_or(DVec3::ZERO, |t| sum_tinted(&t.emitters, patch_b))
    }

    /// Element `e`'s record of what it sees through transmissive surfaces, made where missing.
    fn tinted_mut(&mut self, e: usize) -> &mut Tinted {
        self.tinted[e].get_or_insert_with(Box::default)
    }

    /// Element `e`'s encoded row of `kind` as kept, `len` bytes of it (see [`crate::cache`]).
    pub fn raw(&self, kind: Kind, e: usize, len: usize) -> Option<&[u8]> {
        match kind {
            Kind::Hemicube => self.rows.raw(e, len),
            Kind::Emitters => self.emitter_rows.raw(e, len),
        }
    }

    /// Lets go of the encoded rows once the solve is done (the per-element shares stay); a gather
    /// after it would cast every row again.
    pub fn release_rows(&mut self) {
        self.flat = None;
        self.rows.release();
        self.emitter_rows.release();
    }
}

/// Σ B·w over a tinted list, per channel.
fn sum_tinted(list: &[(u32, Vec3)], patch_b: &[DVec3]) -> DVec3 {
    list.iter().fold(DVec3::ZERO, |h, &(p, w)| h + patch_b[p as usize] * w.as_dvec3())
}

pub(crate) fn hash(mut x: u64) -> u64 {
    // splitmix64: a fixed, per-texel pseudo-random rotation, independent of thread scheduling.
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Settings for the form-factor pass.
#[derive(Clone, Debug)]
pub struct FormFactorSettings {
    /// Ray origin offset along the face normal (world units).
    pub offset: f32,
    /// Rotate each element's hemicube about its normal by a per-texel angle, turning the grid's
    /// aliasing into fine noise instead of coherent bands.
    pub rotate: bool,
    /// An environment sky: escaping rays gather its radiance by direction (`Rows::sky`).
    pub sky: Option<std::sync::Arc<crate::sky::EnvMap>>,
    /// Gather small emitters by a shadow ray to each of their texels instead of through the
    /// hemicube, where that is cheap (see [`EmitterSampling`]).
    pub sample_emitters: bool,
}

/// Elements whose rows share one block (one allocation; a memory limit keeps or leaves out a whole
/// block), and the unit of work of the pass's threads.
const BLOCK: usize = 16;

thread_local! {
    /// Per thread, the block being filled.
    static BLOCK_BYTES: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The rows of `chunk`'s elements, `BLOCK` at a time on any thread: per block its encoding (`None`
/// unless `keep`) and per element where its row starts, its entry count and what else `row` saw.
/// `row(e, block)` appends element `e`'s row to `block`.
#[allow(clippy::type_complexity)]
fn in_blocks<T: Send>(
    chunk: &[usize],
    keep: bool,
    row: &(dyn Fn(usize, &mut Vec<u8>) -> (usize, T) + Sync),
) -> Vec<(Option<Box<[u8]>>, Vec<(u32, usize, T)>)> {
    chunk
        .par_chunks(BLOCK)
        .map(|elements| {
            BLOCK_BYTES.with_borrow_mut(|block| {
                block.clear();
                let rows = elements
                    .iter()
                    .map(|&e| {
                        let start = block.len() as u32;
                        let (entries, x) = row(e, block);
                        if !keep {
                            block.clear();
                        }
                        (start, entries, x)
                    })
                    .collect();
                (keep.then(|| Box::from(&block[..])), rows)
            })
        })
        .collect()
}

/// Elements per step of the form-factor pass: rows are kept in element order while they fit the
/// budget, decided after each step, so which rows are kept does not depend on the thread count. A
/// step is only encoded when the rows so far say it fits, so the budget is overshot by at most the
/// first step's rows.
const STEP: usize = 256;

/// Elements per step without a budget: nothing is decided between steps, and longer ones leave
/// the threads less often idle at a step's end.
const UNBOUNDED_STEP: usize = 4096;
/// Casts every element's hemicube (with `interpolate`, only those that cannot take their anchors'
/// mean) and keeps its row while the kept rows fit `budget` bytes (all of them without one); later
/// rows are cast again at every sweep of the solve.
/// `done(n)` is told as elements finish (from any thread).
pub fn compute(
    caster: &Caster,
    budget: Option<usize>,
    interpolate: Option<&Interpolate>,
    done: &(dyn Fn(u64) + Sync),
) -> Rows {
    match compute_split(caster, budget, interpolate, done, None) {
        Ok((rows, _)) => rows,
        Err(m) => unreachable!("an unsplit pass reads no shard: {m}"),
    }
}

/// Where a shard's pass stopped: the round it cast its share of.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stopped {
    /// The round.
    pub round: u32,
    /// Texels of that round (all shards together).
    pub of: usize,
    /// This shard's share of them, as positions in the round's list.
    pub share: std::ops::Range<usize>,
    /// Rounds the pass had run before (only less than `round` + 1 where the pass ended sooner:
    /// the shard then casts nothing).
    pub rounds: u32,
}

/// The passes's rounds of casting: each a list of texels whose hemicubes are cast together, and
/// each decided by the rows of the rounds before it (interpolation's refinement), so the texels of
/// a round are known only once every row before it is.
struct Rounds {
    split: Option<Split>,
    next: u32,
}

/// What a pass does with one round's list.
enum Part {
    /// Casts (or reads) the whole list.
    All,
    /// Casts this shard's share of it, then stops.
    Share(std::ops::Range<usize>),
}

impl Rounds {
    /// What to do with the next round's `list`, checking that a split bake holds every row a
    /// round before its own needs (`missing(list)`: how many it lacks).
    fn part(&mut self, list: &[usize], missing: &dyn Fn(&[usize]) -> usize) -> Result<Part, String> {
        let round = self.next;
        self.next += 1;
        let (len, gone) = match self.split {
            None => return Ok(Part::All),
            Some(Split::Shard { round: r, index, count }) if r == round => {
                let at = |i: u32| (list.len() as u64 * i as u64 / count as u64) as usize;
                return Ok(Part::Share(at(index - 1)..at(index)));
            }
            Some(_) => (list.len(), missing(list)),
        };
        if gone > 0 {
            return Err(format!(
                "round {round} lacks {gone} of its {len} texels' rows: its shards are missing or were made for other light"
            ));
        }
        Ok(Part::All)
    }
}

/// Rows of every element with nothing cast yet (a sky vector `with_sky`, tinted records where
/// the scene has panes).
fn nothing_cast(caster: &Caster, with_sky: bool) -> Rows {
    let n = caster.texels.elements.len();
    Rows {
        rows: RowStore::new(n),
        escaped: vec![0.0; n],
        absorbed_unmapped: vec![0.0; n],
        sky: if with_sky { vec![Vec3::ZERO; n] } else { Vec::new() },
        tinted: if caster.tracer.has_panes() { (0..n).map(|_| None).collect() } else { Vec::new() },
        ..Default::default()
    }
}

/// The estimate of an earlier bake that interpolation may take instead of making its own: one of
/// the same first lattice (`first`) and `patches` patches.
fn reusable<'a>(
    interpolate: Option<&Interpolate<'a>>,
    first: Option<&[usize]>,
    patches: usize,
) -> Option<&'a Estimated> {
    let (i, first) = (interpolate?, first?);
    i.reuse.filter(|r| r.probe.len() == first.len() && r.pb.len() == patches)
}

/// [`compute`] for a bake split across machines: a shard casts its share of its round and stops
/// (returning where); the merge casts nothing. An error says which round's rows are missing.
pub fn compute_split(
    caster: &Caster,
    budget: Option<usize>,
    interpolate: Option<&Interpolate>,
    done: &(dyn Fn(u64) + Sync),
    split: Option<Split>,
) -> Result<(Rows, Option<Stopped>), String> {
    let texels = caster.texels;
    let n = texels.elements.len();
    let with_sky = caster.settings.sky.is_some();
    let mut out = nothing_cast(caster, with_sky);
    let step = if budget.is_some() { STEP } else { UNBOUNDED_STEP };
    // Rows to the sampled emitters first (a few shadow rays per texel), with the light each brings.
    let sampling = !caster.emitters.targets.is_empty();
    // Interpolation's first lattice, and the estimate a bake of the same judged light made of it.
    let lattice = interpolate.map(|i| Refinement::new(texels, caster.unwrap, i.stride));
    let reuse = reusable(interpolate, lattice.as_ref().map(|l| &l.1[..]), texels.patch_area.len());
    // The first bounce the estimate starts from (judged), unless the estimate is reused.
    let mut b0: Option<Vec<DVec3>> =
        interpolate.filter(|_| reuse.is_none()).map(|i| i.b0.iter().map(|b| b.as_dvec3()).collect());
    let mut rounds = Rounds { split, next: 0 };
    let held = |kind: Kind| {
        move |list: &[usize]| caster.memo.map_or(list.len(), |m| list.iter().filter(|&&e| !m.has(kind, e)).count())
    };
    let (emitters_held, hemicubes_held) = (held(Kind::Emitters), held(Kind::Hemicube));
    let all: Vec<usize> = (0..n).collect();
    if sampling {
        // The rows to the sampled emitters are cast in the first round, beside the first hemicubes.
        let list = match (Rounds { split, next: 0 }).part(&all, &emitters_held)? {
            Part::All => &all[..],
            Part::Share(r) => &all[r],
        };
        emitter_pass(caster, budget, step, b0.as_mut(), &mut out, list);
    }
    // Rows the bake cache holds are read in place from its file, not copied.
    if let Some(m) = caster.memo {
        out.rows.share(m.files(Kind::Hemicube));
    }
    let mut pass = HemicubePass::new(caster, budget, step, interpolate, b0, done);
    // Each round's list: all of it cast (or read), or a shard's share cast and the pass stopped.
    macro_rules! round {
        ($list:expr) => {{
            let list: &[usize] = $list;
            match rounds.part(list, &hemicubes_held)? {
                Part::All => pass.run(list, &mut out),
                Part::Share(share) => {
                    pass.run(&list[share.clone()], &mut out);
                    out.rays = pass.rays;
                    let stopped = Stopped { round: rounds.next - 1, of: list.len(), share, rounds: rounds.next };
                    return Ok((out, Some(stopped)));
                }
            }
        }};
    }
    match interpolate {
        None => round!(&all),
        Some(i) => {
            let (mut refine, first) = lattice.expect("a lattice where interpolation runs");
            round!(&first);
            match reuse {
                Some(r) => pass.reuse(&first, r),
                None => pass.estimate(&first, &out),
            }
            out.estimated = Some(Estimated {
                probe: first.iter().map(|&e| pass.probe[e]).collect(),
                pb: pass.pb.clone().unwrap_or_default(),
            });
            let level = pass.light_level(&first);
            loop {
                let next = refine.step(i, level, &pass.probe, &out.absorbed_unmapped);
                if next.is_empty() {
                    break;
                }
                round!(&next);
            }
            let rest = refine.leftovers();
            round!(&rest);
            out.estimate = pass.probe.iter().map(|&h| h as f32).collect();
            out.anchors = refine.finish(&mut out);
            done(out.interpolated as u64);
        }
    }
    out.rays = pass.rays;
    // A shard whose round lies past the pass's last casts nothing.
    let stopped = match split {
        Some(Split::Shard { round, .. }) => Some(Stopped { round, of: 0, share: 0..0, rounds: rounds.next }),
        _ => None,
    };
    Ok((out, stopped))
}

/// The most rounds a pass can take with interpolation cells of `stride` texels (0: interpolation
/// off): the first lattice, one round per halving of the cells down to two texels, the finest
/// cells' texels, the leftovers. A split bake runs this many rounds of shards (those past the
/// pass's last cast nothing).
pub fn max_rounds(stride: Option<u32>) -> u32 {
    let Some(stride) = stride else { return 1 };
    let (mut d, mut halvings) = (stride.max(1), 0);
    while d > 2 {
        d = d.div_ceil(2);
        halvings += 1;
    }
    1 + halvings + 1 + 1
}

/// Sweeps of the estimate interpolation judges texels by ([`HemicubePass::estimate`]): each carries
/// the uniform start's light one bounce further. On the shared level pandora at production density
/// (1.28 M texels) 1, 2, 4 and 8 sweeps cast 188, 186, 190 and 200 M rays; 4 and 8 measured 4.60 %
/// and 4.57 % error, a difference the measure does not resolve (only respacing hemicube 10's pixels
/// moved it by 0.2 points).
pub(crate) const ESTIMATE_SWEEPS: usize = 4;

/// The reflectance interpolation judges every surface by: its estimate ([`Interpolate`]) bounces
/// light off grey surfaces of this reflectance, whatever the materials say, so which texels cast
/// depends on the geometry and the light alone, and a bake after a change of base colours,
/// textures or metallic factors reads every row from the bake cache (see [`crate::cache`]): a
/// material change costs the solve, not the pass. A decision needs the light's spread over a cell,
/// not its level; the reflectance sets how much bounced light, which varies slowly, evens the
/// corners out. 0.7 is a level's usual mean (the shared level pandora's is 0.700: the same 156 M
/// rays and 4.65 % error at production density as judged by its own materials; judged at 0.5 it
/// casts 188 M rays for 4.62 %).
pub const JUDGED_REFLECTANCE: f32 = 0.7;

/// Interpolation's estimate after the first round ([`Interpolate`]): a function of the first
/// round's rows (the geometry, the bake cache's key) and of the judged light
/// ([`crate::shard::lighting`]) alone, so the bake cache keeps it beside the rows and a bake of
/// the same geometry and judged light takes it instead of sweeping the rows again (on the shared
/// level pandora 0.3 s of a 2.5 s re-bake).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimated {
    /// The first round's texels' estimated irradiance (the channels' mean), in the round's order.
    pub probe: Vec<f64>,
    /// Every patch's estimated radiosity.
    pub pb: Vec<DVec3>,
}

/// The light interpolation judges texels by ([`judged`]).
#[derive(Clone, Debug)]
pub struct Judged {
    /// Per element, its first-bounce radiosity as judged: the mean over R, G and B of π·emission
    /// plus [`JUDGED_REFLECTANCE`] × the punctual lights' direct irradiance, over the brightest
    /// source's, in all three channels.
    pub b0: Vec<Vec3>,
    /// The uniform sky's radiance as judged, in the same units (zero with a sky map).
    pub sky: Vec3,
    /// What the sky map's radiance is multiplied by to be judged (one over the brightest source;
    /// zero without a map).
    pub map_scale: f32,
}

/// The light interpolation judges texels by: per element its first-bounce radiosity, and the sky,
/// each the mean of its three channels over the brightest source's (the largest of any element's
/// first bounce, the uniform sky, the sky map's mean).
///
/// Interpolation compares irradiance estimates relative to their own level, and its estimate
/// bounces light off one grey ([`JUDGED_REFLECTANCE`]), so its decisions depend on the channels'
/// mean alone and are the same under any scale of the whole light. Judged this way they are so
/// bit for bit where a scene has one source: a sky of another colour or strength, or an emitter's
/// emission scaled, judges every texel by the same numbers (the brightest source is exactly 1),
/// and the bake cache's estimate of the last bake serves the next ([`crate::cache`]).
pub fn judged(texels: &Texels, direct: &[Vec3], sky: Vec3, map: Option<&crate::sky::EnvMap>) -> Judged {
    let mono = |v: Vec3| (v.x + v.y + v.z) / 3.0;
    let raw: Vec<f32> = texels
        .elements
        .iter()
        .zip(direct)
        .map(|(e, d)| mono(e.emission * std::f32::consts::PI + *d * JUDGED_REFLECTANCE))
        .collect();
    let sky = if map.is_some() { 0.0 } else { mono(sky) };
    let map_mean = map.map_or(0.0, |m| mono(m.mean()));
    let n = raw.iter().copied().fold(sky.max(map_mean), f32::max);
    let n = if n > 0.0 && n.is_finite() { n } else { 1.0 };
    let map_scale = if map.is_some() { 1.0 / n } else { 0.0 };
    Judged { b0: raw.iter().map(|&b| Vec3::splat(b / n)).collect(), sky: Vec3::splat(sky / n), map_scale }
}

/// Per patch, the reflectance its gathers are judged by ([`JUDGED_REFLECTANCE`]).
fn patch_albedo(texels: &Texels) -> Vec<DVec3> {
    vec![DVec3::splat(JUDGED_REFLECTANCE as f64); texels.patch_area.len()]
}

/// Every element's row to the sampled emitters, kept while they fit a quarter of `budget`. With
/// `b0` (interpolation's first-bounce radiosity), each element's adds the bounce of the light its
/// emitter row brings: the hemicube no longer sees sampled emitters, so what the anchors gather
/// first, by which interpolation judges them, is that light's bounce.
fn emitter_pass(
    caster: &Caster,
    budget: Option<usize>,
    step: usize,
    mut b0: Option<&mut Vec<DVec3>>,
    out: &mut Rows,
    list: &[usize],
) {
    let texels = caster.texels;
    let n = texels.elements.len();
    let pe0 = b0.as_deref().map(|b0| patch_means(texels, b0));
    out.emitter_rows = RowStore::new(n);
    // Rows the bake cache holds are read in place from its file, not copied.
    if let Some(m) = caster.memo {
        out.emitter_rows.share(m.files(Kind::Emitters));
    }
    out.sampled_share = vec![0.0; n];
    let share = budget.map(|b| b / 4);
    let mut emitter_full = false;
    for chunk in list.chunks(step) {
        let made = in_blocks(chunk, true, &|e, block| {
            let shared = caster.memo.and_then(|m| m.row_at(Kind::Emitters, e));
            caster.with_emitter_row(e, |bytes, entries, rays, tinted| {
                if let (None, Some(m)) = (shared, caster.memo) {
                    let tail = memo::emitter_tail(rays, tinted);
                    m.add(
                        Kind::Emitters,
                        Added { e: e as u32, entries: entries as u32, len: bytes.len() as u32, tail },
                    );
                }
                let h = pe0.as_ref().map_or(DVec3::ZERO, |pe| {
                    RowEntries::new(bytes).fold(DVec3::ZERO, |h, (p, w)| h + pe[p as usize] * w as f64)
                        + tinted.iter().fold(DVec3::ZERO, |h, &(p, w)| h + pe[p as usize] * w)
                });
                if shared.is_none() {
                    block.extend_from_slice(bytes);
                }
                let shared = shared.map(|at| (at, bytes.len()));
                (entries, (rays, h, (!tinted.is_empty()).then(|| as_kept(tinted)), shared))
            })
        });
        for (elements, (block, mut rows)) in chunk.chunks(BLOCK).zip(made) {
            for (&e, (_, _, (rays, h, tinted, _))) in elements.iter().zip(&mut rows) {
                out.emitter_rays += *rays;
                if let Some(b0) = b0.as_deref_mut() {
                    b0[e] += *h * JUDGED_REFLECTANCE as f64;
                }
                if let Some(list) = tinted.take() {
                    let t = out.tinted_mut(e);
                    t.emitters = list;
                    out.bytes += t.bytes();
                }
            }
            let cost = block.as_ref().map_or(0, |b| b.len() + BLOCK_OVERHEAD);
            emitter_full |= share.is_some_and(|b| out.bytes + cost > b);
            if emitter_full {
                out.emitter_recast += elements.len();
            } else if let Some(block) = block {
                out.bytes += cost;
                out.entries += rows.iter().map(|r| r.1).sum::<usize>();
                out.emitter_rows.add_block(block, elements.iter().zip(&rows).map(|(&e, r)| (e, r.0)));
                for (&e, (_, _, (_, _, _, shared))) in elements.iter().zip(&rows) {
                    if let Some(((file, at), len)) = *shared {
                        out.emitter_rows.set_shared(e, file, at);
                        out.bytes += len;
                    }
                }
            }
        }
    }
}

/// The hemicube rows, cast a list of elements at a time, kept while they fit the budget.
struct HemicubePass<'a, 'c> {
    /// Hemicube rays cast so far.
    rays: u64,
    caster: &'a Caster<'c>,
    budget: Option<usize>,
    step: usize,
    interpolate: Option<&'a Interpolate<'a>>,
    /// Per patch (with interpolation), the radiosity the hemicubes' gathers are judged by: the
    /// first-bounce radiosity, then the estimate ([`HemicubePass::estimate`]).
    pb: Option<Vec<DVec3>>,
    /// Per patch (with interpolation), the mean reflectance of its elements.
    albedo: Option<Vec<DVec3>>,
    sampling: bool,
    with_sky: bool,
    /// The budget is spent: no more row is kept.
    full: bool,
    /// Elements cast so far.
    cast: usize,
    /// First-bounce irradiance of every element cast so far (the anchors' tells whether a texel
    /// between them can be interpolated); empty without interpolation.
    probe: Vec<f64>,
    /// Per element cast so far: the share of its hemicube that lands on patches, weighted by their
    /// reflectance (what it gathers of light reflected everywhere alike).
    reflected: Vec<f64>,
    done: &'a (dyn Fn(u64) + Sync),
}

impl<'c, 'a> HemicubePass<'c, 'a> {
    /// The pass over `caster`'s texels; `b0`, the first bounce interpolation's anchors are judged
    /// by until the estimate.
    fn new(
        caster: &'c Caster<'a>,
        budget: Option<usize>,
        step: usize,
        interpolate: Option<&'c Interpolate<'c>>,
        b0: Option<Vec<DVec3>>,
        done: &'c (dyn Fn(u64) + Sync),
    ) -> Self {
        let (texels, n) = (caster.texels, caster.texels.elements.len());
        HemicubePass {
            rays: 0,
            caster,
            budget,
            step,
            interpolate,
            // What the anchors' hemicubes gather first: by it they are judged until the estimate.
            pb: b0.map(|b0| patch_means(texels, &b0)),
            albedo: interpolate.map(|_| patch_albedo(texels)),
            sampling: !caster.emitters.targets.is_empty(),
            with_sky: caster.settings.sky.is_some(),
            full: false,
            cast: 0,
            probe: vec![0.0f64; if interpolate.is_some() { n } else { 0 }],
            reflected: vec![0.0f64; if interpolate.is_some() { n } else { 0 }],
            done,
        }
    }
}

impl HemicubePass<'_, '_> {
    /// The mean estimated irradiance over the first lattice `first`: dark texels beside bright ones
    /// are told apart by the scene's light level, not their own.
    fn light_level(&self, first: &[usize]) -> f64 {
        first.iter().map(|&e| self.probe[e]).sum::<f64>() / first.len().max(1) as f64
    }

    /// The estimate interpolation judges texels by (see [`Interpolate`]): every patch's radiosity
    /// from the hemicubes cast so far (`cast`), `ESTIMATE_SWEEPS` sweeps of the
    /// system on their rows from a start where every patch receives the scene's mean irradiance
    /// (the first gather's, taken through the geometric series of the bounces at the reflectance
    /// the hemicubes see). `probe` becomes each cast texel's estimated irradiance, and later casts
    /// are judged by the same estimate.
    fn estimate(&mut self, cast: &[usize], out: &Rows) {
        let (Some(i), Some(pb0), Some(albedo)) = (self.interpolate, self.pb.as_ref(), self.albedo.as_ref()) else {
            return;
        };
        let texels = self.caster.texels;
        let count = cast.len().max(1) as f64;
        let first = cast.iter().map(|&e| self.probe[e]).sum::<f64>() / count;
        // The share of a hemicube that returns light, capped short of a closed white room's 1.
        let returns = (cast.iter().map(|&e| self.reflected[e]).sum::<f64>() / count).min(0.99);
        let mean = first / (1.0 - returns);
        let sky = |e: usize| -> DVec3 {
            let l = if self.with_sky {
                out.sky[e].as_dvec3() * i.map_scale as f64
            } else {
                i.sky.as_dvec3() * (out.escaped[e] as f64 + out.escaped_through(e).as_dvec3())
            };
            l * std::f64::consts::PI
        };
        let np = texels.patch_area.len();
        let mut pb: Vec<DVec3> = (0..np).map(|p| pb0[p] + albedo[p] * mean).collect();
        let caster = self.caster;
        let mut h = vec![DVec3::ZERO; cast.len()];
        for _ in 0..ESTIMATE_SWEEPS {
            let compact = caster::compact(&pb);
            h.par_iter_mut().with_min_len(256).zip(cast).for_each(|(h, &e)| {
                // A row a memory limit left out is cast again, as the solve does: the estimate, and
                // so the lightmaps, do not depend on which rows were kept.
                let gathered = caster.gather_own(out, e, &pb, &compact);
                *h = gathered + sky(e);
            });
            let mut sums = vec![(DVec3::ZERO, 0.0f64); np];
            let (mut all, mut area) = (DVec3::ZERO, 0.0);
            for (&e, h) in cast.iter().zip(&h) {
                let el = &texels.elements[e];
                let a = el.area as f64;
                let s = &mut sums[el.patch as usize];
                s.0 += *h * a;
                s.1 += a;
                all += *h * a;
                area += a;
            }
            // A patch none of whose texels cast yet receives the mean of those that did.
            let mean = if area > 0.0 { all / area } else { DVec3::splat(mean) };
            for (p, (sum, a)) in sums.iter().enumerate() {
                pb[p] = pb0[p] + albedo[p] * if *a > 0.0 { *sum / *a } else { mean };
            }
        }
        for (&e, h) in cast.iter().zip(&h) {
            self.probe[e] = (h.x + h.y + h.z) / 3.0;
        }
        self.pb = Some(pb);
    }

    /// The estimate of a bake of the same geometry and judged light, as [`HemicubePass::estimate`]
    /// would make it again.
    fn reuse(&mut self, cast: &[usize], r: &Estimated) {
        for (&e, &p) in cast.iter().zip(&r.probe) {
            self.probe[e] = p;
        }
        self.pb = Some(r.pb.clone());
    }

    fn run(&mut self, list: &[usize], out: &mut Rows) {
        let (caster, budget) = (self.caster, self.budget);

        self.rays += list.iter().map(|&e| caster.cube_of(e).len() as u64).sum::<u64>();
        for chunk in list.chunks(self.step) {
            // Rows of a step that would not fit, judged by the mean row so far, are not even encoded.
            let kept = self.cast - out.recast;
            let mean = if kept > 0 { out.bytes as f64 / kept as f64 } else { 0.0 };
            self.full |= budget.is_some_and(|b| out.bytes as f64 + mean * chunk.len() as f64 > b as f64);
            let keep = !self.full;
            let (interpolate, pb, albedo, with_sky, done) =
                (self.interpolate, &self.pb, &self.albedo, self.with_sky, self.done);
            let pre = caster.pretrace(chunk);
            let made = in_blocks(chunk, keep, &|e, block| {
                let shared = caster.memo.and_then(|m| m.row_at(Kind::Hemicube, e));
                let r = caster.with_pretraced(pre.as_ref(), e, || {
                    caster.with_row(e, |bytes, entries, seen, tinted| {
                        if let (None, Some(m)) = (shared, caster.memo) {
                            let tail = memo::hemicube_tail(&seen, tinted);
                            let (entries, len) = (entries as u32, bytes.len() as u32);
                            m.add(Kind::Hemicube, Added { e: e as u32, entries, len, tail });
                        }
                        let h0 = match (interpolate, pb, albedo) {
                            (Some(i), Some(pb), Some(albedo)) => {
                                let (h, a) = RowEntries::new(bytes).fold((DVec3::ZERO, 0.0), |(h, a), (p, w)| {
                                    let rho = albedo[p as usize];
                                    (h + pb[p as usize] * w as f64, a + (rho.x + rho.y + rho.z) / 3.0 * w as f64)
                                });
                                let (h, a) = tinted.iter().fold((h, a), |(h, a), &(p, w)| {
                                    let rho = albedo[p as usize] * w;
                                    (h + pb[p as usize] * w, a + (rho.x + rho.y + rho.z) / 3.0)
                                });
                                let sky = if with_sky {
                                    seen.sky * i.map_scale as f64
                                } else {
                                    i.sky.as_dvec3() * (seen.escaped + seen.escaped_through)
                                };
                                let h = h + sky * std::f64::consts::PI;
                                ((h.x + h.y + h.z) / 3.0, a)
                            }
                            _ => (0.0, 0.0),
                        };
                        if shared.is_none() {
                            block.extend_from_slice(bytes);
                        }
                        let shared = shared.map(|at| (at, bytes.len()));
                        (entries, (seen, h0, (!tinted.is_empty()).then(|| as_kept(tinted)), shared))
                    })
                });
                done(1);
                r
            });
            for (elements, (block, rows)) in chunk.chunks(BLOCK).zip(made) {
                let cost = block.as_ref().map_or(0, |b| b.len() + BLOCK_OVERHEAD);
                self.full |= budget.is_some_and(|b| out.bytes + cost > b);
                match block {
                    Some(block) if !self.full => {
                        out.bytes += cost;
                        out.entries += rows.iter().map(|r| r.1).sum::<usize>();
                        out.rows.add_block(block, elements.iter().zip(&rows).map(|(&e, r)| (e, r.0)));
                        for (&e, (_, _, (_, _, _, shared))) in elements.iter().zip(&rows) {
                            if let Some(((file, at), len)) = *shared {
                                out.rows.set_shared(e, file, at);
                                out.bytes += len;
                            }
                        }
                    }
                    _ => out.recast += elements.len(),
                }
                self.cast += elements.len();
                for (&e, (_, _, (seen, h0, tinted, _))) in elements.iter().zip(rows) {
                    self.rays += seen.outline_rays as u64;
                    if tinted.is_some() || seen.escaped_through != DVec3::ZERO || seen.lost_through != DVec3::ZERO {
                        let t = out.tinted_mut(e);
                        let before = t.bytes();
                        t.hemicube = tinted.unwrap_or_default();
                        t.escaped = seen.escaped_through.as_vec3();
                        t.lost = seen.lost_through.as_vec3();
                        out.bytes += t.bytes() - before;
                    }
                    out.escaped[e] = seen.escaped as f32;
                    out.absorbed_unmapped[e] = seen.lost as f32;
                    if self.sampling {
                        out.sampled_share[e] = seen.sampled as f32;
                    }
                    if with_sky {
                        out.sky[e] = seen.sky.as_vec3();
                    }
                    if !self.probe.is_empty() {
                        (self.probe[e], self.reflected[e]) = h0;
                    }
                }
            }
        }
    }
}
