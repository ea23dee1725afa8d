//! Form factors by ray-cast hemicubes: from each element, one ray per hemicube pixel; the pixel's
//! delta form factor goes to the patch the ray hits ("sum the pixels per patch"). Rows are sparse:
//! an element sees few patches compared with all of them.

use crate::hemicube::{frame, Hemicube};
use crate::raster::{Element, Texels};
pub use crate::rows::{encode_row, RowEntries};
use crate::rows::{encode_row_with, RowStore, Scratch, BLOCK_OVERHEAD, EMITTER_MANTISSA, HEMICUBE_MANTISSA};
use crate::trace::{Hit, Tracer};
use crate::unwrap::Unwrap;
use glam::{DVec3, Vec2, Vec3};
use rayon::prelude::*;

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
    /// Per element (empty without interpolation): the anchors whose irradiance it takes the mean of.
    pub anchors: Vec<Option<[u32; 4]>>,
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

    /// Lets go of the encoded rows once the solve is done (the per-element shares stay); a gather
    /// after it would cast every row again.
    pub fn release_rows(&mut self) {
        self.rows.release();
        self.emitter_rows.release();
    }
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

/// A texel of a directly sampled patch, as a shadow ray's target.
#[derive(Clone, Debug)]
struct EmitterTexel {
    /// Sample point on the surface (shadow rays aim at it lifted by the ray offset).
    position: Vec3,
    /// Face normal: it sends from its front only.
    normal: Vec3,
    area: f32,
    patch: u32,
    /// The pieces of surface the texel holds: `Texels::emitter_pieces[range]`.
    pieces: std::ops::Range<u32>,
}

/// Unoccluded form factor from a point `p` with normal `n` to a planar polygon (at most 15
/// corners): Lambert's contour integral Σ θₖ·(n·ĝₖ) / 2π over the polygon's part above the
/// point's tangent plane. Exact at any distance, so a receiver touching an emitter gets its near
/// field right where the point and disc approximations fail.
pub fn point_to_polygon(p: Vec3, n: Vec3, polygon: &[Vec3]) -> f64 {
    let (p, n) = (p.as_dvec3(), n.as_dvec3());
    let mut clipped = [DVec3::ZERO; 16];
    let mut k = 0;
    let m = polygon.len().min(15);
    for i in 0..m {
        let (a, b) = (polygon[i].as_dvec3() - p, polygon[(i + 1) % m].as_dvec3() - p);
        let (da, db) = (n.dot(a), n.dot(b));
        if da >= 0.0 {
            clipped[k] = a;
            k += 1;
        }
        if (da >= 0.0) != (db >= 0.0) {
            clipped[k] = a + (b - a) * (da / (da - db));
            k += 1;
        }
    }
    let mut sum = 0.0;
    for i in 0..k {
        let (a, b) = (clipped[i], clipped[(i + 1) % k]);
        let c = a.cross(b);
        let len = c.length();
        if len > 0.0 {
            sum += len.atan2(a.dot(b)) * n.dot(c) / len;
        }
    }
    sum.abs() / std::f64::consts::TAU
}

/// Emitter texels that are sampled directly however coarse the hemicube (see [`EmitterSampling`]).
pub const MIN_SAMPLED_TEXELS: usize = 2048;

/// Direct emitter sampling: a small bright emitter covers a few hemicube pixels, so whether a
/// pixel's ray hits it or misses it decides a large share of a texel's light, and the grid's
/// aliasing shows as blotches and banded shadows. Instead, every texel casts one shadow ray to
/// each texel of the emitting patches (Wallace, Elmquist, Haines 1989) and, where it is visible,
/// takes that texel's form factor by Lambert's contour formula over its footprint
/// ([`point_to_polygon`]: exact near the emitter too); the hemicube's rays that land on those patches
/// are dropped. The emitters' own radiosity (what they reflect) travels the same way, so bounces
/// stay consistent through the solve. Used when those texels number no more than a hemicube's
/// rays or [`MIN_SAMPLED_TEXELS`], whichever is more (a coarse hemicube then suffices for the rest),
/// and no more than an eighth of all texels: large emitters are what the hemicube samples well.
#[derive(Clone, Debug, Default)]
pub struct EmitterSampling {
    targets: Vec<EmitterTexel>,
    /// Patches gathered by shadow rays.
    pub patches: usize,
    /// The decision, in one line.
    pub decision: String,
}

impl EmitterSampling {
    /// Texels sampled: shadow rays per receiving texel, at most.
    pub fn texels(&self) -> usize {
        self.targets.len()
    }

    /// Decides for these texels and this hemicube; `sampled[p]` is set for each sampled patch.
    fn decide(texels: &Texels, cube_rays: usize, s: &FormFactorSettings, sampled: &mut [bool]) -> EmitterSampling {
        let emits = |e: &Element| !e.hidden && e.emission.max_element() > 0.0;
        let patches: Vec<usize> = (0..texels.patch_area.len())
            .filter(|&p| {
                let (s, t) = (texels.patch_start[p] as usize, texels.patch_start[p + 1] as usize);
                texels.patch_elements[s..t].iter().any(|&e| emits(&texels.elements[e as usize]))
            })
            .collect();
        if patches.is_empty() {
            return EmitterSampling { decision: "no emissive texel: nothing to sample".into(), ..Default::default() };
        }
        // The texels a sampled patch sends from (a hidden one sends nothing).
        let members = |p: usize| {
            let (s, t) = (texels.patch_start[p] as usize, texels.patch_start[p + 1] as usize);
            texels.patch_elements[s..t].iter().copied().filter(|&e| {
                let e = &texels.elements[e as usize];
                !e.hidden && e.area > 0.0
            })
        };
        let n: usize = patches.iter().map(|&p| members(p).count()).sum();
        let limit = cube_rays.max(MIN_SAMPLED_TEXELS).min(texels.elements.len() / 8);
        let (np, nt) = (patches.len(), n);
        if !s.sample_emitters {
            return EmitterSampling {
                decision: format!(
                    "{nt} emissive-patch texel(s) gathered through the hemicube (--emitter-sampling off)"
                ),
                ..Default::default()
            };
        }
        if n > limit {
            return EmitterSampling {
                decision: format!(
                    "{nt} emissive-patch texels gathered through the hemicube: more than the {limit} a texel casts shadow rays to (the hemicube's rays or {MIN_SAMPLED_TEXELS}, whichever is more, and at most an eighth of all texels): large emitters are what the hemicube samples well"
                ),
                ..Default::default()
            };
        }
        let all = &texels.emitter_pieces;
        let mut targets = Vec::with_capacity(n);
        for &p in &patches {
            sampled[p] = true;
            for ei in members(p) {
                let e = &texels.elements[ei as usize];
                let first = all.partition_point(|q| q.0 < ei);
                let end = first + all[first..].iter().take_while(|q| q.0 == ei).count();
                targets.push(EmitterTexel {
                    position: e.position,
                    normal: e.face_normal,
                    area: e.area,
                    patch: p as u32,
                    pieces: first as u32..end as u32,
                });
            }
        }
        EmitterSampling {
            targets,
            patches: np,
            decision: format!(
                "{np} emissive patch(es) sampled directly: a shadow ray from every texel to each of their {nt} texels ({:.1} % of a hemicube's {cube_rays} rays) instead of the hemicube's aliased hits",
                100.0 * nt as f64 / cube_rays.max(1) as f64
            ),
        }
    }
}

/// An element's hemicube placement: ray origin and the frame that maps hemicube directions to world.
#[derive(Clone, Copy, Debug)]
pub struct ElementFrame {
    /// Ray origin: the sample point lifted off the surface along the face normal.
    pub origin: Vec3,
    t: Vec3,
    b: Vec3,
    n: Vec3,
    ng: Vec3,
}

impl ElementFrame {
    /// The frame of element `e`.
    pub fn new(e: &Element, s: &FormFactorSettings) -> ElementFrame {
        let n = e.normal;
        let ng = e.face_normal;
        let (mut t, mut b) = frame(n);
        if s.rotate {
            let key = ((e.atlas as u64) << 42) | ((e.y as u64) << 21) | e.x as u64;
            let phi = (hash(key) >> 40) as f32 / (1u64 << 24) as f32 * std::f32::consts::TAU;
            let (sn, cs) = phi.sin_cos();
            (t, b) = (t * cs + b * sn, b * cs - t * sn);
        }
        ElementFrame { origin: e.position + ng * s.offset, t, b, n, ng }
    }

    /// World direction of hemicube direction `d` (element frame, +z = normal).
    #[inline]
    pub fn direction(&self, d: Vec3) -> Vec3 {
        let mut dir = self.t * d.x + self.b * d.y + self.n * d.z;
        let below = dir.dot(self.ng);
        if below <= 0.0 {
            // A shading normal tilts part of the hemicube under the surface: mirror those rays
            // back above it rather than letting them hit the surface itself.
            dir -= self.ng * (2.0 * below);
        }
        dir
    }
}

/// What one element's hemicube saw besides the patches it hit: the escaping and lost fractions and
/// the weighted sky radiance of the escaping rays.
#[derive(Clone, Copy, Debug, Default)]
pub struct Seen {
    /// Fraction that escapes the scene.
    pub escaped: f64,
    /// Fraction absorbed by back faces and unmapped surface.
    pub lost: f64,
    /// Σ weight × sky radiance over escaping rays.
    pub sky: DVec3,
    /// Fraction that lands on sampled emitters and is dropped (see [`EmitterSampling`]).
    pub sampled: f64,
}

/// What a ray's hit needs of the element a lightmap texel holds, laid out per atlas texel so that
/// a hit's lookup is one small load (the element itself is only looked up for straddling texels).
#[derive(Clone, Copy, Debug)]
pub struct HitCell {
    /// Patch of the element.
    pub patch: u32,
    /// Chart of the element (the low 30 bits; [`HitCell::EMPTY_CHART`] for a texel without one),
    /// whether it straddles (bit 31) and whether its patch is sampled (bit 30).
    bits: u32,
}

impl HitCell {
    const STRADDLES: u32 = 1 << 31;
    const SAMPLED: u32 = 1 << 30;
    /// The chart of a texel without an element: no triangle's.
    pub const EMPTY_CHART: u32 = (1 << 30) - 1;

    /// The element's chart.
    #[inline]
    pub fn chart(self) -> u32 {
        self.bits & Self::EMPTY_CHART
    }

    /// Whether its sample point may be hidden from a hit (see [`Caster::element_at_hit`]).
    #[inline]
    pub fn straddles(self) -> bool {
        self.bits & Self::STRADDLES != 0
    }

    /// Whether its patch is gathered by shadow rays rather than the hemicube ([`EmitterSampling`]).
    #[inline]
    pub fn sampled(self) -> bool {
        self.bits & Self::SAMPLED != 0
    }
}

/// Per atlas, a [`HitCell`] per texel; `sampled` tells which patches are gathered by shadow rays.
fn hit_cells(texels: &Texels, sampled: &[bool]) -> Vec<Vec<HitCell>> {
    texels
        .grids
        .iter()
        .map(|grid| {
            grid.iter()
                .map(|&e| {
                    let Some(el) = texels.elements.get(e as usize) else {
                        return HitCell { patch: 0, bits: HitCell::EMPTY_CHART };
                    };
                    debug_assert!(el.chart < HitCell::EMPTY_CHART, "more than 2³⁰ charts");
                    let mut bits = el.chart;
                    bits |= if el.straddles { HitCell::STRADDLES } else { 0 };
                    bits |= if sampled[el.patch as usize] { HitCell::SAMPLED } else { 0 };
                    HitCell { patch: el.patch, bits }
                })
                .collect()
        })
        .collect()
}

/// Everything a hemicube cast needs: the form-factor pass builds rows with it, the solve casts again
/// the rows that were not kept.
#[derive(Clone)]
pub struct Caster<'a> {
    /// Elements and patches.
    pub texels: &'a Texels,
    /// Lightmap UVs (hit → texel).
    pub unwrap: &'a Unwrap,
    /// The scene's BVH.
    pub tracer: &'a Tracer,
    /// Directions and weights.
    pub cube: &'a Hemicube,
    /// Offset, rotation, sky.
    pub settings: &'a FormFactorSettings,
    /// How emitters are gathered.
    pub emitters: EmitterSampling,
    cells: Vec<Vec<HitCell>>,
    tris: Vec<HitTri>,
}

/// Per scene triangle: its lightmap UVs in texels (corner 0 and the edges to corners 1 and 2), atlas
/// and chart.
#[derive(Clone, Copy, Debug)]
struct HitTri {
    p0: Vec2,
    e1: Vec2,
    e2: Vec2,
    atlas: u32,
    chart: u32,
}

/// A row being summed: a weight per patch, and the patches touched (the first `n` of `touched`,
/// which has room for one more than the most additions a row makes).
struct Sums<'a> {
    acc: &'a mut [f64],
    touched: &'a mut [u32],
    n: usize,
}

impl Sums<'_> {
    #[inline]
    fn add(&mut self, p: u32, w: f64) {
        let slot = &mut self.acc[p as usize];
        // Without a branch: whether a patch is new is as good as random from ray to ray.
        self.touched[self.n] = p;
        self.n += (*slot == 0.0) as usize;
        *slot += w;
    }
}

/// Per thread: a weight per patch (all zero between rows), the patches a row touched, the row's
/// encoding and the encoder's buffers.
#[derive(Default)]
struct RowBuffers {
    acc: Vec<f64>,
    touched: Vec<u32>,
    bytes: Vec<u8>,
    scratch: Scratch,
}

thread_local! {
    /// Per thread, a hemicube's hits and their rays, reused from cast to cast.
    static HITS: std::cell::RefCell<Vec<(Hit, u32)>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, reused from row to row.
    static ROW_SUMS: std::cell::RefCell<RowBuffers> = std::cell::RefCell::new(RowBuffers::default());
}

impl<'a> Caster<'a> {
    /// A caster over these texels (taken as they are now: patches split and straddling texels
    /// marked).
    pub fn new(
        texels: &'a Texels,
        unwrap: &'a Unwrap,
        tracer: &'a Tracer,
        cube: &'a Hemicube,
        settings: &'a FormFactorSettings,
    ) -> Caster<'a> {
        let mut sampled = vec![false; texels.patch_area.len()];
        let emitters = EmitterSampling::decide(texels, cube.len(), settings, &mut sampled);
        let cells = hit_cells(texels, &sampled);
        let tris = tracer
            .tris
            .iter()
            .map(|r| {
                let ii = r.instance as usize;
                let u = &unwrap.uvs[ii];
                let ai = unwrap.atlas_of_instance[ii];
                let atlas = &unwrap.atlases[ai];
                let size = Vec2::new(atlas.width as f32, atlas.height as f32);
                let t = r.triangle as usize;
                let [p0, p1, p2] = u.corners(t).map(|c| c * size);
                HitTri { p0, e1: p1 - p0, e2: p2 - p0, atlas: ai as u32, chart: u.chart[t] }
            })
            .collect();
        Caster { texels, unwrap, tracer, cube, settings, emitters, cells, tris }
    }

    /// Maps a hit on a triangle to the element whose texel holds that point.
    ///
    /// `seen_from` is the hit point lifted off the surface: an element that straddles an occluder (its
    /// texel runs under a wall, say) is only taken when its sample point is visible from there;
    /// otherwise the nearest visible element of the same chart is, so a texel whose sample point lies
    /// beyond a thin wall cannot carry that side's light to this one.
    pub fn element_at_hit(&self, hit: &Hit, seen_from: Vec3) -> Option<HitCell> {
        let (tracer, texels, offset) = (self.tracer, self.texels, self.settings.offset);
        let ht = self.tris[hit.tri as usize];
        let ai = ht.atlas as usize;
        let atlas = &self.unwrap.atlases[ai];
        let p = ht.p0 + ht.e1 * hit.u + ht.e2 * hit.v;
        let (cells, grid) = (&self.cells[ai], &texels.grids[ai]);
        let (w, h) = (atlas.width as i64, atlas.height as i64);
        // Truncation of a non-negative value is its floor (and needs no libm call); below 0 both clamp
        // to texel 0.
        let (x, y) = ((p.x.max(0.0) as i64).min(w - 1), (p.y.max(0.0) as i64).min(h - 1));
        let chart = ht.chart;
        let visible = |k: usize| {
            if !cells[k].straddles() {
                return true;
            }
            let el = &texels.elements[grid[k] as usize];
            let target = el.position + el.face_normal * offset;
            let d = target - seen_from;
            let len = d.length();
            len <= 0.0 || !tracer.any_hit(seen_from, d / len, len * (1.0 - 1e-4))
        };
        let k = (y * w + x) as usize;
        if cells[k].chart() == chart && visible(k) {
            return Some(cells[k]);
        }
        // The texel belongs to another chart's claim, is empty (a sliver), or its sample point is
        // hidden from the hit: take the nearest usable texel of the same chart.
        // At most the 8 neighbours, on the stack (this runs for a good share of all hits).
        let mut candidates = [(0.0f32, 0u32); 8];
        let mut n = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (xx, yy) = (x + dx, y + dy);
                if (dx, dy) == (0, 0) || xx < 0 || yy < 0 || xx >= w || yy >= h {
                    continue;
                }
                let k = (yy * w + xx) as u32;
                if cells[k as usize].chart() == chart {
                    candidates[n] = ((Vec2::new(xx as f32 + 0.5, yy as f32 + 0.5) - p).length_squared(), k);
                    n += 1;
                }
            }
        }
        let candidates = &mut candidates[..n];
        // Nearest first, ties by element.
        candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(grid[a.1 as usize].cmp(&grid[b.1 as usize])));
        candidates.iter().map(|c| c.1 as usize).find(|&k| visible(k)).map(|k| cells[k])
    }

    /// Casts element `e`'s hemicube; `hit(patch, weight)` is told every ray that lands on a patch,
    /// in ray order.
    pub fn cast(&self, e: usize, mut hit: impl FnMut(u32, f64)) -> Seen {
        let (texels, tracer, s) = (self.texels, self.tracer, self.settings);
        let frame = ElementFrame::new(&texels.elements[e], s);
        let origin = frame.origin;
        let mut seen = Seen::default();
        HITS.with_borrow_mut(|hits| {
            // The rays first, then the texels they hit: the traversal runs in a loop of its own,
            // and the lookups of a whole hemicube overlap each other's cache misses.
            hits.clear();
            let (weights, sky) = (&self.cube.weights, &s.sky);
            let dirs = self.cube.directions.iter().map(|d| frame.direction(*d));
            tracer.closest_from(origin, dirs, |k, dir, found| {
                let w = weights[k] as f64;
                match found {
                    None => {
                        seen.escaped += w;
                        if let Some(map) = sky {
                            seen.sky += map.radiance(dir).as_dvec3() * w;
                        }
                    }
                    // An element is one-sided: it gathers through its front hemisphere and sends
                    // from its front face only. A back face (double-sided or not) therefore
                    // absorbs and emits nothing; treating it as the front texel would let a
                    // double-sided emitter light what lies behind it without paying for it.
                    Some(h) if dir.dot(tracer.face_normals[h.tri as usize]) >= 0.0 => seen.lost += w,
                    Some(h) => hits.push((h, k as u32)),
                }
            });
            for (h, k) in hits.iter() {
                let (dir, w) = (frame.direction(self.cube.directions[*k as usize]), self.cube.weights[*k as usize]);
                let at = origin + dir * h.t + tracer.face_normals[h.tri as usize] * s.offset;
                match self.element_at_hit(h, at) {
                    // Gathered by its shadow rays ([`Caster::sample`]).
                    Some(c) if c.sampled() => seen.sampled += w as f64,
                    Some(c) => hit(c.patch, w as f64),
                    None => seen.lost += w as f64,
                }
            }
        });
        seen
    }

    /// Element `e`'s shadow rays to the texels of the sampled emitters: `hit(patch, form factor)`
    /// for each one it sees, in target order. The form factor is Lambert's formula over the
    /// texel's pieces of surface from the sample point on the surface (so that a closed scene's
    /// form factors sum to exactly 1); the ray runs between the lifted points. Returns the rays.
    pub fn sample(&self, e: usize, mut hit: impl FnMut(u32, f64)) -> u64 {
        let (texels, tracer, s) = (self.texels, self.tracer, self.settings);
        let el = &texels.elements[e];
        let origin = el.position + el.face_normal * s.offset;
        let mut rays = 0;
        for t in &self.emitters.targets {
            let d = t.position + t.normal * s.offset - origin;
            let r2 = d.length_squared();
            if r2 <= 0.0 || !r2.is_finite() {
                continue;
            }
            let r = r2.sqrt();
            let dir = d / r;
            let (cos_i, cos_j) = (el.normal.dot(dir), -t.normal.dot(dir));
            if cos_i <= 0.0 || cos_j <= 0.0 || el.face_normal.dot(dir) <= 0.0 {
                continue;
            }
            rays += 1;
            if tracer.any_hit(origin, dir, r * (1.0 - 1e-4)) {
                continue;
            }
            let f = if t.pieces.is_empty() {
                // The disc approximation, bounded where r → 0.
                t.area as f64 * cos_i as f64 * cos_j as f64 / (std::f64::consts::PI * r2 as f64 + t.area as f64)
            } else {
                let pieces = &texels.emitter_pieces[t.pieces.start as usize..t.pieces.end as usize];
                pieces.iter().map(|q| point_to_polygon(el.position, el.normal, &q.1)).sum()
            };
            if f > 0.0 {
                hit(t.patch, f);
            }
        }
        rays
    }

    /// Sums what `fill` adds per patch (in its order: the same sums whatever the thread) and
    /// encodes the row; `f` is handed the encoding, its entry count and what `fill` returned.
    fn encoded<X, R>(
        &self,
        mantissa: u32,
        fill: impl FnOnce(&mut Sums) -> X,
        f: impl FnOnce(&[u8], usize, X) -> R,
    ) -> R {
        let n_patches = self.texels.patch_area.len();
        ROW_SUMS.with_borrow_mut(|RowBuffers { acc, touched, bytes, scratch }| {
            // All zero since the previous row; grown once per thread, not zeroed per job.
            if acc.len() < n_patches {
                acc.resize(n_patches, 0.0);
            }
            // A hemicube adds at most a weight per ray, an emitter row one per target.
            let most = self.cube.len().max(self.emitters.targets.len()) + 1;
            if touched.len() < most {
                touched.resize(most, 0);
            }
            let mut sums = Sums { acc, touched, n: 0 };
            let x = fill(&mut sums);
            let n = sums.n;
            let touched = &mut touched[..n];
            // In patch order: a row touching a good share of all patches reads them off the
            // accumulator in order, a sparse one sorts what it touched (the same row either way).
            let mut row = std::mem::take(&mut scratch.row);
            row.clear();
            if touched.len() * 8 >= n_patches {
                row.extend(
                    acc[..n_patches]
                        .iter_mut()
                        .enumerate()
                        .filter(|(_, w)| **w != 0.0)
                        .map(|(p, w)| (p as u32, std::mem::take(w))),
                );
            } else {
                touched.sort_unstable();
                row.extend(touched.iter().map(|&p| (p, std::mem::take(&mut acc[p as usize]))));
            }
            bytes.clear();
            encode_row_with(&row, mantissa, bytes, scratch);
            let n = row.len();
            scratch.row = row;
            f(bytes, n, x)
        })
    }

    /// Casts element `e`'s hemicube, sums its rays per patch and encodes the row; `f` is handed the
    /// encoding, its entry count and what else the hemicube saw.
    pub fn with_row<R>(&self, e: usize, f: impl FnOnce(&[u8], usize, Seen) -> R) -> R {
        self.encoded(HEMICUBE_MANTISSA, |sums| self.cast(e, |p, w| sums.add(p, w)), f)
    }

    /// Element `e`'s row to the sampled emitters ([`Caster::sample`]), encoded like a hemicube
    /// row; `f` is handed the encoding, its entry count and the shadow rays cast.
    pub fn with_emitter_row<R>(&self, e: usize, f: impl FnOnce(&[u8], usize, u64) -> R) -> R {
        self.encoded(EMITTER_MANTISSA, |sums| self.sample(e, |p, w| sums.add(p, w)), f)
    }

    /// Irradiance gathered by every element from patch radiosities `patch_b`, each row read once:
    /// through its kept row, or through the same row cast and encoded again, so that which rows a
    /// memory limit keeps does not change a single bit of the answer; an interpolated texel takes
    /// the mean of its anchors' hemicube gathers. Every texel adds its own row to the sampled
    /// emitters.
    pub fn gather_all(&self, rows: &Rows, patch_b: &[DVec3]) -> Vec<DVec3> {
        let n = self.texels.elements.len();
        let interpolated = |e: usize| matches!(rows.anchors.get(e), Some(Some(_)));
        let mut h: Vec<DVec3> = (0..n)
            .into_par_iter()
            .with_min_len(256)
            .map(|e| if interpolated(e) { DVec3::ZERO } else { self.gather_own(rows, e, patch_b) })
            .collect();
        if rows.interpolated > 0 {
            // In place: anchors cast their own hemicubes, they are never interpolated themselves.
            for e in 0..n {
                if let Some(set) = rows.anchors[e] {
                    h[e] = set.iter().map(|&a| h[a as usize]).sum::<DVec3>() * 0.25;
                }
            }
        }
        if !rows.emitter_rows.is_empty() {
            let sum = |row: RowEntries| row.fold(DVec3::ZERO, |h, (p, w)| h + patch_b[p as usize] * w as f64);
            h.par_iter_mut().with_min_len(256).enumerate().for_each(|(e, h)| {
                *h += match rows.emitter_row(e) {
                    Some(row) => sum(row),
                    None => self.with_emitter_row(e, |bytes, _, _| sum(RowEntries::new(bytes))),
                }
            });
        }
        h
    }

    fn gather_own(&self, rows: &Rows, e: usize, patch_b: &[DVec3]) -> DVec3 {
        let sum = |row: RowEntries| row.fold(DVec3::ZERO, |h, (p, w)| h + patch_b[p as usize] * w as f64);
        match rows.row(e) {
            Some(row) => sum(row),
            None => self.with_row(e, |bytes, _, _| sum(RowEntries::new(bytes))),
        }
    }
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

/// Hemicube interpolation (as in ands/lightmapper): hemicubes are cast at every other texel in
/// each direction (the anchors) first; a texel between anchors of its own chart whose first-bounce
/// irradiance agrees to `threshold` takes their mean instead of casting its own, and every other
/// texel casts. Saves up to three quarters of the rays where light is smooth; shadow edges and
/// contacts, where anchors disagree, keep their own hemicubes.
#[derive(Clone, Copy, Debug)]
pub struct Interpolate<'a> {
    /// Largest spread (max − min) of the anchors' first-bounce irradiance, relative to their mean,
    /// at which a texel is interpolated.
    pub threshold: f32,
    /// Per element: radiosity before any bounce (π·emission + ρ·direct light of punctual lights).
    pub b0: &'a [Vec3],
    /// The uniform sky's radiance (ignored with an environment map, whose radiance rows carry).
    pub sky: Vec3,
}

/// Area-weighted mean of `b` over each patch's elements.
pub fn patch_means(texels: &Texels, b: &[DVec3]) -> Vec<DVec3> {
    (0..texels.patch_area.len())
        .into_par_iter()
        .map(|p| {
            let (s, e) = (texels.patch_start[p] as usize, texels.patch_start[p + 1] as usize);
            let mut acc = DVec3::ZERO;
            for &el in &texels.patch_elements[s..e] {
                acc += b[el as usize] * texels.elements[el as usize].area as f64;
            }
            let a = texels.patch_area[p] as f64;
            if a > 0.0 {
                acc / a
            } else {
                DVec3::ZERO
            }
        })
        .collect()
}

/// For each element, the anchors it could be interpolated from: the two or four nearest texels at
/// even (x, y) of the same chart, unoccluded and facing the same way. `None` for anchors, and for
/// texels without a full set (chart borders, straddling or covered texels), which cast.
fn anchor_sets(texels: &Texels, unwrap: &Unwrap) -> Vec<Option<[u32; 4]>> {
    let usable = |e: u32, of: &Element| {
        let a = &texels.elements[e as usize];
        a.chart == of.chart && !a.straddles && !a.hidden && a.normal.dot(of.normal) > 0.9
    };
    texels
        .elements
        .par_iter()
        .map(|el| {
            let (x, y) = (el.x as i64, el.y as i64);
            if (x % 2 == 0 && y % 2 == 0) || el.straddles || el.hidden {
                return None;
            }
            let atlas = &unwrap.atlases[el.atlas as usize];
            let (w, h) = (atlas.width as i64, atlas.height as i64);
            let grid = &texels.grids[el.atlas as usize];
            let at = |dx: i64, dy: i64| -> Option<u32> {
                let (xx, yy) = (x + dx, y + dy);
                if xx < 0 || yy < 0 || xx >= w || yy >= h {
                    return None;
                }
                let e = grid[(yy * w + xx) as usize];
                (e != u32::MAX && usable(e, el)).then_some(e)
            };
            let set = match (x % 2 != 0, y % 2 != 0) {
                (true, false) => [at(-1, 0)?, at(1, 0)?, at(-1, 0)?, at(1, 0)?],
                (false, true) => [at(0, -1)?, at(0, 1)?, at(0, -1)?, at(0, 1)?],
                _ => [at(-1, -1)?, at(1, -1)?, at(-1, 1)?, at(1, 1)?],
            };
            Some(set)
        })
        .collect()
}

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
    let texels = caster.texels;
    let n = texels.elements.len();
    let with_sky = caster.settings.sky.is_some();
    let mut out = Rows {
        rows: RowStore::new(n),
        escaped: vec![0.0; n],
        absorbed_unmapped: vec![0.0; n],
        sky: if with_sky { vec![Vec3::ZERO; n] } else { Vec::new() },
        ..Default::default()
    };
    let step = if budget.is_some() { STEP } else { UNBOUNDED_STEP };
    // Per element: the anchors it may take the mean of (empty without interpolation); what is left
    // of it after the first pass becomes `out.anchors`.
    let mut sets = match interpolate {
        Some(_) => anchor_sets(texels, caster.unwrap),
        None => Vec::new(),
    };
    // Rows to the sampled emitters first (a few shadow rays per texel), with the light each brings.
    let sampling = !caster.emitters.targets.is_empty();
    let mut b0: Option<Vec<DVec3>> = interpolate.map(|i| i.b0.iter().map(|b| b.as_dvec3()).collect());
    let pe0 = b0.as_ref().filter(|_| sampling).map(|b0| patch_means(texels, b0));
    if sampling {
        out.emitter_rows = RowStore::new(n);
        out.sampled_share = vec![0.0; n];
        let share = budget.map(|b| b / 4);
        let mut emitter_full = false;
        let all: Vec<usize> = (0..n).collect();
        for chunk in all.chunks(step) {
            let made = in_blocks(chunk, true, &|e, block| {
                caster.with_emitter_row(e, |bytes, entries, rays| {
                    let h = pe0.as_ref().map_or(DVec3::ZERO, |pe| {
                        RowEntries::new(bytes).fold(DVec3::ZERO, |h, (p, w)| h + pe[p as usize] * w as f64)
                    });
                    block.extend_from_slice(bytes);
                    (entries, (rays, h))
                })
            });
            for (elements, (block, rows)) in chunk.chunks(BLOCK).zip(made) {
                for (&e, &(_, _, (rays, h))) in elements.iter().zip(&rows) {
                    out.emitter_rays += rays;
                    // With emitters sampled the hemicube no longer sees them: what the anchors
                    // gather first, by which interpolation judges them, is their light's bounce.
                    if let Some(b0) = b0.as_mut() {
                        b0[e] += texels.elements[e].albedo.as_dvec3() * h;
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
                }
            }
        }
    }
    // What the anchors' hemicubes gather first, by which interpolation judges them.
    let pb0 = b0.map(|b0| patch_means(texels, &b0));
    // First-bounce irradiance of every element cast so far (the anchors' tells whether a texel
    // between them can be interpolated).
    let mut probe = vec![0.0f64; if interpolate.is_some() { n } else { 0 }];
    let mut full = false;
    let mut cast = 0usize;
    let mut pass = |list: &[usize], out: &mut Rows, probe: &mut Vec<f64>| {
        for chunk in list.chunks(step) {
            // Rows of a step that would not fit, judged by the mean row so far, are not even encoded.
            let kept = cast - out.recast;
            let mean = if kept > 0 { out.bytes as f64 / kept as f64 } else { 0.0 };
            full |= budget.is_some_and(|b| out.bytes as f64 + mean * chunk.len() as f64 > b as f64);
            let keep = !full;
            let made = in_blocks(chunk, keep, &|e, block| {
                let r = caster.with_row(e, |bytes, entries, seen| {
                    let h0 = match (interpolate, &pb0) {
                        (Some(i), Some(pb)) => {
                            let h = RowEntries::new(bytes).fold(DVec3::ZERO, |h, (p, w)| h + pb[p as usize] * w as f64);
                            let sky = if with_sky { seen.sky } else { i.sky.as_dvec3() * seen.escaped };
                            let h = h + sky * std::f64::consts::PI;
                            (h.x + h.y + h.z) / 3.0
                        }
                        _ => 0.0,
                    };
                    block.extend_from_slice(bytes);
                    (entries, (seen, h0))
                });
                done(1);
                r
            });
            for (elements, (block, rows)) in chunk.chunks(BLOCK).zip(made) {
                let cost = block.as_ref().map_or(0, |b| b.len() + BLOCK_OVERHEAD);
                full |= budget.is_some_and(|b| out.bytes + cost > b);
                match block {
                    Some(block) if !full => {
                        out.bytes += cost;
                        out.entries += rows.iter().map(|r| r.1).sum::<usize>();
                        out.rows.add_block(block, elements.iter().zip(&rows).map(|(&e, r)| (e, r.0)));
                    }
                    _ => out.recast += elements.len(),
                }
                cast += elements.len();
                for (&e, &(_, _, (seen, h0))) in elements.iter().zip(&rows) {
                    out.escaped[e] = seen.escaped as f32;
                    out.absorbed_unmapped[e] = seen.lost as f32;
                    if sampling {
                        out.sampled_share[e] = seen.sampled as f32;
                    }
                    if with_sky {
                        out.sky[e] = seen.sky.as_vec3();
                    }
                    if !probe.is_empty() {
                        probe[e] = h0;
                    }
                }
            }
        }
    };
    let first: Vec<usize> = (0..n).filter(|&e| sets.get(e).is_none_or(|s| s.is_none())).collect();
    pass(&first, &mut out, &mut probe);
    if let Some(i) = interpolate {
        // Dark texels beside bright ones are told apart by the scene's light level, not their own.
        let level = first.iter().map(|&e| probe[e]).sum::<f64>() / first.len().max(1) as f64;
        let mut second = Vec::new();
        for (e, slot) in sets.iter_mut().enumerate() {
            let Some(set) = *slot else { continue };
            let h = set.map(|a| probe[a as usize]);
            let (lo, hi) = (h.iter().cloned().fold(f64::INFINITY, f64::min), h.iter().cloned().fold(0.0, f64::max));
            let mean = h.iter().sum::<f64>() / 4.0;
            let lost = set.iter().map(|&a| out.absorbed_unmapped[a as usize]).fold(0.0, f32::max);
            if lost < 0.1 && hi - lo <= i.threshold as f64 * mean.max(0.02 * level) {
                let avg = |v: &[f32]| set.iter().map(|&a| v[a as usize]).sum::<f32>() / 4.0;
                out.escaped[e] = avg(&out.escaped);
                out.absorbed_unmapped[e] = avg(&out.absorbed_unmapped);
                if sampling {
                    out.sampled_share[e] = avg(&out.sampled_share);
                }
                if with_sky {
                    out.sky[e] = set.iter().map(|&a| out.sky[a as usize]).sum::<Vec3>() / 4.0;
                }
                out.interpolated += 1;
            } else {
                *slot = None;
                second.push(e);
            }
        }
        out.anchors = sets;
        done(out.interpolated as u64);
        pass(&second, &mut out, &mut probe);
    }
    out.rays = cast as u64 * caster.cube.len() as u64;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lamberts_formula_gives_the_closed_forms_and_clips_at_the_horizon() {
        let sq = |h: f32, s: f32| [(-s, -s), (s, -s), (s, s), (-s, s)].map(|(x, y)| Vec3::new(x, y, h));
        // A point under the centre of a square of half-side a at height 1:
        // F = (2/π)·2·(x/√(1+x²))·atan(x/√(1+x²)) with x = a.
        let a = 0.5f64;
        let q = a / (1.0 + a * a).sqrt();
        let exact = 4.0 / std::f64::consts::PI * q * q.atan();
        let f = point_to_polygon(Vec3::ZERO, Vec3::Z, &sq(1.0, 0.5));
        assert!((f - exact).abs() < 1e-6, "{f} vs {exact}");
        // An unbounded plane above fills the hemisphere: F → 1.
        assert!((point_to_polygon(Vec3::ZERO, Vec3::Z, &sq(1.0, 1e5)) - 1.0).abs() < 1e-4);
        // A wall standing on the horizon, half below it: only the half above counts.
        let wall = |z0: f32| {
            [Vec3::new(1.0, -1.0, z0), Vec3::new(1.0, 1.0, z0), Vec3::new(1.0, 1.0, 1.0), Vec3::new(1.0, -1.0, 1.0)]
        };
        let (whole, clipped) =
            (point_to_polygon(Vec3::ZERO, Vec3::Z, &wall(-1.0)), point_to_polygon(Vec3::ZERO, Vec3::Z, &wall(0.0)));
        assert!(whole > 0.0 && (whole - clipped).abs() < 1e-9, "{whole} vs {clipped}");
        // Behind the tangent plane: nothing; the winding does not matter.
        assert_eq!(point_to_polygon(Vec3::ZERO, Vec3::Z, &sq(-1.0, 0.5)), 0.0);
        let mut rev = sq(1.0, 0.5);
        rev.reverse();
        assert!((point_to_polygon(Vec3::ZERO, Vec3::Z, &rev) - exact).abs() < 1e-6);
    }
}
