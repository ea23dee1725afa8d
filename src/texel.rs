//! Texel geometry, below both the unwrap and the rasterizer: triangles (in texel units) clipped
//! against texel squares, the covered area and centroid of each piece, barycentric coordinates.

use glam::{Vec2, Vec3};

/// Overlaps smaller than this fraction of a texel are numerical noise from shared edges.
const MIN_OVERLAP: f32 = 1e-6;

/// `poly` clipped to the half-space where `keep` (a signed distance) is ≥ 0: Sutherland–Hodgman
/// against one plane, in texel space or in the world.
pub fn clip<T>(poly: &[T], keep: impl Fn(T) -> f32) -> Vec<T>
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Sub<Output = T> + std::ops::Mul<f32, Output = T>,
{
    let mut out = Vec::with_capacity(poly.len() + 2);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (da, db) = (keep(a), keep(b));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out.push(a + (b - a) * t);
        }
    }
    out
}

/// The part of triangle `tri` (texel units) inside texel (x, y), as a polygon.
pub fn texel_piece(tri: [Vec2; 3], x: u32, y: u32) -> Vec<Vec2> {
    let (x0, y0) = (x as f32, y as f32);
    let mut p = tri.to_vec();
    p = clip(&p, |q| q.x - x0);
    p = clip(&p, |q| x0 + 1.0 - q.x);
    p = clip(&p, |q| q.y - y0);
    clip(&p, |q| y0 + 1.0 - q.y)
}

/// Area and centroid of the part of triangle `tri` (texel units) inside texel (x, y).
pub fn texel_overlap(tri: [Vec2; 3], x: u32, y: u32) -> (f32, Vec2) {
    let p = texel_piece(tri, x, y);
    if p.len() < 3 {
        return (0.0, Vec2::ZERO);
    }
    let (mut a2, mut c) = (0.0f32, Vec2::ZERO);
    for i in 0..p.len() {
        let (u, v) = (p[i] - p[0], p[(i + 1) % p.len()] - p[0]);
        let cross = u.perp_dot(v);
        a2 += cross;
        c += (u + v) * cross;
    }
    if a2.abs() < 1e-12 {
        return (0.0, Vec2::ZERO);
    }
    (0.5 * a2.abs(), p[0] + c / (3.0 * a2))
}

/// Calls `f(x, y, covered_area, centroid)` for every texel of a `w`×`h` grid that the triangle
/// (in texel units) covers by more than a numerical sliver.
pub fn for_each_covered(tri: [Vec2; 3], w: u32, h: u32, mut f: impl FnMut(u32, u32, f32, Vec2)) {
    if tri.iter().any(|p| !p.is_finite()) {
        return;
    }
    let lo = tri[0].min(tri[1]).min(tri[2]).floor().max(Vec2::ZERO);
    let hi = tri[0].max(tri[1]).max(tri[2]).ceil().min(Vec2::new(w as f32, h as f32));
    for y in lo.y as u32..hi.y as u32 {
        for x in lo.x as u32..hi.x as u32 {
            let (a, c) = texel_overlap(tri, x, y);
            if a > MIN_OVERLAP {
                f(x, y, a, c);
            }
        }
    }
}

/// Barycentric coordinates of `p` in the plane of the 2D triangle `t`, negative outside it (None
/// for a degenerate triangle).
pub fn barycentric_unclamped(t: [Vec2; 3], p: Vec2) -> Option<Vec3> {
    let (v0, v1, v2) = (t[1] - t[0], t[2] - t[0], p - t[0]);
    let d = v0.perp_dot(v1);
    if d.abs() < 1e-20 {
        return None;
    }
    let (b1, b2) = (v2.perp_dot(v1) / d, v0.perp_dot(v2) / d);
    Some(Vec3::new(1.0 - b1 - b2, b1, b2))
}

/// Barycentric coordinates of `p` in the 2D triangle `t`, clamped onto the triangle.
pub fn barycentric(t: [Vec2; 3], p: Vec2) -> Vec3 {
    let (v0, v1, v2) = (t[1] - t[0], t[2] - t[0], p - t[0]);
    let d = v0.perp_dot(v1);
    if d.abs() < 1e-20 {
        return Vec3::new(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0);
    }
    let b1 = v2.perp_dot(v1) / d;
    let b2 = v0.perp_dot(v2) / d;
    let b = Vec3::new(1.0 - b1 - b2, b1, b2).max(Vec3::ZERO);
    b / (b.x + b.y + b.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipped_coverage_of_a_triangle_sums_to_its_area() {
        let tri = [Vec2::new(0.3, 0.2), Vec2::new(7.6, 1.1), Vec2::new(2.2, 5.9)];
        let exact = 0.5 * (tri[1] - tri[0]).perp_dot(tri[2] - tri[0]).abs();
        let mut sum = 0.0;
        for_each_covered(tri, 16, 16, |_, _, a, c| {
            sum += a;
            // The centroid of the covered part lies inside the triangle.
            let b = barycentric(tri, c);
            assert!(b.min_element() >= 0.0);
        });
        assert!((sum - exact).abs() < 1e-4 * exact, "{sum} vs {exact}");
    }

    #[test]
    fn partly_covered_texel_gets_a_sample_point_inside_the_triangle() {
        // A thin sliver through the corner of texel (1,1): its centre (1.5,1.5) is outside.
        let tri = [Vec2::new(1.0, 1.0), Vec2::new(1.4, 1.0), Vec2::new(1.0, 1.4)];
        let (a, c) = texel_overlap(tri, 1, 1);
        assert!((a - 0.08).abs() < 1e-6);
        assert!(c.x + c.y < 2.4 && c.x > 1.0 && c.y > 1.0);
    }
}
