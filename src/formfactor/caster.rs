//! Hemicube casting: an element's rays, the texel each hit lands on, and the encoded row.

use super::emitters::EmitterSampling;
use super::memo::{self, Kind, RowMemo};
use super::{hash, FormFactorSettings, Rows};
use crate::hemicube::{frame, Hemicube, Outline};
use crate::raster::{Element, Texels};
use crate::rows::{encode_row_with, RowEntries, Scratch, HEMICUBE_MANTISSA};
use crate::scene::Scene;
use crate::trace::{Hit, Tracer, MAX_PANES};
use crate::unwrap::Unwrap;
use glam::{DVec3, Vec2, Vec3, Vec3A};
use rayon::prelude::*;

/// An element's hemicube placement: ray origin and the frame that maps hemicube directions to world.
#[derive(Clone, Copy, Debug, PartialEq)]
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

    /// World direction `w` in the element's frame (+z the normal), unmirrored.
    #[inline]
    pub fn local(&self, w: Vec3) -> Vec3 {
        Vec3::new(w.dot(self.t), w.dot(self.b), w.dot(self.n))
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
    /// Σ weight × direction over escaping rays (world space; with a sky map, × the map's
    /// luminance in that direction): the sky's share of a directional lightmap
    /// ([`crate::direction`]).
    pub escaped_dir: DVec3,
    /// Fraction that lands on sampled emitters and is dropped (see [`EmitterSampling`]).
    pub sampled: f64,
    /// Per channel, the weight that escapes the scene through transmissive surfaces (their
    /// transmittances multiplied in).
    pub escaped_through: DVec3,
    /// Rays cast beyond a ray per pixel: the parts of the pixels on the sky's outline.
    pub outline_rays: u32,
    /// Per channel, the weight absorbed by back faces behind transmissive surfaces, by the backs of
    /// transmissive surfaces themselves (what they do not let through) and by unmapped surface
    /// behind them.
    pub lost_through: DVec3,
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

/// A hemicube ray: its world direction, weight and closest hit, and whether it is a pixel whose
/// parts were cast instead (their rays follow the pixels').
#[derive(Clone, Copy, Debug)]
struct Traced {
    dir: Vec3,
    w: f32,
    found: Option<Hit>,
    split: bool,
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
    /// The scene (its triangles, for a receiver's texel seen up close by emitter sampling).
    pub scene: &'a Scene,
    /// Elements and patches.
    pub texels: &'a Texels,
    /// Lightmap UVs (hit → texel).
    pub unwrap: &'a Unwrap,
    /// The scene's BVH.
    pub tracer: &'a Tracer,
    /// Directions and weights.
    pub cube: &'a Hemicube,
    /// The hemicube of the texels interpolation's refinement casts, and per element whether it
    /// cast in the first round (with `cube`); `None`: every texel casts `cube`
    /// ([`crate::Settings::refine_hemicube_for`]).
    pub refine: Option<(&'a Hemicube, &'a [bool])>,
    /// Offset, rotation, sky.
    pub settings: &'a FormFactorSettings,
    /// How emitters are gathered.
    pub emitters: EmitterSampling,
    cells: Vec<Vec<HitCell>>,
    tris: Vec<HitTri>,
    /// The bake cache's rows, read instead of casting where it holds them; the pass adds the rows
    /// it casts (see [`crate::cache`]).
    pub memo: Option<&'a dyn RowMemo>,
    /// Where the sky's slivers are looked for: which pixels the first lattice's texels see the
    /// sky through ([`super::Slivers`]).
    pub slivers: Option<std::sync::Arc<super::Slivers>>,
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
pub(super) struct Sums<'a> {
    acc: &'a mut [f64],
    touched: &'a mut [u32],
    n: usize,
}

impl Sums<'_> {
    #[inline]
    pub(super) fn add(&mut self, p: u32, w: f64) {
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

/// Marks a hemicube hit on a transmissive surface (the ray index's top bit).
const PANE_HIT: u32 = 1 << 31;

thread_local! {
    /// Per thread, a hemicube's hits and their rays (with [`PANE_HIT`] on transmissive surfaces),
    /// reused from cast to cast.
    static HITS: std::cell::RefCell<Vec<(Hit, u32)>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, a hemicube's rays ([`Caster::traced`]), reused from cast to cast.
    static RAYS: std::cell::RefCell<Vec<Traced>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, a hemicube's hits behind transmissive surfaces, their rays and what the
    /// surfaces let through.
    static THROUGH: std::cell::RefCell<Vec<(Hit, u32, Vec3)>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, a row's entries behind transmissive surfaces, summed by patch.
    static TINTED: std::cell::RefCell<Vec<(u32, DVec3)>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, the pixels a cast sends again at their parts for the sky's slivers.
    static FORCED: std::cell::RefCell<Vec<bool>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per thread, reused from row to row.
    static ROW_SUMS: std::cell::RefCell<RowBuffers> = std::cell::RefCell::new(RowBuffers::default());
}

impl<'a> Caster<'a> {
    /// A caster over these texels (taken as they are now: patches split and straddling texels
    /// marked).
    pub fn new(
        scene: &'a Scene,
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
        let (refine, memo, slivers) = (None, None, None);
        Caster { scene, texels, unwrap, tracer, cube, refine, settings, emitters, cells, tris, memo, slivers }
    }

    /// The hemicube element `e` casts: `cube` in the first round, the refinement's after it.
    #[inline]
    pub fn cube_of(&self, e: usize) -> &'a Hemicube {
        match &self.refine {
            Some((cube, first)) if !first[e] => cube,
            _ => self.cube,
        }
    }

    /// Maps a hit on a triangle to the element whose texel holds that point.
    ///
    /// `seen_from` is the hit point lifted off the surface: an element that straddles an occluder (its
    /// texel runs under a wall, say) is only taken when its sample point is visible from there;
    /// otherwise the nearest visible element of the same chart is, so a texel whose sample point lies
    /// beyond a thin wall cannot carry that side's light to this one.
    pub fn element_at_hit(&self, hit: &Hit, seen_from: Vec3) -> Option<HitCell> {
        self.texel_at_hit(hit, seen_from).map(|(ai, k)| self.cells[ai][k])
    }

    /// The element [`Caster::element_at_hit`] takes for a hit: its index, and whether its patch is
    /// gathered by shadow rays rather than by rays that happen to hit it ([`EmitterSampling`]).
    pub fn element_index_at_hit(&self, hit: &Hit, seen_from: Vec3) -> Option<(u32, bool)> {
        self.texel_at_hit(hit, seen_from).map(|(ai, k)| (self.texels.grids[ai][k], self.cells[ai][k].sampled()))
    }

    /// [`Caster::element_at_hit`]'s texel: its atlas and its index in the atlas's grid.
    fn texel_at_hit(&self, hit: &Hit, seen_from: Vec3) -> Option<(usize, usize)> {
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
            return Some((ai, k));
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
        candidates.iter().map(|c| c.1 as usize).find(|&k| visible(k)).map(|k| (ai, k))
    }

    /// Casts element `e`'s hemicube; `hit(patch, weight)` is told every ray that lands on a patch,
    /// in ray order, and `tinted(patch, weight × transmittance)` every ray that lands on one
    /// through transmissive surfaces (`Caster::cast_through`).
    /// `hit` is also told the ray's world direction.
    pub fn cast(&self, e: usize, hit: impl FnMut(u32, f64, Vec3), tinted: impl FnMut(u32, DVec3)) -> Seen {
        self.cast_each(e, hit, tinted, |_, _| {})
    }

    /// [`Caster::cast`], also telling `escaped(weight, direction)` every ray that leaves the
    /// scene unblocked (the direction study, [`crate::direction::study`], weighs them one by one).
    pub fn cast_each(
        &self,
        e: usize,
        hit: impl FnMut(u32, f64, Vec3),
        tinted: impl FnMut(u32, DVec3),
        escaped: impl FnMut(f64, Vec3),
    ) -> Seen {
        self.cast_framed(e, ElementFrame::new(&self.texels.elements[e], self.settings), hit, tinted, escaped)
    }

    /// Element `e`'s gather of patch radiosities `patch_b` by a hemicube turned to its face normal
    /// and its emitter row from the face normal, both cast afresh (never read from the cache), and
    /// what else that hemicube saw: the reciprocal gather of a texel whose shading normal leaves
    /// its face, for the energy audit's share of the shading normals.
    pub fn gather_along_face(&self, e: usize, patch_b: &[DVec3]) -> (DVec3, Seen) {
        let mut el = self.texels.elements[e].clone();
        el.normal = el.face_normal;
        let mut h = DVec3::ZERO;
        let mut tint = DVec3::ZERO;
        let seen = self.cast_framed(
            e,
            ElementFrame::new(&el, self.settings),
            |p, w, _| h += patch_b[p as usize] * w,
            |p, w| tint += patch_b[p as usize] * w,
            |_, _| {},
        );
        if !self.emitters.targets.is_empty() {
            self.sample_from(&el, |p, f| h += patch_b[p as usize] * f, |p, w| tint += patch_b[p as usize] * w);
        }
        (h + tint, seen)
    }

    /// [`Caster::cast_each`] from `frame`.
    fn cast_framed(
        &self,
        e: usize,
        frame: ElementFrame,
        mut hit: impl FnMut(u32, f64, Vec3),
        mut tinted: impl FnMut(u32, DVec3),
        mut escaped: impl FnMut(f64, Vec3),
    ) -> Seen {
        let (tracer, s) = (self.tracer, self.settings);
        let origin = frame.origin;
        let mut seen = Seen::default();
        let panes = tracer.has_panes();
        let cube = self.cube_of(e);
        RAYS.with_borrow_mut(|rays| {
            HITS.with_borrow_mut(|hits| {
                seen.outline_rays = self.traced(e, cube, &frame, rays) as u32;
                // The rays first, then the texels they hit: the traversal runs in a loop of its own,
                // and the lookups of a whole hemicube overlap each other's cache misses.
                hits.clear();
                for (k, r) in rays.iter().enumerate().filter(|(_, r)| !r.split) {
                    let (w, dir) = (r.w as f64, r.dir);
                    match r.found {
                        None => {
                            seen.escaped += w;
                            let mut along = w;
                            if let Some(map) = &s.sky {
                                let l = map.radiance(dir);
                                seen.sky += l.as_dvec3() * w;
                                along *= crate::lightmap::luminance(l) as f64;
                            }
                            seen.escaped_dir += dir.as_dvec3() * along;
                            escaped(w, dir);
                        }
                        // A transmissive surface, from either side: followed through below.
                        Some(h) if panes && tracer.transmits(h.tri) => hits.push((h, k as u32 | PANE_HIT)),
                        // An element is one-sided: it gathers through its front hemisphere and sends
                        // from its front face only. A back face (double-sided or not) therefore
                        // absorbs and emits nothing; treating it as the front texel would let a
                        // double-sided emitter light what lies behind it without paying for it.
                        Some(h) if dir.dot(tracer.face_normals[h.tri as usize]) >= 0.0 => seen.lost += w,
                        Some(h) => hits.push((h, k as u32)),
                    }
                }
                let mut landed = |h: &Hit, k: u32, seen: &mut Seen| {
                    let Traced { dir, w, .. } = rays[k as usize];
                    let at = origin + dir * h.t + tracer.face_normals[h.tri as usize] * s.offset;
                    match self.element_at_hit(h, at) {
                        // Gathered by its shadow rays ([`Caster::sample`]).
                        Some(c) if c.sampled() => seen.sampled += w as f64,
                        Some(c) => hit(c.patch, w as f64, dir),
                        None => seen.lost += w as f64,
                    }
                };
                if !panes {
                    for (h, k) in hits.iter() {
                        landed(h, *k, &mut seen);
                    }
                    return;
                }
                THROUGH.with_borrow_mut(|through| {
                    through.clear();
                    for (h, k) in hits.iter() {
                        let (k, pane) = (*k & !PANE_HIT, *k & PANE_HIT != 0);
                        let Traced { dir, w, .. } = rays[k as usize];
                        let front = !pane || dir.dot(tracer.face_normals[h.tri as usize]) < 0.0;
                        // A transmissive surface's front face is gathered as any other's, and the ray
                        // goes on through it.
                        if front {
                            landed(h, k, &mut seen);
                        }
                        if pane {
                            self.cast_through(origin, dir, *h, w as f64, front, k, &mut seen, through);
                        }
                    }
                    for (h, k, tau) in through.iter() {
                        let Traced { dir, w, .. } = rays[*k as usize];
                        let at = origin + dir * h.t + tracer.face_normals[h.tri as usize] * s.offset;
                        let w = tau.as_dvec3() * w as f64;
                        match self.element_at_hit(h, at) {
                            // Its shadow rays pass the same surfaces ([`Caster::sample`]).
                            Some(c) if c.sampled() => {}
                            Some(c) => tinted(c.patch, w),
                            None => seen.lost_through += w,
                        }
                    }
                })
            })
        });
        seen
    }

    /// Traces `cube` from `frame` into `rays`: a ray per cell (world direction, weight, closest
    /// hit), and where the cube has an outline ([`crate::hemicube::Outline`]), after them the parts
    /// of every cell on the sky's outline or on a sky sliver ([`super::slivers`]), the cell itself
    /// marked `split`. A cell is on the outline when its neighbours hold both escaping and blocked
    /// rays. Returns the rays cast beyond a ray per cell.
    fn traced(&self, e: usize, cube: &Hemicube, frame: &ElementFrame, rays: &mut Vec<Traced>) -> usize {
        rays.clear();
        let dirs = cube.directions.iter().map(|d| frame.direction(*d));
        match self.pretraced(e, frame) {
            Some(hits) => rays.extend(dirs.zip(hits.iter()).zip(&cube.weights).map(|((dir, &found), &w)| Traced {
                dir,
                w,
                found,
                split: false,
            })),
            None => self.tracer.closest_from(frame.origin, dirs, |k, dir, found| {
                rays.push(Traced { dir, w: cube.weights[k], found, split: false })
            }),
        }
        let Some(outline) = &cube.outline else {
            return 0;
        };
        FORCED.with_borrow_mut(|forced| {
            let slivers = self.sliver_pixels(e, frame, forced);
            let extra = if slivers || rays.iter().any(|r| r.found.is_none()) {
                self.split_cells(outline, frame, forced, rays)
            } else {
                0
            };
            extra
        })
    }

    /// [`Caster::traced`]'s parts: every cell on the sky's outline or `forced` cast again at its
    /// parts, appended to `rays`.
    fn split_cells(&self, outline: &Outline, frame: &ElementFrame, forced: &[bool], rays: &mut Vec<Traced>) -> usize {
        let (n, kk) = (rays.len(), (outline.k * outline.k) as usize);
        for p in 0..n {
            // Decided by the neighbours alone: a cell whose own ray steered its refinement would
            // see an opening narrower than itself only when that ray found it, and then weigh it
            // by its parts, which loses light on average (see the method notes).
            let mut around =
                outline.neighbours[p].iter().take_while(|&&q| q != u32::MAX).map(|&q| rays[q as usize].found.is_none());
            let first = around.next();
            if !forced[p] && !first.is_some_and(|f| around.any(|o| o != f)) {
                continue;
            }
            rays[p].split = true;
            let (dirs, weights) = (&outline.directions[p * kk..(p + 1) * kk], &outline.weights[p * kk..(p + 1) * kk]);
            self.tracer.closest_from(frame.origin, dirs.iter().map(|d| frame.direction(*d)), |q, dir, found| {
                rays.push(Traced { dir, w: weights[q], found, split: false })
            });
        }
        rays.len() - n
    }

    /// Follows a hemicube ray of weight `w` through the transmissive surface it hit (`h`, from
    /// the front or not): what lies behind is seen dimmed by the transmittance, surfaces it meets
    /// go to `through` with the transmittance so far, the sky beyond is seen tinted. Light a back
    /// face does not let through is absorbed there (elements are one-sided: the back of a pane
    /// reflects nothing), as is what is left after [`MAX_PANES`] surfaces.
    #[allow(clippy::too_many_arguments)]
    fn cast_through(
        &self,
        origin: Vec3,
        dir: Vec3,
        mut h: Hit,
        w: f64,
        mut front: bool,
        k: u32,
        seen: &mut Seen,
        through: &mut Vec<(Hit, u32, Vec3)>,
    ) {
        let tracer = self.tracer;
        let mut tau = Vec3::ONE;
        for _ in 0..MAX_PANES {
            let here = tracer.transmittance_at(h.tri, h.u, h.v);
            if !front {
                seen.lost_through += (tau * (Vec3::ONE - here)).as_dvec3() * w;
            }
            tau *= here;
            if tau.max_element() <= 0.0 {
                return;
            }
            let Some(next) = tracer.closest_beyond(origin, dir, h.t) else {
                seen.escaped_through += tau.as_dvec3() * w;
                if let Some(map) = &self.settings.sky {
                    seen.sky += (map.radiance(dir) * tau).as_dvec3() * w;
                }
                return;
            };
            front = dir.dot(tracer.face_normals[next.tri as usize]) < 0.0;
            if front {
                through.push((next, k, tau));
            }
            if !tracer.transmits(next.tri) {
                if !front {
                    seen.lost_through += tau.as_dvec3() * w;
                }
                return;
            }
            h = next;
        }
        seen.lost_through += tau.as_dvec3() * w;
    }

    /// Sums what `fill` adds per patch (in its order: the same sums whatever the thread) and
    /// encodes the row; `f` is handed the encoding, its entry count, what `fill` returned and the
    /// tinted entries `fill` pushed (light through transmissive surfaces), summed per patch in
    /// patch order.
    pub(super) fn encoded<X, R>(
        &self,
        mantissa: u32,
        fill: impl FnOnce(&mut Sums, &mut Vec<(u32, DVec3)>) -> X,
        f: impl FnOnce(&[u8], usize, X, &[(u32, DVec3)]) -> R,
    ) -> R {
        let n_patches = self.texels.patch_area.len();
        TINTED.with_borrow_mut(|tinted| {
            ROW_SUMS.with_borrow_mut(|RowBuffers { acc, touched, bytes, scratch }| {
                // All zero since the previous row; grown once per thread, not zeroed per job.
                if acc.len() < n_patches {
                    acc.resize(n_patches, 0.0);
                }
                // A hemicube adds at most a weight per ray, an emitter row one per target.
                let rays = self.cube.most_rays().max(self.refine.as_ref().map_or(0, |r| r.0.most_rays()));
                let most = rays.max(self.emitters.targets.len()) + 1;
                if touched.len() < most {
                    touched.resize(most, 0);
                }
                let mut sums = Sums { acc, touched, n: 0 };
                tinted.clear();
                let x = fill(&mut sums, tinted);
                merge_by_patch(tinted);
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
                f(bytes, n, x, tinted)
            })
        })
    }

    /// Casts element `e`'s hemicube, sums its rays per patch and encodes the row; `f` is handed the
    /// encoding, its entry count, what else the hemicube saw and its tinted entries (patches seen
    /// through transmissive surfaces).
    pub fn with_row<R>(&self, e: usize, f: impl FnOnce(&[u8], usize, Seen, &[(u32, DVec3)]) -> R) -> R {
        if let Some(rec) = self.memo.and_then(|m| m.record(Kind::Hemicube, e)) {
            let (bytes, entries, seen, tinted) = memo::read_hemicube(rec);
            return f(bytes, entries, seen, &tinted);
        }
        self.encoded(
            HEMICUBE_MANTISSA,
            |sums, tinted| self.cast(e, |p, w, _| sums.add(p, w), |p, w| tinted.push((p, w))),
            f,
        )
    }

    /// Irradiance gathered by every element from patch radiosities `patch_b`, each row read once:
    /// through its kept row, or through the same row cast and encoded again, so that which rows a
    /// memory limit keeps does not change a single bit of the answer; an interpolated texel takes
    /// the bilinear blend of its anchors' hemicube gathers. Every texel adds its own row to the sampled
    /// emitters.
    pub fn gather_all(&self, rows: &Rows, patch_b: &[DVec3]) -> Vec<DVec3> {
        let n = self.texels.elements.len();
        let interpolated = |e: usize| matches!(rows.anchors.get(e), Some(Some(_)));
        let pb = compact(patch_b);
        let mut h: Vec<DVec3> = (0..n)
            .into_par_iter()
            .with_min_len(256)
            .map(|e| if interpolated(e) { DVec3::ZERO } else { self.gather_own(rows, e, patch_b, &pb) })
            .collect();
        if rows.interpolated > 0 {
            // In place: anchors cast their own hemicubes, they are never interpolated themselves.
            for e in 0..n {
                if let Some(a) = rows.anchors[e] {
                    h[e] = (0..4).map(|k| h[a.at[k] as usize] * a.w[k] as f64).sum::<DVec3>();
                }
            }
        }
        if !rows.emitter_rows.is_empty() {
            let add = |h: DVec3, (p, w): (u32, f32)| h + term(&pb, p, w);
            h.par_iter_mut().with_min_len(256).enumerate().for_each(|(e, h)| {
                *h += match rows.fold_emitter_row(e, DVec3::ZERO, add) {
                    Some(sum) => sum,
                    None => self.with_emitter_row(e, |bytes, _, _, _| RowEntries::new(bytes).fold(DVec3::ZERO, add)),
                };
                *h += rows.tinted_emitter_gather(e, patch_b);
            });
        }
        h
    }

    /// [`Caster::gather_all`] for several right-hand sides at once (light groups): each row is
    /// decoded once and summed into every side, each in the same order as its own gather, so each
    /// side's irradiance is bit for bit what `gather_all` gives it.
    pub fn gather_all_many(&self, rows: &Rows, patch_b: &[Vec<DVec3>]) -> Vec<Vec<DVec3>> {
        let (n, k) = (self.texels.elements.len(), patch_b.len());
        let interpolated = |e: usize| matches!(rows.anchors.get(e), Some(Some(_)));
        let mut flat = vec![DVec3::ZERO; n * k];
        if k == 0 {
            return Vec::new();
        }
        let compacted: Vec<Vec<Vec3A>> = patch_b.iter().map(|b| compact(b)).collect();
        let add = |out: &mut [DVec3], (p, w): (u32, f32)| {
            for (o, pb) in out.iter_mut().zip(&compacted) {
                *o += term(pb, p, w);
            }
        };
        let into = |row: RowEntries, out: &mut [DVec3]| row.for_each(|x| add(out, x));
        flat.par_chunks_mut(k).with_min_len(64).enumerate().for_each(|(e, h)| {
            if interpolated(e) {
                return;
            }
            if rows.fold_row(e, (), |(), x| add(h, x)).is_none() {
                self.with_row(e, |bytes, _, _, _| into(RowEntries::new(bytes), h));
            }
            // Tinted entries are always kept: a row cast again leaves its own aside.
            for (o, pb) in h.iter_mut().zip(patch_b) {
                *o = rows.tinted_gather(e, pb) + *o;
            }
        });
        if rows.interpolated > 0 {
            for e in 0..n {
                if let Some(a) = rows.anchors[e] {
                    for g in 0..k {
                        flat[e * k + g] = (0..4).map(|j| flat[a.at[j] as usize * k + g] * a.w[j] as f64).sum::<DVec3>();
                    }
                }
            }
        }
        if !rows.emitter_rows.is_empty() {
            flat.par_chunks_mut(k).with_min_len(64).enumerate().for_each(|(e, h)| {
                let mut sums = vec![DVec3::ZERO; k];
                if rows.fold_emitter_row(e, (), |(), x| add(&mut sums, x)).is_none() {
                    self.with_emitter_row(e, |bytes, _, _, _| into(RowEntries::new(bytes), &mut sums));
                }
                for ((o, s), pb) in h.iter_mut().zip(sums).zip(patch_b) {
                    *o += s;
                    *o += rows.tinted_emitter_gather(e, pb);
                }
            });
        }
        (0..k).map(|g| (0..n).map(|e| flat[e * k + g]).collect()).collect()
    }

    /// Element `e`'s gather of the patch radiosities (`pb` their [`compact`] copy) through its kept
    /// row, or its row cast again where it was not kept.
    pub(super) fn gather_own(&self, rows: &Rows, e: usize, patch_b: &[DVec3], pb: &[Vec3A]) -> DVec3 {
        let add = |h: DVec3, (p, w): (u32, f32)| h + term(pb, p, w);
        // Tinted entries are always kept: a row cast again leaves its own aside.
        rows.tinted_gather(e, patch_b)
            + match rows.fold_row(e, DVec3::ZERO, add) {
                Some(sum) => sum,
                None => self.with_row(e, |bytes, _, _, _| RowEntries::new(bytes).fold(DVec3::ZERO, add)),
            }
    }
}

/// Patch radiosities as the rows' sums read them: in single precision, 16 bytes a patch, so that
/// a level's patches (117,475 on pandora: 1.9 MB instead of 2.8) stay nearer the cores' caches
/// while a row's entries jump between them; each product and the sum are still taken in double
/// precision (with the decoder inlined into the sum, a pandora sweep went from 0.26 to 0.17 s).
pub(crate) fn compact(patch_b: &[DVec3]) -> Vec<Vec3A> {
    patch_b.iter().map(|b| b.as_vec3a()).collect()
}

/// A row entry's share of the gather.
#[inline(always)]
fn term(pb: &[Vec3A], p: u32, w: f32) -> DVec3 {
    pb[p as usize].as_dvec3() * w as f64
}

/// Sums entries of the same patch (in the order they came: the same sums whatever the thread),
/// in place, leaving them in patch order.
fn merge_by_patch(list: &mut Vec<(u32, DVec3)>) {
    if list.len() < 2 {
        return;
    }
    list.sort_by_key(|e| e.0);
    let mut n = 0;
    for k in 0..list.len() {
        if n > 0 && list[n - 1].0 == list[k].0 {
            let w = list[k].1;
            list[n - 1].1 += w;
        } else {
            list[n] = list[k];
            n += 1;
        }
    }
    list.truncate(n);
}
