//! Form-factor rows encoded for memory: per row its entry count, its largest weight's binary order
//! of magnitude and a correction factor, then a bit stream with, per entry, the gap to the previous
//! patch as an Exp-Golomb code and the weight as a small float relative to that order of magnitude.
//!
//! The gaps follow the patch numbering: an element sees whole stretches of a wall, so most gaps
//! are 0 or a few patches; Exp-Golomb spends 1 bit on a gap of 0, 3 on 1–2, 5 on 3–6 (2.6 bits an
//! entry on the Cornell box, within a tenth of the gaps' entropy). A weight is `4 + m` bits: a
//! 4-bit exponent over the 15 octaves below the row's largest weight (gradual underflow below
//! them) and `m` mantissa bits: 10 bits for a hemicube row. What rounding leaves over is put back by
//! the row's factor (its sum over that of the rounded weights, an f32), so the row's sum — the
//! element's mapped share of its hemicube, which energy conservation rests on — comes back to f32
//! precision however coarse the weights.

/// Mantissa bits of a hemicube row's weights: 2⁻⁷ of each weight, carried on (see [`encode_row`]),
/// against the hemicube's own aliasing of a patch's form factor (a share of a few rays). Measured on
/// the Cornell box against 12 bits: texels 0.004–0.017 % apart on the mean, 0.19 % at the 99th
/// percentile (8 bits: 0.001–0.004 %; 4 bits: 0.02–0.07 %, 0.7 %), where the bake is 0.65 % from
/// the reference.
pub const HEMICUBE_MANTISSA: u32 = 6;

/// Mantissa bits of a row to sampled emitters: direct light from a small emitter rests on a few
/// weights, each kept to 2⁻¹³ of itself.
pub const EMITTER_MANTISSA: u32 = 12;

/// Octaves below the row's largest weight with a full mantissa (the exponent's 4 bits, less the
/// gradual-underflow code).
const OCTAVES: i32 = 15;

/// A row's largest weight's order of magnitude is kept in [-MIN_EXPONENT, MAX_EXPONENT - MIN_EXPONENT]
/// (a byte, and within f32's normal range below the octaves).
const MIN_EXPONENT: i32 = -100;
const MAX_EXPONENT: i32 = 20;

/// Heap bytes a block of rows costs beyond its encoding (the box and the allocator's header).
pub const BLOCK_OVERHEAD: usize = 32;

fn push_varint(out: &mut Vec<u8>, mut d: u32) {
    loop {
        let byte = (d & 0x7f) as u8;
        d >>= 7;
        if d == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

#[inline]
fn read_varint(bytes: &[u8], i: &mut usize) -> u32 {
    let (mut d, mut shift) = (0u32, 0);
    loop {
        let b = bytes[*i];
        *i += 1;
        d |= ((b & 0x7f) as u32) << shift;
        if b & 0x80 == 0 {
            return d;
        }
        shift += 7;
    }
}

/// Bits appended least significant first.
struct Bits<'a> {
    out: &'a mut Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits<'_> {
    /// Appends the low `n` (≤ 32) bits of `v`.
    #[inline]
    fn push(&mut self, v: u32, n: u32) {
        self.acc |= (v as u64) << self.n;
        self.n += n;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }

    /// Exp-Golomb (order 0): `z` zeros, a one, then the `z` bits of `v + 1` below its top bit.
    #[inline]
    fn push_gap(&mut self, v: u32) {
        let x = v as u64 + 1;
        let z = 63 - x.leading_zeros();
        self.push(0, z);
        self.push(1, 1);
        self.push((x & ((1 << z) - 1)) as u32, z);
    }

    fn finish(self) {
        if self.n > 0 {
            self.out.push(self.acc as u8);
        }
    }
}

/// Buffers [`encode_row_with`] reuses from row to row.
#[derive(Default)]
pub struct Scratch {
    /// Entries in rounding order.
    order: Vec<u32>,
    /// Weight code per entry.
    q: Vec<u16>,
    /// The row being encoded.
    pub row: Vec<(u32, f64)>,
}

/// Orders of magnitude told apart when rounding: 1 down to 2⁻⁶², all below share the last.
const MAGNITUDES: usize = 64;

/// A weight's order of magnitude, 0 for 1 and more, k for [2⁻ᵏ, 2¹⁻ᵏ).
#[inline]
fn magnitude(w: f64) -> usize {
    let exponent = (w.max(0.0).to_bits() >> 52) as i64;
    (1023 - exponent).clamp(0, MAGNITUDES as i64 - 1) as usize
}

/// 2^k for an integer k within f64's normal range.
#[inline]
fn pow2(k: i32) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// The code nearest `y` (a weight over 2^top, ≥ 0) with `m` mantissa bits, and its value. Integer
/// arithmetic on the bits of `y` (half steps round up, as `f64::round` does for positive values).
#[inline]
fn quantize(y: f64, m: u32) -> (u32, f64) {
    let max = (1u32 << (4 + m)) - 1;
    let bits = y.to_bits();
    let exponent = (bits >> 52) as i32 - 1023;
    let code = if exponent < 1 - OCTAVES {
        // Gradual underflow: a fixed step of 2^(1 − OCTAVES − m).
        (y * pow2(OCTAVES - 1 + m as i32)).round() as u32
    } else if exponent > 0 {
        // Only a carry can take a weight past the largest one's octave.
        max
    } else {
        let shift = 52 - m;
        let mantissa = ((bits & ((1 << 52) - 1)) + (1 << (shift - 1))) >> shift;
        // A mantissa rounded up to 2^m carries into the exponent, as the codes are laid out.
        (((exponent + OCTAVES) as u32) << m) + mantissa as u32
    }
    .min(max);
    (code, code_value(code, m))
}

/// What a code stands for, over 2^top.
#[inline]
fn code_value(code: u32, m: u32) -> f64 {
    let e = (code >> m) as i32;
    if e == 0 {
        code as f64 * pow2(1 - OCTAVES - m as i32)
    } else {
        let frac = (code & ((1 << m) - 1)) as u64;
        f64::from_bits((((e - OCTAVES + 1023) as u64) << 52) | (frac << (52 - m)))
    }
}

/// Encodes a row (ascending patches) into `out` (appended), with `m` mantissa bits per weight.
///
/// Weights are rounded largest first (by binary order of magnitude, in patch order within one),
/// each with the rounding error of the one before carried into it, so what is left over at the end
/// is the last one's rounding, which the row's factor puts back: the row's sum (the element's
/// mapped hemicube fraction, which energy conservation rests on — a scene of reflectance 0.999
/// multiplies a bias in it by a thousand) comes back to f32 rounding, and each entry is off by at
/// most its own rounding and that of the weight before it, which is less than twice its next larger
/// neighbour (2^-(m+1) of each), and the factor's share of it.
pub fn encode_row(row: &[(u32, f64)], m: u32, out: &mut Vec<u8>) {
    encode_row_with(row, m, out, &mut Scratch::default());
}

/// [`encode_row`] with reused buffers.
pub fn encode_row_with(row: &[(u32, f64)], m: u32, out: &mut Vec<u8>, scratch: &mut Scratch) {
    debug_assert!(m <= 12);
    push_varint(out, row.len() as u32);
    if row.is_empty() {
        return;
    }
    let largest = row.iter().map(|r| r.1).fold(0.0f64, f64::max);
    let top = if largest > 0.0 { (largest.to_bits() >> 52) as i32 - 1023 } else { MIN_EXPONENT };
    let top = top.clamp(MIN_EXPONENT, MAX_EXPONENT);
    out.push(m as u8);
    out.push((top - MIN_EXPONENT) as u8);
    let at_factor = out.len();
    out.extend_from_slice(&[0; 4]);
    let scale = pow2(-top);
    // Largest first, by a counting sort on the order of magnitude (a full sort by value cost as much
    // as the rest of the encoding; within a factor of two the order makes no difference to the
    // bounds above).
    let mut start = [0u32; MAGNITUDES + 1];
    for &(_, w) in row {
        start[magnitude(w) + 1] += 1;
    }
    for k in 0..MAGNITUDES {
        start[k + 1] += start[k];
    }
    let order = &mut scratch.order;
    order.clear();
    order.resize(row.len(), 0);
    for (k, &(_, w)) in row.iter().enumerate() {
        let slot = &mut start[magnitude(w)];
        order[*slot as usize] = k as u32;
        *slot += 1;
    }
    let q = &mut scratch.q;
    q.clear();
    q.resize(row.len(), 0);
    let mut carry = 0.0f64;
    let (mut sum, mut sum_q) = (0.0f64, 0.0f64);
    for &k in order.iter() {
        let k = k as usize;
        let target = row[k].1 * scale + carry;
        let (code, value) = quantize(target.max(0.0), m);
        carry = target - value;
        q[k] = code as u16;
        sum += row[k].1 * scale;
        sum_q += value;
    }
    // What the last rounding left over (up to half a step of the smallest weights) is put back by
    // one factor for the whole row.
    let factor = if sum_q > 0.0 { (sum / sum_q) as f32 } else { 1.0 };
    out[at_factor..at_factor + 4].copy_from_slice(&factor.to_le_bytes());
    let mut bits = Bits { out, acc: 0, n: 0 };
    let mut next = 0u32;
    for (&(p, _), &c) in row.iter().zip(q.iter()) {
        bits.push_gap(p - next);
        bits.push(c as u32, 4 + m);
        next = p + 1;
    }
    bits.finish();
}

/// The entries of an encoded row: (patch, form factor) in ascending patch order.
#[derive(Clone, Debug)]
pub struct RowEntries<'a> {
    /// From the row's bit stream on (it may run on into the next rows of its block).
    bytes: &'a [u8],
    /// Bit position in `bytes`.
    pos: usize,
    /// Entries left.
    left: u32,
    /// Next patch (before the gap).
    patch: u32,
    /// Mantissa bits.
    m: u32,
    /// Added to a code's exponent field to make an f32 exponent field.
    bias: i32,
    /// Value of the lowest code step (gradual underflow).
    step: f32,
    /// Every weight's factor (the row's sum over that of its rounded weights).
    factor: f32,
}

impl<'a> RowEntries<'a> {
    /// The row that starts at `bytes` (which may go on past it).
    pub fn new(bytes: &'a [u8]) -> RowEntries<'a> {
        let mut i = 0;
        let left = read_varint(bytes, &mut i);
        let (mut m, mut bias, mut step, mut factor) = (0, 0, 0.0, 1.0);
        if left > 0 {
            m = bytes[i] as u32;
            let top = bytes[i + 1] as i32 + MIN_EXPONENT;
            factor = f32::from_le_bytes(bytes[i + 2..i + 6].try_into().expect("4 bytes"));
            i += 6;
            // Code exponent e stands for 2^(top + e − OCTAVES).
            bias = top - OCTAVES + 127;
            step = pow2(top + 1 - OCTAVES - m as i32) as f32;
        }
        RowEntries { bytes: &bytes[i..], pos: 0, left, patch: 0, m, bias, step, factor }
    }

    /// 57 or more bits from the current position on (zeros past the end).
    #[inline(always)]
    fn peek(&self) -> u64 {
        let b = self.pos >> 3;
        let word = match self.bytes.get(b..b + 8) {
            Some(s) => u64::from_le_bytes(s.try_into().expect("8 bytes")),
            None => {
                let mut w = [0u8; 8];
                let rest = &self.bytes[b.min(self.bytes.len())..];
                w[..rest.len()].copy_from_slice(rest);
                u64::from_le_bytes(w)
            }
        };
        word >> (self.pos & 7)
    }
}

impl Iterator for RowEntries<'_> {
    type Item = (u32, f32);

    #[inline(always)]
    fn next(&mut self) -> Option<(u32, f32)> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        let width = 4 + self.m;
        let mut x = self.peek();
        let z = x.trailing_zeros();
        let gap;
        if 2 * z + 1 + width <= 57 {
            x >>= z + 1;
            gap = ((1u64 << z) | (x & ((1u64 << z) - 1))) - 1;
            x >>= z;
            self.pos += (2 * z + 1) as usize;
        } else {
            self.pos += (z + 1) as usize;
            let low = self.peek() & ((1u64 << z) - 1);
            gap = ((1u64 << z) | low) - 1;
            self.pos += z as usize;
            x = self.peek();
        }
        let code = (x & ((1u64 << width) - 1)) as u32;
        self.pos += width as usize;
        let p = self.patch + gap as u32;
        self.patch = p + 1;
        let e = (code >> self.m) as i32;
        let frac = code & ((1 << self.m) - 1);
        let w = if e == 0 {
            frac as f32 * self.step
        } else {
            f32::from_bits((((e + self.bias) as u32) << 23) | (frac << (23 - self.m)))
        };
        Some((p, w * self.factor))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left as usize, Some(self.left as usize))
    }
}

/// The block index of rows read in place from shared file 0; file k is `SHARED - k`.
const SHARED: u32 = u32::MAX - 1;

/// Rows kept in blocks: each block holds the rows of a few consecutive elements of the pass back
/// to back (one allocation for all of them), and each element notes its block and where its row
/// starts, or that it has none kept.
#[derive(Clone, Debug, Default)]
pub struct RowStore {
    blocks: Vec<Box<[u8]>>,
    /// A bake cache's files whose rows are read in place (see [`crate::cache`]; several for a
    /// split bake's shards): elements whose block is [`SHARED`] − k have their row in file k.
    shared: Vec<std::sync::Arc<Vec<u8>>>,
    /// Per element: (block, byte offset); block `u32::MAX` where the row was not kept.
    at: Vec<(u32, u32)>,
    /// Whether the rows were let go ([`RowStore::release`]): no row is kept since.
    released: bool,
}

impl RowStore {
    /// `n` elements, none with a row kept.
    pub fn new(n: usize) -> RowStore {
        RowStore { blocks: Vec::new(), shared: Vec::new(), at: vec![(u32::MAX, 0); n], released: false }
    }

    /// `n` elements whose rows are all empty.
    pub fn all_empty(n: usize) -> RowStore {
        let mut empty = Vec::new();
        encode_row(&[], 0, &mut empty);
        RowStore { blocks: vec![empty.into()], shared: Vec::new(), at: vec![(0, 0); n], released: false }
    }

    /// Whether it never held any element (a store let go still counts its elements, all of them
    /// without a kept row).
    pub fn is_empty(&self) -> bool {
        self.at.is_empty() && !self.released
    }

    /// Keeps a block whose rows belong to `elements`, starting at `starts` within it.
    pub fn add_block(&mut self, block: Box<[u8]>, elements: impl IntoIterator<Item = (usize, u32)>) {
        let b = self.blocks.len() as u32;
        for (e, start) in elements {
            self.at[e] = (b, start);
        }
        self.blocks.push(block);
    }

    /// Reads rows in place from `files` (a bake cache's, see [`RowStore::set_shared`]).
    pub fn share(&mut self, files: Vec<std::sync::Arc<Vec<u8>>>) {
        assert!(files.len() < (u32::MAX / 2) as usize, "as many shared files as blocks");
        self.shared = files;
    }

    /// Element `e`'s row is in shared file `file`, from byte `start`.
    pub fn set_shared(&mut self, e: usize, file: u32, start: u32) {
        self.at[e] = (SHARED - file, start);
    }

    fn block(&self, b: u32) -> Option<&[u8]> {
        let k = SHARED.wrapping_sub(b) as usize;
        if b != u32::MAX && k < self.shared.len() {
            Some(&self.shared[k][..])
        } else {
            self.blocks.get(b as usize).map(|b| &b[..])
        }
    }

    /// Element `e`'s row, or `None` where it was not kept.
    pub fn get(&self, e: usize) -> Option<RowEntries<'_>> {
        let (b, start) = *self.at.get(e)?;
        let block = self.block(b)?;
        Some(RowEntries::new(&block[start as usize..]))
    }

    /// Whether element `e`'s row is kept.
    pub fn has(&self, e: usize) -> bool {
        self.at.get(e).is_some_and(|&(b, _)| self.block(b).is_some())
    }

    /// The `len` bytes of element `e`'s row, or `None` where it was not kept.
    pub fn raw(&self, e: usize, len: usize) -> Option<&[u8]> {
        let (b, start) = *self.at.get(e)?;
        self.block(b)?.get(start as usize..start as usize + len)
    }

    /// Lets go of every block (what the solve needed); no row is kept afterwards, so a gather
    /// that still came would cast every row again.
    pub fn release(&mut self) {
        let released = !self.is_empty();
        *self = RowStore { released, ..RowStore::default() };
    }
}

/// Rows decoded once into flat arrays (4 bytes of patch and 4 of weight an entry instead of the
/// encoding's 1.7–2.5): a sweep then sums them without reading a bit stream. The weights are the
/// very f32s [`RowEntries`] yields, in the same order, so a sum over either is the same bits.
#[derive(Clone, Debug, Default)]
pub struct FlatRows {
    /// Per element the index of its first entry, and one past the last element's.
    start: Vec<u32>,
    patch: Vec<u32>,
    weight: Vec<f32>,
}

impl FlatRows {
    /// Every kept row of `store` decoded (an element without one has no entries here), or `None`
    /// where they hold 2³² entries or more.
    pub fn of(store: &RowStore) -> Option<FlatRows> {
        use rayon::prelude::*;
        let n = store.at.len();
        let counts: Vec<u32> = (0..n).into_par_iter().map(|e| store.get(e).map_or(0, |r| r.left)).collect();
        let total: usize = counts.iter().map(|&c| c as usize).sum();
        if total >= u32::MAX as usize {
            return None;
        }
        let mut start = Vec::with_capacity(n + 1);
        let mut at = 0u32;
        start.push(0);
        for c in &counts {
            at += c;
            start.push(at);
        }
        drop(counts);
        let (mut patch, mut weight) = (vec![0u32; total], vec![0f32; total]);
        // Elements a task decodes, and the slices of the arrays that are theirs.
        const CHUNK: usize = 512;
        let mut tasks = Vec::with_capacity(n.div_ceil(CHUNK));
        let (mut p, mut w) = (&mut patch[..], &mut weight[..]);
        for first in (0..n).step_by(CHUNK) {
            let last = (first + CHUNK).min(n);
            let len = (start[last] - start[first]) as usize;
            let (ph, pt) = p.split_at_mut(len);
            let (wh, wt) = w.split_at_mut(len);
            (p, w) = (pt, wt);
            tasks.push((first..last, ph, wh));
        }
        tasks.into_par_iter().for_each(|(elements, p, w)| {
            let mut k = 0;
            for e in elements {
                // Not `into_iter().flatten()`: through it the decoder is not inlined (the Cornell
                // box's solve took about 3 ms longer).
                let Some(row) = store.get(e) else { continue };
                for (q, x) in row {
                    (p[k], w[k]) = (q, x);
                    k += 1;
                }
            }
        });
        Some(FlatRows { start, patch, weight })
    }

    /// Element `e`'s (patch, form factor) entries in ascending patch order.
    #[inline]
    pub fn entries(&self, e: usize) -> impl Iterator<Item = (u32, f32)> + '_ {
        let (a, b) = (self.start[e] as usize, self.start[e + 1] as usize);
        self.patch[a..b].iter().copied().zip(self.weight[a..b].iter().copied())
    }

    /// Heap bytes it takes.
    pub fn bytes(&self) -> usize {
        FlatRows::size(self.patch.len(), self.start.len() - 1)
    }

    /// Heap bytes `entries` entries of `elements` elements' rows take decoded: 8 an entry (patch
    /// and weight), 4 an element and one more (where each row starts).
    pub fn size(entries: usize, elements: usize) -> usize {
        entries * 8 + (elements + 1) * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> Vec<(u32, f32)> {
        RowEntries::new(bytes).collect()
    }

    fn random_row() -> Vec<(u32, f64)> {
        let mut row = Vec::new();
        let mut x = 12345u64;
        let mut p = 0u32;
        for k in 0..3000 {
            x = crate::formfactor::hash(x);
            p += match k % 7 {
                0 => 1 + (x % 300) as u32,
                1 => 20_000,
                2 => 3_000_000,
                _ => 1,
            };
            let w = 10f64.powf(-9.0 * (x >> 11) as f64 / (1u64 << 53) as f64);
            row.push((if k == 0 { 0 } else { p }, w));
        }
        row
    }

    /// A hemicube's worth of weights of one order of magnitude, on consecutive patches.
    fn even_row() -> Vec<(u32, f64)> {
        let mut x = 99u64;
        (0..700u32)
            .map(|p| {
                x = crate::formfactor::hash(x);
                (p, (1.0 + (x >> 11) as f64 / (1u64 << 53) as f64) / 1050.0)
            })
            .collect()
    }

    #[test]
    fn encoded_rows_give_back_every_patch_each_weight_to_its_rounding_and_the_row_sum() {
        for (row, m) in [(random_row(), 4), (random_row(), HEMICUBE_MANTISSA), (random_row(), EMITTER_MANTISSA)]
            .into_iter()
            .chain([4, HEMICUBE_MANTISSA].map(|m| (even_row(), m)))
        {
            let mut bytes = Vec::new();
            encode_row(&row, m, &mut bytes);
            let back = decode(&bytes);
            assert_eq!(back.len(), row.len());
            let largest = row.iter().map(|r| r.1).fold(0.0, f64::max);
            let smallest = row.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
            let sum: f64 = row.iter().map(|r| r.1).sum();
            // The lowest code step, below 2^-14 of the largest weight's order of magnitude.
            let step = 2f64.powi((largest.log2().floor() as i32) + 1 - OCTAVES - m as i32);
            let rel = 2f64.powi(-(m as i32) - 1);
            // What the last rounding leaves over, which the row's factor puts back on every weight.
            let leftover = step / 2.0 + rel * 2.0 * smallest;
            let factor = leftover / (sum - leftover) + 2f64.powi(-23);
            // Rounding is carried from larger weights to smaller ones (by order of magnitude): no
            // entry is off by more than its own rounding and that of a weight under twice its next
            // larger neighbour (twice itself for the largest), and the factor.
            let mut by_size: Vec<usize> = (0..row.len()).collect();
            by_size.sort_by(|&a, &b| row[b].1.total_cmp(&row[a].1).then(a.cmp(&b)));
            for (i, &k) in by_size.iter().enumerate() {
                let ((p, w), (q, v)) = (row[k], back[k]);
                assert_eq!(p, q);
                let larger = if i == 0 { w } else { row[by_size[i - 1]].1 };
                let bound = (rel * (w + 2.0 * larger) * 1.001 + step) * (1.0 + factor) + factor * w;
                assert!((v as f64 - w).abs() <= bound, "m {m}, patch {p}: {w} came back as {v}");
            }
            // The row's sum to f32 rounding (of the factor and of each weight times it), however
            // coarse the weights.
            let sum_back: f64 = back.iter().map(|r| r.1 as f64).sum();
            assert!((sum_back - sum).abs() <= 2f64.powi(-22) * sum, "m {m}: row sum {sum} came back as {sum_back}");
            // The count, the mantissa and order-of-magnitude bytes, the factor (4 bytes), then per
            // entry 2⌊log₂(gap + 1)⌋ + 1 bits for the gap and 4 + m for the weight, nothing else.
            let mut next = 0;
            let mut stream = 0u64;
            for &(p, _) in &row {
                stream += 2 * (p - next + 1).ilog2() as u64 + 1 + 4 + m as u64;
                next = p + 1;
            }
            let count = if row.len() < 128 { 1 } else { 2 };
            assert_eq!(bytes.len() as u64, count + 2 + 4 + stream.div_ceil(8), "m {m}");
        }
    }

    #[test]
    fn every_weight_is_rounded_to_its_nearest_code() {
        let mut x = 7u64;
        for m in [4, HEMICUBE_MANTISSA, 8, EMITTER_MANTISSA] {
            let max = (1u32 << (4 + m)) - 1;
            for _ in 0..20_000 {
                x = crate::formfactor::hash(x);
                // From far below the octaves (gradual underflow) to past the top one (a carry).
                let y = 2f64.powf(-24.0 + 26.0 * (x >> 11) as f64 / (1u64 << 53) as f64);
                let (code, value) = quantize(y, m);
                assert!(code <= max && value == code_value(code, m));
                let off = (value - y).abs();
                for other in [code.wrapping_sub(1), code + 1].into_iter().filter(|&c| c <= max) {
                    assert!(off <= (code_value(other, m) - y).abs(), "m {m}: {y} to {value}, code {other} is nearer");
                }
            }
        }
    }

    #[test]
    fn an_empty_row_is_one_byte_and_gives_back_nothing() {
        let mut bytes = Vec::new();
        encode_row(&[], HEMICUBE_MANTISSA, &mut bytes);
        assert_eq!(bytes.len(), 1);
        assert!(decode(&bytes).is_empty());
    }

    #[test]
    fn a_row_read_off_its_block_stops_at_its_own_end_and_none_is_kept_once_let_go() {
        let (a, b) = (vec![(3u32, 0.25f64), (4, 0.5)], vec![(0u32, 1.0f64)]);
        let mut block = Vec::new();
        encode_row(&a, HEMICUBE_MANTISSA, &mut block);
        let start_b = block.len() as u32;
        encode_row(&b, EMITTER_MANTISSA, &mut block);
        let mut store = RowStore::new(3);
        store.add_block(block.into(), [(0, 0), (2, start_b)]);
        assert_eq!(store.get(0).unwrap().collect::<Vec<_>>(), vec![(3, 0.25), (4, 0.5)]);
        assert_eq!(store.get(2).unwrap().collect::<Vec<_>>(), vec![(0, 1.0)]);
        assert!(store.get(1).is_none());
        store.release();
        assert!(!store.is_empty() && store.get(0).is_none() && store.get(2).is_none());
    }

    #[test]
    fn weights_of_every_code_come_back_as_the_value_the_encoder_rounded_to() {
        // Powers of two and the largest weight itself are kept exactly, at any order of magnitude.
        for top in [-60, -20, -3, 0] {
            let s = 2f64.powi(top);
            let row = [(0u32, 1.5 * s), (1, s), (2, 0.25 * s), (9, 2f64.powi(-14) * s)];
            let mut bytes = Vec::new();
            encode_row(&row, HEMICUBE_MANTISSA, &mut bytes);
            for ((p, w), (q, v)) in row.iter().zip(decode(&bytes)) {
                assert_eq!((*p, *w as f32), (q, v), "top {top}");
            }
        }
    }
}
