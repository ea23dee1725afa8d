//! A KTX 2.0 writer for one uncompressed RGBA16F texture of one mip level (a 3D texture when its
//! depth is over 1), with the data format descriptor the specification requires: what Bevy's
//! irradiance volumes read ([`crate::probes`]).

use exr::prelude::f16;

/// `VK_FORMAT_R16G16B16A16_SFLOAT`.
pub const VK_R16G16B16A16_SFLOAT: u32 = 97;

/// The file's first twelve bytes.
pub const IDENTIFIER: [u8; 12] = [0xAB, b'K', b'T', b'X', b' ', b'2', b'0', 0xBB, b'\r', b'\n', 0x1A, b'\n'];

/// The KTX2 file of a `width` × `height` × `depth` RGBA16F texture; `texels` run x fastest, then y,
/// then z.
pub fn rgba16f(width: u32, height: u32, depth: u32, texels: &[[f32; 4]]) -> Vec<u8> {
    assert_eq!(texels.len(), (width * height * depth) as usize, "texel count");
    let dfd = descriptor();
    let (header, level_index) = (80u32, 24u32);
    let dfd_offset = header + level_index;
    // Level data starts on a multiple of the texel size (8 bytes).
    let data_offset = (dfd_offset + dfd.len() as u32).div_ceil(8) * 8;
    let data_len = texels.len() as u64 * 8;
    let mut out = Vec::with_capacity(data_offset as usize + data_len as usize);
    out.extend_from_slice(&IDENTIFIER);
    let depth_field = if depth > 1 { depth } else { 0 };
    for v in [VK_R16G16B16A16_SFLOAT, 2, width, height, depth_field, 0, 1, 1, 0] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    // Index: the descriptor, no key/value data, no supercompression data.
    for v in [dfd_offset, dfd.len() as u32, 0, 0] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&0u64.to_le_bytes());
    out.extend_from_slice(&0u64.to_le_bytes());
    for v in [data_offset as u64, data_len, data_len] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&dfd);
    out.resize(data_offset as usize, 0);
    for t in texels {
        for c in t {
            out.extend_from_slice(&f16::from_f32(*c).to_bits().to_le_bytes());
        }
    }
    out
}

/// The data format descriptor of linear RGBA16F: one basic block, four float samples.
fn descriptor() -> Vec<u8> {
    let mut block = Vec::new();
    block.extend_from_slice(&0u32.to_le_bytes()); // vendor 0 (Khronos), descriptor type 0 (basic)
    block.extend_from_slice(&2u16.to_le_bytes()); // version 2
    block.extend_from_slice(&(24u16 + 16 * 4).to_le_bytes());
    // RGBSDA colour model, BT.709 primaries, linear transfer, straight alpha.
    block.extend_from_slice(&[1, 1, 1, 0]);
    block.extend_from_slice(&[0, 0, 0, 0]); // a 1 × 1 × 1 texel block
    block.extend_from_slice(&[8, 0, 0, 0, 0, 0, 0, 0]); // 8 bytes in plane 0
    for (k, channel) in [0u8, 1, 2, 15].into_iter().enumerate() {
        block.extend_from_slice(&(16 * k as u16).to_le_bytes()); // bit offset
        block.extend_from_slice(&[15, channel | 0x80 | 0x40]); // 16 bits, float, signed
        block.extend_from_slice(&[0, 0, 0, 0]); // sample position
        block.extend_from_slice(&(-1.0f32).to_bits().to_le_bytes());
        block.extend_from_slice(&1.0f32.to_bits().to_le_bytes());
    }
    let mut dfd = ((block.len() + 4) as u32).to_le_bytes().to_vec();
    dfd.extend_from_slice(&block);
    dfd
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_3d_rgba16f_texture_has_the_header_index_and_texels_the_specification_lays_out() {
        let texels: Vec<[f32; 4]> = (0..2 * 3 * 4).map(|i| [i as f32, 0.5, -2.0, 1.0]).collect();
        let file = rgba16f(2, 3, 4, &texels);
        let u32_at = |o: usize| u32::from_le_bytes(file[o..o + 4].try_into().unwrap());
        let u64_at = |o: usize| u64::from_le_bytes(file[o..o + 8].try_into().unwrap());
        assert_eq!(file[..12], IDENTIFIER);
        assert_eq!([u32_at(12), u32_at(16), u32_at(20), u32_at(24), u32_at(28)], [97, 2, 2, 3, 4]);
        assert_eq!([u32_at(32), u32_at(36), u32_at(40), u32_at(44)], [0, 1, 1, 0]);
        let (dfd_offset, dfd_len) = (u32_at(48) as usize, u32_at(52) as usize);
        assert_eq!((dfd_offset, dfd_len), (104, 92));
        assert_eq!(u32_at(dfd_offset) as usize, dfd_len, "the descriptor's own total size");
        let (offset, len) = (u64_at(80) as usize, u64_at(88) as usize);
        assert_eq!(offset % 8, 0);
        assert_eq!(len, 24 * 8);
        assert_eq!(file.len(), offset + len);
        // Texel 5: (5, 0.5, −2, 1) as half floats.
        let at = offset + 5 * 8;
        let half = |k: usize| f16::from_bits(u16::from_le_bytes([file[at + 2 * k], file[at + 2 * k + 1]])).to_f32();
        assert_eq!([half(0), half(1), half(2), half(3)], [5.0, 0.5, -2.0, 1.0]);
    }
}
