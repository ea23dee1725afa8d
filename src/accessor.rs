//! Bounds-checked reading of glTF accessors.
//!
//! The gltf crate's readers index buffers directly and panic on a malformed file (a buffer view
//! longer than its buffer, an accessor running past its view). Every read here checks the ranges
//! first and returns a message naming the accessor, so a broken file is an error, never a panic.

use gltf::accessor::{DataType, Dimensions};

/// One accessor's elements, densely packed (`elem_size` bytes each), with sparse substitution applied.
#[derive(Clone, Debug)]
pub struct RawAccessor {
    /// Bytes per element (component size × component count).
    pub elem_size: usize,
    /// Number of elements.
    pub count: usize,
    /// `count * elem_size` bytes.
    pub data: Vec<u8>,
    /// Component type.
    pub data_type: DataType,
    /// Element shape.
    pub dimensions: Dimensions,
    /// Whether integer components are normalized to [0, 1] or [-1, 1].
    pub normalized: bool,
}

fn component_size(t: DataType) -> usize {
    match t {
        DataType::I8 | DataType::U8 => 1,
        DataType::I16 | DataType::U16 => 2,
        DataType::U32 | DataType::F32 => 4,
    }
}

fn component_count(d: Dimensions) -> usize {
    match d {
        Dimensions::Scalar => 1,
        Dimensions::Vec2 => 2,
        Dimensions::Vec3 => 3,
        Dimensions::Vec4 | Dimensions::Mat2 => 4,
        Dimensions::Mat3 => 9,
        Dimensions::Mat4 => 16,
    }
}

/// Copies `count` elements of `elem_size` bytes from a buffer view, checking every range.
fn gather_view(
    buffers: &[Vec<u8>],
    view: &gltf::buffer::View,
    offset: usize,
    count: usize,
    elem_size: usize,
    what: &str,
) -> Result<Vec<u8>, String> {
    let buffer = buffers
        .get(view.buffer().index())
        .ok_or_else(|| format!("{what}: buffer {} is missing", view.buffer().index()))?;
    let view_end = view.offset().checked_add(view.length()).filter(|&e| e <= buffer.len()).ok_or_else(|| {
        format!(
            "{what}: bufferView {} (offset {}, length {}) runs past the end of buffer {} ({} bytes)",
            view.index(),
            view.offset(),
            view.length(),
            view.buffer().index(),
            buffer.len()
        )
    })?;
    let bytes = &buffer[view.offset()..view_end];
    let stride = view.stride().unwrap_or(elem_size).max(elem_size);
    if count > 0 {
        let need =
            stride.checked_mul(count - 1).and_then(|x| x.checked_add(offset)).and_then(|x| x.checked_add(elem_size));
        if need.is_none_or(|n| n > bytes.len()) {
            return Err(format!(
                "{what}: {count} elements of {elem_size} bytes (stride {stride}, offset {offset}) do not fit in bufferView {} ({} bytes)",
                view.index(),
                bytes.len()
            ));
        }
    }
    let mut out = Vec::with_capacity(count * elem_size);
    for i in 0..count {
        let s = offset + i * stride;
        out.extend_from_slice(&bytes[s..s + elem_size]);
    }
    Ok(out)
}

/// Reads an accessor into densely packed bytes.
pub fn read_raw(buffers: &[Vec<u8>], acc: &gltf::Accessor) -> Result<RawAccessor, String> {
    let what = format!("accessor {}", acc.index());
    let elem_size = component_size(acc.data_type()) * component_count(acc.dimensions());
    let count = acc.count();
    let mut data = match acc.view() {
        Some(view) => gather_view(buffers, &view, acc.offset(), count, elem_size, &what)?,
        None => vec![0u8; count.checked_mul(elem_size).ok_or(format!("{what}: too large"))?],
    };
    if let Some(sparse) = acc.sparse() {
        let n = sparse.count();
        let idx = sparse.indices();
        let isz = match idx.index_type() {
            gltf::accessor::sparse::IndexType::U8 => 1,
            gltf::accessor::sparse::IndexType::U16 => 2,
            gltf::accessor::sparse::IndexType::U32 => 4,
        };
        let ibytes = gather_view(buffers, &idx.view(), idx.offset(), n, isz, &what)?;
        let vals = sparse.values();
        let vbytes = gather_view(buffers, &vals.view(), vals.offset(), n, elem_size, &what)?;
        for k in 0..n {
            let i = match isz {
                1 => ibytes[k] as usize,
                2 => u16::from_le_bytes([ibytes[2 * k], ibytes[2 * k + 1]]) as usize,
                _ => u32::from_le_bytes(ibytes[4 * k..4 * k + 4].try_into().unwrap()) as usize,
            };
            if i >= count {
                return Err(format!("{what}: sparse index {i} is out of range (count {count})"));
            }
            data[i * elem_size..(i + 1) * elem_size].copy_from_slice(&vbytes[k * elem_size..(k + 1) * elem_size]);
        }
    }
    Ok(RawAccessor {
        elem_size,
        count,
        data,
        data_type: acc.data_type(),
        dimensions: acc.dimensions(),
        normalized: acc.normalized(),
    })
}

impl RawAccessor {
    /// Number of components per element.
    pub fn components(&self) -> usize {
        component_count(self.dimensions)
    }

    /// All components as f32, applying normalization for integer types as the glTF spec defines it.
    pub fn to_f32(&self) -> Vec<f32> {
        (0..self.count * self.components()).map(|i| self.component(i)).collect()
    }

    /// Component `i` (counting over all elements) as f32, normalized integers mapped as the glTF
    /// spec defines it.
    pub fn component(&self, i: usize) -> f32 {
        let d = &self.data;
        let norm = |x: f32, scale: f32, signed: bool| match (self.normalized, signed) {
            (false, _) => x,
            (true, false) => x / scale,
            (true, true) => (x / scale).max(-1.0),
        };
        match self.data_type {
            DataType::F32 => f32::from_le_bytes(d[4 * i..4 * i + 4].try_into().unwrap()),
            DataType::U8 => norm(d[i] as f32, 255.0, false),
            DataType::I8 => norm(d[i] as i8 as f32, 127.0, true),
            DataType::U16 => norm(u16::from_le_bytes([d[2 * i], d[2 * i + 1]]) as f32, 65535.0, false),
            DataType::I16 => norm(i16::from_le_bytes([d[2 * i], d[2 * i + 1]]) as f32, 32767.0, true),
            DataType::U32 => u32::from_le_bytes(d[4 * i..4 * i + 4].try_into().unwrap()) as f32,
        }
    }

    /// Appends the value `x` encoded as one of this accessor's components (normalized integers
    /// rounded to the nearest step, plain ones to the nearest integer, both clamped to range).
    pub fn encode(&self, x: f32, out: &mut Vec<u8>) {
        let int = |x: f32, lo: f32, hi: f32, scale: f32| {
            let v = if self.normalized { x * scale } else { x };
            v.round().clamp(lo, hi)
        };
        match self.data_type {
            DataType::F32 => out.extend_from_slice(&x.to_le_bytes()),
            DataType::U8 => out.push(int(x, 0.0, 255.0, 255.0) as u8),
            DataType::I8 => out.push(int(x, -127.0, 127.0, 127.0) as i8 as u8),
            DataType::U16 => out.extend_from_slice(&(int(x, 0.0, 65535.0, 65535.0) as u16).to_le_bytes()),
            DataType::I16 => out.extend_from_slice(&(int(x, -32767.0, 32767.0, 32767.0) as i16).to_le_bytes()),
            DataType::U32 => out.extend_from_slice(&(x.round().max(0.0) as u32).to_le_bytes()),
        }
    }

    /// Scalar integer elements (indices).
    pub fn to_u32(&self) -> Result<Vec<u32>, String> {
        let d = &self.data;
        Ok(match self.data_type {
            DataType::U8 => d.iter().map(|&x| x as u32).collect(),
            DataType::U16 => d.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as u32).collect(),
            DataType::U32 => d.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            t => return Err(format!("indices have component type {t:?}; glTF allows only unsigned integers")),
        })
    }

    /// A new accessor whose element `i` is element `remap[i]` of this one.
    pub fn gather(&self, remap: &[u32]) -> RawAccessor {
        let mut data = Vec::with_capacity(remap.len() * self.elem_size);
        for &r in remap {
            let s = r as usize * self.elem_size;
            data.extend_from_slice(&self.data[s..s + self.elem_size]);
        }
        RawAccessor { count: remap.len(), data, ..self.clone() }
    }
}
