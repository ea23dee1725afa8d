//! Ray queries over the scene's world-space triangles: an obvhs compressed wide BVH, shared
//! read-only by all rayon threads.

use crate::scene::Scene;
use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::builder::build_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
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
        if prims.is_empty() {
            return Tracer { bvh: None, origin, scale, slots: Vec::new(), slot_to_tri: Vec::new(), tris, face_normals };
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
        let bvh = build_cwbvh(&boxes, BvhBuildParams::fast_build(), &mut Duration::default());
        let slots = bvh.primitive_indices.iter().map(|&i| RtTriangle::from(&prims[i as usize])).collect();
        let slot_to_tri = bvh.primitive_indices.clone();
        Tracer { bvh: Some(bvh), origin, scale, slots, slot_to_tri, tris, face_normals }
    }

    /// The closest triangle along `origin + t·dir`, t ∈ (0, ∞).
    #[inline]
    pub fn closest(&self, origin: Vec3, dir: Vec3) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let o = Vec3A::from((origin - self.origin) / self.scale);
        let ray = Ray::new(o, unsigned_zeros(dir), 0.0, f32::INFINITY);
        let mut hit = RayHit::none();
        if bvh.ray_traverse(ray, &mut hit, |r, id| self.slots[id].intersect(r)) {
            let slot = hit.primitive_id as usize;
            let uv = self.slots[slot].compute_barycentric(&ray);
            Some(Hit { tri: self.slot_to_tri[slot], t: hit.t * self.scale, u: uv.x, v: uv.y })
        } else {
            None
        }
    }

    /// Whether any triangle lies along the ray (for throughput comparisons).
    #[inline]
    pub fn any_hit(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        let o = Vec3A::from((origin - self.origin) / self.scale);
        let ray = Ray::new(o, unsigned_zeros(dir), 0.0, tmax / self.scale);
        !bvh.ray_traverse_miss(ray, |r, id| self.slots[id].intersect(r))
    }
}
