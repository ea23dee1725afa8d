//! Per-element values → lightmap images, with dilation so bilinear filtering and the first mip
//! levels never read an empty texel.

use crate::raster::Texels;
use crate::unwrap::AtlasInfo;
use glam::Vec3;

/// Luminance of a linear RGB value (Rec. 709 weights): how the pass, the direction gather and the
/// pictures weigh colours.
pub fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// One lightmap image (row 0 at the top, like the glTF UV convention).
#[derive(Clone, Debug)]
pub struct Lightmap {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Linear RGB per texel.
    pub texels: Vec<[f32; 3]>,
    /// Whether a surface element owns the texel (false: padding filled by dilation, or empty).
    pub covered: Vec<bool>,
}

/// Writes element values into their atlas's image and dilates `passes` texels outward.
///
/// Elements marked invalid (their sample point lies inside geometry: most of their hemicube sees
/// back faces) are first filled from their valid neighbours, so an object standing on a floor does
/// not get a dark outline from the floor texels under its base.
pub fn build(
    atlas_index: usize,
    atlas: &AtlasInfo,
    texels: &Texels,
    values: &[Vec3],
    invalid: &[bool],
    passes: u32,
) -> Lightmap {
    let (w, h) = (atlas.width, atlas.height);
    let mut lm = Lightmap {
        width: w,
        height: h,
        texels: vec![[0.0; 3]; (w * h) as usize],
        covered: vec![false; (w * h) as usize],
    };
    let mut fill_targets = vec![false; (w * h) as usize];
    for (i, &e) in texels.grids[atlas_index].iter().enumerate() {
        if e != u32::MAX {
            lm.texels[i] = values[e as usize].to_array();
            lm.covered[i] = true;
            fill_targets[i] = invalid[e as usize];
        }
    }
    if fill_targets.iter().any(|&t| t) {
        let sources: Vec<bool> = lm.covered.iter().zip(&fill_targets).map(|(&c, &t)| c && !t).collect();
        grow(&mut lm, sources, Some(&fill_targets), 64);
    }
    let filled = fill_footprints(&mut lm, atlas, atlas_index, texels);
    grow(&mut lm, filled, None, passes);
    lm
}

/// Fills each chart's footprint (the texels a bilinear read of the chart can reach, see
/// [`crate::pack`]) from that chart's own covered neighbours, so a read never mixes two charts
/// that sit side by side. Returns which texels hold a value.
fn fill_footprints(lm: &mut Lightmap, atlas: &AtlasInfo, atlas_index: usize, texels: &Texels) -> Vec<bool> {
    let mut filled = lm.covered.clone();
    if atlas.owner.len() != lm.texels.len() {
        return filled;
    }
    let (w, h) = (lm.width as i64, lm.height as i64);
    let grid = &texels.grids[atlas_index];
    let chart_at = |i: usize| (grid[i] != u32::MAX).then(|| texels.elements[grid[i] as usize].chart);
    let mut out = lm.texels.clone();
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let own = atlas.owner[i];
            if lm.covered[i] || own == u32::MAX {
                continue;
            }
            if let Some(mean) = neighbour_mean(lm, x, y, |j| lm.covered[j] && chart_at(j) == Some(own)) {
                out[i] = mean;
                filled[i] = true;
            }
        }
    }
    lm.texels = out;
    filled
}

/// The mean of texel (x, y)'s 8-neighbours that `take` accepts (by index), if any.
fn neighbour_mean(lm: &Lightmap, x: i64, y: i64, take: impl Fn(usize) -> bool) -> Option<[f32; 3]> {
    let (w, h) = (lm.width as i64, lm.height as i64);
    let (mut acc, mut n) = ([0.0f32; 3], 0);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (xx, yy) = (x + dx, y + dy);
            if (dx, dy) == (0, 0) || xx < 0 || yy < 0 || xx >= w || yy >= h {
                continue;
            }
            let j = (yy * w + xx) as usize;
            if take(j) {
                for (a, v) in acc.iter_mut().zip(lm.texels[j]) {
                    *a += v;
                }
                n += 1;
            }
        }
    }
    (n > 0).then(|| acc.map(|a| a / n as f32))
}

/// Fills empty texels from the mean of their filled 8-neighbours, one ring per pass.
pub fn dilate(lm: &mut Lightmap, passes: u32) {
    let filled = lm.covered.clone();
    grow(lm, filled, None, passes);
}

/// Grows the `filled` texels outward, one ring per pass, into `targets` (or every texel).
fn grow(lm: &mut Lightmap, mut filled: Vec<bool>, targets: Option<&[bool]>, passes: u32) {
    let (w, h) = (lm.width as i64, lm.height as i64);
    for _ in 0..passes {
        let mut next = filled.clone();
        let mut out = lm.texels.clone();
        let mut changed = false;
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                if filled[i] || targets.is_some_and(|t| !t[i]) {
                    continue;
                }
                if let Some(mean) = neighbour_mean(lm, x, y, |j| filled[j]) {
                    out[i] = mean;
                    next[i] = true;
                    changed = true;
                }
            }
        }
        lm.texels = out;
        filled = next;
        if !changed {
            break;
        }
    }
}

/// Writes an RGB float EXR (ZIP-compressed scanlines, row 0 = top).
pub fn write_exr(lm: &Lightmap, path: &std::path::Path) -> Result<(), String> {
    write_exr_as(lm, path, |x| x)
}

/// Writes an RGB half-float EXR, as [`write_exr`] (direction maps: values in [0, 1], where half
/// floats keep 11 bits, a direction to within 0.03°).
pub fn write_exr_half(lm: &Lightmap, path: &std::path::Path) -> Result<(), String> {
    write_exr_as(lm, path, exr::prelude::f16::from_f32)
}

fn write_exr_as<T: exr::prelude::IntoSample>(
    lm: &Lightmap,
    path: &std::path::Path,
    sample: impl Fn(f32) -> T + Sync,
) -> Result<(), String> {
    use exr::prelude::*;
    let w = lm.width as usize;
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let p = lm.texels[y * w + x];
        (sample(p[0]), sample(p[1]), sample(p[2]))
    });
    let enc =
        Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let layer = Layer::new((w, lm.height as usize), LayerAttributes::named("lightmap"), enc, channels);
    Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_file(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Reads an RGB(A) EXR back as (width, height, rgb texels). The error does not repeat the path:
/// the caller names the file.
pub fn read_exr(path: &std::path::Path) -> Result<(usize, usize, Vec<[f32; 3]>), String> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        path,
        |r: Vec2<usize>, _| (r.0, r.1, vec![[0f32; 3]; r.0 * r.1]),
        |(w, _, px): &mut (usize, usize, Vec<[f32; 3]>), Vec2(x, y), (r, g, b, _a): (f32, f32, f32, f32)| {
            px[y * *w + x] = [r, g, b]
        },
    )
    .map_err(|e| e.to_string())?;
    Ok(img.layer_data.channel_data.pixels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilation_fills_a_ring_around_covered_texels_and_keeps_covered_ones() {
        let mut lm = Lightmap { width: 5, height: 5, texels: vec![[0.0; 3]; 25], covered: vec![false; 25] };
        lm.texels[12] = [2.0, 4.0, 6.0];
        lm.covered[12] = true;
        dilate(&mut lm, 1);
        for y in 1..4 {
            for x in 1..4 {
                assert_eq!(lm.texels[y * 5 + x], [2.0, 4.0, 6.0]);
            }
        }
        assert_eq!(lm.texels[0], [0.0; 3], "one pass reaches one ring only");
        // Passes count from the covered texels: two reach the corner of the 5×5 image.
        dilate(&mut lm, 2);
        assert_eq!(lm.texels[0], [2.0, 4.0, 6.0]);
        assert!(!lm.covered[0], "dilated texels stay marked as padding");
    }
}
