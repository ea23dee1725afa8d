//! The radiosity solve: B = E + ρ·F·B in R, G and B, on the two-level element/patch scheme
//! (Cohen, Greenberg, Immel, Brock 1986): elements gather from patches, patches are the area-weighted
//! mean of their elements.
//!
//! Each sweep is one sparse matrix–vector product (no rays). The iteration converges geometrically
//! at the rate q ≈ ρ·(1 − escape); the remaining error after a sweep whose change was r is about
//! r·q/(1 − q), which is what the stopping test bounds, so a slowly converging scene (ρ near 1)
//! is not stopped early by a small per-sweep change.

use crate::formfactor::patch_means;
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
    /// Why the solve stopped without converging.
    pub note: Option<String>,
}

/// The answer when nothing is gathered (no emissive surface, no sky, nothing reflects): irradiance is
/// the incident light, radiosity what surfaces emit and reflect of it. No sweep runs.
pub fn direct_only(texels: &Texels, incident: &(dyn Fn(usize) -> Vec3 + Sync)) -> Solution {
    let irradiance: Vec<Vec3> = (0..texels.elements.len()).map(incident).collect();
    let radiosity = texels
        .elements
        .iter()
        .zip(&irradiance)
        .map(|(e, h)| e.emission * std::f32::consts::PI + e.albedo * *h)
        .collect();
    Solution { radiosity, irradiance, sweeps: 0, last_change: 0.0, residual: 0.0, converged: true, note: None }
}

/// Per-channel Σ A·|x − y| and Σ A·x, with x the next radiosity of each element and y the current.
fn change_and_power(texels: &Texels, y: &[DVec3], x: &impl Fn(usize) -> DVec3) -> (DVec3, DVec3) {
    let (mut c, mut p) = (DVec3::ZERO, DVec3::ZERO);
    for (k, (e, b)) in texels.elements.iter().zip(y).enumerate() {
        let w = e.area as f64;
        let a = x(k);
        c += (a - *b).abs() * w;
        p += a * w;
    }
    (c, p)
}

/// Iterates to the tolerance. `gather(patch_b)` is every element's irradiance from the patches'
/// radiosities (one matrix–vector product); `incident(k)` is irradiance that does not depend on B
/// (the sky through each element's escaping hemicube fraction), added to every gather.
///
/// Near ρ = 1 the plain iteration needs about ln(tol)/ln(ρ) sweeps (≈ 7000 at 0.999). Once the
/// per-channel ratio q of successive changes has settled, the remaining geometric tail
/// Δ·q/(1 − q) is added at once (Aitken extrapolation along the dominant mode, the role of the
/// "ambient" or overshooting term of progressive radiosity), and plain sweeps continue from
/// there; the tolerance is only tested after a plain sweep. When q stays at 1 (a closed scene that
/// reflects everything has no finite solution) the solve stops with `converged: false` and
/// finite values instead of iterating forever.
pub fn solve(
    texels: &Texels,
    gather: &(dyn Fn(&[DVec3]) -> Vec<DVec3> + Sync),
    incident: &(dyn Fn(usize) -> Vec3 + Sync),
    s: &SolveSettings,
) -> Solution {
    let n = texels.elements.len();
    // The iteration runs in f64: near ρ = 1 the changes it must measure fall below f32 precision.
    // Exitance and reflectance are read off the elements (no copies: memory goes to the rows).
    let exitance = |e: &crate::raster::Element| (e.emission * std::f32::consts::PI).as_dvec3();
    let mut b: Vec<DVec3> = texels.elements.iter().map(exitance).collect();
    let mut h = vec![DVec3::ZERO; n];
    let mut sweeps = 0u32;
    let mut note = None;
    let (mut last_change, mut residual);
    let mut converged = false;
    let mut rate = Rate::default();
    let reflects = texels.elements.iter().any(|e| e.albedo.max_element() > 0.0);
    loop {
        let pb = patch_means(texels, &b);
        // The previous sweep's irradiance is not needed while the next is gathered.
        drop(std::mem::take(&mut h));
        h = gather(&pb);
        h.par_iter_mut().enumerate().for_each(|(k, h)| *h += incident(k).as_dvec3());
        // The next radiosity, element by element (it replaces `b` in place below, no third vector).
        let next = |k: usize| exitance(&texels.elements[k]) + texels.elements[k].albedo.as_dvec3() * h[k];
        sweeps += 1;
        rate.since_extrapolation += 1;
        if !reflects {
            // Nothing reflects: the first gather is the answer, no bounce carries energy.
            b.par_iter_mut().enumerate().for_each(|(k, b)| *b = next(k));
            (last_change, residual, converged) = (0.0, 0.0, true);
            break;
        }
        let (c, p) = change_and_power(texels, &b, &next);
        let rel = DVec3::new(
            if p.x > 0.0 { c.x / p.x } else { 0.0 },
            if p.y > 0.0 { c.y / p.y } else { 0.0 },
            if p.z > 0.0 { c.z / p.z } else { 0.0 },
        );
        let (residual_now, f) = rate.step(c, rel);
        residual = residual_now;
        last_change = rel.max_element();
        if f == DVec3::ZERO {
            b.par_iter_mut().with_min_len(256).enumerate().for_each(|(k, b)| *b = next(k));
        } else {
            b.par_iter_mut().with_min_len(256).enumerate().for_each(|(k, b)| {
                let x = next(k);
                *b = (x + (x - *b) * f).max(DVec3::ZERO)
            });
        }
        if !residual.is_finite() || b.iter().any(|v| !v.is_finite()) {
            note = Some("the iteration diverged".to_string());
            break;
        }
        if rate.since_extrapolation > 0 && rate.hist.len() >= 2 && residual < s.tolerance {
            converged = true;
            break;
        }
        if rate.stuck_at_one >= 50 {
            note = Some(
                "light is not absorbed anywhere (a closed scene with reflectance 1 has no finite solution)".to_string(),
            );
            break;
        }
        if sweeps >= s.max_sweeps {
            note = Some(format!("the sweep limit {} was reached", s.max_sweeps));
            break;
        }
    }
    let radiosity = b.iter().map(|v| v.as_vec3()).collect();
    drop(b);
    let irradiance = h.iter().map(|v| v.as_vec3()).collect();
    Solution { radiosity, irradiance, sweeps, last_change, residual, converged, note }
}

/// The solve's convergence rate: per-channel absolute changes since the last extrapolation, the
/// settled rate of the dominant mode, and how long the rate has stayed at 1.
#[derive(Default)]
struct Rate {
    hist: Vec<DVec3>,
    since_extrapolation: u32,
    stuck_at_one: u32,
    q_floor: DVec3,
}

impl Rate {
    /// Takes a sweep's absolute change `c` and relative change `rel` (per channel); returns the
    /// estimated remaining error and the per-channel extrapolation factor (zero: a plain sweep).
    fn step(&mut self, c: DVec3, rel: DVec3) -> (f64, DVec3) {
        // Ratios come from absolute changes: they fall geometrically at rate q in an absorbing
        // scene and stay constant (q = 1) when light is never absorbed.
        let hist = &mut self.hist;
        hist.push(c);
        let k = hist.len();
        let ratio = |a: DVec3, b: DVec3| -> DVec3 {
            let r = |x: f64, y: f64| if y > 0.0 { (x / y).min(0.999_999) } else { 0.0 };
            DVec3::new(r(a.x, b.x), r(a.y, b.y), r(a.z, b.z))
        };
        let q = if k >= 2 { ratio(hist[k - 1], hist[k - 2]) } else { DVec3::splat(0.5) };
        // After an extrapolation other modes dominate the first changes; the settled rate of the
        // dominant mode stays a bound on the rate of what is left.
        let q = q.max(self.q_floor);
        let tail = |x: f64, q: f64| if x == 0.0 { 0.0 } else { x * q / (1.0 - q) };
        let residual = tail(rel.x, q.x).max(tail(rel.y, q.y)).max(tail(rel.z, q.z));
        if q.max_element() >= 0.999_99 && rel.max_element() > 1e-9 {
            self.stuck_at_one += 1;
        } else {
            self.stuck_at_one = 0;
        }
        // Extrapolate a channel whose ratio has settled (two estimates within 0.2 %) and converges slowly.
        let mut f = DVec3::ZERO;
        if k >= 3 && self.since_extrapolation >= 3 {
            let q_prev = ratio(hist[k - 2], hist[k - 3]);
            let settled = |a: f64, b: f64| a > 0.5 && a < 0.999_9 && (a - b).abs() < 2e-3 * a;
            f = DVec3::new(
                if settled(q.x, q_prev.x) { q.x / (1.0 - q.x) } else { 0.0 },
                if settled(q.y, q_prev.y) { q.y / (1.0 - q.y) } else { 0.0 },
                if settled(q.z, q_prev.z) { q.z / (1.0 - q.z) } else { 0.0 },
            );
            if f.max_element() > 0.0 {
                self.q_floor = self.q_floor.max(DVec3::new(
                    if f.x > 0.0 { q.x } else { 0.0 },
                    if f.y > 0.0 { q.y } else { 0.0 },
                    if f.z > 0.0 { q.z } else { 0.0 },
                ));
                self.since_extrapolation = 0;
                hist.clear();
            }
        }
        (residual, f)
    }
}
