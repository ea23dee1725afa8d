//! Packing charts into one atlas, filter-safe without a padding ring.
//!
//! A chart is placed with the corner of its UV bounding box on a texel *centre*. A bilinear read at
//! a point of the chart weighs the four texel centres around it, so the texels a chart can ever
//! read are the corners of the "dual" cells (squares between four texel centres) that the chart
//! overlaps: its footprint. Footprints of different charts never share a texel, and the
//! lightmap's dilation fills every footprint texel that no surface covers from its own chart. An
//! axis-aligned rectangle of w × h texels then takes (w + 1) × (h + 1) texels, half-covered at its
//! border, instead of the (w + 2p) × (h + 2p) of a padded layout; charts sit side by side.
//!
//! Point charts (islands under a texel) take one texel each, strips (charts thinner than a texel)
//! one row: their triangles stay within [`crate::charts::POINT_HALF`] of the texel centres, where
//! a bilinear read weighs the neighbouring texels by at most that much.
//!
//! Placement is first fit on a bitmap (the lowest top, then the leftmost), charts largest first,
//! each tried in both orientations (small charts fill the holes of concave ones); several atlas
//! widths are tried (round the square root of the charts' area, and round the longest chart's
//! side) and the smallest atlas wins.

use crate::charts::{Chart, ChartKind};
use crate::texel::for_each_covered;
use glam::Vec2;
use rayon::prelude::*;

/// How far (texels) a chart may reach into the next dual cell without that cell counting.
const SLACK: f32 = 1e-3;

/// A chart's footprint in texels, relative to the texel where its box's corner sits.
#[derive(Clone, Debug)]
pub struct Footprint {
    /// Width in texels.
    pub w: u32,
    /// Height in texels.
    pub h: u32,
    /// Texels of the footprint, row-major `w × h`.
    pub mask: Vec<bool>,
    /// Texels that the rasterizer will make elements of (a triangle overlaps them).
    pub covered: u32,
}

/// The footprint of `chart` (UVs in texels, box from (0, 0)), transposed or not, grown by `pad`
/// texels all round.
pub fn footprint(chart: &Chart, transposed: bool, pad: u32) -> Footprint {
    let tr = |p: Vec2| if transposed { Vec2::new(p.y, p.x) } else { p };
    if chart.kind == ChartKind::Point {
        let s = 1 + 2 * pad;
        return Footprint { w: s, h: s, mask: vec![true; (s * s) as usize], covered: 1 };
    }
    if chart.kind == ChartKind::Strip {
        // One row of texels along u: the texel centres from the box's corner to past its end.
        // Read: the centres round the dual cells [0, ⌈L⌉); covered: the texels [0.5, L + 0.5] meets.
        let len = chart.extent().x;
        let n = (len - SLACK).ceil().max(1.0) as u32 + 1;
        let covered = ((len + 0.5).ceil() as u32).clamp(1, n);
        let (w, h) = if transposed { (1 + 2 * pad, n + 2 * pad) } else { (n + 2 * pad, 1 + 2 * pad) };
        return Footprint { w, h, mask: vec![true; (w * h) as usize], covered };
    }
    let e = tr(chart.extent());
    // Dual cells are the unit squares of the chart's own UV frame (its box corner on a centre). A
    // chart reaching less than a thousandth of a texel into the next cell (float rounding of a
    // whole number of texels) is read there with a weight under a thousandth: not counted.
    let cells = |x: f32| (x - SLACK).ceil().max(1.0) as u32;
    let (cw, ch) = (cells(e.x), cells(e.y));
    let (w, h) = (cw + 1 + 2 * pad, ch + 1 + 2 * pad);
    let mut mask = vec![false; (w * h) as usize];
    // Covered texels: texel squares are the dual cells shifted by half a texel.
    let (tw, th) = (cw + 1, ch + 1);
    let mut cov = vec![false; (tw * th) as usize];
    for tri in &chart.uv {
        let t = tri.map(tr);
        for_each_covered(t, cw, ch, |x, y, _, _| {
            for dy in 0..=1 {
                for dx in 0..=1 {
                    mask[((y + dy + pad) * w + x + dx + pad) as usize] = true;
                }
            }
        });
        for_each_covered(t.map(|p| p + Vec2::splat(0.5)), tw, th, |x, y, _, _| cov[(y * tw + x) as usize] = true);
    }
    if pad > 0 {
        let core = mask.clone();
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let near = (-(pad as i64)..=pad as i64).any(|dy| {
                    (-(pad as i64)..=pad as i64).any(|dx| {
                        let (xx, yy) = (x + dx, y + dy);
                        xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 && core[(yy * w as i64 + xx) as usize]
                    })
                });
                mask[(y * w as i64 + x) as usize] = near;
            }
        }
    }
    Footprint { w, h, mask, covered: cov.iter().filter(|&&c| c).count() as u32 }
}

/// Where a chart went.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// Texel column of the footprint's corner.
    pub x: u32,
    /// Texel row of the footprint's corner.
    pub y: u32,
    /// Whether the chart's u and v were swapped.
    pub transposed: bool,
}

/// A packed atlas.
#[derive(Clone, Debug)]
pub struct Packed {
    /// Atlas width.
    pub width: u32,
    /// Atlas height.
    pub height: u32,
    /// One per chart, in the charts' order.
    pub placements: Vec<Placement>,
    /// Texels that some chart covers.
    pub covered: u64,
    /// Each chart's footprint in the orientation it was placed in, in the charts' order.
    pub footprints: Vec<Footprint>,
}

/// Per row, the [start, end) runs of a footprint's texels.
type Runs = Vec<Vec<(u32, u32)>>;

/// A placement as (x, y, transposed).
type Spot = (u32, u32, bool);

/// Placements, and the atlas height they reach.
type Layout = (Vec<Spot>, u32);

/// Row runs of a footprint: per row, the [start, end) spans of its texels.
fn runs(f: &Footprint) -> Runs {
    (0..f.h)
        .map(|y| {
            let row = &f.mask[(y * f.w) as usize..((y + 1) * f.w) as usize];
            let mut out = Vec::new();
            let mut x = 0;
            while x < f.w {
                if row[x as usize] {
                    let s = x;
                    while x < f.w && row[x as usize] {
                        x += 1;
                    }
                    out.push((s, x));
                } else {
                    x += 1;
                }
            }
            out
        })
        .collect()
}

/// An occupancy bitmap, one bit per texel, with each row's longest free run.
struct Occupancy {
    width: u32,
    words: usize,
    bits: Vec<u64>,
    longest_free: Vec<u32>,
}

impl Occupancy {
    fn new(width: u32, height: u32) -> Self {
        let words = width.div_ceil(64) as usize;
        Occupancy { width, words, bits: vec![0; words * height as usize], longest_free: vec![width; height as usize] }
    }
    /// The first free texel of row y at or after `from` (the width when none).
    fn next_free(&self, y: u32, from: u32) -> u32 {
        let row = &self.bits[y as usize * self.words..(y as usize + 1) * self.words];
        let mut x = from;
        while x < self.width {
            let (w, o) = ((x / 64) as usize, x % 64);
            let ones = (row[w] >> o).trailing_ones();
            if ones < 64 - o {
                return (x + ones).min(self.width);
            }
            x += 64 - o;
        }
        self.width
    }
    /// The last occupied texel of row y in [a, b), if any (a chart there must start past it).
    fn blocker(&self, y: u32, a: u32, b: u32) -> Option<u32> {
        let row = &self.bits[y as usize * self.words..(y as usize + 1) * self.words];
        let mut end = b;
        while end > a {
            let last = end - 1;
            let (w, o) = ((last / 64) as usize, last % 64);
            // Bits [max(a, word start), last] of this word.
            let start = a.max(last - o);
            let n = last - start + 1;
            let m = if n == 64 { u64::MAX } else { ((1u64 << n) - 1) << (start % 64) };
            let hit = row[w] & m;
            if hit != 0 {
                return Some(w as u32 * 64 + 63 - hit.leading_zeros());
            }
            end = start;
        }
        None
    }
    fn fill(&mut self, y: u32, a: u32, b: u32) {
        let base = y as usize * self.words;
        for x in a..b {
            self.bits[base + (x / 64) as usize] |= 1u64 << (x % 64);
        }
    }
    fn update_longest(&mut self, y: u32) {
        let base = y as usize * self.words;
        let (mut best, mut run) = (0, 0);
        for x in 0..self.width {
            if self.bits[base + (x / 64) as usize] >> (x % 64) & 1 == 0 {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        self.longest_free[y as usize] = best;
    }
}

/// First fit, bottom-left: each chart goes to the lowest row, then the leftmost column, where its
/// footprint meets no other, in either orientation; concave charts' holes take smaller charts.
fn bitmap(prints: &[[Footprint; 2]], spans: &[[Runs; 2]], order: &[usize], width: u32, max_h: u32) -> Option<Layout> {
    let mut occ = Occupancy::new(width, max_h);
    let mut out = vec![(0, 0, false); prints.len()];
    let mut height = 0u32;
    for &i in order {
        // (top, x, y, orientation): the lowest top wins, then the leftmost.
        let mut best: Option<(u32, u32, u32, usize)> = None;
        for o in 0..2 {
            let f = &prints[i][o];
            if f.w > width || f.h > max_h {
                continue;
            }
            let rows = &spans[i][o];
            let widest: Vec<u32> = rows.iter().map(|r| r.iter().map(|s| s.1 - s.0).max().unwrap_or(0)).collect();
            let y_end = best.map_or(max_h - f.h + 1, |b| (b.0 + 1).saturating_sub(f.h).min(max_h - f.h + 1));
            'rows: for y in 0..y_end {
                // A row whose longest free run is shorter than the chart's run there rules out y.
                if (0..f.h).any(|r| occ.longest_free[(y + r) as usize] < widest[r as usize]) {
                    continue;
                }
                // Leftmost x where every run is free: a run blocked at texel p moves the chart
                // just past p.
                let mut x = 0;
                'columns: while x + f.w <= width {
                    for (r, rs) in rows.iter().enumerate() {
                        for &(a, b) in rs {
                            if let Some(p) = occ.blocker(y + r as u32, x + a, x + b) {
                                // The run must start on the next free texel past p.
                                x = occ.next_free(y + r as u32, p + 1) - a;
                                continue 'columns;
                            }
                        }
                    }
                    if best.is_none_or(|b| (y + f.h, x) < (b.0, b.1)) {
                        best = Some((y + f.h, x, y, o));
                    }
                    break 'rows;
                }
            }
        }
        let (_, x, y, o) = best?;
        let f = &prints[i][o];
        for (r, rs) in spans[i][o].iter().enumerate() {
            for &(a, b) in rs {
                occ.fill(y + r as u32, x + a, x + b);
            }
            occ.update_longest(y + r as u32);
        }
        height = height.max(y + f.h);
        out[i] = (x, y, o == 1);
    }
    Some((out, height))
}

/// Packs the charts into one atlas no larger than `max_res` on either side, or None when they do
/// not fit at this density.
pub fn pack(charts: &[Chart], pad: u32, max_res: u32) -> Option<Packed> {
    if charts.is_empty() {
        return Some(Packed { width: 1, height: 1, placements: Vec::new(), covered: 0, footprints: Vec::new() });
    }
    let prints: Vec<[Footprint; 2]> =
        charts.iter().map(|c| [footprint(c, false, pad), footprint(c, true, pad)]).collect();
    let sizes: Vec<[(u32, u32); 2]> = prints.iter().map(|p| [(p[0].w, p[0].h), (p[1].w, p[1].h)]).collect();
    let area: u64 = prints.iter().map(|p| p[0].mask.iter().filter(|&&m| m).count() as u64).sum();
    let widest = sizes.iter().map(|s| s[0].0.min(s[0].1)).max().unwrap_or(1);
    if widest > max_res {
        return None;
    }
    let spans: Vec<[Runs; 2]> = prints.iter().map(|p| [runs(&p[0]), runs(&p[1])]).collect();
    // Largest first: by footprint texels, then the longer side, then the input order.
    let mut order: Vec<usize> = (0..charts.len()).collect();
    let key = |i: usize| {
        let (w, h) = sizes[i][0];
        (std::cmp::Reverse(prints[i][0].mask.iter().filter(|&&m| m).count()), std::cmp::Reverse(w.max(h)), i)
    };
    order.sort_by_key(|&i| key(i));
    let root = (area as f64).sqrt();
    // Widths round the square root of the footprints' area, and the longest chart's side (a long
    // thin chart lies along the atlas instead of setting its height).
    let longest = sizes.iter().map(|s| s[0].0.max(s[0].1)).max().unwrap_or(1);
    let mut widths: Vec<u32> = [1.0, 1.1, 1.25, 1.5]
        .iter()
        .map(|f| (root * f).ceil() as u32)
        .chain([longest, longest + longest / 4])
        .map(|w| w.max(widest).min(max_res))
        .collect();
    widths.sort_unstable();
    widths.dedup();
    let mut best: Option<(u64, u32, u32, Vec<Spot>)> = None;
    // The widths pack independently; the smallest atlas wins, the narrower width on a tie, so the
    // result does not depend on the thread count.
    let tries: Vec<Option<Layout>> =
        widths.par_iter().map(|&width| bitmap(&prints, &spans, &order, width, max_res)).collect();
    for (pl, height) in tries.into_iter().flatten() {
        // The atlas is as wide as its charts reach.
        let used_w = pl.iter().enumerate().map(|(i, &(x, _, t))| x + sizes[i][t as usize].0).max().unwrap_or(1);
        let cost = used_w as u64 * height as u64;
        if best.as_ref().is_none_or(|b| cost < b.0) {
            best = Some((cost, used_w.max(1), height.max(1), pl));
        }
    }
    let (_, width, height, pl) = best?;
    let footprints: Vec<Footprint> =
        prints.into_iter().zip(&pl).map(|(p, &(_, _, t))| p.into_iter().nth(t as usize).expect("two")).collect();
    Some(Packed {
        width,
        height,
        placements: pl.into_iter().map(|(x, y, transposed)| Placement { x, y, transposed }).collect(),
        covered: footprints.iter().map(|f| f.covered as u64).sum(),
        footprints,
    })
}

/// A chart corner's texel coordinates in the atlas once placed.
#[inline]
pub fn place(chart_kind: ChartKind, p: Vec2, at: Placement, pad: u32) -> Vec2 {
    let q = if at.transposed { Vec2::new(p.y, p.x) } else { p };
    let corner = Vec2::new((at.x + pad) as f32, (at.y + pad) as f32);
    match chart_kind {
        // A point chart's UVs are already around the centre of its one texel.
        ChartKind::Point => corner + q,
        // A strip's v is already round its row's centres.
        ChartKind::Strip if at.transposed => corner + q + Vec2::new(0.0, 0.5),
        ChartKind::Strip => corner + q + Vec2::new(0.5, 0.0),
        _ => corner + q + Vec2::splat(0.5),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: f32, h: f32) -> Chart {
        Chart {
            kind: ChartKind::Planar,
            members: vec![0, 1],
            uv: vec![
                [Vec2::ZERO, Vec2::new(w, 0.0), Vec2::new(w, h)],
                [Vec2::ZERO, Vec2::new(w, h), Vec2::new(0.0, h)],
            ],
            texel_area: (w * h) as f64,
        }
    }

    #[test]
    fn a_rectangle_on_texel_centres_reads_one_texel_more_each_way_and_covers_them_all() {
        let f = footprint(&rect(4.0, 2.0), false, 0);
        assert_eq!((f.w, f.h), (5, 3));
        assert!(f.mask.iter().all(|&m| m));
        assert_eq!(f.covered, 15);
        let t = footprint(&rect(4.0, 2.0), true, 0);
        assert_eq!((t.w, t.h), (3, 5));
    }

    #[test]
    fn footprints_never_share_a_texel_and_the_atlas_holds_them() {
        let charts: Vec<Chart> = (0..40).map(|i| rect(1.0 + (i % 7) as f32 * 1.5, 1.0 + (i % 5) as f32)).collect();
        let p = pack(&charts, 0, 256).unwrap();
        let mut owner = vec![usize::MAX; (p.width * p.height) as usize];
        for (i, (c, at)) in charts.iter().zip(&p.placements).enumerate() {
            let f = footprint(c, at.transposed, 0);
            for y in 0..f.h {
                for x in 0..f.w {
                    if f.mask[(y * f.w + x) as usize] {
                        let k = ((at.y + y) * p.width + at.x + x) as usize;
                        assert_eq!(owner[k], usize::MAX, "texel shared by charts {} and {i}", owner[k]);
                        owner[k] = i;
                    }
                }
            }
        }
        let used = owner.iter().filter(|&&o| o != usize::MAX).count() as f64;
        assert!(used / owner.len() as f64 > 0.7, "skyline fill {:.2}", used / owner.len() as f64);
    }
}
