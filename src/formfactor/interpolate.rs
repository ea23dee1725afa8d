//! Hemicube interpolation: texels between agreeing anchors take their mean instead of casting.

use super::Rows;
use crate::raster::{Element, Texels};
use crate::unwrap::Unwrap;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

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
pub(super) fn anchor_sets(texels: &Texels, unwrap: &Unwrap) -> Vec<Option<[u32; 4]>> {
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

/// After the first pass (`first`, whose first-bounce irradiance is `probe`): each texel whose
/// anchors agree takes their mean of what the hemicube saw (its `sets` entry stays); the others
/// lose theirs and are returned, to cast their own.
pub(super) fn take_means(
    i: &Interpolate,
    sets: &mut [Option<[u32; 4]>],
    first: &[usize],
    probe: &[f64],
    out: &mut Rows,
) -> Vec<usize> {
    let (sampling, with_sky) = (!out.sampled_share.is_empty(), !out.sky.is_empty());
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
    second
}
