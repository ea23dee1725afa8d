//! The hemicube: a unit cube's upper half around a surface point, split into pixels, each with its
//! delta form factor (the fraction of a diffuse emitter's power that the pixel's solid angle carries).
//!
//! ```text
//!              +------------------+          top face z = 1, x,y ∈ [-1, 1]: N×N pixels
//!             /|      top        /|          ΔF = ΔA / (π (x² + y² + 1)²)
//!            / |                / |
//!           +------------------+  |          side faces, e.g. x = 1, y ∈ [-1, 1], z ∈ [0, 1]:
//!           |  |   sides       |  |          N × N/2 pixels, ΔF = z ΔA / (π (y² + z² + 1)²)
//!           |  +---------------|--+
//!           | /    n = +z      | /           one ray per pixel centre, in the element's frame
//!           +------------------+
//! ```
//!
//! Why hemicubes when rays are cast anyway: the delta form factors make every ray's weight exact for
//! its pixel, with no random sampling, so a row of form factors is a deterministic quadrature of the
//! visible hemisphere. The table is normalized so that a full hemicube sums to exactly 1: an element
//! in a closed scene distributes all its power.

use glam::Vec3;

/// Delta form factor of a top-face pixel covering \[x0,x1\]×\[y0,y1\] at z = 1, evaluated at its centre.
pub fn top_pixel_delta_form_factor(x0: f32, y0: f32, x1: f32, y1: f32) -> f32 {
    let (x, y) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let da = ((x1 - x0) * (y1 - y0)).abs();
    let r2 = x * x + y * y + 1.0;
    da / (std::f32::consts::PI * r2 * r2)
}

/// Delta form factor of a side-face pixel at height z (0..1) and lateral offset `s`, area `da`.
pub fn side_pixel_delta_form_factor(s: f32, z: f32, da: f32) -> f32 {
    let r2 = s * s + z * z + 1.0;
    z * da / (std::f32::consts::PI * r2 * r2)
}

/// One hemicube: a ray direction (element frame, +z along the normal) and weight per pixel.
#[derive(Clone, Debug)]
pub struct Hemicube {
    /// Pixels across the top face (even).
    pub resolution: u32,
    /// Unit directions in the element's frame.
    pub directions: Vec<Vec3>,
    /// Normalized delta form factors; they sum to 1.
    pub weights: Vec<f32>,
    /// The raw sum of delta form factors before normalization (→ 1 as the resolution grows).
    pub raw_sum: f64,
}

impl Hemicube {
    /// Builds the table for a top face of `resolution`×`resolution` pixels (rounded up to even).
    pub fn new(resolution: u32) -> Hemicube {
        let n = resolution.max(2).div_ceil(2) * 2;
        let px = 2.0 / n as f32;
        let da = px * px;
        let mut directions = Vec::with_capacity((3 * n * n) as usize);
        let mut raw = Vec::with_capacity((3 * n * n) as usize);
        for j in 0..n {
            for i in 0..n {
                let x = -1.0 + (i as f32 + 0.5) * px;
                let y = -1.0 + (j as f32 + 0.5) * px;
                directions.push(Vec3::new(x, y, 1.0).normalize());
                raw.push(top_pixel_delta_form_factor(x - 0.5 * px, y - 0.5 * px, x + 0.5 * px, y + 0.5 * px) as f64);
            }
        }
        for side in 0..4 {
            for j in 0..n / 2 {
                for i in 0..n {
                    let s = -1.0 + (i as f32 + 0.5) * px;
                    let z = (j as f32 + 0.5) * px;
                    let d = match side {
                        0 => Vec3::new(1.0, s, z),
                        1 => Vec3::new(-1.0, -s, z),
                        2 => Vec3::new(-s, 1.0, z),
                        _ => Vec3::new(s, -1.0, z),
                    };
                    directions.push(d.normalize());
                    raw.push(side_pixel_delta_form_factor(s, z, da) as f64);
                }
            }
        }
        let raw_sum: f64 = raw.iter().sum();
        let weights = raw.iter().map(|w| (w / raw_sum) as f32).collect();
        Hemicube { resolution: n, directions, weights, raw_sum }
    }

    /// Number of rays (pixels): N² on top plus 4 × N²/2 on the sides.
    pub fn len(&self) -> usize {
        self.directions.len()
    }

    /// Whether the table is empty (never, for a built hemicube).
    pub fn is_empty(&self) -> bool {
        self.directions.is_empty()
    }
}

/// An orthonormal frame (t, b, n) around unit `n` (Duff et al. 2017, branchless).
pub fn frame(n: Vec3) -> (Vec3, Vec3) {
    let s = 1.0f32.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x), Vec3::new(b, s + n.y * n.y * a, -n.y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_face_centre_pixel_reproduces_the_problem_break_value_0_00318() {
        let f = top_pixel_delta_form_factor(-0.05, -0.05, 0.05, 0.05);
        assert!((f - 0.00318).abs() < 5e-6, "{f}");
    }

    #[test]
    fn top_face_pixel_at_x_minus_half_reproduces_the_problem_break_value_0_002() {
        // The lecture writes the pixel as {-0.45, -0.05, -0.55, 0.05}: centre (-0.5, 0), ΔA = 0.01.
        let f = top_pixel_delta_form_factor(-0.45, -0.05, -0.55, 0.05);
        assert!((f - 0.01 / (1.5625 * std::f32::consts::PI)).abs() < 1e-7);
        assert!((f - 0.002).abs() < 5e-5, "{f}");
    }

    #[test]
    fn full_hemicube_delta_form_factors_sum_to_one() {
        for n in [8, 32, 128] {
            let h = Hemicube::new(n);
            let s: f64 = h.weights.iter().map(|&w| w as f64).sum();
            assert!((s - 1.0).abs() < 1e-5, "normalized sum {s} at N={n}");
            // Before normalization the quadrature already converges on 1 (midpoint rule).
            assert!((h.raw_sum - 1.0).abs() < 2.0 / (n * n) as f64, "raw sum {} at N={n}", h.raw_sum);
            assert_eq!(h.len(), (3 * n * n) as usize);
        }
    }

    #[test]
    fn hemicube_weights_integrate_cosine_like_the_analytic_disc_form_factor() {
        // Form factor to the cone of half-angle θ around the normal is sin²θ.
        let h = Hemicube::new(128);
        let theta = 0.6f32;
        let f: f32 = h.directions.iter().zip(&h.weights).filter(|(d, _)| d.z > theta.cos()).map(|(_, w)| w).sum();
        assert!((f - theta.sin().powi(2)).abs() < 5e-3, "{f}");
    }

    #[test]
    fn frame_is_orthonormal_for_any_normal() {
        for n in
            [Vec3::Z, -Vec3::Z, Vec3::X, Vec3::new(0.3, -0.5, 0.81).normalize(), Vec3::new(1e-8, 0.0, -1.0).normalize()]
        {
            let (t, b) = frame(n);
            assert!(t.dot(b).abs() < 1e-5 && t.dot(n).abs() < 1e-5 && b.dot(n).abs() < 1e-5);
            assert!((t.length() - 1.0).abs() < 1e-5 && (b.length() - 1.0).abs() < 1e-5);
            assert!(t.cross(b).dot(n) > 0.99);
        }
    }
}
