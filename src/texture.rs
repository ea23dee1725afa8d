//! Material textures: decoding (only the ones a bake reads), sRGB → linear, and bilinear sampling
//! with the sampler's wrap modes and KHR_texture_transform.

use glam::{Mat3, Vec2, Vec3};

/// A decoded texture in linear RGBA.
#[derive(Clone, Debug)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major linear RGBA, row 0 at the top (v = 0).
    pub pixels: Vec<[f32; 4]>,
}

/// How texture coordinates outside [0, 1] are mapped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    /// GL_CLAMP_TO_EDGE.
    Clamp,
    /// GL_REPEAT.
    Repeat,
    /// GL_MIRRORED_REPEAT.
    Mirror,
}

impl From<gltf::texture::WrappingMode> for Wrap {
    fn from(m: gltf::texture::WrappingMode) -> Self {
        match m {
            gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        }
    }
}

/// A material's reference to a texture: which decoded image, which UV set, and how to map it.
#[derive(Clone, Debug)]
pub struct TextureRef {
    /// Index into `Scene::images`.
    pub image: usize,
    /// The TEXCOORD_n set the texture reads.
    pub tex_coord: u32,
    /// KHR_texture_transform as a 3×3 matrix (identity when absent).
    pub uv_from_texcoord: Mat3,
    /// Horizontal wrap.
    pub wrap_s: Wrap,
    /// Vertical wrap.
    pub wrap_t: Wrap,
}

/// sRGB transfer function → linear, exact per the sRGB standard.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The KHR_texture_transform matrix: translation × rotation × scale.
pub fn texture_transform(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> Mat3 {
    let (s, c) = rotation.sin_cos();
    let t = Mat3::from_cols(Vec3::X, Vec3::Y, Vec3::new(offset[0], offset[1], 1.0));
    // Rows (c, s, 0) and (-s, c, 0) as the extension defines them.
    let r = Mat3::from_cols(Vec3::new(c, -s, 0.0), Vec3::new(s, c, 0.0), Vec3::Z);
    let sc = Mat3::from_diagonal(Vec3::new(scale[0], scale[1], 1.0));
    t * r * sc
}

fn wrap(i: i64, n: usize, mode: Wrap) -> usize {
    let n = n as i64;
    let r = match mode {
        Wrap::Clamp => i.clamp(0, n - 1),
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::Mirror => {
            let p = i.rem_euclid(2 * n);
            if p < n {
                p
            } else {
                2 * n - 1 - p
            }
        }
    };
    r as usize
}

impl Image {
    /// Converts 8-bit RGBA; colour channels are sRGB-decoded when `srgb`, alpha stays linear.
    pub fn from_rgba8(data: &image::RgbaImage, srgb: bool) -> Image {
        let lut: Vec<f32> = (0..256)
            .map(|i| {
                let x = i as f32 / 255.0;
                if srgb {
                    srgb_to_linear(x)
                } else {
                    x
                }
            })
            .collect();
        let pixels = data
            .pixels()
            .map(|p| [lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize], p[3] as f32 / 255.0])
            .collect();
        Image { width: data.width() as usize, height: data.height() as usize, pixels }
    }

    /// Bilinear lookup at texture coordinate `uv` (glTF convention: (0,0) is the top-left corner).
    pub fn sample(&self, uv: Vec2, wrap_s: Wrap, wrap_t: Wrap) -> [f32; 4] {
        if self.width == 0 || self.height == 0 {
            return [1.0; 4];
        }
        let x = uv.x * self.width as f32 - 0.5;
        let y = uv.y * self.height as f32 - 0.5;
        if !x.is_finite() || !y.is_finite() {
            return self.pixels[0];
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let at =
            |xi: i64, yi: i64| self.pixels[wrap(yi, self.height, wrap_t) * self.width + wrap(xi, self.width, wrap_s)];
        let (a, b, c, d) = (at(x0, y0), at(x0 + 1, y0), at(x0, y0 + 1), at(x0 + 1, y0 + 1));
        let mut out = [0.0; 4];
        for k in 0..4 {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bot = c[k] + (d[k] - c[k]) * fx;
            out[k] = top + (bot - top) * fy;
        }
        out
    }
}

impl TextureRef {
    /// Samples the referenced image at the primitive's texture coordinate `texcoord`.
    pub fn sample(&self, images: &[Image], texcoord: Vec2) -> [f32; 4] {
        let uv = self.uv_from_texcoord * texcoord.extend(1.0);
        images[self.image].sample(Vec2::new(uv.x, uv.y), self.wrap_s, self.wrap_t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_mid_grey_decodes_to_the_standard_linear_value() {
        // 0x5C = 92 → 0.1070 linear (the value image's to_rgba32f does not produce).
        assert!((srgb_to_linear(92.0 / 255.0) - 0.1070).abs() < 1e-4);
    }

    #[test]
    fn texture_transform_applies_scale_then_rotation_then_offset() {
        let m = texture_transform([0.5, 0.25], std::f32::consts::FRAC_PI_2, [2.0, 1.0]);
        // (1,0) scaled → (2,0); rotated by the extension's matrix → (0,-2); offset → (0.5,-1.75).
        let p = m * Vec3::new(1.0, 0.0, 1.0);
        assert!((p.x - 0.5).abs() < 1e-5 && (p.y + 1.75).abs() < 1e-5, "{p:?}");
    }

    #[test]
    fn repeat_and_mirror_wrap_map_outside_texels_back_inside() {
        assert_eq!(wrap(-1, 4, Wrap::Repeat), 3);
        assert_eq!(wrap(-1, 4, Wrap::Mirror), 0);
        assert_eq!(wrap(5, 4, Wrap::Mirror), 2);
        assert_eq!(wrap(9, 4, Wrap::Clamp), 3);
    }
}
