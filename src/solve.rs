//! The radiosity solve: B = E + ρ·F·B in R, G and B, on the two-level element/patch scheme
//! (Cohen, Greenberg, Immel, Brock 1986): elements gather from patches, patches are the area-weighted
//! mean of their elements.
//!
//! Each sweep is one sparse matrix–vector product (no rays). The iteration converges geometrically
//! at the rate q ≈ ρ·(1 − escape); the remaining error after a sweep whose change was r is about
//! r·q/(1 − q), which is what the stopping test bounds, so a slowly converging scene (ρ near 1)
//! is not stopped early by a small per-sweep change.

use crate::formfactor::Rows;
use crate::raster::Texels;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Solver knobs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolveSettings {
    /// Stop when the estimated remaining relative error in radiosity power is below this.
    pub tolerance: f64,
    /// Give up after this many sweeps (reported as not converged).
    pub max_sweeps: u32,
}

/// The solution.
#[derive(Clone, Debug)]
pub struct Solution {
    /// Radiosity (exitance) per element.
    pub radiosity: Vec<Vec3>,
    /// Irradiance per element: H = Σ F·B.
    pub irradiance: Vec<Vec3>,
    /// Sweeps run.
    pub sweeps: u32,
    /// Relative change in radiosity power of the last sweep.
    pub last_change: f64,
    /// Estimated remaining relative error when stopped.
    pub residual: f64,
    /// Whether the tolerance was met.
    pub converged: bool,
}

fn gather(rows: &Rows, patch_b: &[Vec3], e: usize) -> Vec3 {
    let mut h = DVec3::ZERO;
    for k in rows.start[e]..rows.start[e + 1] {
        h += patch_b[rows.patch[k] as usize].as_dvec3() * rows.weight[k] as f64;
    }
    h.as_vec3()
}

fn patch_means(texels: &Texels, b: &[Vec3]) -> Vec<Vec3> {
    (0..texels.patch_area.len())
        .into_par_iter()
        .map(|p| {
            let (s, e) = (texels.patch_start[p] as usize, texels.patch_start[p + 1] as usize);
            let mut acc = DVec3::ZERO;
            for &el in &texels.patch_elements[s..e] {
                acc += b[el as usize].as_dvec3() * texels.elements[el as usize].area as f64;
            }
            let a = texels.patch_area[p] as f64;
            if a > 0.0 {
                (acc / a).as_vec3()
            } else {
                Vec3::ZERO
            }
        })
        .collect()
}

fn power(texels: &Texels, b: &[Vec3]) -> f64 {
    texels.elements.iter().zip(b).map(|(e, b)| (b.x + b.y + b.z) as f64 * e.area as f64).sum()
}

/// Iterates to the tolerance.
/// `incident` is irradiance that does not depend on B (the sky through each element's escaping
/// hemicube fraction); it is added to every gather.
pub fn solve(texels: &Texels, rows: &Rows, incident: &[Vec3], s: &SolveSettings) -> Solution {
    let n = texels.elements.len();
    let exitance: Vec<Vec3> = texels.elements.iter().map(|e| e.emission * std::f32::consts::PI).collect();
    let mut b = exitance.clone();
    let mut h = vec![Vec3::ZERO; n];
    let mut sweeps = 0u32;
    let (mut last_change, mut residual, converged);
    let mut prev_change = f64::NAN;
    let reflects = texels.elements.iter().any(|e| e.albedo.max_element() > 0.0);
    loop {
        let pb = patch_means(texels, &b);
        h = (0..n).into_par_iter().with_min_len(256).map(|e| gather(rows, &pb, e) + incident[e]).collect();
        let nb: Vec<Vec3> =
            (0..n).into_par_iter().with_min_len(256).map(|e| exitance[e] + texels.elements[e].albedo * h[e]).collect();
        sweeps += 1;
        let total = power(texels, &nb).max(f64::MIN_POSITIVE);
        let change: f64 = texels
            .elements
            .iter()
            .zip(nb.iter().zip(&b))
            .map(|(e, (x, y))| {
                let d = (*x - *y).abs();
                (d.x + d.y + d.z) as f64 * e.area as f64
            })
            .sum::<f64>()
            / total;
        b = nb;
        if !reflects {
            // Nothing reflects: the first gather is the answer, no bounce carries energy.
            (last_change, residual, converged) = (0.0, 0.0, true);
            break;
        }
        let q = if prev_change.is_finite() && prev_change > 0.0 { (change / prev_change).min(0.999_999) } else { 0.5 };
        last_change = change;
        residual = if change == 0.0 { 0.0 } else { change * q / (1.0 - q) };
        prev_change = change;
        if !residual.is_finite() || b.iter().any(|v| !v.is_finite()) {
            converged = false;
            break;
        }
        if residual < s.tolerance && sweeps >= 2 {
            converged = true;
            break;
        }
        if sweeps >= s.max_sweeps {
            converged = false;
            break;
        }
    }
    Solution { radiosity: b, irradiance: h, sweeps, last_change, residual, converged }
}
