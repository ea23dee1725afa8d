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
//! **What one vector loses against L1 spherical harmonics per channel**: a single mean direction
//! per texel, for all three channels together. Light of two colours from two directions (a red
//! wall to the left, a blue window to the right) collapses into one direction between them, its
//! colour the sum: a bump facing the red wall turns no redder. L1 SH per channel keeps a direction
//! per channel (three RGB vectors plus the irradiance: 12 values per texel instead of 6, two
//! more EXRs per material). It is not built here.

use crate::formfactor::{patch_means, Caster, RowEntries, Rows};
use crate::lights::arriving;
use crate::preview::luminance;
use crate::scene::{PunctualLight, Scene};
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Which materials get a direction map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Directional {
    /// Materials with a normalTexture.
    #[default]
    Auto,
    /// Every material.
    On,
    /// None.
    Off,
}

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
