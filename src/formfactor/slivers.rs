//! Sky slivers: hemicube pixels cast again at their parts where the first lattice's texels beside a
//! texel saw both the sky and a surface through them.
//!
//! A texel that sees the sky through an opening narrower than a hemicube pixel (a lattice
//! skylight seen from the floor below) either misses it or counts the whole pixel, and the sky's
//! outline ([`crate::hemicube::Outline`]) cannot find it: it splits a pixel where the pixels round
//! it disagree, and those are all blocked. Splitting a pixel because its own ray escaped would be
//! biased (a sliver of a fraction f of the pixel is found with probability f and then weighed at
//! f). What finds it without bias is a decision that none of the texel's own rays takes part in:
//! the texels of interpolation's first lattice within [`Slivers::reach`] texels on its chart each
//! look ahead, a ray per pixel of their hemicube, at which pixels escape the scene; turned into this
//! texel's frame, the pixels through which one of them saw the sky while another sees a surface
//! along the pixel's direction, and the pixels round those, are cast at their parts.
//!
//! A first-lattice texel's own hemicube rays answer its look ahead (a pixel escapes when its ray
//! finds nothing): the pass traces each step's first-lattice texels before it casts them
//! ([`Pretraced`]), so only the texels just past a step, asked about by the step's last, cast rays
//! of their own to look ahead.
//!
//! The first lattice is the unwrap's alone (no light decides it), and each look ahead is made
//! when first asked for and kept, so a texel's rays are the same whichever round, thread, shard
//! or bake casts them: rows stay independent of the light, as the bake cache needs. On pandora
//! under `--sky 1,1,1` the default's texels come within p95 7.4 % (p99 16.2 %) of a converged
//! bake instead of 9.9 % (23.3 %), for 1.17–1.32 times the time; the crate docs ("Slivers of
//! sky") and tools/curve/README.md have the measurements.

use super::caster::{Caster, ElementFrame};
use crate::trace::Hit;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

/// Which texels look ahead, and what they saw.
#[derive(Debug)]
pub struct Slivers {
    /// Per element: whether it is a texel of interpolation's first lattice.
    first: Vec<bool>,
    /// Per element of the first lattice, once asked for: its hemicube's frame and its pixels that
    /// escape, a bit each.
    seen: Vec<OnceLock<(ElementFrame, Box<[u64]>)>>,
    /// How far (texels, along either axis, on the same chart) a texel looks for the first
    /// lattice's texels: the lattice's stride.
    pub reach: i32,
}

impl Slivers {
    /// Looking ahead from the texels `first` marks, for texels up to `reach` from them.
    pub fn new(first: Vec<bool>, reach: u32) -> Slivers {
        let seen = (0..first.len()).map(|_| OnceLock::new()).collect();
        Slivers { first, seen, reach: reach.max(1) as i32 }
    }
}

/// One texel's pretraced hits, a pixel's closest hit each.
type Hits = Box<[Option<Hit>]>;

/// A step's first-lattice texels' hemicube rays, traced before the step casts them: per texel, the
/// closest hit of each pixel's ray from its own frame, taken by its cast ([`Caster::pretraced`]).
#[derive(Debug, Default)]
pub struct Pretraced {
    hits: HashMap<usize, Mutex<Option<Hits>>>,
}

thread_local! {
    /// Per thread, the element being cast and its pretraced hits ([`Caster::with_pretraced`]).
    static HANDED: std::cell::RefCell<Option<(usize, Hits)>> = const { std::cell::RefCell::new(None) };
}

/// Sets bit `k` of `bits`.
fn set(bits: &mut [u64], k: usize) {
    bits[k / 64] |= 1 << (k % 64);
}

/// `n` pixels' escapes as bits.
fn escaping(escapes: impl Iterator<Item = bool>, n: usize) -> Box<[u64]> {
    let mut bits = vec![0u64; n.div_ceil(64)];
    for (k, _) in escapes.enumerate().filter(|(_, x)| *x) {
        set(&mut bits, k);
    }
    bits.into_boxed_slice()
}

/// Whether bit `k` of `bits` is set.
fn get(bits: &[u64], k: usize) -> bool {
    bits[k / 64] & (1 << (k % 64)) != 0
}

impl Caster<'_> {
    /// First-lattice texel `o`'s frame and which pixels of its hemicube escape the scene, a ray
    /// each (made once).
    fn looked_ahead<'s>(&self, s: &'s Slivers, o: usize) -> &'s (ElementFrame, Box<[u64]>) {
        s.seen[o].get_or_init(|| {
            let (cube, frame) = (self.cube_of(o), ElementFrame::new(&self.texels.elements[o], self.settings));
            let escapes =
                cube.directions.iter().map(|d| !self.tracer.any_hit(frame.origin, frame.direction(*d), f32::INFINITY));
            (frame, escaping(escapes, cube.len()))
        })
    }

    /// Traces the hemicubes of `list`'s first-lattice texels whose rows are not in the bake cache,
    /// a ray per pixel from each one's frame, and keeps what they saw as their look ahead (the
    /// same answer [`Caster::looked_ahead`]'s rays give); `None` without the sliver pass.
    pub(super) fn pretrace(&self, list: &[usize]) -> Option<Pretraced> {
        let s = self.slivers.as_ref()?;
        let held = |e: usize| self.memo.is_some_and(|m| m.record(super::Kind::Hemicube, e).is_some());
        let todo: Vec<usize> = list.iter().copied().filter(|&e| s.first[e] && !held(e)).collect();
        let traced: Vec<(usize, Hits)> = todo
            .par_iter()
            .with_min_len(16)
            .map(|&e| {
                let (cube, frame) = (self.cube_of(e), ElementFrame::new(&self.texels.elements[e], self.settings));
                let mut hits = Vec::with_capacity(cube.len());
                self.tracer.closest_from(
                    frame.origin,
                    cube.directions.iter().map(|d| frame.direction(*d)),
                    |_, _, h| hits.push(h),
                );
                s.seen[e].get_or_init(|| (frame, escaping(hits.iter().map(|h| h.is_none()), cube.len())));
                (e, hits.into_boxed_slice())
            })
            .collect();
        Some(Pretraced { hits: traced.into_iter().map(|(e, h)| (e, Mutex::new(Some(h)))).collect() })
    }

    /// Runs `f` (element `e`'s cast) with `e`'s pretraced hits handed to it, if `pre` holds them.
    pub(super) fn with_pretraced<R>(&self, pre: Option<&Pretraced>, e: usize, f: impl FnOnce() -> R) -> R {
        let hits = pre.and_then(|p| p.hits.get(&e)).and_then(|m| m.lock().map_or(None, |mut h| h.take()));
        HANDED.set(hits.map(|h| (e, h)));
        let r = f();
        HANDED.set(None);
        r
    }

    /// The pretraced closest hits of element `e`'s pixels, if its cast from `frame` was handed them
    /// and `frame` is its own (they were traced from that).
    pub(super) fn pretraced(&self, e: usize, frame: &ElementFrame) -> Option<Hits> {
        let (_, hits) = HANDED.with_borrow_mut(|h| h.take_if(|(at, _)| *at == e))?;
        (ElementFrame::new(&self.texels.elements[e], self.settings) == *frame).then_some(hits)
    }

    /// Which pixels of element `e`'s hemicube (seen from `frame`) to cast at their parts because the
    /// first lattice's texels beside it saw both the sky and a surface through them (see the module
    /// docs); `forced` is resized to the hemicube's pixels. Returns whether any is.
    pub(super) fn sliver_pixels(&self, e: usize, frame: &ElementFrame, forced: &mut Vec<bool>) -> bool {
        let cube = self.cube_of(e);
        forced.clear();
        forced.resize(cube.len(), false);
        let (Some(s), Some(outline)) = (self.slivers.as_ref(), cube.outline.as_ref()) else {
            return false;
        };
        let texels = self.texels;
        let el = &texels.elements[e];
        let (grid, width) = (&texels.grids[el.atlas as usize], self.unwrap.atlases[el.atlas as usize].width as i32);
        let height = grid.len() as i32 / width.max(1);
        // The first lattice's texels beside, and the pixels of this hemicube through which one of
        // them saw the sky (each of its escaping rays turned into this frame).
        let mut sky = vec![false; cube.len()];
        let mut beside = Vec::new();
        for dy in -s.reach..=s.reach {
            for dx in -s.reach..=s.reach {
                let (x, y) = (el.x as i32 + dx, el.y as i32 + dy);
                if (dx, dy) == (0, 0) || x < 0 || y < 0 || x >= width || y >= height {
                    continue;
                }
                let o = grid[(y * width + x) as usize] as usize;
                if !texels.elements.get(o).is_some_and(|n| n.chart == el.chart && s.first[o]) {
                    continue;
                }
                let (theirs, (their_frame, bits)) = (self.cube_of(o), self.looked_ahead(s, o));
                for (_, d) in theirs.directions.iter().enumerate().filter(|(k, _)| get(bits, *k)) {
                    if let Some(c) = cube.cell_of(frame.local(their_frame.direction(*d))) {
                        sky[c] = true;
                    }
                }
                beside.push((theirs, their_frame, bits));
            }
        }
        // Of those, the pixels whose direction another of them sees a surface along (a sliver some
        // found and some missed).
        let mixed: Vec<bool> = (0..cube.len())
            .map(|c| {
                sky[c] && {
                    let w = frame.direction(cube.directions[c]);
                    beside.iter().any(|(theirs, f, bits)| theirs.cell_of(f.local(w)).is_some_and(|k| !get(bits, k)))
                }
            })
            .collect();
        let mixed = |c: usize| mixed[c];
        let mut any = false;
        for (c, f) in forced.iter_mut().enumerate() {
            let round_it = outline.neighbours[c].iter().take_while(|&&q| q != u32::MAX);
            *f = mixed(c) || round_it.copied().any(|q| mixed(q as usize));
            any |= *f;
        }
        any
    }
}
