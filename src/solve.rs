//! The radiosity solve: B = E + ρ·F·B in R, G and B, on the two-level element/patch scheme
//! (Cohen, Greenberg, Immel, Brock 1986): elements gather from patches, patches are the area-weighted
//! mean of their elements.
//!
//! Each sweep is one sparse matrix–vector product (no rays). The iteration converges geometrically
//! at the rate q ≈ ρ·(1 − escape); the remaining error after a sweep whose change was r is about
//! r·q/(1 − q), which is what the stopping test bounds, so a slowly converging scene (ρ near 1)
//! is not stopped early by a small per-sweep change.
//!
//! Where three plain sweeps show a rate between 0.3 and 0.95 (most scenes: a level, a lit room),
//! the sweeps from the fourth on are steps of the Chebyshev semi-iteration on [−σ, σ], σ the rate
//! read off them (5 % up): by reciprocity (Aᵢ·Fᵢⱼ = Aⱼ·Fⱼᵢ) M = ρ·F is similar to a symmetric
//! matrix, up to the hemicube's quadrature, so its eigenvalues are real and lie in [−σ, σ] (two
//! facing walls passing light back and forth give the negative ones), and light falls by
//! σ/(1 + √(1 − σ²)) a sweep instead of σ: 0.46 instead of 0.67 on the shared level pandora, 14
//! sweeps to the tolerance 1e-4 instead of 16 (5.9e-5 off the power of a solve to 1e-7, which
//! takes 33). An eigenvalue beyond σ but inside (−1, 1) still decays, more slowly. The stopping
//! test bounds the error by the residual over 1 − σ.

use crate::formfactor::patch_means;
use crate::raster::Texels;
pub use crate::settings::SolveSettings;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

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
    /// What each sweep did, in order: [`replay`] applies the same linear steps to another
    /// right-hand side (a light group's), so that groups sum to the whole.
    pub schedule: Vec<Step>,
}

impl Solution {
    /// The solve's figures without its per-element vectors or schedule.
    pub fn clone_stats(&self) -> Solution {
        Solution {
            radiosity: Vec::new(),
            irradiance: Vec::new(),
            sweeps: self.sweeps,
            last_change: self.last_change,
            residual: self.residual,
            converged: self.converged,
            note: self.note.clone(),
            schedule: Vec::new(),
        }
    }
}

/// What a sweep of the solve did with the radiosity it gathered, `next` = E + ρ·H.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    /// B ← next.
    Plain,
    /// B ← max(0, next + (next − B)·f), per channel (the geometric tail added at once).
    Extrapolated(DVec3),
    /// The Chebyshev semi-iteration starts: the previous iterate is kept, B ← next.
    ChebyshevStart,
    /// B ← max(0, ω·next + (1 − ω)·previous), the previous iterate ← B.
    Weighted(f64),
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
    Solution {
        radiosity,
        irradiance,
        sweeps: 0,
        last_change: 0.0,
        residual: 0.0,
        converged: true,
        note: None,
        schedule: Vec::new(),
    }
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
/// there; the tolerance is only tested after a plain sweep (the Chebyshev semi-iteration, in the
/// module docs, takes over instead where the rate is under 0.95). When q stays at 1 (a closed scene that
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
    let mut chebyshev: Option<Chebyshev> = None;
    // The iterate before the current one, once the Chebyshev semi-iteration runs.
    let mut previous = Vec::new();
    let mut schedule = Vec::new();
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
            schedule.push(Step::Plain);
            (last_change, residual, converged) = (0.0, 0.0, true);
            break;
        }
        let (c, p) = change_and_power(texels, &b, &next);
        let rel = DVec3::new(
            if p.x > 0.0 { c.x / p.x } else { 0.0 },
            if p.y > 0.0 { c.y / p.y } else { 0.0 },
            if p.z > 0.0 { c.z / p.z } else { 0.0 },
        );
        last_change = rel.max_element();
        let f = if let Some(cheb) = chebyshev.as_ref() {
            // The error is at most the residual over 1 − σ (the step that follows only lowers
            // it; counting that on the rate's theory or its observed fall stopped pandora a sweep
            // early, 1.2e-4 off a tight solve's power at tolerance 1e-4).
            residual = last_change / (1.0 - cheb.sigma);
            DVec3::ZERO
        } else {
            let (residual_now, f) = rate.step(c, rel);
            residual = residual_now;
            f
        };
        let step = if let Some(cheb) = chebyshev.as_mut() {
            Step::Weighted(cheb.next_weight())
        } else if let Some(sigma) = rate.chebyshev_sigma(sweeps) {
            // The rate has been read off three sweeps: from here each sweep is a step of the
            // Chebyshev semi-iteration on [−σ, σ] (this sweep the plain one it starts from).
            chebyshev = Some(Chebyshev { sigma, weight: 1.0 });
            Step::ChebyshevStart
        } else if f == DVec3::ZERO {
            Step::Plain
        } else {
            Step::Extrapolated(f)
        };
        step.apply(&mut b, &mut previous, next);
        schedule.push(step);
        if !residual.is_finite() || b.iter().any(|v| !v.is_finite()) {
            note = Some("the iteration diverged".to_string());
            break;
        }
        let settled = chebyshev.is_some() || (rate.since_extrapolation > 0 && rate.hist.len() >= 2);
        if settled && residual < s.tolerance {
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
    Solution { radiosity, irradiance, sweeps, last_change, residual, converged, note, schedule }
}

impl Step {
    /// Applies the step to radiosity `b` given `next(k)` = E + ρ·H of element k (`previous`: the
    /// iterate before `b`, kept by the Chebyshev steps).
    fn apply(self, b: &mut Vec<DVec3>, previous: &mut Vec<DVec3>, next: impl Fn(usize) -> DVec3 + Sync) {
        match self {
            Step::Plain => b.par_iter_mut().with_min_len(256).enumerate().for_each(|(k, b)| *b = next(k)),
            Step::ChebyshevStart => {
                *previous = b.clone();
                b.par_iter_mut().with_min_len(256).enumerate().for_each(|(k, b)| *b = next(k));
            }
            Step::Weighted(w) => {
                b.par_iter_mut().zip(previous.par_iter_mut()).with_min_len(256).enumerate().for_each(|(k, (b, p))| {
                    let x = (next(k) * w + *p * (1.0 - w)).max(DVec3::ZERO);
                    *p = *b;
                    *b = x;
                })
            }
            Step::Extrapolated(f) => b.par_iter_mut().with_min_len(256).enumerate().for_each(|(k, b)| {
                let x = next(k);
                *b = (x + (x - *b) * f).max(DVec3::ZERO)
            }),
        }
    }
}

/// A gather of several right-hand sides at once: each side's patch radiosities → its irradiance.
pub type GatherMany<'a> = dyn Fn(&[Vec<DVec3>]) -> Vec<Vec<DVec3>> + Sync + 'a;

/// A right-hand side of the system: per element its exitance and its incident light.
pub struct Side<'a> {
    /// Exitance (π × emission) per element.
    pub exitance: &'a (dyn Fn(usize) -> DVec3 + Sync),
    /// Incident light (direct and sky) per element.
    pub incident: &'a (dyn Fn(usize) -> Vec3 + Sync),
}

/// The irradiance of other right-hand sides (light groups' exitance and incident light) by the
/// very steps `schedule` of a solve, each sweep the same linear map, all sides through each sweep's
/// one gather (`gather` takes every side's patch radiosities): sides that sum to the solve's give
/// irradiances that sum to its (up to the clamp at zero, which acts only where an over-relaxed
/// step would make radiosity negative), and one that equals it gives the same bits. An empty
/// schedule (no gather) gives the incident light.
pub fn replay(texels: &Texels, gather: &GatherMany, sides: &[Side], schedule: &[Step]) -> Vec<Vec<Vec3>> {
    let n = texels.elements.len();
    if schedule.is_empty() {
        return sides.iter().map(|s| (0..n).map(s.incident).collect()).collect();
    }
    let mut b: Vec<Vec<DVec3>> = sides.iter().map(|s| (0..n).map(s.exitance).collect()).collect();
    let mut h: Vec<Vec<DVec3>> = Vec::new();
    let mut previous: Vec<Vec<DVec3>> = vec![Vec::new(); sides.len()];
    for step in schedule {
        let pb: Vec<Vec<DVec3>> = b.iter().map(|b| patch_means(texels, b)).collect();
        drop(std::mem::take(&mut h));
        h = gather(&pb);
        for (((s, h), b), previous) in sides.iter().zip(&mut h).zip(&mut b).zip(&mut previous) {
            h.par_iter_mut().enumerate().for_each(|(k, h)| *h += (s.incident)(k).as_dvec3());
            let h = &*h;
            let next = |k: usize| (s.exitance)(k) + texels.elements[k].albedo.as_dvec3() * h[k];
            step.apply(b, previous, next);
        }
    }
    h.iter().map(|h| h.iter().map(|v| v.as_vec3()).collect()).collect()
}

/// The Chebyshev semi-iteration (Golub and Varga 1961) for B = E + M·B where M's eigenvalues lie in
/// [−σ, σ]: x_{k+1} = ω_{k+1}·(E + M·x_k) + (1 − ω_{k+1})·x_{k−1}, with ω_2 = 1/(1 − σ²/2) and
/// ω_{k+1} = 1/(1 − σ²·ω_k/4). Its error falls by σ/(1 + √(1 − σ²)) a sweep instead of σ.
struct Chebyshev {
    sigma: f64,
    /// The last weight used (1 for the plain sweep the iteration starts from).
    weight: f64,
}

impl Chebyshev {
    fn next_weight(&mut self) -> f64 {
        let s2 = self.sigma * self.sigma;
        self.weight = if self.weight == 1.0 { 1.0 / (1.0 - s2 / 2.0) } else { 1.0 / (1.0 - s2 * self.weight / 4.0) };
        self.weight
    }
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
    /// The σ the Chebyshev semi-iteration runs with once three plain sweeps have shown the rate:
    /// the largest ratio of successive changes over them, 5 % up (a σ above the true one only
    /// slows the iteration; one below it leaves modes between the two to the plain rate). `None`
    /// before, after an extrapolation, where the rate has settled already, or where light
    /// converges so slowly (0.95 and up: ρ near 1,
    /// scenes that may have no finite solution) or so fast (under 0.3) that the extrapolation and
    /// plain sweeps are left to it.
    fn chebyshev_sigma(&self, sweeps: u32) -> Option<f64> {
        if sweeps != 4 || self.hist.len() != 4 || self.since_extrapolation != 4 {
            return None;
        }
        let h = &self.hist;
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        let ratios: Vec<f64> = (1..4)
            .map(|k| {
                let (a, b) = (h[k], h[k - 1]);
                ratio(a.x, b.x).max(ratio(a.y, b.y)).max(ratio(a.z, b.z))
            })
            .collect();
        // One slow mode already rules (a white furnace, any uniform room): the extrapolation
        // removes it at once, where the semi-iteration would take sweeps.
        if ratios[2] > 0.5 && (ratios[2] - ratios[1]).abs() < 2e-3 * ratios[2] {
            return None;
        }
        let q = ratios.iter().copied().fold(0.0, f64::max);
        (0.3..0.95).contains(&q).then(|| (q * 1.05).min(0.99))
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::Element;

    /// `n` elements of unit area, each its own patch, with reflectance `rho` and element 0 emitting.
    fn chain(n: usize, rho: f32) -> Texels {
        let element = |k: usize| Element {
            atlas: 0,
            x: k as u32,
            y: 0,
            position: Vec3::ZERO,
            normal: Vec3::Z,
            face_normal: Vec3::Z,
            area: 1.0,
            albedo: Vec3::splat(rho),
            emission: if k == 0 { Vec3::splat(1.0 / std::f32::consts::PI) } else { Vec3::ZERO },
            instance: 0,
            triangle: 0,
            chart: 0,
            patch: k as u32,
            straddles: false,
            hidden: false,
            touching: false,
        };
        Texels {
            elements: (0..n).map(element).collect(),
            patch_area: vec![1.0; n],
            patch_start: (0..=n as u32).collect(),
            patch_elements: (0..n as u32).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn a_spectrum_of_both_signs_converges_at_the_chebyshev_rate_to_the_exact_solution() {
        // Patches in a row, each seeing its two neighbours with form factor a (reciprocal: a
        // symmetric F whose eigenvalues 2a·cos(kπ/(n + 1)) fill (−2a, 2a), as facing walls that
        // pass light back and forth give). Plain sweeps fall at ρ·2a = 0.72 per sweep.
        let (n, rho, a) = (40usize, 0.9f32, 0.4f64);
        let texels = chain(n, rho);
        let gather = |pb: &[DVec3]| -> Vec<DVec3> {
            (0..n)
                .map(|i| {
                    let left = if i > 0 { pb[i - 1] } else { DVec3::ZERO };
                    let right = if i + 1 < n { pb[i + 1] } else { DVec3::ZERO };
                    (left + right) * a
                })
                .collect()
        };
        let tolerance = 1e-6;
        let s = SolveSettings { tolerance, max_sweeps: 1000 };
        let sol = solve(&texels, &gather, &|_| Vec3::ZERO, &s);
        assert!(sol.converged, "{:?}", sol.note);
        // The exact answer: (I − ρF)·B = E, tridiagonal, by the Thomas algorithm.
        let (off, e0) = (-(rho as f64) * a, 1.0);
        let (mut c, mut d) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            let rhs = if i == 0 { e0 } else { 0.0 };
            let m = 1.0 - if i > 0 { off * c[i - 1] } else { 0.0 };
            c[i] = off / m;
            d[i] = (rhs - if i > 0 { off * d[i - 1] } else { 0.0 }) / m;
        }
        let mut exact = vec![0.0; n];
        for i in (0..n).rev() {
            exact[i] = d[i] - if i + 1 < n { c[i] * exact[i + 1] } else { 0.0 };
        }
        let power: f64 = exact.iter().sum();
        let off_by: f64 = (0..n).map(|i| (sol.radiosity[i].x as f64 - exact[i]).abs()).sum::<f64>() / power;
        let q = rho as f64 * 2.0 * a * (std::f64::consts::PI / (n + 1) as f64).cos();
        let plain = ((tolerance * (1.0 - q) / q).ln() / q.ln()).ceil() as u32;
        eprintln!("{} sweeps (plain iteration about {plain}), {off_by:.2e} off the exact power", sol.sweeps);
        assert!(off_by < tolerance, "{off_by:e} off the exact solution");
        assert!(sol.sweeps * 2 <= plain, "{} sweeps where plain iteration takes about {plain}", sol.sweeps);
    }
}
