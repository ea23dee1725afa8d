//! Direct light from KHR_lights_punctual lights: irradiance at each element by one shadow ray per
//! light, in the extension's photometric units (candela for point and spot lights, lux for
//! directional ones), so the result is illuminance in lux like the rest of the lightmap.

use crate::raster::{Element, Texels};
use crate::scene::{LightKind, PunctualLight};
use crate::trace::Tracer;
use glam::Vec3;
use rayon::prelude::*;

/// The spec's recommended spot falloff: 1 inside the inner cone, 0 outside the outer one, and the
/// square of a linear ramp in the cosine between them.
pub fn spot_falloff(cos_angle: f32, inner_cone: f32, outer_cone: f32) -> f32 {
    let (ci, co) = (inner_cone.cos(), outer_cone.cos());
    let scale = 1.0 / (ci - co).max(1e-3);
    let t = ((cos_angle - co) * scale).clamp(0.0, 1.0);
    t * t
}

/// The spec's recommended range window: (1 − (d/range)⁴) clamped to [0, 1].
pub fn range_window(d: f32, range: Option<f32>) -> f32 {
    range.map_or(1.0, |r| (1.0 - (d / r).powi(4)).clamp(0.0, 1.0))
}

/// Irradiance at a point with normal `n` from one light, ignoring occlusion, and the unit vector
/// towards the light with the distance a shadow ray must clear (infinite for directional lights).
pub fn unoccluded(light: &PunctualLight, p: Vec3, n: Vec3) -> Option<(Vec3, Vec3, f32)> {
    let (to_light, dist, at_unit_distance) = match light.kind {
        LightKind::Directional => (-light.direction, f32::INFINITY, light.intensity),
        LightKind::Point | LightKind::Spot { .. } => {
            let d = light.position - p;
            let dist = d.length();
            if dist.is_nan() || dist <= 0.0 {
                return None;
            }
            let l = d / dist;
            let cone = match light.kind {
                LightKind::Spot { inner_cone, outer_cone } => {
                    spot_falloff(light.direction.dot(-l), inner_cone, outer_cone)
                }
                _ => 1.0,
            };
            let w = cone * range_window(dist, light.range) / (dist * dist);
            (l, dist, light.intensity * w)
        }
    };
    let cos = n.dot(to_light);
    if cos <= 0.0 || at_unit_distance.max_element() <= 0.0 {
        return None;
    }
    Some((at_unit_distance * cos, to_light, dist))
}

/// The irradiance `light` brings element `e` (through transmissive surfaces, dimmed and tinted by
/// them) and the unit vector towards it, or `None` where it cannot reach the element's front (its
/// shadow ray is cast only then; a blocked one gives zero irradiance).
pub fn arriving(light: &PunctualLight, e: &Element, tracer: &Tracer, offset: f32) -> Option<(Vec3, Vec3)> {
    // Light arriving at the back of the face is absorbed there (elements are one-sided).
    let (irr, l, dist) = unoccluded(light, e.position, e.normal)?;
    if e.face_normal.dot(l) <= 0.0 {
        return None;
    }
    let origin = e.position + e.face_normal * offset;
    let tmax = if dist.is_finite() { dist - 2.0 * offset } else { f32::INFINITY };
    let through = if tmax > 0.0 { tracer.transmittance(origin, l, tmax) } else { Vec3::ONE };
    Some((irr * through, l))
}

/// Direct irradiance per element from every light, and the number of shadow rays cast.
pub fn direct(lights: &[PunctualLight], texels: &Texels, tracer: &Tracer, offset: f32) -> (Vec<Vec3>, u64) {
    if lights.is_empty() {
        return (vec![Vec3::ZERO; texels.elements.len()], 0);
    }
    let per: Vec<(Vec3, u64)> = texels
        .elements
        .par_iter()
        .with_min_len(64)
        .map(|e| {
            let (mut h, mut rays) = (Vec3::ZERO, 0u64);
            for light in lights {
                if let Some((irr, _)) = arriving(light, e, tracer, offset) {
                    rays += 1;
                    h += irr;
                }
            }
            (h, rays)
        })
        .collect();
    let rays = per.iter().map(|p| p.1).sum();
    (per.into_iter().map(|p| p.0).collect(), rays)
}
