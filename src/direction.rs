//! Directional lightmaps: per texel, the irradiance-weighted mean direction its light arrives from.
//!
//! An irradiance lightmap says how much light arrives, not from where, so a normal-mapped wall
//! under baked light looks flat. For every material with a `normalTexture` (`--directional auto`,
//! the default; `on` for every material, `off` for none) the bake also writes
//! `lightmaps/<material>.dir.exr`: per texel
//!
//! ```text
//!     d = Σ (F · B · ω) / Σ (F · B)
//! ```
//!
//! over everything the texel gathers, with B the luminance of what each form factor F carries and
//! ω the unit direction it arrives from, in glTF world space. |d| ≤ 1; |d| = 1 when all the light
//! comes from one direction, and it shrinks as light arrives from many (Unity's directional
//! encoding: direction and directionality in one vector). The file holds (d + 1) / 2 in RGB, linear
//! half floats, the same size and texel layout as the irradiance lightmap, which stays exactly as
//! it is without the direction (the same bytes: the direction is gathered after the solve).
//!
//! What each source adds, once the solve has the patches' radiosities:
//! * **hemicube rows**: the texel's hemicube is cast again, and every ray that lands on a patch adds
//!   its weight × the patch's radiosity (luminance) along the ray; escaping rays add the sky's
//!   (uniform, or the map's luminance in the ray's direction). An interpolated texel takes its
//!   anchors' bilinear blend of these sums, as it takes their irradiance.
//! * **emitter rows** (sampled emitters): each target patch's share along the direction to the
//!   patch's centre (area-weighted mean of its texels' sample points).
//! * **punctual lights**: each light's unoccluded irradiance at the texel along the direction to
//!   the light.
//!
//! Light that comes through transmissive surfaces (dimmed and tinted by them) is left out of the
//! direction; it still counts in the irradiance.
//!
//! The cosine weighting is part of the definition: the form factors are cosine-weighted, so a
//! texel under a uniform sky or in a white furnace gets d = (2/3)·n (the mean of cos θ·ω over the
//! hemisphere, over the mean of cos θ), not zero: light from every direction of the hemisphere
//! still arrives mostly along the normal. |d| is at most 1 and falls to 2/3 for light that is
//! uniform over the hemisphere.
//!
//! **Shading with it** (the usual directional-lightmap reconstruction): a pixel whose shading
//! normal n (from the normal map) differs from the geometric normal nᵍ takes
//! `irradiance × max(0, n·d) / max(ε, nᵍ·d)`: where n leans toward the light it brightens, away from
//! it darkens, and with n = nᵍ it is the irradiance. Godot and Unity shaders read the same vector
//! (Unity's `DecodeDirectionalLightmap` uses (n·d/2 + 0.5) / max(1e-4, |d|) instead, a softer
//! rebalance of the same data).
//!
//! **What one vector loses, and why no second encoding is baked** ([`study`], the bench's
//! `--direction-encodings`, the crate docs' table, "Directional lightmaps"): at shading normals tilted 30°, against the
//! texel's own incident light re-weighted for the tilt, the one vector's luminance error is 4.4 %
//! on the Cornell box, 7.8 % on `fixtures/bumps`, 3.4 % in the lamp room and 7.0 % on the pandora
//! level under a uniform sky, against 12–52 % for the irradiance alone. L1 spherical harmonics per
//! channel (12 values a texel, evaluated as Godot's LightmapGI does, E(n) = ∫L dω/4π +
//! n·∫Lω dω/2π) do worse wherever light comes from emitters and lamps (16–26 %): a truncated
//! expansion reads a small source at (1 + 2 cos θ)/4 of its cosine, 3/4 along it; they do better
//! only under an open sky, whose lune a tilted normal still sees (pandora: 4.8 %; at 45°, 5.3 %
//! against 16.7 %). One vector per channel (also 12 values) has the one vector's luminance error
//! and takes colour that differs by direction back (a red wall to one side, a green one to the
//! other: mean chromaticity error |Δ(r, g)| 0.038 → 0.014 on the Cornell box); on the level, lit
//! grey, it changes nothing. Neither is worth the memory for the scenes baked here: SH per channel
//! is a worse picture at twice the direction data, per-channel vectors a hue shift on bumps beside
//! saturated walls for 12 more bytes a texel.
//!
//! Weighting d by radiance instead (each contribution over its cosine, so that n′·d scales
//! exactly as the irradiance at n′ while no light is clamped below n′'s horizon) halves the
//! error under the panel (3.7 %) and the lamps (1.6 %) but is worse under the level's sky
//! (7.7 %), and it changes the directionality |d| that Unity-style shaders read (1/2 under
//! uniform light): d keeps the irradiance weighting.

use crate::formfactor::{patch_means, Caster, RowEntries, Rows};
use crate::lightmap::luminance;
use crate::lights::arriving;
use crate::preview::DIRECTIONAL_EPSILON;
use crate::scene::{PunctualLight, Scene};
pub use crate::settings::Directional;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Per scene material, whether it gets a direction map under `mode`.
pub fn wanted(scene: &Scene, mode: Directional) -> Vec<bool> {
    scene
        .materials
        .iter()
        .map(|m| match mode {
            Directional::Auto => m.normal_map,
            Directional::On => true,
            Directional::Off => false,
        })
        .collect()
}

/// The plan's line: which materials get a direction map, and why.
pub fn plan_effect(scene: &Scene, mode: Directional, wanted: &[bool]) -> crate::plan::Effect {
    let used: Vec<usize> = {
        let mut u: Vec<usize> = scene.instances.iter().map(|i| i.material).collect();
        u.sort_unstable();
        u.dedup();
        u
    };
    let on: Vec<&str> = used.iter().filter(|&&m| wanted[m]).map(|&m| scene.materials[m].name.as_str()).collect();
    let n = on.len();
    let names = || {
        let mut s = on.iter().take(8).copied().collect::<Vec<_>>().join(", ");
        if n > 8 {
            s.push_str(&format!(" and {} more", n - 8));
        }
        s
    };
    let reason = match mode {
        Directional::Off => "--directional off: irradiance lightmaps only".to_string(),
        Directional::On => format!("--directional on: a direction map for every material ({})", names()),
        Directional::Auto if n == 0 => {
            "no material has a normal map: irradiance alone shades them (--directional on bakes a direction anyway)".into()
        }
        Directional::Auto => format!(
            "{n} material(s) with a normal map get a direction map (<material>.dir.exr, the mean direction light arrives from), gathered after the solve: {}",
            names()
        ),
    };
    crate::plan::Effect { name: "directional", on: n > 0, reason }
}

/// What the direction gather reads.
pub struct Inputs<'a> {
    /// The pass's caster (its hemicubes are cast again).
    pub caster: &'a Caster<'a>,
    /// The pass's rows (anchors, emitter rows).
    pub rows: &'a Rows,
    /// Per element, its solved radiosity.
    pub radiosity: &'a [Vec3],
    /// Punctual lights.
    pub lights: &'a [PunctualLight],
    /// Uniform sky radiance (ignored with a sky map, whose luminance the hemicube rays carry).
    pub sky: Vec3,
    /// Whether a sky map replaces the uniform sky.
    pub sky_map: bool,
    /// Whether the hemicube gather ran at all.
    pub gather: bool,
}

/// Σ F·B·ω and Σ F·B (luminance) of one texel.
#[derive(Clone, Copy, Debug, Default)]
struct Sum {
    along: DVec3,
    total: f64,
}

impl Sum {
    fn add(&mut self, dir: DVec3, w: f64) {
        self.along += dir * w;
        self.total += w;
    }
}

/// Per element, d = Σ F·B·ω / Σ F·B for the elements `want` marks (zero elsewhere, and where no
/// light arrives). Returns the vectors and the hemicube rays cast again.
pub fn gather(inp: &Inputs, want: &[bool]) -> (Vec<Vec3>, u64) {
    let caster = inp.caster;
    let texels = caster.texels;
    let n = texels.elements.len();
    let b: Vec<DVec3> = inp.radiosity.iter().map(|r| DVec3::splat(luminance(*r) as f64)).collect();
    let patch_b: Vec<f64> = patch_means(texels, &b).iter().map(|v| v.x).collect();
    let positions: Vec<DVec3> = texels.elements.iter().map(|e| e.position.as_dvec3()).collect();
    let centres = patch_means(texels, &positions);
    let anchors = |e: usize| inp.rows.anchors.get(e).copied().flatten();
    // Texels whose own hemicube is cast again: the wanted ones that cast, and the anchors of the
    // wanted ones that were interpolated.
    let mut recast = vec![false; n];
    if inp.gather {
        for e in (0..n).filter(|&e| want[e]) {
            match anchors(e) {
                Some(a) => a.at.iter().zip(a.w).filter(|(_, w)| *w > 0.0).for_each(|(&k, _)| recast[k as usize] = true),
                None => recast[e] = true,
            }
        }
    }
    let sky = luminance(inp.sky) as f64;
    let hemicube: Vec<Sum> = (0..n)
        .into_par_iter()
        .with_min_len(64)
        .map(|e| {
            if !recast[e] {
                return Sum::default();
            }
            let mut s = Sum::default();
            let seen = caster.cast(e, |p, w, dir| s.add(dir.as_dvec3(), w * patch_b[p as usize]), |_, _| {});
            // The escaping rays' Σ w·ω (× the map's luminance with a map).
            let scale = if inp.sky_map { 1.0 } else { sky };
            s.along += seen.escaped_dir * scale;
            s.total += if inp.sky_map { luminance(seen.sky.as_vec3()) as f64 } else { seen.escaped * sky };
            s
        })
        .collect();
    let d = (0..n)
        .into_par_iter()
        .with_min_len(64)
        .map(|e| {
            if !want[e] {
                return Vec3::ZERO;
            }
            let el = &texels.elements[e];
            let mut s = match anchors(e) {
                Some(a) => {
                    let mut s = Sum::default();
                    for (&k, &w) in a.at.iter().zip(&a.w) {
                        s.along += hemicube[k as usize].along * w as f64;
                        s.total += hemicube[k as usize].total * w as f64;
                    }
                    s
                }
                None => hemicube[e],
            };
            let towards = |c: DVec3| (c - positions[e]).normalize_or_zero();
            let mut emitters = |row: RowEntries| {
                for (p, w) in row {
                    s.add(towards(centres[p as usize]), w as f64 * patch_b[p as usize]);
                }
            };
            match inp.rows.emitter_row(e) {
                Some(row) => emitters(row),
                None => caster.with_emitter_row(e, |bytes, _, _, _| emitters(RowEntries::new(bytes))),
            }
            for light in inp.lights {
                if let Some((h, l)) = arriving(light, el, caster.tracer, caster.settings.offset) {
                    s.add(l.as_dvec3(), luminance(h) as f64);
                }
            }
            if s.total > 0.0 {
                (s.along / s.total).as_vec3()
            } else {
                Vec3::ZERO
            }
        })
        .collect();
    let rays = recast.iter().enumerate().filter(|(_, &r)| r).map(|(e, _)| caster.cube_of(e).len() as u64).sum::<u64>();
    (d, rays)
}

/// At most this many texels are studied (evenly spread over the wanted, flat ones).
pub const STUDY_TEXELS: usize = 20_000;

/// Azimuths of the tilted normals per studied texel.
const STUDY_AZIMUTHS: usize = 8;

/// Tilts of the shading normals studied, in degrees (a normal map's bumps lean this far).
pub const STUDY_TILTS: [f32; 3] = [15.0, 30.0, 45.0];

/// What one encoding of a texel's incident light loses at tilted shading normals.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EncodingError {
    /// The encoding.
    pub encoding: &'static str,
    /// Values per texel it stores (the irradiance lightmap's three included).
    pub values: usize,
    /// Σ |luminance error| / Σ luminance, over every tilted normal of every studied texel.
    pub luminance: f64,
    /// Σ_c Σ |error_c| / Σ_c Σ truth_c (R, G and B each).
    pub rgb: f64,
    /// Mean and 95th percentile of the chromaticity error, |Δ(r, g)| with r = R/(R+G+B) and
    /// g = G/(R+G+B), over the tilted normals that receive light.
    pub chroma_mean: f64,
    /// See `chroma_mean`.
    pub chroma_p95: f64,
}

/// What the direction study measured ([`study`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Study {
    /// Tilt of the shading normals from the surface's, in degrees.
    pub tilt_deg: f32,
    /// Texels studied.
    pub texels: usize,
    /// Tilted normals evaluated (texels × azimuths).
    pub samples: usize,
    /// Per encoding, what it loses.
    pub encodings: Vec<EncodingError>,
}

/// Measures what the direction encodings lose where a normal map tilts the shading normal.
///
/// For up to `max_texels` texels of the wanted materials (flat ones: shading normal within 0.8° of
/// the face's, so that the hemicube's directions are its own), the texel's hemicube is cast again
/// and every contribution it gathers is kept with its direction and colour: each ray's patch
/// radiosity or sky radiance, each emitter row entry (along the direction to the emitter patch's
/// centre), each punctual light. The truth at a shading normal n′ tilted `tilt` degrees from the
/// surface normal n, at 8 azimuths, is the same contributions re-weighted by max(0, n′·ω)/(n·ω)
/// (light from below the surface stays blocked by it); each encoding reconstructs it from what it
/// stores:
/// * `irradiance only`: E (RGB), the bump does not read;
/// * `one vector (luminance)`: what the bake writes, E × max(0, n′·d)/max(ε, n·d) with d the
///   luminance-weighted mean direction;
/// * `one vector per channel`: the same with d_c weighted by channel c alone (E and three vectors:
///   12 values);
/// * `L1 SH per channel`: the radiance's order-0 and order-1 spherical-harmonic coefficients per
///   channel (12 values), evaluated with the clamped-cosine convolution (Ramamoorthi–Hanrahan),
///   as Godot's LightmapGI stores and reads them: E(n′) = ∫L dω / 4π + n′·∫L ω dω / 2π.
///
/// All four read the same contributions, so the study isolates the encoding's loss from the
/// bake's own error (hemicube, interpolation: a studied texel casts its own hemicube here even
/// where the bake interpolated it).
pub fn study(inp: &Inputs, want: &[bool], tilt: f32, max_texels: usize) -> Study {
    let texels = inp.caster.texels;
    let n = texels.elements.len();
    let flat = |e: usize| {
        let el = &texels.elements[e];
        want[e] && el.normal.dot(el.face_normal) > 0.9999
    };
    let candidates: Vec<usize> = (0..n).filter(|&e| flat(e)).collect();
    let step = candidates.len().div_ceil(max_texels.max(1)).max(1);
    let studied: Vec<usize> = candidates.iter().step_by(step).copied().collect();
    let b: Vec<DVec3> = inp.radiosity.iter().map(|r| r.as_dvec3()).collect();
    let positions: Vec<DVec3> = texels.elements.iter().map(|e| e.position.as_dvec3()).collect();
    let at = Patches { b: patch_means(texels, &b), centres: patch_means(texels, &positions), positions };
    let (sin, cos) = (tilt.to_radians() as f64).sin_cos();
    // Per studied texel: per encoding, per azimuth, the reconstruction; and the truth.
    let per_texel: Vec<Vec<([DVec3; 6], DVec3)>> = studied
        .par_iter()
        .with_min_len(16)
        .map(|&e| reconstructions(&contributions(inp, &at, e), texels.elements[e].normal.as_dvec3(), (sin, cos)))
        .collect();
    let samples: Vec<&([DVec3; 6], DVec3)> = per_texel.iter().flatten().collect();
    let encodings = encoding_errors(&samples);
    Study { tilt_deg: tilt, texels: studied.len(), samples: samples.len(), encodings }
}

/// The patches' radiosities and centres, and the elements' positions, as the study reads them.
struct Patches {
    b: Vec<DVec3>,
    centres: Vec<DVec3>,
    positions: Vec<DVec3>,
}

/// Every contribution to element `e`'s irradiance: (direction, irradiance it brings).
fn contributions(inp: &Inputs, at: &Patches, e: usize) -> Vec<(DVec3, DVec3)> {
    let caster = inp.caster;
    let el = &caster.texels.elements[e];
    let nrm = el.normal.as_dvec3();
    let (patch_b, centres, positions) = (&at.b, &at.centres, &at.positions);
    let sky = inp.sky.as_dvec3();
    let map = caster.settings.sky.as_ref();
    // (direction, irradiance it brings).
    let mut parts: Vec<(DVec3, DVec3)> = Vec::new();
    if inp.gather {
        let mut escaping = Vec::new();
        caster.cast_each(
            e,
            |p, w, dir| parts.push((dir.as_dvec3(), patch_b[p as usize] * w)),
            |_, _| {},
            |w, dir| {
                let l = map.map_or(sky, |m| m.radiance(dir).as_dvec3());
                escaping.push((dir.as_dvec3(), l * w));
            },
        );
        parts.extend(escaping);
    }
    let towards = |c: DVec3| (c - positions[e]).normalize_or_zero();
    let mut emitters = |row: RowEntries| {
        for (p, w) in row {
            parts.push((towards(centres[p as usize]), patch_b[p as usize] * w as f64));
        }
    };
    match inp.rows.emitter_row(e) {
        Some(row) => emitters(row),
        None => caster.with_emitter_row(e, |bytes, _, _, _| emitters(RowEntries::new(bytes))),
    }
    for light in inp.lights {
        if let Some((h, l)) = arriving(light, el, caster.tracer, caster.settings.offset) {
            parts.push((l.as_dvec3(), h.as_dvec3()));
        }
    }
    // An emitter patch or light whose centre lies at or below the horizon (a patch seen
    // edge-on from close by) still lights the texel through its visible part, just above
    // the horizon: its direction is lifted there, to the hemicube's lowest ray row.
    let lift = (0.5 / caster.cube.resolution as f64).max(1e-3);
    for (dir, _) in parts.iter_mut() {
        let up = dir.dot(nrm);
        if up < lift {
            let flat = (*dir - nrm * up).normalize_or(nrm.any_orthonormal_vector());
            *dir = flat * (1.0 - lift * lift).sqrt() + nrm * lift;
        }
    }
    parts
}

/// Per azimuth around `nrm` tilted by (sin, cos), each encoding's reconstruction of the
/// irradiance from `parts`, and the truth.
fn reconstructions(parts: &[(DVec3, DVec3)], nrm: DVec3, (sin, cos): (f64, f64)) -> Vec<([DVec3; 6], DVec3)> {
    let cos_of = |dir: DVec3| dir.dot(nrm);
    let irradiance: DVec3 = parts.iter().map(|p| p.1).sum();
    let lum = |c: DVec3| luminance(c.as_vec3()) as f64;
    let mean_dir = |weight: &dyn Fn(DVec3) -> f64| {
        let (mut a, mut t) = (DVec3::ZERO, 0.0);
        for (dir, c) in parts {
            a += *dir * weight(*c);
            t += weight(*c);
        }
        if t > 0.0 {
            a / t
        } else {
            DVec3::ZERO
        }
    };
    let d = mean_dir(&|c| lum(c));
    let d_c = [mean_dir(&|c| c.x), mean_dir(&|c| c.y), mean_dir(&|c| c.z)];
    // Radiance-weighted: each contribution's irradiance over its cosine (L dω / π).
    let v = |ch: Option<usize>| {
        let mut a = DVec3::ZERO;
        for (dir, c) in parts {
            a += *dir * (ch.map_or(lum(*c), |k| c[k]) / cos_of(*dir));
        }
        a
    };
    let r = v(None);
    let r_c = [v(Some(0)), v(Some(1)), v(Some(2))];
    // ∫L dω and ∫L ω dω per channel, with L dω = irradiance · π / (n·ω).
    let (mut l0, mut l1) = (DVec3::ZERO, [DVec3::ZERO; 3]);
    for (dir, c) in parts {
        let ld = *c * std::f64::consts::PI / cos_of(*dir);
        l0 += ld;
        for ch in 0..3 {
            l1[ch] += *dir * ld[ch];
        }
    }
    let shade = |np: DVec3, d: DVec3| np.dot(d).max(0.0) / nrm.dot(d).max(DIRECTIONAL_EPSILON as f64);
    let (t, bt) = nrm.any_orthonormal_pair();
    (0..STUDY_AZIMUTHS)
        .map(|k| {
            let phi = k as f64 * std::f64::consts::TAU / STUDY_AZIMUTHS as f64;
            let np = nrm * cos + (t * phi.cos() + bt * phi.sin()) * sin;
            let truth: DVec3 = parts.iter().map(|(dir, c)| *c * (np.dot(*dir).max(0.0) / cos_of(*dir))).sum();
            let one = irradiance * shade(np, d);
            let per = DVec3::new(
                irradiance.x * shade(np, d_c[0]),
                irradiance.y * shade(np, d_c[1]),
                irradiance.z * shade(np, d_c[2]),
            );
            let sh =
                |ch: usize| (l0[ch] / (4.0 * std::f64::consts::PI) + np.dot(l1[ch]) / std::f64::consts::TAU).max(0.0);
            let one_r = irradiance * shade(np, r);
            let per_r = DVec3::new(
                irradiance.x * shade(np, r_c[0]),
                irradiance.y * shade(np, r_c[1]),
                irradiance.z * shade(np, r_c[2]),
            );
            ([irradiance, one, per, DVec3::new(sh(0), sh(1), sh(2)), one_r, per_r], truth)
        })
        .collect()
}

/// Each encoding's error over the samples.
fn encoding_errors(samples: &[&([DVec3; 6], DVec3)]) -> Vec<EncodingError> {
    let names = [
        ("irradiance only", 3),
        ("one vector (luminance)", 6),
        ("one vector per channel", 12),
        ("L1 SH per channel", 12),
        ("one vector (luminance), radiance-weighted", 6),
        ("one vector per channel, radiance-weighted", 12),
    ];
    let lum = |c: DVec3| luminance(c.as_vec3()) as f64;
    let mean_lum = samples.iter().map(|s| lum(s.1)).sum::<f64>() / samples.len().max(1) as f64;
    let chroma = |c: DVec3| {
        let s = c.x + c.y + c.z;
        if s > 0.0 {
            glam::DVec2::new(c.x / s, c.y / s)
        } else {
            glam::DVec2::splat(1.0 / 3.0)
        }
    };
    names
        .iter()
        .enumerate()
        .map(|(i, &(encoding, values))| {
            let (mut dl, mut tl, mut dc, mut tc) = (0.0, 0.0, 0.0, 0.0);
            let mut chromas = Vec::new();
            for (recon, truth) in samples {
                let r = recon[i];
                dl += (lum(r) - lum(*truth)).abs();
                tl += lum(*truth);
                dc += (r - *truth).abs().element_sum();
                tc += truth.element_sum();
                if lum(*truth) > 1e-3 * mean_lum {
                    chromas.push((chroma(r) - chroma(*truth)).length());
                }
            }
            chromas.sort_by(f64::total_cmp);
            let p95 = chromas.get((chromas.len() * 95 / 100).min(chromas.len().saturating_sub(1))).copied();
            EncodingError {
                encoding,
                values,
                luminance: if tl > 0.0 { dl / tl } else { 0.0 },
                rgb: if tc > 0.0 { dc / tc } else { 0.0 },
                chroma_mean: chromas.iter().sum::<f64>() / chromas.len().max(1) as f64,
                chroma_p95: p95.unwrap_or(0.0),
            }
        })
        .collect()
}
