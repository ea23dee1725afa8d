//! Direct emitter sampling: shadow rays to each texel of small emitters, with Lambert's exact
//! point-to-polygon form factor.

use super::caster::Caster;
use super::memo::{self, Kind};
use super::FormFactorSettings;
use crate::raster::{Element, Texels};
use crate::rows::EMITTER_MANTISSA;
use glam::{DVec3, Vec3};

/// A texel of a directly sampled patch, as a shadow ray's target.
#[derive(Clone, Debug)]
pub(super) struct EmitterTexel {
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

/// Receivers nearer an emitter texel than this many of their own texel sides take the mean of
/// Lambert's formula over their texel's open points ([`crate::raster::texel_close_up`]) instead
/// of its value at their sample point. The form factor of a texel beside a thin lamp slab's side
/// falls off steeply and convexly across it, so its value at the texel's centre is under the
/// texel's mean: on a 5 cm slab flush against a ceiling of 6.6 cm texels the receivers took
/// 10–16 % less of the sides' light than the sides' own hemicubes sent, 0.7 % of the room's
/// power in the energy audit. The midpoint's relative error falls as (side / distance)², under
/// 0.5 % past four sides.
pub const NEAR_FIELD_TEXELS: f32 = 4.0;

/// The close-up grids of the near field, finest first: (the height above the receiver's plane, in
/// its texel sides, under which an emitter texel calls for the grid; the grid's side in points).
/// The form factor to a piece standing `h` above the receiver's plane falls off over a length
/// `h` across the texel, and a grid's midpoints miss the peak at the piece's foot: the side of a
/// lamp pressed into a wall, standing 1 cm proud of it beside 6.5 cm texels, gave the straddling
/// wall texels 56 % of their mean on 4 × 4 points (the midpoint rule over a whole texel: 85 % at
/// h = 0.15 sides, 96 % on 8 × 8, 99 % on 16 × 16; 96 % at h = 0.3 on 4 × 4, 99 % on 8 × 8; over
/// 99 % on 4 × 4 from h = 0.8). A piece standing half a side or more keeps the 4 × 4 grid.
pub const CLOSE_UP_GRIDS: [(f32, usize); 3] = [(0.2, 16), (0.5, 8), (f32::INFINITY, 4)];

/// Which of [`CLOSE_UP_GRIDS`] receiver `el` (texel side `side`) takes for an emitter texel of
/// these pieces: by the height of their highest corner above its plane (the coarsest for one
/// wholly on or under it).
fn close_up_grid(el: &Element, pieces: &[(u32, Vec<Vec3>)], side: f32) -> usize {
    let h = pieces
        .iter()
        .flat_map(|(_, q)| q.iter())
        .map(|&v| (v - el.position).dot(el.face_normal))
        .fold(0.0f32, f32::max);
    let coarsest = CLOSE_UP_GRIDS.len() - 1;
    if h <= 1e-4 * side {
        // Wholly on or under its plane: the receiver's points see none of it.
        return coarsest;
    }
    CLOSE_UP_GRIDS.iter().position(|&(below, _)| h < below * side).unwrap_or(coarsest)
}

/// The mean over `points` (with normal `n`) of Lambert's formula to the pieces of an emitter
/// texel of normal `m`, piece by piece over the points off its plane by more than `eps`: a point
/// behind a piece sees none of it, and a point on its very plane (a grid point on the plane of a
/// lamp slab's side, the texel's grid and the slab aligned) sees it edge-on where the points
/// beside it on the open side see it at up to half their hemisphere, so it is no sample of it.
fn near_field(points: &[Vec3], n: Vec3, (m, eps): (Vec3, f32), pieces: &[(u32, Vec<Vec3>)]) -> f64 {
    pieces
        .iter()
        .filter_map(|(_, q)| {
            let c = *q.first()?;
            let (mut sum, mut count) = (0.0, 0usize);
            for &p in points {
                let h = (p - c).dot(m);
                if h > eps {
                    sum += point_to_polygon(p, n, q);
                }
                count += (h.abs() > eps) as usize;
            }
            (count > 0).then(|| sum / count as f64)
        })
        .sum()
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
    pub(super) targets: Vec<EmitterTexel>,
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

    /// The texels sampled: each one's sample point, face normal, area and patch.
    pub fn sampled_texels(&self) -> impl Iterator<Item = (Vec3, Vec3, f32, u32)> + '_ {
        self.targets.iter().map(|t| (t.position, t.normal, t.area, t.patch))
    }

    /// Decides for these texels and this hemicube; `sampled[p]` is set for each sampled patch.
    pub(super) fn decide(
        texels: &Texels,
        cube_rays: usize,
        s: &FormFactorSettings,
        sampled: &mut [bool],
    ) -> EmitterSampling {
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

impl Caster<'_> {
    /// Element `e`'s shadow rays to the texels of the sampled emitters: `hit(patch, form factor)`
    /// for each one it sees, in target order. The form factor is Lambert's formula over the
    /// texel's pieces of surface from the sample point on the surface (so that a closed scene's
    /// form factors sum to exactly 1); the ray runs between the lifted points. A texel seen
    /// through transmissive surfaces goes to `tinted(patch, form factor × transmittance)` instead.
    /// Returns the rays.
    pub fn sample(&self, e: usize, hit: impl FnMut(u32, f64), tinted: impl FnMut(u32, DVec3)) -> u64 {
        self.sample_from(&self.texels.elements[e], hit, tinted)
    }

    /// [`Caster::sample`] for element `el` (a texel's element, its normal perhaps turned).
    pub(super) fn sample_from(
        &self,
        el: &Element,
        mut hit: impl FnMut(u32, f64),
        mut tinted: impl FnMut(u32, DVec3),
    ) -> u64 {
        let (texels, tracer, s) = (self.texels, self.tracer, self.settings);
        let origin = el.position + el.face_normal * s.offset;
        let side = crate::raster::texel_side(el, self.scene, self.unwrap);
        let near = NEAR_FIELD_TEXELS * side;
        // The receiver's texel up close on each grid of [`CLOSE_UP_GRIDS`], once some target is
        // near (see [`NEAR_FIELD_TEXELS`]); empty where every point of it is buried (it keeps its
        // sample point and the gates below).
        let mut close_ups: [Option<Vec<Vec3>>; CLOSE_UP_GRIDS.len()] = Default::default();
        let mut rays = 0;
        for t in &self.emitters.targets {
            let d = t.position + t.normal * s.offset - origin;
            let r2 = d.length_squared();
            if r2 <= 0.0 || !r2.is_finite() {
                continue;
            }
            let r = r2.sqrt();
            let dir = d / r;
            let pieces = &texels.emitter_pieces[t.pieces.start as usize..t.pieces.end as usize];
            let close_up = (r < near && !pieces.is_empty()).then(|| {
                let k = close_up_grid(el, pieces, side);
                close_ups[k]
                    .get_or_insert_with(|| {
                        let view = (self.scene, self.unwrap);
                        crate::raster::texel_close_up(el, view, tracer, s.offset, CLOSE_UP_GRIDS[k].1)
                    })
                    .as_slice()
            });
            let is_near = close_up.is_some_and(|c| !c.is_empty());
            let (cos_i, cos_j) = (el.normal.dot(dir), -t.normal.dot(dir));
            // Up close the texel's own points decide what it sees of the target, not the
            // direction between the two sample points (a point on the plane of a slab's side
            // sees it edge-on, the rest of its texel at up to 90°).
            if !is_near && (cos_i <= 0.0 || cos_j <= 0.0 || el.face_normal.dot(dir) <= 0.0) {
                continue;
            }
            let f = if is_near {
                near_field(close_up.unwrap_or_default(), el.normal, (t.normal, 1e-4 * side), pieces)
            } else if pieces.is_empty() {
                // The disc approximation, bounded where r → 0.
                t.area as f64 * cos_i as f64 * cos_j as f64 / (std::f64::consts::PI * r2 as f64 + t.area as f64)
            } else {
                pieces.iter().map(|q| point_to_polygon(el.position, el.normal, &q.1)).sum()
            };
            if f <= 0.0 {
                continue;
            }
            rays += 1;
            let through = tracer.transmittance(origin, dir, r * (1.0 - 1e-4));
            if through == Vec3::ONE {
                hit(t.patch, f);
            } else if through.max_element() > 0.0 {
                tinted(t.patch, through.as_dvec3() * f);
            }
        }
        rays
    }

    /// Element `e`'s row to the sampled emitters ([`Caster::sample`]), encoded like a hemicube
    /// row; `f` is handed the encoding, its entry count, the shadow rays cast and the tinted
    /// entries (emitter texels seen through transmissive surfaces).
    pub fn with_emitter_row<R>(&self, e: usize, f: impl FnOnce(&[u8], usize, u64, &[(u32, DVec3)]) -> R) -> R {
        if let Some(rec) = self.memo.and_then(|m| m.record(Kind::Emitters, e)) {
            let (bytes, entries, rays, tinted) = memo::read_emitter(rec);
            return f(bytes, entries, rays, &tinted);
        }
        self.encoded(
            EMITTER_MANTISSA,
            |sums, tinted| self.sample(e, |p, w| sums.add(p, w), |p, w| tinted.push((p, w))),
            f,
        )
    }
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
