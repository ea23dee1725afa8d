//! Form factors by ray-cast hemicubes: from each element, one ray per hemicube pixel; the pixel's
//! delta form factor goes to the patch the ray hits ("sum the pixels per patch"). Rows are sparse:
//! an element sees few patches compared with all of them.

use crate::hemicube::{frame, Hemicube};
use crate::raster::{Element, Texels};
use crate::trace::{Hit, Tracer};
use crate::unwrap::Unwrap;
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Sparse rows F[element → patch] (compressed sparse rows).
#[derive(Clone, Debug, Default)]
pub struct Rows {
    /// Row `e` is `patch[start[e]..start[e+1]]` with weights `weight[..]`.
    pub start: Vec<usize>,
    /// Patch indices, ascending within a row.
    pub patch: Vec<u32>,
    /// Form factors.
    pub weight: Vec<f32>,
    /// Per element: fraction of its hemicube that escapes the scene.
    pub escaped: Vec<f32>,
    /// Per element: fraction that lands on back faces, or on surface the lightmap does not cover;
    /// that light is absorbed there.
    pub absorbed_unmapped: Vec<f32>,
    /// Rays cast.
    pub rays: u64,
    /// Per element, with an environment sky: Σ over escaping rays of weight × sky radiance, so the
    /// sky's irradiance is π times it (empty without one).
    pub sky: Vec<Vec3>,
}

impl Rows {
    /// No form factors: every element's hemicube went uncast.
    pub fn empty(elements: usize) -> Rows {
        Rows {
            start: vec![0; elements + 1],
            patch: Vec::new(),
            weight: Vec::new(),
            escaped: vec![0.0; elements],
            absorbed_unmapped: vec![0.0; elements],
            rays: 0,
            sky: Vec::new(),
        }
    }
}

fn hash(mut x: u64) -> u64 {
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
}

/// Maps a hit on a triangle to the element whose texel holds that point.
///
/// `seen_from` is the hit point lifted off the surface: an element that straddles an occluder (its
/// texel runs under a wall, say) is only taken when its sample point is visible from there;
/// otherwise the nearest visible element of the same chart is, so a texel whose sample point lies
/// beyond a thin wall cannot carry that side's light to this one.
pub fn element_at_hit(
    hit: &Hit,
    tracer: &Tracer,
    unwrap: &Unwrap,
    texels: &Texels,
    seen_from: Vec3,
    offset: f32,
) -> Option<u32> {
    let r = tracer.tris[hit.tri as usize];
    let ii = r.instance as usize;
    let u = &unwrap.uvs[ii];
    let atlas = &unwrap.atlases[unwrap.atlas_of_instance[ii]];
    let size = Vec2::new(atlas.width as f32, atlas.height as f32);
    let t = r.triangle as usize;
    let c = [0, 1, 2].map(|k| u.uv[u.indices[3 * t + k] as usize] * size);
    let p = c[0] * (1.0 - hit.u - hit.v) + c[1] * hit.u + c[2] * hit.v;
    let grid = &texels.grids[unwrap.atlas_of_instance[ii]];
    let (w, h) = (atlas.width as i64, atlas.height as i64);
    let (x, y) = ((p.x.floor() as i64).clamp(0, w - 1), (p.y.floor() as i64).clamp(0, h - 1));
    let chart = u.chart[t];
    let visible = |e: u32| {
        let el = &texels.elements[e as usize];
        if !el.straddles {
            return true;
        }
        let target = el.position + el.face_normal * offset;
        let d = target - seen_from;
        let len = d.length();
        len <= 0.0 || !tracer.any_hit(seen_from, d / len, len * (1.0 - 1e-4))
    };
    let e = grid[(y * w + x) as usize];
    if e != u32::MAX && texels.elements[e as usize].chart == chart && visible(e) {
        return Some(e);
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
            let e = grid[(yy * w + xx) as usize];
            if e != u32::MAX && texels.elements[e as usize].chart == chart {
                candidates[n] = ((Vec2::new(xx as f32 + 0.5, yy as f32 + 0.5) - p).length_squared(), e);
                n += 1;
            }
        }
    }
    let candidates = &mut candidates[..n];
    candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    candidates.iter().map(|c| c.1).find(|&e| visible(e))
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

/// One element's row before packing: (patch, form factor) pairs, escaped and lost weight, and the
/// weighted sky radiance of its escaping rays.
type RowParts = (Vec<(u32, f32)>, f32, f32, Vec3);

thread_local! {
    /// Per thread: a weight per patch (all zero between rows) and the patches a row touched.
    static ROW_SUMS: std::cell::RefCell<(Vec<f64>, Vec<u32>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// Casts every element's hemicube and accumulates its row.
/// `done(n)` is told as elements finish (from any thread).
pub fn compute(
    texels: &Texels,
    unwrap: &Unwrap,
    tracer: &Tracer,
    cube: &Hemicube,
    s: &FormFactorSettings,
    done: &(dyn Fn(u64) + Sync),
) -> Rows {
    let n_patches = texels.patch_area.len();
    let rows: Vec<RowParts> = texels
        .elements
        .par_iter()
        .with_min_len(16)
        .map(|e| {
            ROW_SUMS.with_borrow_mut(|(acc, touched)| {
                // All zero since the previous row; grown once per thread, not zeroed per rayon job.
                if acc.len() < n_patches {
                    acc.resize(n_patches, 0.0);
                }
                let frame = ElementFrame::new(e, s);
                let origin = frame.origin;
                let (mut escaped, mut lost) = (0.0f64, 0.0f64);
                let mut sky = glam::DVec3::ZERO;
                for (d, &w) in cube.directions.iter().zip(&cube.weights) {
                    let dir = frame.direction(*d);
                    match tracer.closest(origin, dir) {
                        None => {
                            escaped += w as f64;
                            if let Some(map) = &s.sky {
                                sky += map.radiance(dir).as_dvec3() * w as f64;
                            }
                        }
                        Some(hit) => {
                            let tri = hit.tri as usize;
                            // An element is one-sided: it gathers through its front hemisphere and sends
                            // from its front face only. A back face (double-sided or not) therefore
                            // absorbs and emits nothing; treating it as the front texel would let a
                            // double-sided emitter light what lies behind it without paying for it.
                            if dir.dot(tracer.face_normals[tri]) >= 0.0 {
                                lost += w as f64;
                                continue;
                            }
                            let at = origin + dir * hit.t + tracer.face_normals[tri] * s.offset;
                            match element_at_hit(&hit, tracer, unwrap, texels, at, s.offset) {
                                Some(el) => {
                                    // Summed per patch in ray order (a dense, per-thread accumulator:
                                    // the same sums whatever the thread).
                                    let p = texels.elements[el as usize].patch;
                                    let slot = &mut acc[p as usize];
                                    if *slot == 0.0 {
                                        touched.push(p);
                                    }
                                    *slot += w as f64;
                                }
                                None => lost += w as f64,
                            }
                        }
                    }
                }
                touched.sort_unstable();
                let row: Vec<(u32, f32)> = touched
                    .drain(..)
                    .map(|p| {
                        let w = std::mem::take(&mut acc[p as usize]);
                        (p, w as f32)
                    })
                    .collect();
                done(1);
                (row, escaped as f32, lost as f32, sky.as_vec3())
            })
        })
        .collect();
    let mut out = Rows { start: Vec::with_capacity(rows.len() + 1), ..Default::default() };
    out.start.push(0);
    for (row, esc, lost, sky) in rows {
        for (p, w) in row {
            out.patch.push(p);
            out.weight.push(w);
        }
        out.start.push(out.patch.len());
        out.escaped.push(esc);
        out.absorbed_unmapped.push(lost);
        if s.sky.is_some() {
            out.sky.push(sky);
        }
    }
    out.rays = texels.elements.len() as u64 * cube.len() as u64;
    out
}
