//! Texels → elements: every lightmap texel that a triangle covers becomes a radiosity element with
//! a sample point inside the surface, and neighbouring elements of one chart group into patches.
//!
//! Coverage is exact: each triangle is clipped against each texel square, so partly covered edge
//! texels get the centroid of their covered part as sample point (always inside the triangle) and
//! the element's area is the true surface area that the texel holds.

use crate::scene::Scene;
pub use crate::texel::{barycentric, barycentric_unclamped, for_each_covered, texel_overlap, texel_piece};
use crate::unwrap::Unwrap;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;

/// A radiosity element: one lightmap texel's piece of surface.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Element {
    /// Atlas index.
    pub atlas: u32,
    /// Texel column.
    pub x: u32,
    /// Texel row (row 0 is the top of the image).
    pub y: u32,
    /// World-space sample point, inside the surface.
    pub position: Vec3,
    /// Orientation of the hemicube: interpolated shading normal, or the face normal.
    pub normal: Vec3,
    /// Geometric normal of the triangle holding the sample point.
    pub face_normal: Vec3,
    /// Surface area held by this texel (world units²).
    pub area: f32,
    /// Diffuse reflectance.
    pub albedo: Vec3,
    /// Emitted radiance.
    pub emission: Vec3,
    /// Scene instance.
    pub instance: u32,
    /// Triangle within the instance.
    pub triangle: u32,
    /// Chart id within the atlas.
    pub chart: u32,
    /// Patch this element belongs to.
    pub patch: u32,
    /// Whether part of the texel's surface is hidden from its sample point (it runs under or
    /// through an occluder); see [`mark_visibility`].
    pub straddles: bool,
    /// Whether another surface covers this one at its sample point (a coplanar duplicate, a tile
    /// lying on a floor): light arriving there lands on the cover, so this element absorbs nothing
    /// in the energy audit and sends nothing.
    pub hidden: bool,
    /// Whether a facing surface touches every point of the texel ([`CONTACT_SHARE`]): it is then
    /// hidden too, and the lightmap fills it from its neighbours as it does a texel inside
    /// geometry (the light in a gap it cannot resolve is no light a viewer sees).
    #[serde(default)]
    pub touching: bool,
}

/// All elements and patches of a scene.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Texels {
    /// Elements in atlas-major, row-major order.
    pub elements: Vec<Element>,
    /// Per atlas: element index per texel, `u32::MAX` where the texel is empty.
    pub grids: Vec<Vec<u32>>,
    /// Per patch: total area.
    pub patch_area: Vec<f32>,
    /// Per patch: its elements, contiguous: `patch_elements[patch_start[p]..patch_start[p+1]]`.
    pub patch_start: Vec<u32>,
    /// Element indices grouped by patch.
    pub patch_elements: Vec<u32>,
    /// For the elements of emissive materials, sorted by element: the world-space pieces of
    /// surface their texel holds (the texel square clipped to each triangle it overlaps), which
    /// direct emitter sampling integrates over.
    pub emitter_pieces: Vec<(u32, Vec<Vec3>)>,
    /// Per element, the share of light passing straight through it (KHR_materials_transmission,
    /// [`crate::scene::Surface::transmittance`]); empty when no material lets light through.
    pub transmittance: Vec<Vec3>,
    /// Elements whose sample point lay inside geometry and was moved to a visible part of their
    /// texel (see [`prepare_for_gather`]).
    pub relocated: u32,
    /// Elements that a facing surface touches at every point ([`CONTACT_SHARE`]), marked hidden.
    #[serde(default)]
    pub touching: u32,
    /// For the elements of squeezed charts (point charts and strips), sorted by
    /// element: the faces their texel holds, each with its share of the area and the centroid of
    /// that share, which the burial probe tests one by one (a point of the texel off its centre
    /// row lies on no face).
    pub squeezed_pieces: Vec<(u32, SqueezedPiece)>,
    /// Per element, where its reflectance, emission and transmittance were read off its material
    /// ([`resample`] reads them there again for other materials); emptied once the bake cache
    /// holds them.
    pub samples: Vec<Sample>,
}

/// Where an element's surface was read: the triangle that claimed its texel and the barycentric
/// coordinates of the claim's centroid (before any relocation moved the sample point).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// Scene instance.
    pub instance: u32,
    /// Triangle within the instance.
    pub triangle: u32,
    /// Barycentric coordinates in it.
    pub bary: Vec3,
}

/// One face's share of a squeezed texel (see [`Texels::squeezed_pieces`]).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct SqueezedPiece {
    /// Scene instance.
    pub instance: u32,
    /// Triangle within the instance.
    pub triangle: u32,
    /// World-space area of the face inside the texel.
    pub area: f32,
    /// World-space centroid of that part.
    pub point: Vec3,
}

struct Claim {
    best: f32,
    area: f32,
    instance: u32,
    triangle: u32,
    centroid: Vec2,
}

/// Rasterizes every triangle into its atlas and builds elements and patches of
/// `patch_size`×`patch_size` texels.
pub fn build(scene: &Scene, unwrap: &Unwrap, patch_size: u32) -> Texels {
    let mut t = Texels::default();
    let transmits = scene.materials.iter().any(|m| m.transmits());
    let mut patch_of: HashMap<(u32, u32, u32, u32), u32> = HashMap::new();
    let mut patch_members: Vec<Vec<u32>> = Vec::new();
    for (ai, atlas) in unwrap.atlases.iter().enumerate() {
        let (w, h) = (atlas.width, atlas.height);
        let (claims, mut pieces, mut squeezed) = claim_texels(scene, unwrap, atlas);
        let mut grid = vec![u32::MAX; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let Some(cl) = &claims[(y * w + x) as usize] else {
                    continue;
                };
                let (mut el, tau, sample) = element_of(scene, unwrap, ai, cl, x, y);
                t.samples.push(sample);
                if transmits {
                    t.transmittance.push(tau);
                }
                let key = (ai as u32, el.chart, x / patch_size.max(1), y / patch_size.max(1));
                let next = patch_of.len() as u32;
                el.patch = *patch_of.entry(key).or_insert(next);
                if el.patch as usize == patch_members.len() {
                    patch_members.push(Vec::new());
                }
                let ei = t.elements.len() as u32;
                if let Some(list) = pieces.remove(&(y * w + x)) {
                    t.emitter_pieces.extend(list.into_iter().map(|p| (ei, p)));
                }
                if let Some(list) = squeezed.remove(&(y * w + x)) {
                    t.squeezed_pieces.extend(list.into_iter().map(|p| (ei, p)));
                }
                patch_members[el.patch as usize].push(ei);
                grid[(y * w + x) as usize] = ei;
                t.elements.push(el);
            }
        }
        t.grids.push(grid);
    }
    t.patch_start.push(0);
    for members in &patch_members {
        t.patch_area.push(members.iter().map(|&e| t.elements[e as usize].area).sum());
        t.patch_elements.extend_from_slice(members);
        t.patch_start.push(t.patch_elements.len() as u32);
    }
    // Pushed one by one, the elements' capacity doubled past their count (up to half again their
    // size): trimmed before the rows are allocated.
    t.elements.shrink_to_fit();
    t
}

/// Per texel (y·width + x), the world-space pieces of surface of an emissive texel.
type Pieces = HashMap<u32, Vec<Vec<Vec3>>>;

/// Per texel (y·width + x) of a squeezed chart, the faces it holds.
type Squeezed = HashMap<u32, Vec<SqueezedPiece>>;

/// Per texel of `atlas`, the claim of the triangles covering it (the surface area they bring, and
/// the one covering most of it); per texel of an emissive triangle, its pieces of surface in world
/// space; per texel of a squeezed chart, the faces it holds.
fn claim_texels(
    scene: &Scene,
    unwrap: &Unwrap,
    atlas: &crate::unwrap::AtlasInfo,
) -> (Vec<Option<Claim>>, Pieces, Squeezed) {
    let (w, h) = (atlas.width, atlas.height);
    let size = Vec2::new(w as f32, h as f32);
    let mut claims: Vec<Option<Claim>> = (0..w * h).map(|_| None).collect();
    let mut pieces = Pieces::new();
    let mut squeezed = Squeezed::new();
    for &ii in &atlas.instances {
        let inst = &scene.instances[ii];
        let u = &unwrap.uvs[ii];
        let emits = scene.materials[inst.material].emission.max_element() > 0.0;
        for tri in 0..inst.triangle_count() {
            let thin = atlas.squeezed.get(u.chart[tri] as usize).copied().unwrap_or(false);
            let px = u.corners(tri).map(|c| c * size);
            let uv_area = 0.5 * (px[1] - px[0]).perp_dot(px[2] - px[0]).abs();
            let [a, b, c] = inst.triangle(tri);
            let world_area = 0.5 * (b - a).cross(c - a).length();
            if uv_area <= 1e-12 || world_area <= 0.0 || !world_area.is_finite() {
                continue;
            }
            let scale = world_area / uv_area;
            for_each_covered(px, w, h, |x, y, cov, centroid| {
                if emits {
                    let world = texel_piece(px, x, y)
                        .into_iter()
                        .map(|q| {
                            let bary = barycentric(px, q);
                            a * bary.x + b * bary.y + c * bary.z
                        })
                        .collect();
                    pieces.entry(y * w + x).or_default().push(world);
                }
                if thin {
                    let bary = barycentric(px, centroid);
                    let point = a * bary.x + b * bary.y + c * bary.z;
                    let piece = SqueezedPiece { instance: ii as u32, triangle: tri as u32, area: cov * scale, point };
                    squeezed.entry(y * w + x).or_default().push(piece);
                }
                let slot = &mut claims[(y * w + x) as usize];
                match slot {
                    Some(cl) => {
                        cl.area += cov * scale;
                        if cov > cl.best {
                            cl.best = cov;
                            cl.instance = ii as u32;
                            cl.triangle = tri as u32;
                            cl.centroid = centroid;
                        }
                    }
                    None => {
                        *slot = Some(Claim {
                            best: cov,
                            area: cov * scale,
                            instance: ii as u32,
                            triangle: tri as u32,
                            centroid,
                        })
                    }
                }
            });
        }
    }
    (claims, pieces, squeezed)
}

/// The surface of instance `ii`'s triangle `tri` at barycentric coordinates `bary`, read off its
/// material (textures through the triangle's texture coordinates).
fn surface_at(scene: &Scene, unwrap: &Unwrap, ii: usize, tri: usize, bary: Vec3) -> crate::scene::Surface {
    let inst = &scene.instances[ii];
    let u = &unwrap.uvs[ii];
    let src = [0, 1, 2].map(|k| u.xref[u.indices[3 * tri + k] as usize] as usize);
    let texcoord = |set: u32| -> Vec2 {
        match inst.texcoords.get(set as usize) {
            Some(tc) => tc[src[0]] * bary.x + tc[src[1]] * bary.y + tc[src[2]] * bary.z,
            None => Vec2::ZERO,
        }
    };
    scene.materials[inst.material].at(&scene.images, texcoord)
}

/// Reads every element's reflectance, emission and transmittance off this scene's materials again,
/// where its [`Texels::samples`] say (the bake cache's texels under other materials: what a fresh
/// rasterization would give, bit for bit, without clipping a texel). False, leaving `t` as it
/// was, where the samples do not fit the scene and unwrap.
pub fn resample(t: &mut Texels, scene: &Scene, unwrap: &Unwrap) -> bool {
    // (The cache's checksums and key vouch for the samples; a mismatch must not index past an
    // array.)
    let fits = |s: &Sample| {
        let (Some(inst), Some(u)) = (scene.instances.get(s.instance as usize), unwrap.uvs.get(s.instance as usize))
        else {
            return false;
        };
        let Some(corners) = u.indices.get(3 * s.triangle as usize..3 * s.triangle as usize + 3) else {
            return false;
        };
        corners.iter().all(|&v| {
            u.xref.get(v as usize).is_some_and(|&src| inst.texcoords.iter().all(|tc| (src as usize) < tc.len()))
        })
    };
    if t.samples.len() != t.elements.len() || !t.samples.iter().all(fits) {
        return false;
    }
    let surfaces: Vec<crate::scene::Surface> = t
        .samples
        .par_iter()
        .map(|s| surface_at(scene, unwrap, s.instance as usize, s.triangle as usize, s.bary))
        .collect();
    let transmits = scene.materials.iter().any(|m| m.transmits());
    t.transmittance = if transmits { surfaces.iter().map(|s| s.transmittance).collect() } else { Vec::new() };
    for (e, s) in t.elements.iter_mut().zip(surfaces) {
        (e.albedo, e.emission) = (s.albedo, s.emission);
    }
    true
}

/// The element of texel (x, y) of atlas `ai`, sampled at the centroid of its claiming triangle's
/// coverage (its patch still to be set), its transmittance and where its surface was read.
fn element_of(scene: &Scene, unwrap: &Unwrap, ai: usize, cl: &Claim, x: u32, y: u32) -> (Element, Vec3, Sample) {
    let atlas = &unwrap.atlases[ai];
    let size = Vec2::new(atlas.width as f32, atlas.height as f32);
    let inst = &scene.instances[cl.instance as usize];
    let u = &unwrap.uvs[cl.instance as usize];
    let tri = cl.triangle as usize;
    let vi = [0, 1, 2].map(|k| u.indices[3 * tri + k] as usize);
    let px = vi.map(|v| u.uv[v] * size);
    let bary = barycentric(px, cl.centroid);
    let src = vi.map(|v| u.xref[v] as usize);
    let corners = inst.triangle(tri);
    let position = corners[0] * bary.x + corners[1] * bary.y + corners[2] * bary.z;
    let face_normal = inst.face_normal(tri);
    let normal = match &inst.normals {
        Some(n) => {
            let s = (n[src[0]] * bary.x + n[src[1]] * bary.y + n[src[2]] * bary.z).normalize_or_zero();
            // A shading normal far from the surface would aim the hemicube into it.
            if s.dot(face_normal) > 0.2 {
                s
            } else {
                face_normal
            }
        }
        None => face_normal,
    };
    let surface = surface_at(scene, unwrap, cl.instance as usize, tri, bary);
    let el = Element {
        atlas: ai as u32,
        x,
        y,
        position,
        normal,
        face_normal,
        area: cl.area,
        albedo: surface.albedo,
        emission: surface.emission,
        instance: cl.instance,
        triangle: cl.triangle,
        chart: u.chart[tri],
        patch: 0,
        straddles: false,
        hidden: false,
        touching: false,
    };
    (el, surface.transmittance, Sample { instance: cl.instance, triangle: cl.triangle, bary })
}

/// Whether a corner of element `e`'s texel (clamped into its triangle `px` → `corners`, lifted by
/// `offset`) is hidden from its lifted sample point `from`: the texel straddles an occluder.
fn straddles(
    e: &Element,
    px: [Vec2; 3],
    corners: [Vec3; 3],
    from: Vec3,
    tracer: &crate::trace::Tracer,
    offset: f32,
) -> bool {
    [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].iter().any(|&(dx, dy)| {
        let b = barycentric(px, Vec2::new(e.x as f32 + dx, e.y as f32 + dy));
        let p = corners[0] * b.x + corners[1] * b.y + corners[2] * b.z + e.face_normal * offset;
        let d = p - from;
        let len = d.length();
        len > 0.0 && tracer.any_hit(from, d / len, len * (1.0 - 1e-4))
    })
}

/// Marks straddling and hidden elements. Straddling: the texel corners (clamped into the triangle
/// and lifted by `offset`) are tested against the sample point, one ray each. Hidden: a ray from the
/// lifted sample point back onto the surface meets another triangle first.
///
/// `corners_seen` marks the elements whose sample point the burial probe already saw every corner
/// from (`relocate_buried` casts the same test and leaves those texels where they are): they do
/// not straddle, and their corners are not cast again.
pub fn mark_visibility(
    t: &mut Texels,
    (scene, unwrap): (&Scene, &Unwrap),
    tracer: &crate::trace::Tracer,
    offset: f32,
    corners_seen: &[bool],
) {
    use rayon::prelude::*;
    let flags: Vec<(bool, bool)> = t
        .elements
        .par_iter()
        .enumerate()
        .map(|(i, e)| {
            let inst = &scene.instances[e.instance as usize];
            let u = &unwrap.uvs[e.instance as usize];
            let atlas = &unwrap.atlases[e.atlas as usize];
            let size = Vec2::new(atlas.width as f32, atlas.height as f32);
            let tri = e.triangle as usize;
            let px = u.corners(tri).map(|c| c * size);
            let corners = inst.triangle(tri);
            let from = e.position + e.face_normal * offset;
            let hidden = match tracer.closest(from, -e.face_normal) {
                Some(hit) => {
                    let r = tracer.tris[hit.tri as usize];
                    hit.t < 2.0 * offset
                        && (r.instance != e.instance || r.triangle != e.triangle)
                        && tracer.face_normals[hit.tri as usize].dot(e.face_normal) > 0.0
                        && {
                            // A neighbouring triangle of the same surface at the shared edge is not a cover.
                            let own = inst.triangle(tri);
                            let n = (own[1] - own[0]).cross(own[2] - own[0]);
                            let p = from - e.face_normal * hit.t;
                            r.instance != e.instance || (p - own[0]).dot(n).abs() > 1e-3 * offset * n.length()
                        }
                }
                None => false,
            };
            let seen = corners_seen[i];
            (!seen && straddles(e, px, corners, from, tracer, offset), hidden || e.touching)
        })
        .collect();
    for (e, (s, h)) in t.elements.iter_mut().zip(flags) {
        e.straddles = s;
        e.hidden = h;
    }
}

/// What the form-factor pass needs of the texels beyond [`build`]: sample points moved out of
/// geometry, patches split where their texels cannot see each other, and the texels that straddle
/// an occluder or lie under a cover marked.
pub fn prepare_for_gather(t: &mut Texels, scene: &Scene, unwrap: &Unwrap, tracer: &crate::trace::Tracer, offset: f32) {
    let corners_seen = relocate_buried(t, scene, unwrap, tracer, offset);
    clip_emitter_pieces(t, scene, tracer, offset, &corners_seen);
    split_patches_by_visibility(t, tracer, offset);
    mark_visibility(t, (scene, unwrap), tracer, offset, &corners_seen);
}

/// How many occluders' planes an emitter texel's pieces are clipped by at most
/// ([`clip_emitter_pieces`]).
const EMITTER_CLIPS: usize = 2;

/// Emitter texels that run through a surface (the side of a lamp pressed half into a wall, a
/// texel wider than the part of the side left in the room): each piece of surface the texel holds
/// is clipped by the plane of what hides a corner of it from the sample point, keeping the sample
/// point's side, and the element's area shrinks with its pieces. The texel then sends, and its
/// receivers integrate ([`crate::formfactor`]'s emitter sampling), only the part its hemicube
/// stands in. Without it the hemicube at the sample point sent the whole texel's light into the
/// room (half of it onto the wall beside the lamp) while the wall's texels took the light of the
/// part in the room only, and a panel pressed half into a wall lost 0.6 % of its light in the
/// energy audit.
fn clip_emitter_pieces(t: &mut Texels, scene: &Scene, tracer: &crate::trace::Tracer, offset: f32, seen: &[bool]) {
    let elements = &t.elements;
    let hider = |e: &Element, from: Vec3, poly: &[Vec3]| {
        poly.iter().find_map(|&v| {
            let d = v + e.face_normal * offset - from;
            let len = d.length();
            let hit = (len > 0.0).then(|| tracer.closest(from, d / len)).flatten()?;
            (hit.t < len * (1.0 - 1e-4)).then_some(hit.tri)
        })
    };
    let clipped: Vec<Option<(f32, f32)>> = t
        .emitter_pieces
        .par_iter_mut()
        .map(|(ei, poly)| {
            let e = &elements[*ei as usize];
            if seen[*ei as usize] {
                return None;
            }
            let from = e.position + e.face_normal * offset;
            let before = polygon_area(poly);
            for _ in 0..EMITTER_CLIPS {
                let Some(tri) = hider(e, from, poly) else {
                    break;
                };
                let r = tracer.tris[tri as usize];
                let n = tracer.face_normals[tri as usize];
                let on = scene.instances[r.instance as usize].triangle(r.triangle as usize)[0];
                let side = (from - on).dot(n);
                if side.abs() <= offset * 1e-3 {
                    break;
                }
                *poly = crate::texel::clip(poly, |p| (p - on).dot(n) * side.signum());
            }
            Some((before, polygon_area(poly)))
        })
        .collect();
    let mut kept: HashMap<u32, (f32, f32)> = HashMap::new();
    for ((ei, _), c) in t.emitter_pieces.iter().zip(clipped) {
        if let Some((before, after)) = c {
            let k = kept.entry(*ei).or_default();
            k.0 += before;
            k.1 += after;
        }
    }
    for (ei, (before, after)) in kept {
        if before > 0.0 && after < before {
            t.elements[ei as usize].area *= after / before;
        }
    }
    t.emitter_pieces.retain(|(_, poly)| poly.len() >= 3);
}

/// The area of a planar world-space polygon.
fn polygon_area(poly: &[Vec3]) -> f32 {
    0.5 * twice_area_normal(poly).length()
}

/// Newell's normal of a planar world-space polygon: its unit normal × twice its area.
fn twice_area_normal(poly: &[Vec3]) -> Vec3 {
    (0..poly.len()).map(|i| poly[i].cross(poly[(i + 1) % poly.len()])).sum()
}

/// Rays of the burial probe: the face normal and eight directions 60° from it.
const PROBE_RAYS: usize = 9;

/// Whether `p` (lifted off a surface of normal `n`) lies inside a solid (under a bar lying on a
/// floor, inside a block standing on it): more than half of the probe's rays meet a back face
/// first. The rays stop as soon as the majority is known.
pub fn is_buried(tracer: &crate::trace::Tracer, p: Vec3, n: Vec3) -> bool {
    burial(tracer, p, n, 0.0).is_some()
}

/// [`is_buried`], and the triangle whose back face the first buried ray met (`None`: not buried);
/// a ray meeting a face turned towards `n` nearer than `contact` along `n` counts as buried too
/// (see [`CONTACT_SHARE`]).
fn burial(tracer: &crate::trace::Tracer, p: Vec3, n: Vec3, contact: f32) -> Option<u32> {
    let (t1, t2) = n.any_orthonormal_pair();
    let (s, c) = (60f32.to_radians().sin(), 60f32.to_radians().cos());
    let half = PROBE_RAYS / 2;
    let (mut back, mut open, mut first) = (0, 0, u32::MAX);
    for k in 0..PROBE_RAYS {
        let d = if k == 0 {
            n
        } else {
            let a = (k - 1) as f32 * std::f32::consts::FRAC_PI_4;
            (n * c + (t1 * a.cos() + t2 * a.sin()) * s).normalize()
        };
        match tracer.closest(p, d) {
            Some(h)
                if tracer.face_normals[h.tri as usize].dot(d) >= 0.0 || touching_hit(tracer, &h, (d, n), contact) =>
            {
                back += 1;
                first = first.min(h.tri);
            }
            _ => open += 1,
        }
        if back > half || open > half {
            break;
        }
    }
    (back > half).then_some(first)
}

/// Points across a texel partly inside geometry on which its open share is probed: 4 × 4, and
/// 8 × 8 where an emitter buries part of it. The share is counted in steps of a grid cell, and a
/// slab's edge runs at one place across a whole row of texels, so the grid's error does not
/// average out: under a 4 × 4 grid the texels along a ceiling lamp's sides were given up to an
/// eighth of a texel too little or too much open area each, the same way all along the side, where
/// they take half the side's light, and the smooth room's audit was off by 0.7 % (0.44 % at 8 × 8,
/// 0.44 % at 16 × 16). Beside a surface that does not shine the error weighs little, and probing
/// every partly buried texel of the shared level pandora on 8 × 8 points doubled the probe's
/// 3.4 s.
const VISIBILITY_GRID: [usize; 2] = [4, 8];

/// Element `e`'s texel seen up close: the points of a `g` × `g` grid over the texel on its
/// triangle (barycentric coordinates clamped onto it) that are not buried (lifted by `offset`,
/// [`is_buried`]), nearest the texel's centre first. Where a receiver's
/// form factor changes within its texel (a lamp slab's side a texel away), the mean over these
/// points is the texel's, where its sample point alone is not ([`crate::formfactor`]'s near field).
pub fn texel_close_up(
    e: &Element,
    (scene, unwrap): (&Scene, &Unwrap),
    tracer: &crate::trace::Tracer,
    offset: f32,
    g: usize,
) -> Vec<Vec3> {
    let atlas = &unwrap.atlases[e.atlas as usize];
    let size = Vec2::new(atlas.width as f32, atlas.height as f32);
    let tri = e.triangle as usize;
    let px = unwrap.uvs[e.instance as usize].corners(tri).map(|c| c * size);
    let corners = scene.instances[e.instance as usize].triangle(tri);
    let at = |q: Vec2| {
        let b = barycentric(px, q);
        corners[0] * b.x + corners[1] * b.y + corners[2] * b.z
    };
    probe_grid(e, g, &|q| Some(at(q)), &|p| burial(tracer, p + e.face_normal * offset, e.face_normal, 0.0)).0
}

/// The entries of `pieces` (sorted by element) that element `e`'s texel holds.
fn pieces_of<T>(pieces: &[(u32, T)], e: usize) -> &[(u32, T)] {
    let lo = pieces.partition_point(|(k, _)| (*k as usize) < e);
    let hi = pieces.partition_point(|(k, _)| (*k as usize) <= e);
    &pieces[lo..hi]
}

/// Whether `p`, projected onto the plane of the convex world-space polygon `piece`, lies inside it
/// (its edges included).
fn in_piece(piece: &[Vec3], p: Vec3) -> bool {
    if piece.len() < 3 {
        return false;
    }
    let n = twice_area_normal(piece);
    let scale = (piece[1] - piece[0]).length_squared().max((piece[2] - piece[0]).length_squared());
    (0..piece.len()).all(|i| {
        let (a, b) = (piece[i], piece[(i + 1) % piece.len()]);
        (b - a).cross(p - a).dot(n) >= -1e-4 * scale * n.length()
    })
}

/// The world length of a texel's side on element `e`'s triangle: the square root of the world
/// area a texel maps to there (0 for a triangle degenerate in the atlas).
pub fn texel_side(e: &Element, scene: &Scene, unwrap: &Unwrap) -> f32 {
    let atlas = &unwrap.atlases[e.atlas as usize];
    let size = Vec2::new(atlas.width as f32, atlas.height as f32);
    let tri = e.triangle as usize;
    let [a, b, c] = unwrap.uvs[e.instance as usize].corners(tri).map(|c| c * size);
    let [p, q, r] = scene.instances[e.instance as usize].triangle(tri);
    let texels = 0.5 * (b - a).perp_dot(c - a).abs();
    let world = 0.5 * (q - p).cross(r - p).length();
    if texels > 0.0 {
        (world / texels).sqrt()
    } else {
        0.0
    }
}

/// Texels partly inside geometry (a texel on a floor half under a bar or a standing block): their
/// sample point moves to the visible part of the texel and their area shrinks to it.
///
/// A texel is looked at closely when its sample point is buried (`is_buried`: over half of nine
/// probe rays meet a back face) or when a texel corner cannot be seen from it. Then a grid of
/// points of the texel ([`VISIBILITY_GRID`]), on the plane of the element's triangle, is probed: the buried fraction of them
/// is taken off the element's area, and the sample point moves to the unburied grid point
/// farthest from the buried ones (nearest the texel's centre among equals; see [`deepest_open`]).
/// A texel buried at every point keeps its point and area (the lightmap fills it from its
/// neighbours).
///
/// Without it a texel whose point lies under the bar gathers in the dark over its whole area, and
/// one whose point lies beside it gathers the light of its open part over its whole area, while
/// the emitters' hemicubes see only the open parts: EmissiveStrengthTest, whose backdrop carries a
/// grid of bars, lost 0.61 % of its light in the audit.
fn relocate_buried(
    t: &mut Texels,
    scene: &Scene,
    unwrap: &Unwrap,
    tracer: &crate::trace::Tracer,
    offset: f32,
) -> Vec<bool> {
    use rayon::prelude::*;
    let pieces = &t.squeezed_pieces;
    let looks: Vec<Look> = (0..t.elements.len())
        .into_par_iter()
        .map(|i| {
            let held = pieces_of(pieces, i);
            if !held.is_empty() {
                let moved = squeezed_visibility(&t.elements[i], held, scene, tracer, offset);
                return Look { moved, ..Look::default() };
            }
            look_closely(t, i, (scene, unwrap), tracer, offset)
        })
        .collect();
    let mut corners_seen = Vec::with_capacity(looks.len());
    t.touching = 0;
    for (e, look) in t.elements.iter_mut().zip(looks) {
        if let Some(m) = look.moved {
            e.position = m.position;
            e.area *= m.visible;
            if let Some((instance, triangle, n)) = m.onto {
                (e.instance, e.triangle, e.face_normal, e.normal) = (instance, triangle, n, n);
            }
            t.relocated += 1;
        }
        corners_seen.push(look.corners_seen);
        e.touching = look.touching;
        t.touching += look.touching as u32;
    }
    // Patch areas are summed again from their elements' by the split that follows.
    corners_seen
}

/// A surface facing a texel nearer than this share of the texel's side touches it. The gap
/// between them holds light bouncing to and fro (behind a panel hung 1 mm off a wall, 2.3 times
/// what the panel's back emits) that the lightmap cannot resolve, and the texels its edge crosses
/// stood for their whole texel from one side of it: the panel 1 mm off the wall was 2.8 % off in
/// the energy audit, 3 mm off 2.6 %, 1 cm off (a sixth of a texel) 0.4 %. Touching points count
/// as buried in the burial probe, and a texel touched at every point is covered
/// ([`Element::hidden`]), as a tile lying on a floor is.
pub const CONTACT_SHARE: f32 = 1.0 / 8.0;

/// What [`look_closely`] found of one element.
#[derive(Default)]
struct Look {
    moved: Option<Moved>,
    /// The burial probe saw every corner of the texel from its sample point.
    corners_seen: bool,
    /// A facing surface touches every point of the texel ([`CONTACT_SHARE`]).
    touching: bool,
}

/// [`relocate_buried`] for element `i` of `t` (not of a squeezed chart).
fn look_closely(
    t: &Texels,
    i: usize,
    (scene, unwrap): (&Scene, &Unwrap),
    tracer: &crate::trace::Tracer,
    offset: f32,
) -> Look {
    let e = &t.elements[i];
    let inst = &scene.instances[e.instance as usize];
    let atlas = &unwrap.atlases[e.atlas as usize];
    let size = Vec2::new(atlas.width as f32, atlas.height as f32);
    let tri = e.triangle as usize;
    let px = unwrap.uvs[e.instance as usize].corners(tri).map(|c| c * size);
    let corners = inst.triangle(tri);
    // The texel's points on the plane of the element's triangle (exact on a flat chart,
    // within a texel of the surface on a curved one).
    let at = |q: Vec2| {
        let b = barycentric_unclamped(px, q).unwrap_or(Vec3::splat(1.0 / 3.0));
        corners[0] * b.x + corners[1] * b.y + corners[2] * b.z
    };
    let from = e.position + e.face_normal * offset;
    let contact = texel_side(e, scene, unwrap) * CONTACT_SHARE;
    let buried = burial(tracer, from, e.face_normal, contact).is_some();
    // The corner test of [`mark_visibility`], which then need not cast it again.
    let straddles = !buried && straddles(e, px, corners, from, tracer, offset);
    let corners_seen = !buried && !straddles;
    if corners_seen && !corner_touches(e, px, corners, tracer, (offset, contact)) {
        return Look { corners_seen, ..Look::default() };
    }
    let emissive = |tri: u32| {
        let r = tracer.tris[tri as usize];
        scene.materials[scene.instances[r.instance as usize].material].emission.max_element() > 0.0
    };
    // An emitter's texel probes only its points on the surface it holds: a lamp's 2 cm
    // side in a 6 cm texel half pressed into a wall otherwise counts the texel's points
    // beyond the side (in the wall or in the room) in its open share.
    let held = pieces_of(&t.emitter_pieces, i);
    let on_surface = |q: Vec2| {
        let p = at(q);
        (held.is_empty() || held.iter().any(|(_, piece)| in_piece(piece, p))).then_some(p)
    };
    let probe =
        |g| probe_grid(e, g, &on_surface, &|p| burial(tracer, p + e.face_normal * offset, e.face_normal, contact));
    let (mut open, mut shut, by) = probe(VISIBILITY_GRID[0]);
    if !open.is_empty() && by.iter().any(|&t| emissive(t)) {
        (open, shut, _) = probe(VISIBILITY_GRID[1]);
    }
    if open.is_empty() {
        // Closed at every point: touched by a facing surface (covered), or inside geometry
        // (it keeps its point and area; the lightmap fills it from its neighbours).
        return Look { corners_seen, touching: !is_buried(tracer, from, e.face_normal), moved: None };
    }
    let visible = open.len() as f32 / (open.len() + shut.len()) as f32;
    let moves = buried || visible < 1.0;
    let position = if moves { deepest_open(&open, &shut) } else { e.position };
    Look { moved: moves.then_some(Moved { position, visible, onto: None }), corners_seen, touching: false }
}

/// Whether a surface facing the texel touches one of its corners (clamped into the triangle and
/// lifted by `offset`): its normal ray meets a face turned towards it within `contact`.
fn corner_touches(
    e: &Element,
    px: [Vec2; 3],
    corners: [Vec3; 3],
    tracer: &crate::trace::Tracer,
    (offset, contact): (f32, f32),
) -> bool {
    [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].iter().any(|&(dx, dy)| {
        let b = barycentric(px, Vec2::new(e.x as f32 + dx, e.y as f32 + dy));
        let p = corners[0] * b.x + corners[1] * b.y + corners[2] * b.z + e.face_normal * offset;
        touches(tracer, p, e.face_normal, e.face_normal, contact)
    })
}

/// Whether the ray from `p` along `d` meets a face turned towards `n` (more than 60° past
/// square to it) nearer than `contact` measured along `n`.
fn touches(tracer: &crate::trace::Tracer, p: Vec3, d: Vec3, n: Vec3, contact: f32) -> bool {
    contact > 0.0 && tracer.closest(p, d).is_some_and(|h| touching_hit(tracer, &h, (d, n), contact))
}

/// Whether hit `h` of a ray along `d` is a face turned towards `n` (more than 60° past square to
/// it) nearer than `contact` measured along `n`.
fn touching_hit(tracer: &crate::trace::Tracer, h: &crate::trace::Hit, (d, n): (Vec3, Vec3), contact: f32) -> bool {
    h.t * d.dot(n) < contact && tracer.face_normals[h.tri as usize].dot(n) < -0.5
}

/// Element `e`'s texel probed on `g` × `g` points mapped by `at` (texel space → world; `None`
/// for a point off the surface the texel holds, which is skipped), nearest the texel's centre
/// first: the open points, the buried ones, and what buried them (`buried` gives the triangle
/// whose back face a buried point's probe met, `None` for an open point).
fn probe_grid(
    e: &Element,
    g: usize,
    at: &dyn Fn(Vec2) -> Option<Vec3>,
    buried: &dyn Fn(Vec3) -> Option<u32>,
) -> (Vec<Vec3>, Vec<Vec3>, Vec<u32>) {
    let centre = Vec2::new(e.x as f32 + 0.5, e.y as f32 + 0.5);
    let mut grid: Vec<Vec2> = (0..g * g)
        .map(|k| {
            let (i, j) = ((k % g) as f32 + 0.5, (k / g) as f32 + 0.5);
            Vec2::new(e.x as f32 + i / g as f32, e.y as f32 + j / g as f32)
        })
        .collect();
    grid.sort_by(|a, b| a.distance_squared(centre).total_cmp(&b.distance_squared(centre)));
    let (mut open, mut shut, mut by) = (Vec::new(), Vec::new(), Vec::new());
    for q in grid {
        let Some(p) = at(q) else {
            continue;
        };
        match buried(p) {
            Some(t) => {
                shut.push(p);
                by.push(t);
            }
            None => open.push(p),
        }
    }
    (open, shut, by)
}

/// The point of `open` (not empty, in order of preference) farthest from every point of `shut`
/// (the first of equals): a grid point on the very plane of an occluder's side (a lamp slab's
/// side, a wall standing on the floor) tests open but sees that side edge-on, and a sample point
/// there gathers none of the light the open part of its texel does.
fn deepest_open(open: &[Vec3], shut: &[Vec3]) -> Vec3 {
    let depth = |p: Vec3| shut.iter().map(|&q| p.distance_squared(q)).fold(f32::INFINITY, f32::min);
    let mut best = (open[0], depth(open[0]));
    for &p in &open[1..] {
        let d = depth(p);
        if d > best.1 * (1.0 + 1e-3) {
            best = (p, d);
        }
    }
    best.0
}

/// Where a texel partly inside geometry samples, and the visible share of its area; `onto` is the
/// face it moved to (instance, triangle, face normal) when that is another face.
struct Moved {
    position: Vec3,
    visible: f32,
    onto: Option<(u32, u32, Vec3)>,
}

/// The burial probe of a squeezed texel, face by face: each face's share is probed at its
/// centroid (lifted along its own normal), the buried shares are taken off the area, and the
/// sample point moves to the largest open share when its own is buried or smaller. A bolt's
/// point chart holds the face it stands on, inside the slab below it; a strip's texel holds
/// stretches of one thin face, each probed where it is. All buried: the texel keeps its point and
/// area, as the grid probe does. (The grid probe maps a texel's points through the face's
/// squeezed UVs, a texel's width off the row landing metres off the face.)
fn squeezed_visibility(
    e: &Element,
    pieces: &[(u32, SqueezedPiece)],
    scene: &Scene,
    tracer: &crate::trace::Tracer,
    offset: f32,
) -> Option<Moved> {
    let total: f32 = pieces.iter().map(|(_, p)| p.area).sum();
    let mut open_area = 0.0f32;
    let mut best: Option<(f32, &SqueezedPiece, Vec3)> = None;
    for (_, p) in pieces {
        let n = scene.instances[p.instance as usize].face_normal(p.triangle as usize);
        let open = !is_buried(tracer, p.point + n * offset, n);
        if open {
            open_area += p.area;
            if best.is_none_or(|(a, _, _)| p.area > a) {
                best = Some((p.area, p, n));
            }
        }
    }
    // The best share is an open one: the texel's own face is open when it is the best.
    let (_, piece, n) = best?;
    let own_is_best = piece.instance == e.instance && piece.triangle == e.triangle;
    if own_is_best && open_area >= total {
        return None;
    }
    let visible = if total > 0.0 { (open_area / total).min(1.0) } else { 1.0 };
    if own_is_best {
        return Some(Moved { position: e.position, visible, onto: None });
    }
    Some(Moved { position: piece.point, visible, onto: Some((piece.instance, piece.triangle, n)) })
}

/// Splits every patch into groups of elements that see each other, so that no patch spans an
/// occluder: a floor patch running under a thin wall would otherwise average the lit side's
/// radiosity into what the dark side gathers (light leaking through the wall).
///
/// Each element joins the first group whose first element it sees along the segment between their
/// sample points (lifted by `offset` along their face normals); at most one ray per group. Nor
/// does a patch span the edge of something standing over it nearer than the patch is wide (a
/// panel hung 3 cm in front of a wall): the elements whose normal ray meets a surface within the
/// patch's width group apart from the rest, one ray each. The segment between two points of the
/// wall runs under the panel, but the wall behind it holds the light bouncing between the two
/// (there 2.3 times the panel's back's own), and a patch averaging it with the wall beside sent
/// the panel's back too little of it and the room too much: 1.06 % in the energy audit, 0.41 %
/// once apart.
pub fn split_patches_by_visibility(t: &mut Texels, tracer: &crate::trace::Tracer, offset: f32) {
    use rayon::prelude::*;
    let n = t.patch_area.len();
    let groups: Vec<Vec<Vec<u32>>> = (0..n)
        .into_par_iter()
        .map(|p| {
            let members = &t.patch_elements[t.patch_start[p] as usize..t.patch_start[p + 1] as usize];
            let extent = t.patch_area[p].sqrt();
            let covered = |el: &Element, a: Vec3| tracer.closest(a, el.face_normal).is_some_and(|h| h.t < extent);
            let mut groups: Vec<(bool, Vec<u32>)> = Vec::new();
            for &e in members {
                let el = &t.elements[e as usize];
                let a = el.position + el.face_normal * offset;
                let under = members.len() > 1 && covered(el, a);
                let joined = groups.iter_mut().filter(|(u, _)| *u == under).map(|(_, g)| g).find(|g| {
                    let r = &t.elements[g[0] as usize];
                    let b = r.position + r.face_normal * offset;
                    let d = b - a;
                    let len = d.length();
                    len <= 0.0 || !tracer.any_hit(a, d / len, len * (1.0 - 1e-4))
                });
                match joined {
                    Some(g) => g.push(e),
                    None => groups.push((under, vec![e])),
                }
            }
            groups.into_iter().map(|(_, g)| g).collect::<Vec<_>>()
        })
        .collect();
    t.patch_area.clear();
    t.patch_start.clear();
    t.patch_elements.clear();
    t.patch_start.push(0);
    for g in groups.into_iter().flatten() {
        let id = t.patch_area.len() as u32;
        let mut area = 0.0;
        for &e in &g {
            t.elements[e as usize].patch = id;
            area += t.elements[e as usize].area;
        }
        t.patch_area.push(area);
        t.patch_elements.extend_from_slice(&g);
        t.patch_start.push(t.patch_elements.len() as u32);
    }
}
