//! What the pass reads from and adds to a store of rows kept between bakes: the [`RowMemo`] it
//! consults (the bake cache implements it, [`crate::cache::Memo`]; a split bake's shards read
//! through the same), and the record format of a kept row, which is the pass's own: a row's
//! encoding, its entry count, its tinted entries and what else its hemicube saw (or the shadow
//! rays its emitter row cast), every float at full precision (interpolation judges texels by them).

use super::Seen;
use glam::DVec3;
use std::sync::Arc;

/// The two kinds of row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Hemicube rows and what else the hemicube saw.
    Hemicube = 0,
    /// Rows to the sampled emitters.
    Emitters = 1,
}

/// A store of kept rows the pass reads before it casts and tells of the rows it cast.
pub trait RowMemo: Sync {
    /// Element `e`'s record of `kind`, where the store holds one.
    fn record(&self, kind: Kind, e: usize) -> Option<&[u8]>;
    /// The buffers the records of `kind` lie in, which the pass's rows share instead of copying
    /// them (none where they cannot be shared).
    fn files(&self, kind: Kind) -> Vec<Arc<Vec<u8>>>;
    /// Which of [`RowMemo::files`] element `e`'s row of `kind` is in and where it starts, where the
    /// store holds it and it can be shared.
    fn row_at(&self, kind: Kind, e: usize) -> Option<(u32, u32)>;
    /// Whether the store holds element `e`'s record of `kind`.
    fn has(&self, kind: Kind, e: usize) -> bool;
    /// Keeps what the record of a row cast by this bake needs besides the row.
    fn add(&self, kind: Kind, added: Added);
}

/// A row this bake cast, as the cache keeps it until it is written: the row's encoding stays in the
/// pass's rows (no second copy), with its entry count and length, and the rest of its record.
pub struct Added {
    /// Element.
    pub e: u32,
    /// Entries of its row.
    pub entries: u32,
    /// Bytes of its encoded row.
    pub len: u32,
    /// The record after the row: tinted entries and what else the hemicube saw (or the shadow rays).
    pub tail: Box<[u8]>,
}

/// Little-endian writer of records.
struct Out(Vec<u8>);

impl Out {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn v3(&mut self, v: DVec3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }
    fn tinted(&mut self, tinted: &[(u32, DVec3)]) {
        self.u32(tinted.len() as u32);
        for &(p, w) in tinted {
            self.u32(p);
            self.v3(w);
        }
    }
}

/// Little-endian reader of records (checked when the file was parsed; a short one reads zeros).
struct In<'a>(&'a [u8], usize);

impl<'a> In<'a> {
    fn take(&mut self, n: usize) -> &'a [u8] {
        let s = self.0.get(self.1..self.1 + n).unwrap_or(&[]);
        self.1 += n;
        s
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take(4).try_into().unwrap_or_default())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take(8).try_into().unwrap_or_default())
    }
    fn v3(&mut self) -> DVec3 {
        DVec3::new(self.f64(), self.f64(), self.f64())
    }
    fn row(&mut self) -> (&'a [u8], usize, Vec<(u32, DVec3)>) {
        let entries = self.u32() as usize;
        let len = self.u32() as usize;
        let bytes = self.take(len);
        let n = self.u32() as usize;
        let tinted = (0..n).map(|_| (self.u32(), self.v3())).collect();
        (bytes, entries, tinted)
    }
}

/// A hemicube row's record: its encoding, entry count, tinted entries and what else it saw, every
/// float at full precision (interpolation judges texels by them).
pub fn hemicube_record(bytes: &[u8], entries: usize, seen: &Seen, tinted: &[(u32, DVec3)]) -> Box<[u8]> {
    record(bytes, entries, &hemicube_tail(seen, tinted))
}

/// A record: the row's entry count, its length, its encoding, then `tail`.
fn record(bytes: &[u8], entries: usize, tail: &[u8]) -> Box<[u8]> {
    let mut o = Out(Vec::with_capacity(bytes.len() + 8 + tail.len()));
    o.u32(entries as u32);
    o.u32(bytes.len() as u32);
    o.0.extend_from_slice(bytes);
    o.0.extend_from_slice(tail);
    o.0.into_boxed_slice()
}

/// What a hemicube record holds after its row.
pub fn hemicube_tail(seen: &Seen, tinted: &[(u32, DVec3)]) -> Box<[u8]> {
    let mut o = Out(Vec::with_capacity(40 + tinted.len() * 28));
    o.tinted(tinted);
    // Twelve floats, most of them zero (no sky map, no pane): a mask of those kept, then them.
    let floats = seen_floats(seen);
    let mask = floats.iter().enumerate().fold(0u16, |m, (k, v)| if v.to_bits() != 0 { m | 1 << k } else { m });
    o.0.extend_from_slice(&mask.to_le_bytes());
    for v in floats.into_iter().filter(|v| v.to_bits() != 0) {
        o.f64(v);
    }
    o.0.into_boxed_slice()
}

/// A hemicube's [`Seen`] as twelve floats.
fn seen_floats(s: &Seen) -> [f64; 12] {
    let (a, b, c) = (s.sky, s.escaped_through, s.lost_through);
    [s.escaped, s.lost, s.sampled, a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z]
}

/// The parts of a hemicube record.
pub fn read_hemicube(rec: &[u8]) -> (&[u8], usize, Seen, Vec<(u32, DVec3)>) {
    let mut i = In(rec, 0);
    let (bytes, entries, tinted) = i.row();
    let mask = u16::from_le_bytes(i.take(2).try_into().unwrap_or_default());
    let f: [f64; 12] = std::array::from_fn(|k| if mask & 1 << k != 0 { i.f64() } else { 0.0 });
    let v = |k: usize| DVec3::new(f[k], f[k + 1], f[k + 2]);
    let seen = Seen {
        escaped: f[0],
        lost: f[1],
        sampled: f[2],
        sky: v(3),
        escaped_through: v(6),
        lost_through: v(9),
        ..Seen::default()
    };
    (bytes, entries, seen, tinted)
}

/// An emitter row's record: its encoding, entry count, shadow rays and tinted entries.
pub fn emitter_record(bytes: &[u8], entries: usize, rays: u64, tinted: &[(u32, DVec3)]) -> Box<[u8]> {
    record(bytes, entries, &emitter_tail(rays, tinted))
}

/// What an emitter record holds after its row.
pub fn emitter_tail(rays: u64, tinted: &[(u32, DVec3)]) -> Box<[u8]> {
    let mut o = Out(Vec::with_capacity(12 + tinted.len() * 28));
    o.tinted(tinted);
    o.f64(f64::from_bits(rays));
    o.0.into_boxed_slice()
}

/// The parts of an emitter record.
pub fn read_emitter(rec: &[u8]) -> (&[u8], usize, u64, Vec<(u32, DVec3)>) {
    let mut i = In(rec, 0);
    let (bytes, entries, tinted) = i.row();
    (bytes, entries, i.f64().to_bits(), tinted)
}
