//! Ray queries over the scene's world-space triangles: an obvhs compressed wide BVH, shared
//! read-only by all rayon threads.

use crate::scene::{Alpha, Material, Scene};
use crate::texture::{Image, TextureRef};
use glam::Vec2;
use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::builder::build_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Where a scene triangle came from.
#[derive(Clone, Copy, Debug)]
pub struct TriRef {
    /// Scene instance.
    pub instance: u32,
    /// Triangle within the instance.
    pub triangle: u32,
}

/// A closest hit.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Index into `Tracer::tris`.
    pub tri: u32,
    /// Distance along the (unit) ray.
    pub t: f32,
    /// Barycentric weights of the triangle's corners 1 and 2 (corner 0 gets 1 − u − v).
    pub u: f32,
    /// See `u`.
    pub v: f32,
}

/// obvhs's traversal takes the octant from the direction's sign bits and loses every hit of a ray
/// with a −0.0 component (straight down as (−0, −1, −0) hit nothing in a closed room); adding +0.0
/// turns −0.0 into +0.0 and changes nothing else.
#[inline]
fn unsigned_zeros(d: Vec3) -> Vec3A {
    Vec3A::from(d) + Vec3A::ZERO
}

/// The scene's triangles in a BVH.
///
/// The BVH is built over the scene mapped into a unit box (`(p − origin) / scale`): obvhs has
/// absolute epsilons, and a scene in millimetres lost 8 % of its hits to them. Rays are mapped the
/// same way, so hits are scale-invariant by construction.
pub struct Tracer {
    bvh: Option<CwBvh>,
    origin: Vec3,
    scale: f32,
    /// Triangles in BVH slot order.
    slots: Vec<RtTriangle>,
    /// BVH slot → index into `tris`.
    slot_to_tri: Vec<u32>,
    /// Every non-degenerate scene triangle.
    pub tris: Vec<TriRef>,
    /// Front-face unit normal per triangle.
    pub face_normals: Vec<Vec3>,
    /// Per BVH slot: index into `masks`, `u32::MAX` for an opaque triangle (empty when the scene
    /// has no MASK material).
    slot_mask: Vec<u32>,
    /// Alpha-masked triangles.
    masks: Vec<MaskTri>,
    /// Per triangle (index into `tris`): index into `panes`, `u32::MAX` for a triangle that lets
    /// no light through (empty when no material transmits).
    pane_of_tri: Vec<u32>,
    /// Triangles of materials that let light through (KHR_materials_transmission).
    panes: Vec<PaneTri>,
    /// The scene's materials (only when there are panes).
    materials: Vec<Material>,
    /// The scene's decoded images (only when there are masks or panes).
    images: Vec<Image>,
    /// Alpha tests done.
    alpha_tests: AtomicU64,
}

/// A triangle of a material that lets light through: its corners' texture coordinates in every
/// set, for the transmittance at a hit.
struct PaneTri {
    uv: Vec<[Vec2; 3]>,
    material: u32,
}

/// Most transmissive surfaces a ray passes through before what is left of it counts as absorbed.
pub const MAX_PANES: usize = 8;

/// A triangle of an alphaMode MASK material: rays pass where its alpha is below the cutoff.
struct MaskTri {
    /// Texture coordinates of its corners in the set the base colour texture reads.
    uv: [Vec2; 3],
    texture: Option<TextureRef>,
    factor: f32,
    cutoff: f32,
}

/// Per BVH slot, its triangle's entry in the alpha-mask list (`u32::MAX`: opaque), and the list;
/// both empty where no material is masked.
fn alpha_masks(scene: &Scene, tris: &[TriRef], slot_to_tri: &[u32]) -> (Vec<u32>, Vec<MaskTri>) {
    let mut masks = Vec::new();
    let mut slot_mask = Vec::new();
    if scene.materials.iter().any(|m| matches!(m.alpha, Alpha::Mask(_))) {
        slot_mask = slot_to_tri
            .iter()
            .map(|&ti| {
                let r = tris[ti as usize];
                let inst = &scene.instances[r.instance as usize];
                let m = &scene.materials[inst.material];
                let Alpha::Mask(cutoff) = m.alpha else { return u32::MAX };
                let set = m.albedo_texture.as_ref().map_or(0, |t| t.tex_coord as usize);
                let uv = match inst.texcoords.get(set) {
                    Some(tc) => [0, 1, 2].map(|k| tc[inst.indices[3 * r.triangle as usize + k] as usize]),
                    None => [Vec2::ZERO; 3],
                };
                let texture = m.albedo_texture.clone().filter(|_| inst.texcoords.len() > set);
                masks.push(MaskTri { uv, texture, factor: m.alpha_factor, cutoff });
                masks.len() as u32 - 1
            })
            .collect();
    }
    (slot_mask, masks)
}

/// Per triangle, its entry in the pane list (`u32::MAX`: not transmissive), and the list; both
/// empty where no material transmits.
fn panes(scene: &Scene, tris: &[TriRef]) -> (Vec<u32>, Vec<PaneTri>) {
    let mut panes = Vec::new();
    let mut pane_of_tri = Vec::new();
    if scene.materials.iter().any(|m| m.transmits()) {
        pane_of_tri = tris
            .iter()
            .map(|r| {
                let inst = &scene.instances[r.instance as usize];
                if !scene.materials[inst.material].transmits() {
                    return u32::MAX;
                }
                let corner = |k: usize| inst.indices[3 * r.triangle as usize + k] as usize;
                let uv = inst.texcoords.iter().map(|tc| [0, 1, 2].map(|k| tc[corner(k)])).collect();
                panes.push(PaneTri { uv, material: inst.material as u32 });
                panes.len() as u32 - 1
            })
            .collect();
    }
    (pane_of_tri, panes)
}

impl Tracer {
    /// Builds the BVH over every triangle with positive area.
    pub fn build(scene: &Scene) -> Tracer {
        let origin = scene.bounds.0;
        let scale = scene.extent().max(f32::MIN_POSITIVE);
        let to_unit = |p: Vec3| Vec3A::from((p - origin) / scale);
        let mut tris = Vec::new();
        let mut prims = Vec::new();
        let mut face_normals = Vec::new();
        for (ii, inst) in scene.instances.iter().enumerate() {
            for t in 0..inst.triangle_count() {
                let n = inst.face_normal(t);
                if n == Vec3::ZERO {
                    continue;
                }
                let [a, b, c] = inst.triangle(t);
                tris.push(TriRef { instance: ii as u32, triangle: t as u32 });
                prims.push(Triangle { v0: to_unit(a), v1: to_unit(b), v2: to_unit(c) });
                face_normals.push(n);
            }
        }
        let empty = |tris, face_normals| Tracer {
            bvh: None,
            origin,
            scale,
            slots: Vec::new(),
            slot_to_tri: Vec::new(),
            tris,
            face_normals,
            slot_mask: Vec::new(),
            masks: Vec::new(),
            pane_of_tri: Vec::new(),
            panes: Vec::new(),
            materials: Vec::new(),
            images: Vec::new(),
            alpha_tests: AtomicU64::new(0),
        };
        if prims.is_empty() {
            return empty(tris, face_normals);
        }
        // obvhs's compressed wide BVH misses hits inside nodes that are (nearly) flat along an axis
        // when the ray starts within a tiny fraction of their extent (a receiver 1e-4 under an
        // emitter lost 27 % of its hits). Leaf boxes padded by 1e-3 of each triangle's own size keep
        // every node's extent away from zero; the triangle test itself stays exact.
        let boxes: Vec<Aabb> = prims
            .iter()
            .map(|t| {
                let b = t.aabb();
                let pad = Vec3A::splat(
                    (b.max - b.min).max_element() * 1e-3 + b.max.abs().max(b.min.abs()).max_element() * 1e-6,
                );
                Aabb::new(b.min - pad, b.max + pad)
            })
            .collect();
        // The slowest preset (the widest PLOC search, reinsertion of every node, a finer sort): on
        // the shared level pandora its BVH traced the form-factor pass's rays 11 % faster than
        // `fast_build`'s (1,280,000 texels: 163.7 s instead of 183.4 s) for 0.1 s more build.
        let bvh = build_cwbvh(&boxes, BvhBuildParams::very_slow_build(), &mut Duration::default());
        let slots = bvh.primitive_indices.iter().map(|&i| RtTriangle::from(&prims[i as usize])).collect();
        let slot_to_tri: Vec<u32> = bvh.primitive_indices.clone();
        let (slot_mask, masks) = alpha_masks(scene, &tris, &slot_to_tri);
        let (pane_of_tri, panes) = panes(scene, &tris);
        let images = if masks.is_empty() && panes.is_empty() { Vec::new() } else { scene.images.clone() };
        let mut t = empty(tris, face_normals);
        if !panes.is_empty() {
            t.materials = scene.materials.clone();
        }
        t.pane_of_tri = pane_of_tri;
        t.panes = panes;
        t.bvh = Some(bvh);
        t.slots = slots;
        t.slot_to_tri = slot_to_tri;
        t.slot_mask = slot_mask;
        t.masks = masks;
        t.images = images;
        t
    }

    /// Distance to slot `id` along `r`, infinite on a miss or where an alpha mask cuts it out.
    #[inline]
    fn intersect(&self, r: &Ray, id: usize) -> f32 {
        let t = self.slots[id].intersect(r);
        if t == f32::INFINITY || self.slot_mask.is_empty() || self.slot_mask[id] == u32::MAX {
            return t;
        }
        self.alpha_tests.fetch_add(1, Ordering::Relaxed);
        let m = &self.masks[self.slot_mask[id] as usize];
        let b = self.slots[id].compute_barycentric(r);
        let alpha = m.factor
            * m.texture.as_ref().map_or(1.0, |tex| {
                let uv = m.uv[0] * (1.0 - b.x - b.y) + m.uv[1] * b.x + m.uv[2] * b.y;
                tex.sample(&self.images, uv)[3]
            });
        if alpha < m.cutoff {
            f32::INFINITY
        } else {
            t
        }
    }

    /// Whether any triangle lets light through.
    #[inline]
    pub fn has_panes(&self) -> bool {
        !self.panes.is_empty()
    }

    /// Whether triangle `tri` (index into `tris`) lets light through.
    #[inline]
    pub fn transmits(&self, tri: u32) -> bool {
        self.pane_of_tri.get(tri as usize).is_some_and(|&p| p != u32::MAX)
    }

    /// The share of light passing through triangle `tri` at barycentrics (u, v), per channel (zero
    /// for a triangle that lets none through).
    pub fn transmittance_at(&self, tri: u32, u: f32, v: f32) -> Vec3 {
        let Some(&p) = self.pane_of_tri.get(tri as usize).filter(|&&p| p != u32::MAX) else {
            return Vec3::ZERO;
        };
        let pane = &self.panes[p as usize];
        let texcoord = |set: u32| match pane.uv.get(set as usize) {
            Some(c) => c[0] * (1.0 - u - v) + c[1] * u + c[2] * v,
            None => Vec2::ZERO,
        };
        self.materials[pane.material as usize].at(&self.images, texcoord).transmittance
    }

    /// The closest hit along `origin + t·dir` beyond distance `after` (a surface hit there
    /// excluded: the next one behind a transmissive hit).
    pub fn closest_beyond(&self, origin: Vec3, dir: Vec3, after: f32) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let tmin = after / self.scale;
        // Past the surface just hit by a few ulps of its distance, and by an absolute step in
        // the unit box for a hit at the origin.
        self.closest_after(bvh, self.to_unit(origin), dir, tmin + tmin * 1e-5 + 1e-7)
    }

    /// The share of light that travels from `origin` along `dir` for `tmax` (a shadow ray), per
    /// channel: zero when an opaque surface lies in the way, else the product of the
    /// transmittances of the transmissive surfaces crossed (one without any: [`Tracer::any_hit`]).
    #[inline]
    pub fn transmittance(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Vec3 {
        if self.panes.is_empty() {
            return if self.any_hit(origin, dir, tmax) { Vec3::ZERO } else { Vec3::ONE };
        }
        self.through_panes(origin, dir, tmax)
    }

    /// [`Tracer::transmittance`] in a scene with transmissive surfaces.
    #[inline(never)]
    fn through_panes(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Vec3 {
        let Some(bvh) = self.bvh.as_ref() else {
            return Vec3::ONE;
        };
        let ray = Ray::new(self.to_unit(origin), unsigned_zeros(dir), 0.0, tmax / self.scale);
        let mut through = Vec3::ONE;
        let mut crossed = 0;
        // Every triangle along the ray is tested once; a transmissive one lets the traversal go on
        // and dims what goes through it, anything else (or a ray dimmed to nothing) stops it.
        let missed = bvh.ray_traverse_miss(ray, |r, id| {
            let t = self.intersect(r, id);
            let tri = self.slot_to_tri[id];
            if t == f32::INFINITY || !self.transmits(tri) {
                return t;
            }
            let b = self.slots[id].compute_barycentric(r);
            through *= self.transmittance_at(tri, b.x, b.y);
            crossed += 1;
            if through.max_element() <= 0.0 || crossed > MAX_PANES {
                t
            } else {
                f32::INFINITY
            }
        });
        if missed {
            through
        } else {
            Vec3::ZERO
        }
    }

    /// Alpha tests done so far (hits on MASK triangles looked up in their texture).
    pub fn alpha_tests(&self) -> u64 {
        self.alpha_tests.load(Ordering::Relaxed)
    }

    /// The closest triangle along `origin + t·dir`, t ∈ (0, ∞).
    #[inline]
    pub fn closest(&self, origin: Vec3, dir: Vec3) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        self.closest_unit(bvh, self.to_unit(origin), dir)
    }

    /// [`Tracer::closest`] for many rays from one origin, in order: `f(k, dir, hit)` for the k-th
    /// direction. One loop of traversal code of its own, set up once (inlined into a caller's hot
    /// loop the traversal ran up to 15 % slower).
    #[inline(never)]
    pub fn closest_from(
        &self,
        origin: Vec3,
        dirs: impl Iterator<Item = Vec3>,
        mut f: impl FnMut(usize, Vec3, Option<Hit>),
    ) {
        let Some(bvh) = self.bvh.as_ref() else {
            dirs.enumerate().for_each(|(k, d)| f(k, d, None));
            return;
        };
        let o = self.to_unit(origin);
        for (k, dir) in dirs.enumerate() {
            f(k, dir, self.closest_unit(bvh, o, dir));
        }
    }

    /// A point in the BVH's unit box.
    #[inline]
    fn to_unit(&self, p: Vec3) -> Vec3A {
        Vec3A::from((p - self.origin) / self.scale)
    }

    /// The closest hit from `o` (in the unit box) along `dir`.
    #[inline(always)]
    fn closest_unit(&self, bvh: &CwBvh, o: Vec3A, dir: Vec3) -> Option<Hit> {
        self.closest_after(bvh, o, dir, 0.0)
    }

    /// The closest hit from `o` (in the unit box) along `dir` beyond unit distance `tmin`.
    #[inline(always)]
    fn closest_after(&self, bvh: &CwBvh, o: Vec3A, dir: Vec3, tmin: f32) -> Option<Hit> {
        let ray = Ray::new(o, unsigned_zeros(dir), tmin, f32::INFINITY);
        let mut hit = RayHit::none();
        if bvh.ray_traverse(ray, &mut hit, |r, id| self.intersect(r, id)) {
            let slot = hit.primitive_id as usize;
            let uv = self.slots[slot].compute_barycentric(&ray);
            Some(Hit { tri: self.slot_to_tri[slot], t: hit.t * self.scale, u: uv.x, v: uv.y })
        } else {
            None
        }
    }

    /// Whether any triangle lies along the ray (the sky slivers' look ahead; throughput comparisons).
    #[inline]
    pub fn any_hit(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        let o = Vec3A::from((origin - self.origin) / self.scale);
        let ray = Ray::new(o, unsigned_zeros(dir), 0.0, tmax / self.scale);
        !bvh.ray_traverse_miss(ray, |r, id| self.intersect(r, id))
    }
}
