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
    /// Per pixel, where it lies on the cube (face, column, row): what its parts divide.
    cells: Vec<(u8, u32, u32)>,
    /// The pixels' parts, cast where the sky's outline crosses them ([`Hemicube::with_outline`]).
    pub outline: Option<Outline>,
}

/// A hemicube's pixels divided `k × k` each, and each pixel's neighbours: the sky's outline in a
/// hemicube is the pixels that escape beside pixels that do not, and those are cast again at the
/// finer pixels (see the crate's method notes, "The sky through small openings").
#[derive(Clone, Debug)]
pub struct Outline {
    /// Sub-pixels across a pixel.
    pub k: u32,
    /// Per pixel, the pixels around it (its edge and corner neighbours, across the cube's edges
    /// too); `u32::MAX` pads.
    pub neighbours: Vec<[u32; 8]>,
    /// Per pixel, `k²` directions.
    pub directions: Vec<Vec3>,
    /// Per pixel, `k²` weights that sum to the pixel's own.
    pub weights: Vec<f32>,
}

/// The centre direction (unnormalized) and raw delta form factor of the pixel of side `px` centred
/// at (a, b) on `face`: face 0 is the top (x, y at z = 1), faces 1–4 the sides (lateral s, height z).
fn pixel(face: u8, a: f32, b: f32, px: f32) -> (Vec3, f64) {
    if face == 0 {
        let h = 0.5 * px;
        return (Vec3::new(a, b, 1.0), top_pixel_delta_form_factor(a - h, b - h, a + h, b + h) as f64);
    }
    let d = match face {
        1 => Vec3::new(1.0, a, b),
        2 => Vec3::new(-1.0, -a, b),
        3 => Vec3::new(-a, 1.0, b),
        _ => Vec3::new(a, -1.0, b),
    };
    (d, side_pixel_delta_form_factor(a, b, px * px) as f64)
}

/// Where on its face the centre of the part `f` (0..1, from the pixel's lower corner) of pixel
/// (column i, row j) of side `px` lies: the top runs from −1, the sides' heights from 0.
fn at(face: u8, i: u32, j: u32, f: (f32, f32), px: f32) -> (f32, f32) {
    let b0 = if face == 0 { -1.0 } else { 0.0 };
    (-1.0 + (i as f32 + f.0) * px, b0 + (j as f32 + f.1) * px)
}

impl Hemicube {
    /// Builds the table for a top face of `resolution`×`resolution` pixels (rounded up to even).
    pub fn new(resolution: u32) -> Hemicube {
        let n = resolution.max(2).div_ceil(2) * 2;
        let px = 2.0 / n as f32;
        let top = (0..n).flat_map(|j| (0..n).map(move |i| (0, i, j)));
        let sides = (1..=4).flat_map(|f| (0..n / 2).flat_map(move |j| (0..n).map(move |i| (f, i, j))));
        let cells: Vec<(u8, u32, u32)> = top.chain(sides).collect();
        let (directions, raw): (Vec<Vec3>, Vec<f64>) = cells
            .iter()
            .map(|&(f, i, j)| {
                let (a, b) = at(f, i, j, (0.5, 0.5), px);
                let (d, w) = pixel(f, a, b, px);
                (d.normalize(), w)
            })
            .unzip();
        let raw_sum: f64 = raw.iter().sum();
        let weights = raw.iter().map(|w| (w / raw_sum) as f32).collect();
        Hemicube { resolution: n, directions, weights, raw_sum, cells, outline: None }
    }

    /// This hemicube with its pixels also divided `k × k` (none below 2), for the pixels on the
    /// sky's outline a cast sends again at their parts.
    pub fn with_outline(mut self, k: u32) -> Hemicube {
        if k < 2 {
            self.outline = None;
            return self;
        }
        let px = 2.0 / self.resolution as f32;
        let sub = |q: u32| (q as f32 + 0.5) / k as f32;
        let (mut directions, mut weights) = (Vec::new(), Vec::new());
        for (c, &(f, i, j)) in self.cells.iter().enumerate() {
            let parts: Vec<(Vec3, f64)> = (0..k * k)
                .map(|q| {
                    let (a, b) = at(f, i, j, (sub(q % k), sub(q / k)), px);
                    pixel(f, a, b, px / k as f32)
                })
                .collect();
            let total: f64 = parts.iter().map(|p| p.1).sum();
            for (d, w) in parts {
                directions.push(d.normalize());
                weights.push((w / total * self.weights[c] as f64) as f32);
            }
        }
        self.outline = Some(Outline { k, neighbours: self.neighbours(), directions, weights });
        self
    }

    /// Per pixel, the pixels whose centres lie within 1.6 pixel pitches of its own (its edge and
    /// corner neighbours on its face, and the nearest across an edge of the cube), nearest first.
    fn neighbours(&self) -> Vec<[u32; 8]> {
        let d = &self.directions;
        (0..d.len())
            .map(|p| {
                let nearest = (0..d.len()).filter(|&q| q != p).map(|q| d[p].dot(d[q])).fold(-1.0f32, f32::max);
                let within = (1.6 * nearest.clamp(-1.0, 1.0).acos()).cos();
                let mut near: Vec<(f32, u32)> = (0..d.len())
                    .filter(|&q| q != p && d[p].dot(d[q]) >= within)
                    .map(|q| (-d[p].dot(d[q]), q as u32))
                    .collect();
                near.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let mut out = [u32::MAX; 8];
                for (slot, &(_, q)) in out.iter_mut().zip(&near) {
                    *slot = q;
                }
                out
            })
            .collect()
    }

    /// The pixel a direction in the element's frame (+z the normal) passes through; `None` below
    /// the horizon. Each pixel's own direction gives that pixel.
    pub fn cell_of(&self, d: Vec3) -> Option<usize> {
        if d.z <= 0.0 {
            return None;
        }
        let n = self.resolution as usize;
        let px = 2.0 / n as f32;
        let (ax, ay) = (d.x.abs(), d.y.abs());
        let index = |a: f32, b: f32, rows: usize, lo: f32| {
            let i = (((a + 1.0) / px).floor().max(0.0) as usize).min(n - 1);
            let j = (((b - lo) / px).floor().max(0.0) as usize).min(rows - 1);
            j * n + i
        };
        if d.z >= ax && d.z >= ay {
            return Some(index(d.x / d.z, d.y / d.z, n, -1.0));
        }
        // The sides as `pixel` lays them out: 1 at x = 1, 2 at x = −1, 3 at y = 1, 4 at y = −1.
        let (face, a, b) = match (ax >= ay, d.x > 0.0, d.y > 0.0) {
            (true, true, _) => (1, d.y / ax, d.z / ax),
            (true, false, _) => (2, -d.y / ax, d.z / ax),
            (false, _, true) => (3, -d.x / ay, d.z / ay),
            (false, _, false) => (4, d.x / ay, d.z / ay),
        };
        Some(n * n + (face - 1) * (n / 2) * n + index(a, b, n / 2, 0.0))
    }

    /// Number of rays (pixels): N² on top plus 4 × N²/2 on the sides.
    pub fn len(&self) -> usize {
        self.directions.len()
    }

    /// The most rays one cast of this hemicube makes: a ray per pixel, and with an outline, a ray per
    /// part of each pixel besides.
    pub fn most_rays(&self) -> usize {
        self.len() * (1 + self.outline.as_ref().map_or(0, |s| (s.k * s.k) as usize))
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
    fn every_pixel_direction_and_every_part_of_it_lies_in_that_pixel() {
        for n in [2, 10, 12] {
            let h = Hemicube::new(n).with_outline(3);
            let o = h.outline.as_ref().unwrap();
            for (c, d) in h.directions.iter().enumerate() {
                assert_eq!(h.cell_of(*d), Some(c), "pixel {c} of hemicube {n}");
                for part in &o.directions[c * 9..(c + 1) * 9] {
                    assert_eq!(h.cell_of(*part), Some(c), "a part of pixel {c} of hemicube {n}");
                }
            }
            assert_eq!(h.cell_of(Vec3::new(1.0, 0.0, -0.1)), None, "below the horizon");
        }
    }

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
    fn outline_parts_sum_to_their_cell_and_integrate_the_cone_closer_than_the_cells() {
        let theta = 0.3f32;
        let exact = theta.sin().powi(2);
        for k in [2u32, 3] {
            let h = Hemicube::new(12).with_outline(k);
            let o = h.outline.as_ref().unwrap();
            let kk = (k * k) as usize;
            for (c, w) in h.weights.iter().enumerate() {
                let parts: f32 = o.weights[c * kk..(c + 1) * kk].iter().sum();
                assert!((parts - w).abs() < 1e-6 * w.max(1e-3), "cell {c}: parts {parts} against {w}");
            }
            // Every cell has its edge neighbours at least (three at a corner of the cube's top).
            assert!(o.neighbours.iter().all(|n| n.iter().filter(|&&q| q != u32::MAX).count() >= 3));
            let inside = |d: &Vec3| d.z > theta.cos();
            let cells: f32 = h.directions.iter().zip(&h.weights).filter(|(d, _)| inside(d)).map(|(_, w)| w).sum();
            let parts: f32 = o.directions.iter().zip(&o.weights).filter(|(d, _)| inside(d)).map(|(_, w)| w).sum();
            assert!(
                (parts - exact).abs() < (cells - exact).abs(),
                "k {k}: parts {parts}, cells {cells}, exact {exact}"
            );
        }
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
