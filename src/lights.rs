//! Direct light from KHR_lights_punctual lights: irradiance at each element by one shadow ray per
//! light, in the extension's photometric units (candela for point and spot lights, lux for
//! directional ones), so the result is illuminance in lux like the rest of the lightmap.

use crate::raster::{Element, Texels};
use crate::scene::{LightKind, PunctualLight, Scene};
use crate::settings::LightBake;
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

/// How one placed light is baked, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LightMode {
    /// The light's index in the document's `KHR_lights_punctual` list.
    pub light: usize,
    /// The node that places it.
    pub node: usize,
    /// The light's name (or `light N`).
    pub name: String,
    /// What the lightmaps hold of it.
    pub bake: LightBake,
    /// Where that was decided: `extras.bake` on its node or on the light, or `--lights-bake`.
    pub why: String,
    /// Its channel of the shadow masks (`r`, `g`, `b`, `a`), where it has one.
    pub shadowmask_channel: Option<&'static str>,
}

/// The channels of a shadow mask, in the order lights take them.
pub const SHADOWMASK_CHANNELS: [&str; 4] = ["r", "g", "b", "a"];

/// How each of `scene`'s lights is baked: its node's `extras.bake` (`"all"`, `"indirect"` or
/// `"none"`), else the light's own, else `default` (`--lights-bake`). With `shadowmask`, the
/// first four `indirect` lights take a shadow-mask channel each. Another word is an error naming
/// the light.
pub fn bake_modes(scene: &Scene, default: LightBake, shadowmask: bool) -> Result<Vec<LightMode>, String> {
    let doc_light = |i: usize| scene.json.pointer(&format!("/extensions/KHR_lights_punctual/lights/{i}"));
    let mut channels = SHADOWMASK_CHANNELS.iter().filter(|_| shadowmask);
    let mut modes = Vec::new();
    for l in &scene.lights {
        let node = scene.json.pointer(&format!("/nodes/{}", l.node));
        let light = doc_light(l.light);
        let said = |v: Option<&serde_json::Value>, on: &str| -> Result<Option<(LightBake, String)>, String> {
            let Some(word) = v.and_then(|v| v.pointer("/extras/bake")) else { return Ok(None) };
            let bake = match word.as_str() {
                Some("all") => LightBake::All,
                Some("indirect") => LightBake::Indirect,
                Some("none") => LightBake::None,
                _ => {
                    return Err(format!(
                        "light {} (node {}): extras.bake {word} on {on} is not \"all\", \"indirect\" or \"none\"",
                        l.light, l.node
                    ))
                }
            };
            Ok(Some((bake, format!("extras.bake on {on}"))))
        };
        let (bake, why) = match (said(node, "its node")?, said(light, "the light")?) {
            (Some(n), _) => n,
            (None, Some(l)) => l,
            (None, None) => (default, format!("--lights-bake {}", default.word())),
        };
        let name = light.and_then(|v| v.get("name")).and_then(|n| n.as_str()).map(str::to_string);
        let shadowmask_channel = (bake == LightBake::Indirect).then(|| channels.next().copied()).flatten();
        modes.push(LightMode {
            light: l.light,
            node: l.node,
            name: name.unwrap_or_else(|| format!("light {}", l.light)),
            bake,
            why,
            shadowmask_channel,
        });
    }
    Ok(modes)
}

/// The plan's line for the lights' bake modes.
pub fn plan_effect(modes: &[LightMode]) -> crate::plan::Effect {
    let reason = if modes.is_empty() {
        "no KHR_lights_punctual light".to_string()
    } else {
        let what = |b: LightBake| match b {
            LightBake::All => "direct and bounced light baked",
            LightBake::Indirect => "only its bounced light baked, the engine draws its direct light",
            LightBake::None => "left out, the engine draws it alone",
        };
        let masked = modes.iter().any(|m| m.shadowmask_channel.is_some());
        let each: Vec<String> = modes
            .iter()
            .map(|m| {
                let mask = match m.shadowmask_channel {
                    Some(c) => format!(", shadow mask channel {c}"),
                    None if masked && m.bake == LightBake::Indirect => {
                        ", no shadow-mask channel left (four at most)".into()
                    }
                    None => String::new(),
                };
                format!("{} {} ({}: {}{mask})", m.name, m.bake.word(), m.why, what(m.bake))
            })
            .collect();
        each.join("; ")
    };
    crate::plan::Effect { name: "light bake", on: modes.iter().any(|m| m.bake != LightBake::None), reason }
}

/// Direct light split by what the lightmaps hold of it.
pub struct Direct {
    /// Per element, the direct irradiance of every baked light (what its surface reflects).
    pub total: Vec<Vec3>,
    /// Per element, the part of `total` from lights baked `indirect` (which the lightmaps leave
    /// out); empty where there is none.
    pub unwritten: Vec<Vec3>,
    /// Shadow rays cast.
    pub rays: u64,
}

/// [`direct`] from `lights`, each baked as `bake` says (the same index), with the part of lights
/// baked `indirect` kept apart (the same shadow rays, the total summed in the same order).
pub fn direct_by_mode(
    lights: &[PunctualLight],
    bake: &[LightBake],
    texels: &Texels,
    tracer: &Tracer,
    offset: f32,
) -> Direct {
    if !bake.contains(&LightBake::Indirect) {
        let (total, rays) = direct(lights, texels, tracer, offset);
        return Direct { total, unwritten: Vec::new(), rays };
    }
    let per: Vec<(Vec3, Vec3, u64)> = texels
        .elements
        .par_iter()
        .with_min_len(64)
        .map(|e| {
            let (mut h, mut u, mut rays) = (Vec3::ZERO, Vec3::ZERO, 0u64);
            for (light, b) in lights.iter().zip(bake) {
                if let Some((irr, _)) = arriving(light, e, tracer, offset) {
                    rays += 1;
                    h += irr;
                    if *b == LightBake::Indirect {
                        u += irr;
                    }
                }
            }
            (h, u, rays)
        })
        .collect();
    let rays = per.iter().map(|p| p.2).sum();
    Direct { total: per.iter().map(|p| p.0).collect(), unwritten: per.iter().map(|p| p.1).collect(), rays }
}

/// Per element, for each light given (at most four), the share of it that reaches the element's
/// front unoccluded: 1 in the open, 0 in a shadow, the transmittance's mean through panes. The
/// element's own facing, the light's cone and range are left to the engine, which reads the mask
/// as Unity's and Godot's shadowmask modes do.
pub fn shadowmask(lights: &[&PunctualLight], texels: &Texels, tracer: &Tracer, offset: f32) -> Vec<[f32; 4]> {
    texels
        .elements
        .par_iter()
        .with_min_len(64)
        .map(|e| {
            let mut v = [1.0f32; 4];
            for (k, light) in lights.iter().take(4).enumerate() {
                let (l, dist) = match light.kind {
                    LightKind::Directional => (-light.direction, f32::INFINITY),
                    _ => {
                        let d = light.position - e.position;
                        (d.normalize_or_zero(), d.length())
                    }
                };
                if l == Vec3::ZERO {
                    continue;
                }
                let origin = e.position + e.face_normal * offset;
                let tmax = if dist.is_finite() { dist - 2.0 * offset } else { f32::INFINITY };
                v[k] = if tmax > 0.0 { tracer.transmittance(origin, l, tmax).element_sum() / 3.0 } else { 1.0 };
            }
            v
        })
        .collect()
}
