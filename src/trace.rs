//! Ray queries over the scene's world-space triangles: an obvhs compressed wide BVH, shared
//! read-only by all rayon threads.

use crate::scene::Scene;
use glam::{Vec3, Vec3A};
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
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

/// The scene's triangles in a BVH.
pub struct Tracer {
    bvh: Option<CwBvh>,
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
                prims.push(Triangle { v0: a.into(), v1: b.into(), v2: c.into() });
                face_normals.push(n);
            }
        }
        if prims.is_empty() {
            return Tracer { bvh: None, slots: Vec::new(), slot_to_tri: Vec::new(), tris, face_normals };
        }
        let bvh = build_cwbvh_from_tris(&prims, BvhBuildParams::fast_build(), &mut Duration::default());
        let slots = bvh.primitive_indices.iter().map(|&i| RtTriangle::from(&prims[i as usize])).collect();
        let slot_to_tri = bvh.primitive_indices.clone();
        Tracer { bvh: Some(bvh), slots, slot_to_tri, tris, face_normals }
    }

    /// The closest triangle along `origin + t·dir`, t ∈ (0, ∞).
    #[inline]
    pub fn closest(&self, origin: Vec3, dir: Vec3) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let ray = Ray::new(Vec3A::from(origin), Vec3A::from(dir), 0.0, f32::INFINITY);
        let mut hit = RayHit::none();
        if bvh.ray_traverse(ray, &mut hit, |r, id| self.slots[id].intersect(r)) {
            let slot = hit.primitive_id as usize;
            let uv = self.slots[slot].compute_barycentric(&ray);
            Some(Hit { tri: self.slot_to_tri[slot], t: hit.t, u: uv.x, v: uv.y })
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
        let ray = Ray::new(Vec3A::from(origin), Vec3A::from(dir), 0.0, tmax);
        !bvh.ray_traverse_miss(ray, |r, id| self.slots[id].intersect(r))
    }
}
