//! Hemicube interpolation: texels between agreeing anchors take their mean instead of casting.

use super::{Rows, Tinted};
use crate::raster::{Element, Texels};
use crate::unwrap::Unwrap;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Hemicube interpolation (after ands/lightmapper's selective interpolation): each chart is
/// covered by cells of `stride` texels on a lattice of its own (starting at its first texel and
/// ending at its last, so that a rectangular chart's borders are lattice lines too). The cells'
/// corners cast first; a cell whose corners (all four, or three where the fourth lies off the
/// chart) are unoccluded, face the same way, and agree in estimated irradiance to `threshold`
/// gives every texel inside it (of the same chart, unoccluded, facing the same way) the bilinear
/// blend of the corners' hemicube gathers instead of a hemicube of its own (with three corners,
/// the blend's weights renormalised over them). A cell that fails is split in four at its
/// midpoints, whose new corners cast next, down to cells of two texel steps (where two agreeing
/// corners on the chart, the others off it, blend by inverse squared distance). Shadow edges and
/// contacts, where corners disagree, keep their own hemicubes; smooth light is cast at one texel
/// in `stride`².
///
/// The irradiance corners are judged by is an estimate of all the light they will gather, not
/// only its first bounce: after the first casts, a few sweeps of the system on their rows give
/// every patch an estimated radiosity, and each cast texel's gather of it (with the sky) is what
/// is compared. Judged by the first bounce alone, a room lit through a window refined wherever
/// the window's direct light changed, even where the room's bounced light, the larger share there,
/// made the total vary by little; and a corner that saw one sky pixel more than its neighbour
/// split a cell in the dark. The estimate bounces light off grey surfaces of
/// [`super::JUDGED_REFLECTANCE`], not the materials' own, so that which texels cast never depends
/// on a base colour.
#[derive(Clone, Copy, Debug)]
pub struct Interpolate<'a> {
    /// Largest spread (max − min) of the corners' estimated irradiance, relative to their mean,
    /// at which a cell is interpolated.
    pub threshold: f32,
    /// The coarsest cells' side in texels (2: every other texel casts at first).
    pub stride: u32,
    /// Per element: radiosity before any bounce as interpolation judges it ([`super::judged`]).
    pub b0: &'a [Vec3],
    /// The uniform sky's radiance as judged (ignored with an environment map, whose radiance rows
    /// carry).
    pub sky: Vec3,
    /// What the rows' sky-map radiance is multiplied by to be judged.
    pub map_scale: f32,
    /// The estimate a bake of the same geometry and judged light made (the bake cache's, see
    /// [`super::Estimated`]): taken instead of sweeping the first round's rows again.
    pub reuse: Option<&'a super::Estimated>,
}

/// An interpolated texel's four cast texels and their bilinear weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchors {
    /// Elements that cast their own hemicube.
    pub at: [u32; 4],
    /// Weights, summing to 1.
    pub w: [f32; 4],
}

impl Anchors {
    /// The weighted sum of `v` over the anchors.
    pub fn blend(&self, v: &[f32]) -> f32 {
        (0..4).map(|k| self.w[k] * v[self.at[k] as usize]).sum()
    }
}

/// A cell of a chart's lattice: texels x0..=x1, y0..=y1 of atlas `atlas`.
#[derive(Clone, Copy, Debug)]
struct Cell {
    atlas: u32,
    chart: u32,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

/// The refinement: cells still to judge, which texels cast, which are interpolated.
pub(super) struct Refinement<'t> {
    texels: &'t Texels,
    widths: Vec<u32>,
    cells: Vec<Cell>,
    cast: Vec<bool>,
    /// Per element (empty before the end): its anchors where interpolated.
    pub anchors: Vec<Option<Anchors>>,
}

/// Per element, whether it casts in interpolation's first round (a corner of its chart's coarsest
/// lattice, or a texel that cannot be interpolated): those cast the gathering hemicube, the
/// refinement's texels after them the refinement's ([`crate::Settings::refine_hemicube_for`]).
pub fn first_round(texels: &Texels, unwrap: &Unwrap, stride: u32) -> Vec<bool> {
    Refinement::new(texels, unwrap, stride).0.cast
}

/// Whether element `e` may take part in interpolation: not straddling an occluder, not covered.
fn usable(el: &Element) -> bool {
    !el.straddles && !el.hidden
}

impl<'t> Refinement<'t> {
    /// The charts' coarsest cells; returns the refinement and the elements that cast first (every
    /// cell's corners, and every texel that cannot be interpolated), in element order.
    pub(super) fn new(texels: &'t Texels, unwrap: &Unwrap, stride: u32) -> (Refinement<'t>, Vec<usize>) {
        let stride = stride.max(1);
        let n = texels.elements.len();
        // Each chart's texel bounds, charts in order of their first element.
        let mut bounds: std::collections::HashMap<(u32, u32), usize> = std::collections::HashMap::new();
        let mut boxes: Vec<Cell> = Vec::new();
        for el in &texels.elements {
            let k = *bounds.entry((el.atlas, el.chart)).or_insert_with(|| {
                boxes.push(Cell { atlas: el.atlas, chart: el.chart, x0: el.x, y0: el.y, x1: el.x, y1: el.y });
                boxes.len() - 1
            });
            let b = &mut boxes[k];
            (b.x0, b.y0, b.x1, b.y1) = (b.x0.min(el.x), b.y0.min(el.y), b.x1.max(el.x), b.y1.max(el.y));
        }
        let lines = |lo: u32, hi: u32| -> Vec<u32> {
            let mut v: Vec<u32> = (lo..hi).step_by(stride as usize).collect();
            v.push(hi);
            v
        };
        let mut cells = Vec::new();
        for b in &boxes {
            let (xs, ys) = (lines(b.x0, b.x1), lines(b.y0, b.y1));
            for yw in ys.windows(2).map(|w| (w[0], w[1])).chain((ys.len() == 1).then_some((ys[0], ys[0]))) {
                for xw in xs.windows(2).map(|w| (w[0], w[1])).chain((xs.len() == 1).then_some((xs[0], xs[0]))) {
                    cells.push(Cell { atlas: b.atlas, chart: b.chart, x0: xw.0, y0: yw.0, x1: xw.1, y1: yw.1 });
                }
            }
        }
        let widths = unwrap.atlases.iter().map(|a| a.width).collect();
        let mut r = Refinement { texels, widths, cells, cast: vec![false; n], anchors: Vec::new() };
        for e in 0..n {
            if !usable(&texels.elements[e]) {
                r.cast[e] = true;
            }
        }
        for k in 0..r.cells.len() {
            for e in r.corners(&r.cells[k]).into_iter().flatten() {
                r.cast[e as usize] = true;
            }
        }
        let first = (0..n).filter(|&e| r.cast[e]).collect();
        (r, first)
    }

    /// The element at texel (x, y) of `c`'s atlas if it belongs to `c`'s chart.
    fn at(&self, c: &Cell, x: u32, y: u32) -> Option<u32> {
        let w = self.widths[c.atlas as usize];
        let e = self.texels.grids[c.atlas as usize][(y * w + x) as usize];
        (e != u32::MAX && self.texels.elements[e as usize].chart == c.chart).then_some(e)
    }

    fn corners(&self, c: &Cell) -> [Option<u32>; 4] {
        [self.at(c, c.x0, c.y0), self.at(c, c.x1, c.y0), self.at(c, c.x0, c.y1), self.at(c, c.x1, c.y1)]
    }

    /// Judges every pending cell by its corners' estimated irradiance `probe` (and what they
    /// lost to back faces): a cell that agrees interpolates its texels, one that does not is split.
    /// Returns the elements that cast next (the split cells' new corners), in element order.
    pub(super) fn step(&mut self, i: &Interpolate, level: f64, probe: &[f64], lost: &[f32]) -> Vec<usize> {
        let mut next_cells = Vec::new();
        let cells = std::mem::take(&mut self.cells);
        if self.anchors.is_empty() {
            self.anchors = vec![None; self.texels.elements.len()];
        }
        let mut next = Vec::new();
        for c in cells {
            let corners = self.corners(&c);
            if self.agrees(&corners, i, level, probe, lost) {
                self.fill(&c);
                continue;
            }
            if c.x1 - c.x0 <= 2 && c.y1 - c.y0 <= 2 {
                self.finest(&c, i, level, probe, lost, &mut next);
                continue;
            }
            let xs: Vec<(u32, u32)> = if c.x1 - c.x0 >= 2 {
                let m = (c.x0 + c.x1) / 2;
                vec![(c.x0, m), (m, c.x1)]
            } else {
                vec![(c.x0, c.x1)]
            };
            let ys: Vec<(u32, u32)> = if c.y1 - c.y0 >= 2 {
                let m = (c.y0 + c.y1) / 2;
                vec![(c.y0, m), (m, c.y1)]
            } else {
                vec![(c.y0, c.y1)]
            };
            for &(y0, y1) in &ys {
                for &(x0, x1) in &xs {
                    next_cells.push(Cell { x0, y0, x1, y1, ..c });
                }
            }
        }
        for c in &next_cells {
            for e in self.corners(c).into_iter().flatten() {
                if !self.cast[e as usize] {
                    self.cast[e as usize] = true;
                    next.push(e as usize);
                }
            }
        }
        self.cells = next_cells;
        next.sort_unstable();
        next.dedup();
        next
    }

    /// Whether these cast texels (a cell's four corners, one of which may be off the chart, or an
    /// edge's two ends) face the same way, lost little to back faces and agree in estimated
    /// irradiance.
    fn agrees(&self, k: &[Option<u32>], i: &Interpolate, level: f64, probe: &[f64], lost: &[f32]) -> bool {
        // A cell's corner may lie off the chart (a chart that is not a rectangle): the other three
        // span it. Two ends of an edge must both be there.
        let present: Vec<u32> = k.iter().flatten().copied().collect();
        if present.len() < k.len() - (k.len() == 4) as usize {
            return false;
        }
        self.all_agree(&present, i, level, probe, lost)
    }

    /// Whether the cast texels `k` face the same way, lost little to back faces and agree in
    /// estimated irradiance.
    fn all_agree(&self, k: &[u32], i: &Interpolate, level: f64, probe: &[f64], lost: &[f32]) -> bool {
        let el = &self.texels.elements;
        let n0 = el[k[0] as usize].normal;
        if k.iter().any(|&e| !self.cast[e as usize] || !usable(&el[e as usize]) || el[e as usize].normal.dot(n0) <= 0.9)
        {
            return false;
        }
        let h = k.iter().map(|&e| probe[e as usize]);
        let (lo, hi) = h.clone().fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
        let mean = h.sum::<f64>() / k.len() as f64;
        let lost = k.iter().map(|&e| lost[e as usize]).fold(0.0, f32::max);
        lost < 0.1 && hi - lo <= i.threshold as f64 * mean.max(0.02 * level)
    }

    /// A failing cell of at most 2 × 2 texel steps: a texel halfway along one of its edges takes
    /// the mean of the edge's two ends where they agree; where only two corners lie on the chart
    /// (its edge crosses the cell) and they agree, the cell's texels on the chart blend the two by
    /// inverse squared distance; every other texel of the cell casts.
    fn finest(&mut self, c: &Cell, i: &Interpolate, level: f64, probe: &[f64], lost: &[f32], next: &mut Vec<usize>) {
        let at = [(c.x0, c.y0), (c.x1, c.y0), (c.x0, c.y1), (c.x1, c.y1)];
        let present: Vec<(u32, (u32, u32))> =
            self.corners(c).into_iter().zip(at).filter_map(|(k, xy)| k.map(|k| (k, xy))).collect();
        let pair = match present[..] {
            [a, b] if self.all_agree(&[a.0, b.0], i, level, probe, lost) => Some([a, b]),
            _ => None,
        };
        for y in c.y0..=c.y1 {
            for x in c.x0..=c.x1 {
                let Some(e) = self.at(c, x, y) else { continue };
                if self.cast[e as usize] || self.anchors[e as usize].is_some() {
                    continue;
                }
                let n = self.texels.elements[e as usize].normal;
                if let Some([(a, pa), (b, pb)]) =
                    pair.filter(|p| self.texels.elements[p[0].0 as usize].normal.dot(n) > 0.9)
                {
                    // Corners are cast, so neither lies at this texel.
                    let inverse =
                        |(cx, cy): (u32, u32)| 1.0 / ((cx as f32 - x as f32).powi(2) + (cy as f32 - y as f32).powi(2));
                    let (wa, wb) = (inverse(pa), inverse(pb));
                    let w = [wa / (wa + wb), wb / (wa + wb), 0.0, 0.0];
                    self.anchors[e as usize] = Some(Anchors { at: [a, b, a, b], w });
                    continue;
                }
                let inside_x = x > c.x0 && x < c.x1;
                let inside_y = y > c.y0 && y < c.y1;
                let ends = match (inside_x, inside_y) {
                    (true, false) => Some([self.at(c, c.x0, y), self.at(c, c.x1, y)]),
                    (false, true) => Some([self.at(c, x, c.y0), self.at(c, x, c.y1)]),
                    _ => None,
                };
                match ends {
                    Some(k)
                        if self.agrees(&k, i, level, probe, lost)
                            && self.texels.elements[k[0].unwrap_or(0) as usize].normal.dot(n) > 0.9 =>
                    {
                        let (a, b) = (k[0].unwrap_or(0), k[1].unwrap_or(0));
                        self.anchors[e as usize] = Some(Anchors { at: [a, b, a, b], w: [0.25; 4] });
                    }
                    _ => {
                        self.cast[e as usize] = true;
                        next.push(e as usize);
                    }
                }
            }
        }
    }

    /// Gives each texel of the agreeing cell `c` that does not cast its corners' bilinear blend
    /// (over the corners on the chart).
    fn fill(&mut self, c: &Cell) {
        let corners = self.corners(c);
        let Some(&any) = corners.iter().flatten().next() else { return };
        let present = corners.map(|k| k.is_some());
        let k = corners.map(|k| k.unwrap_or(any));
        let n0 = self.texels.elements[any as usize].normal;
        let (wx, wy) = ((c.x1 - c.x0).max(1) as f32, (c.y1 - c.y0).max(1) as f32);
        for y in c.y0..=c.y1 {
            for x in c.x0..=c.x1 {
                let Some(e) = self.at(c, x, y) else { continue };
                let el = &self.texels.elements[e as usize];
                if self.cast[e as usize] || self.anchors[e as usize].is_some() || el.normal.dot(n0) <= 0.9 {
                    continue;
                }
                let (fx, fy) = ((x - c.x0) as f32 / wx, (y - c.y0) as f32 / wy);
                let mut w = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
                for j in 0..4 {
                    if !present[j] {
                        w[j] = 0.0;
                    }
                }
                let sum: f32 = w.iter().sum();
                if sum <= 0.0 {
                    continue;
                }
                w = w.map(|x| x / sum);
                self.anchors[e as usize] = Some(Anchors { at: [k[0], k[1], k[2], k[3]], w });
            }
        }
    }

    /// The texels neither cast nor interpolated (of a chart's cell that never agreed down to
    /// adjacent texels, but facing away from its corners), in element order.
    pub(super) fn leftovers(&mut self) -> Vec<usize> {
        let mut rest = Vec::new();
        for e in 0..self.texels.elements.len() {
            if !self.cast[e] && self.anchors.get(e).is_none_or(|a| a.is_none()) {
                self.cast[e] = true;
                rest.push(e);
            }
        }
        rest
    }

    /// Interpolated texels take their anchors' blend of what the hemicube saw; casting texels
    /// lose any anchors a cell gave them before a split made them corners.
    pub(super) fn finish(mut self, out: &mut Rows) -> Vec<Option<Anchors>> {
        let (sampling, with_sky) = (!out.sampled_share.is_empty(), !out.sky.is_empty());
        for e in 0..self.texels.elements.len() {
            if self.cast[e] {
                self.anchors[e] = None;
                continue;
            }
            let Some(a) = self.anchors[e] else { continue };
            out.escaped[e] = a.blend(&out.escaped);
            out.absorbed_unmapped[e] = a.blend(&out.absorbed_unmapped);
            if sampling {
                out.sampled_share[e] = a.blend(&out.sampled_share);
            }
            if with_sky {
                out.sky[e] = (0..4).map(|k| out.sky[a.at[k] as usize] * a.w[k]).sum::<Vec3>();
            }
            if !out.tinted.is_empty() {
                // What it sees through panes, blended as the rest (its gather through them is
                // its anchors' blend with the rest of theirs).
                let blend = |f: &dyn Fn(usize) -> Vec3| (0..4).map(|k| f(a.at[k] as usize) * a.w[k]).sum::<Vec3>();
                let (escaped, lost) = (blend(&|k| out.escaped_through(k)), blend(&|k| out.lost_through(k)));
                if escaped != Vec3::ZERO || lost != Vec3::ZERO {
                    out.tinted[e] = Some(Box::new(Tinted {
                        escaped,
                        lost,
                        emitters: out.tinted[e].take().map(|t| t.emitters).unwrap_or_default(),
                        ..Default::default()
                    }));
                }
            }
            out.interpolated += 1;
        }
        self.anchors
    }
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
