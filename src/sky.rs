//! An environment sky from an equirectangular EXR (`--sky-exr`): radiance by world direction, for
//! the hemicube rays that leave the scene.
//!
//! Convention (glTF is +Y up): the top row looks straight up (+Y), the bottom row straight down;
//! the centre column looks along −Z and u grows towards +X (u = ½ + atan2(x, −z)/2π,
//! v = acos(y)/π).

use glam::Vec3;
use std::f32::consts::{PI, TAU};

/// Equirectangular radiance, linear RGB.
#[derive(Clone, Debug)]
pub struct EnvMap {
    /// Width in texels (longitude).
    pub width: usize,
    /// Height in texels (latitude).
    pub height: usize,
    /// Row-major, row 0 at the top (+Y).
    pub texels: Vec<Vec3>,
}

impl EnvMap {
    /// Reads an EXR and pre-filters it for a hemicube of top-face resolution `hemicube`: the map is
    /// averaged down (by solid angle) until it is no finer than about 4·N × 2·N texels, so that a
    /// hemicube pixel, about (2/N)² sr, covers a texel or more and a small bright feature such as
    /// a sun is integrated instead of hit or missed.
    pub fn load(path: &std::path::Path, hemicube: u32) -> Result<EnvMap, String> {
        // Messages follow the path they are reported with.
        let (w, h, px) = crate::lightmap::read_exr(path).map_err(|e| format!("is not a readable EXR sky ({e})"))?;
        if w == 0 || h == 0 {
            return Err("is an empty EXR sky".into());
        }
        if let Some(bad) = px.iter().flatten().find(|v| !v.is_finite() || **v < 0.0) {
            return Err(format!("holds a sky radiance that is negative or not finite ({bad})"));
        }
        let map = EnvMap { width: w, height: h, texels: px.into_iter().map(Vec3::from).collect() };
        Ok(map.prefiltered(4 * hemicube.max(1) as usize))
    }

    /// Halves the map (2×2 blocks, rows weighted by their solid angle) until width ≤ `max_width`.
    pub fn prefiltered(mut self, max_width: usize) -> EnvMap {
        while self.width > max_width && self.width >= 2 && self.height >= 2 {
            let (w, h) = (self.width / 2, self.height / 2);
            let row_weight = |y: usize| ((y as f32 + 0.5) / self.height as f32 * PI).sin().max(1e-6);
            let mut out = vec![Vec3::ZERO; w * h];
            for y in 0..h {
                for x in 0..w {
                    let (mut acc, mut wsum) = (Vec3::ZERO, 0.0);
                    for dy in 0..2 {
                        let yy = (2 * y + dy).min(self.height - 1);
                        for dx in 0..2 {
                            let xx = (2 * x + dx).min(self.width - 1);
                            acc += self.texels[yy * self.width + xx] * row_weight(yy);
                            wsum += row_weight(yy);
                        }
                    }
                    out[y * w + x] = acc / wsum;
                }
            }
            self = EnvMap { width: w, height: h, texels: out };
        }
        self
    }

    /// The mean radiance over the sphere (each row weighted by the solid angle its texels cover).
    pub fn mean(&self) -> Vec3 {
        let (mut sum, mut weight) = (glam::DVec3::ZERO, 0.0f64);
        for (y, row) in self.texels.chunks(self.width.max(1)).enumerate() {
            let w = ((y as f64 + 0.5) / self.height as f64 * std::f64::consts::PI).sin();
            sum += row.iter().map(|t| t.as_dvec3()).sum::<glam::DVec3>() * w;
            weight += w * row.len() as f64;
        }
        if weight > 0.0 {
            (sum / weight).as_vec3()
        } else {
            Vec3::ZERO
        }
    }

    /// Radiance arriving from direction `d` (unit, pointing away from the scene), bilinear; wraps
    /// around in longitude.
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        let u = 0.5 + d.x.atan2(-d.z) / TAU;
        let v = d.y.clamp(-1.0, 1.0).acos() / PI;
        let x = u * self.width as f32 - 0.5;
        let y = (v * self.height as f32 - 0.5).clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let w = self.width as i64;
        let at = |xi: i64, yi: usize| self.texels[yi.min(self.height - 1) * self.width + xi.rem_euclid(w) as usize];
        let (xi, yi) = (x0 as i64, y0 as usize);
        (at(xi, yi) * (1.0 - fx) + at(xi + 1, yi) * fx) * (1.0 - fy)
            + (at(xi, yi + 1) * (1.0 - fx) + at(xi + 1, yi + 1) * fx) * fy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefiltering_keeps_the_solid_angle_weighted_mean() {
        let (w, h) = (64, 32);
        let texels = (0..w * h).map(|i| Vec3::splat(((i % w) * (i / w)) as f32)).collect();
        let mean = |m: &EnvMap| {
            let (mut acc, mut ws) = (0.0f64, 0.0f64);
            for y in 0..m.height {
                let s = ((y as f64 + 0.5) / m.height as f64 * std::f64::consts::PI).sin();
                for x in 0..m.width {
                    acc += m.texels[y * m.width + x].x as f64 * s;
                    ws += s;
                }
            }
            acc / ws
        };
        let m = EnvMap { width: w, height: h, texels };
        let before = mean(&m);
        let small = m.prefiltered(8);
        assert_eq!((small.width, small.height), (8, 4));
        assert!((mean(&small) - before).abs() < 0.02 * before, "{} vs {before}", mean(&small));
    }

    #[test]
    fn the_top_row_is_up_and_the_centre_column_looks_along_minus_z() {
        let (w, h) = (8, 4);
        let mut texels = vec![Vec3::ZERO; w * h];
        texels[4] = Vec3::X; // top row, centre column
        let m = EnvMap { width: w, height: h, texels };
        // Texel 4's centre: u = 4.5/8, v = 0.5/4.
        let (theta, phi) = (0.125 * PI, (4.5 / 8.0 - 0.5) * TAU);
        let d = Vec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos());
        assert!((m.radiance(d).x - 1.0).abs() < 1e-5, "{}", m.radiance(d));
        assert_eq!(m.radiance(-d).x, 0.0);
        assert_eq!(m.radiance(Vec3::NEG_Y).x, 0.0);
    }
}
