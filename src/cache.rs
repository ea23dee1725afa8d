//! The bake cache: the form-factor rows kept between bakes, keyed by exactly what they depend on.
//!
//! A texel's hemicube row and its row to the sampled emitters depend on the scene's geometry (the
//! triangles, the nodes' transforms, the normals and texture coordinates), on what shapes the
//! rays' paths (alpha masks, the transmittance of transmissive surfaces, which surfaces emit,
//! since sampled emitters are gathered apart), on the unwrap and form-factor settings and on the
//! format. They never depend on how bright anything is: the light's colour and intensity, an
//! emissive strength, a reflectance, the uniform sky. A bake whose [`Key`] matches a cache reads
//! each texel's row from it instead of casting it, bit for bit what the cast would give, so its
//! output is the same bytes as a bake without the cache.
//!
//! Which texels cast a hemicube depends on the light, though: interpolation refines where the
//! estimated irradiance changes (see [`crate::formfactor::Interpolate`]). A re-bake after a light
//! change may want a texel's row that the cache does not hold; it casts that one and adds it, so
//! the cache grows toward the union of every lighting's needs and is never wrong.
//!
//! On disk (`OUT/.cache/` or `--cache DIR`): `manifest.json` (the key's parts, the element count,
//! each file's size and BLAKE3 checksum) and one record file per kind of row, `hemicube.rows` and
//! `emitters.rows`: a 24-byte header (magic `BAKEROWS`, format, kind, element count, record count)
//! then per texel that has a row, in element order, its element index, its record's length and the
//! record. A record file covers a contiguous range of elements (`first..=last` in the manifest),
//! so a bake split by texel range writes one file per range and a merge reads them in order.
//! Beside them `geometry.bin` (postcard: the unwrap and the texels prepared for the gather, each
//! texel with where its surface was read, [`crate::raster::Sample`], so that a hit reads this
//! bake's materials there instead of rasterizing the unwrap again) and `estimate.bin` (postcard:
//! the judged light's hash, [`crate::shard::lighting`], and interpolation's estimate under it,
//! [`crate::formfactor::Estimated`]; a bake of the same judged light reads it instead of sweeping
//! the first lattice's rows again).

#[cfg(test)]
use crate::formfactor::memo::{emitter_record, hemicube_record, read_emitter, read_hemicube};
use crate::formfactor::memo::{Added, Kind, RowMemo};
#[cfg(test)]
use crate::formfactor::Seen;
use crate::scene::{Alpha, Scene};
pub use crate::settings::Location;
#[cfg(test)]
use glam::DVec3;
use std::path::{Path, PathBuf};

/// What a kept row means, beyond the settings: raised whenever the texels' sample points or the
/// rows cast from them change for the same settings (a cache written before holds other rows and
/// must miss). 2: partly buried texels probed on 8 × 8 points and sampled farthest from the
/// buried ones; receivers near a sampled emitter take their texel's mean form factor. 3: emitter
/// texels running through a surface clipped to their sample point's side of it; the near field's
/// grid refined by the emitter's height; an emitter's partly buried texel probed on its surface.
/// 4: elements under a surface nearer than their patch is wide form patches apart. 5: texels that a
/// facing surface nearer than an eighth of their side touches are covered, or sample beside it.
const METHOD: u32 = 5;

/// The on-disk format; a cache of another format is rebuilt.
pub const FORMAT: u32 = 2;

/// The hash of what the rows depend on, in named parts so that a stale cache can say which changed.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Key {
    /// Triangles, transforms, normals, texture coordinates, which material each primitive has.
    pub geometry: String,
    /// Alpha masks, double-sidedness, transmittance, which surfaces emit.
    pub surfaces: String,
    /// Unwrap and form-factor settings, the environment sky's pixels.
    pub settings: String,
}

/// A BLAKE3 hasher with helpers for the scene's arrays.
struct H(blake3::Hasher);

impl H {
    fn new(domain: &str) -> H {
        let mut h = blake3::Hasher::new();
        h.update(domain.as_bytes());
        h.update(&FORMAT.to_le_bytes());
        H(h)
    }
    fn bytes(&mut self, b: &[u8]) {
        self.0.update(&(b.len() as u64).to_le_bytes());
        self.0.update(b);
    }
    fn u64(&mut self, v: u64) {
        self.0.update(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        self.bytes(bytemuck::cast_slice(v));
    }
    fn text(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    fn image(&mut self, scene: &Scene, t: &crate::texture::TextureRef) {
        self.text(&format!("{:?} {:?} {:?} {}", t.uv_from_texcoord, t.wrap_s, t.wrap_t, t.tex_coord));
        match scene.images.get(t.image) {
            Some(img) => {
                self.u64(img.width as u64);
                self.u64(img.height as u64);
                self.bytes(bytemuck::cast_slice(&img.pixels));
            }
            None => self.u64(u64::MAX),
        }
    }
    fn hex(self) -> String {
        self.0.finalize().to_hex().to_string()
    }
}

/// The key of `scene` baked with `settings`: everything the rows depend on and nothing else.
pub fn key(scene: &Scene, settings: &crate::settings::Settings) -> Result<Key, String> {
    let mut g = H::new("geometry");
    g.u64(scene.instances.len() as u64);
    g.u64(scene.materials.len() as u64);
    for inst in &scene.instances {
        g.u64(inst.material as u64);
        g.u64(inst.mirrored as u64);
        g.f32s(bytemuck::cast_slice(&inst.positions));
        match &inst.normals {
            Some(n) => g.f32s(bytemuck::cast_slice(n)),
            None => g.u64(u64::MAX),
        }
        g.u64(inst.texcoords.len() as u64);
        for tc in &inst.texcoords {
            g.f32s(bytemuck::cast_slice(tc));
        }
        g.bytes(bytemuck::cast_slice(&inst.indices));
        g.bytes(&inst.turned);
    }
    let mut s = H::new("surfaces");
    for m in &scene.materials {
        s.u64(m.double_sided as u64);
        match m.alpha {
            Alpha::Mask(cutoff) => {
                // The mask cuts rays: its cutoff, factor and the base colour texture's alpha.
                s.text("mask");
                s.f32s(&[cutoff, m.alpha_factor]);
                if let Some(t) = &m.albedo_texture {
                    s.image(scene, t);
                }
            }
            Alpha::Opaque => s.text("opaque"),
            Alpha::Blend => s.text("blend"),
        }
        if m.transmits() {
            // Rays through a pane carry its transmittance: transmission × base colour × (1 − metallic).
            s.text("transmits");
            s.f32s(&[m.transmission, m.albedo.x, m.albedo.y, m.albedo.z]);
            for t in [&m.transmission_texture, &m.albedo_texture].into_iter().flatten() {
                s.image(scene, t);
            }
            if let Some((c, f, t)) = &m.metallic {
                s.f32s(&[c.x, c.y, c.z, *f]);
                s.image(scene, t);
            }
        }
        // Which texels emit decides which are sampled directly; how brightly does not.
        let emits = m.emission.max_element() > 0.0;
        s.u64(emits as u64);
        if let (true, Some(t)) = (emits, &m.emission_texture) {
            s.image(scene, t);
        }
    }
    let mut k = H::new("settings");
    k.text(env!("CARGO_PKG_VERSION"));
    k.u64(METHOD as u64);
    k.text(&format!(
        "{:?} patch {} hemicube {} level {:?} refine {:?} outline {} slivers {} offset {} rotate {} emitters {:?}",
        settings.unwrap,
        settings.patch_size,
        settings.hemicube_resolution,
        settings.level_hemicube,
        settings.refine_hemicube,
        settings.sky_outline,
        settings.sky_slivers,
        settings.ray_offset,
        settings.rotate_hemicubes,
        settings.emitter_sampling
    ));
    if let Some(p) = &settings.sky_map {
        // Escaping rays gather the environment's radiance by direction in the pass.
        let bytes = std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
        k.bytes(&bytes);
    }
    Ok(Key { geometry: g.hex(), surfaces: s.hex(), settings: k.hex() })
}

/// One record file as written in the manifest.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct FileEntry {
    name: String,
    bytes: u64,
    records: u64,
    first: u64,
    last: u64,
    blake3: String,
}

/// `manifest.json`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Manifest {
    format: u32,
    version: String,
    input: String,
    key: Key,
    elements: u64,
    files: Vec<FileEntry>,
    /// A shard's part in a split bake (see [`mod@crate::shard`]); none in a bake cache.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shard: Option<ShardInfo>,
}

/// What a shard's manifest says of its part in a split bake.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ShardInfo {
    /// The round (from 0).
    pub round: u32,
    /// Which shard (from 1).
    pub index: u32,
    /// Of how many.
    pub count: u32,
    /// Texels of the round, all shards together.
    pub of: u64,
    /// Texels this shard cast (its share of the round).
    pub cast: u64,
    /// The hash of what decides which texels cast ([`crate::shard::lighting`]): every shard of a
    /// bake and its merge must agree on it.
    pub lighting: String,
}

const MAGIC: &[u8; 8] = b"BAKEROWS";
const HEADER: usize = 24;

/// The record file of `kind`.
fn file(kind: Kind) -> &'static str {
    match kind {
        Kind::Hemicube => "hemicube.rows",
        Kind::Emitters => "emitters.rows",
    }
}

/// Records of one kind, by element, in one record file or (a split bake's merge) several.
#[derive(Default)]
pub struct Records {
    files: Vec<std::sync::Arc<Vec<u8>>>,
    /// Per element: its file (the top 24 bits) and where its record starts in it (its length
    /// before it; the low 40 bits), `u64::MAX` where none.
    at: Vec<u64>,
    count: usize,
}

/// Bits of [`Records::at`] that hold the offset.
const OFFSET_BITS: u32 = 40;

impl Records {
    fn locate(&self, e: usize) -> Option<(usize, usize)> {
        let at = *self.at.get(e)?;
        (at != u64::MAX).then_some(((at >> OFFSET_BITS) as usize, (at & ((1 << OFFSET_BITS) - 1)) as usize))
    }

    /// Element `e`'s record.
    pub fn get(&self, e: usize) -> Option<&[u8]> {
        let (k, at) = self.locate(e)?;
        let bytes = &self.files[k];
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().ok()?) as usize;
        Some(&bytes[at + 4..at + 4 + len])
    }

    /// Which file element `e`'s encoded row is in and where it starts, where it has a record.
    fn row_at(&self, e: usize) -> Option<(u32, u32)> {
        // The record's length, then its row's entry count and length, then the row.
        self.locate(e).map(|(k, at)| (k as u32, at as u32 + 12))
    }

    /// Whether element `e` has a record.
    pub fn has(&self, e: usize) -> bool {
        self.at.get(e).is_some_and(|&a| a != u64::MAX)
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Parses a record file of `kind` for `elements` elements.
    fn parse(bytes: Vec<u8>, kind: Kind, elements: usize) -> Result<Records, String> {
        let mut r = Records { files: Vec::new(), at: vec![u64::MAX; elements], count: 0 };
        r.count = scan(&bytes, kind, elements, &mut |e, at| {
            r.at[e] = at as u64;
            Ok(())
        })
        .map_err(|what| format!("{} is corrupt ({what})", file(kind)))?;
        r.files.push(std::sync::Arc::new(bytes));
        Ok(r)
    }

    /// The records of several files of `kind` (a split bake's shards), each read in place; a
    /// texel in two of them is an error naming both.
    fn union(kind: Kind, elements: usize, files: Vec<(PathBuf, Vec<u8>)>) -> Result<Records, String> {
        let mut r = Records { files: Vec::new(), at: vec![u64::MAX; elements], count: 0 };
        for (k, (path, bytes)) in files.iter().enumerate() {
            let mut twice = None;
            let at = &mut r.at;
            r.count += scan(bytes, kind, elements, &mut |e, offset| {
                if at[e] != u64::MAX {
                    twice = Some((e, files[(at[e] >> OFFSET_BITS) as usize].0.clone()));
                    return Err(String::new());
                }
                at[e] = (k as u64) << OFFSET_BITS | offset as u64;
                Ok(())
            })
            .map_err(|what| match &twice {
                Some((e, first)) => format!(
                    "texel {e}'s {} row is in both {} and {} (a duplicated shard)",
                    match kind {
                        Kind::Hemicube => "hemicube",
                        Kind::Emitters => "emitter",
                    },
                    first.display(),
                    path.display()
                ),
                None => format!("{} is corrupt ({what})", path.join(file(kind)).display()),
            })?;
        }
        r.files = files.into_iter().map(|(_, b)| std::sync::Arc::new(b)).collect();
        Ok(r)
    }

    /// Writes the record file of these records and `added`, in element order; `raw(e, len)` is
    /// an added element's encoded row as the pass kept it.
    fn write_with<'r>(
        &self,
        kind: Kind,
        elements: usize,
        added: &mut [Added],
        raw: &dyn Fn(usize, usize) -> Option<&'r [u8]>,
        out: &mut dyn std::io::Write,
    ) -> std::io::Result<()> {
        added.sort_unstable_by_key(|r| r.e);
        out.write_all(MAGIC)?;
        for w in [FORMAT, kind as u32, elements as u32, (self.count + added.len()) as u32] {
            out.write_all(&w.to_le_bytes())?;
        }
        let mut new = added.iter().peekable();
        for e in 0..elements {
            if let Some(a) = new.next_if(|a| a.e as usize == e) {
                let bytes = raw(e, a.len as usize)
                    .ok_or_else(|| std::io::Error::other(format!("the row of texel {e} was not kept")))?;
                let len = 8 + bytes.len() + a.tail.len();
                out.write_all(&(e as u32).to_le_bytes())?;
                out.write_all(&(len as u32).to_le_bytes())?;
                out.write_all(&a.entries.to_le_bytes())?;
                out.write_all(&a.len.to_le_bytes())?;
                out.write_all(bytes)?;
                out.write_all(&a.tail)?;
            } else if let Some(rec) = self.get(e) {
                out.write_all(&(e as u32).to_le_bytes())?;
                out.write_all(&(rec.len() as u32).to_le_bytes())?;
                out.write_all(rec)?;
            }
        }
        Ok(())
    }

    #[cfg(test)]
    fn file_with<'r>(
        &self,
        kind: Kind,
        elements: usize,
        added: &mut [Added],
        raw: &dyn Fn(usize, usize) -> Option<&'r [u8]>,
    ) -> Vec<u8> {
        let mut v = Vec::new();
        self.write_with(kind, elements, added, raw, &mut v).unwrap();
        v
    }
}

/// Reads a record file's header and walks its records, `found(element, where its record's length
/// starts)` for each, in element order; returns how many, or what is wrong.
fn scan(
    bytes: &[u8],
    kind: Kind,
    elements: usize,
    found: &mut dyn FnMut(usize, usize) -> Result<(), String>,
) -> Result<usize, String> {
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return Err("no header".into());
    }
    let word = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap_or_default());
    if word(8) != FORMAT || word(12) != kind as u32 || word(16) as usize != elements {
        return Err("its header does not match the manifest".into());
    }
    let count = word(20) as usize;
    let (mut i, mut last) = (HEADER, None);
    for _ in 0..count {
        if i + 8 > bytes.len() {
            return Err("a record runs past its end".into());
        }
        let e = word(i) as usize;
        let len = word(i + 4) as usize;
        if e >= elements || last.is_some_and(|l| e <= l) || i + 8 + len > bytes.len() {
            return Err("a record is out of order or runs past its end".into());
        }
        found(e, i + 4)?;
        last = Some(e);
        i += 8 + len;
    }
    if i != bytes.len() {
        return Err("bytes after its last record".into());
    }
    Ok(count)
}

/// Whether rows are read in place from this file (offsets within it fit the rows' 32 bits; a
/// larger file's rows are copied as they are read).
fn in_place(r: &Records) -> bool {
    r.files.iter().all(|f| f.len() <= u32::MAX as usize)
}

/// The rows a bake reads from its cache, and those it adds.
#[derive(Default)]
pub struct Memo {
    /// Hemicube records (read without a lock: every lookup of the pass goes through them).
    hemicube: Records,
    /// Emitter-row records.
    emitters: Records,
    /// Records cast by this bake (not in the cache it read).
    added_hemicube: std::sync::Mutex<Vec<Added>>,
    /// Emitter-row records cast by this bake.
    added_emitters: std::sync::Mutex<Vec<Added>>,
}

impl Memo {
    fn held(&self, kind: Kind) -> &Records {
        match kind {
            Kind::Hemicube => &self.hemicube,
            Kind::Emitters => &self.emitters,
        }
    }

    fn added(&self, kind: Kind) -> std::sync::MutexGuard<'_, Vec<Added>> {
        match kind {
            Kind::Hemicube => &self.added_hemicube,
            Kind::Emitters => &self.added_emitters,
        }
        .lock()
        .unwrap_or_else(|p| p.into_inner())
    }

    /// Records of `kind` the cache held.
    pub fn len(&self, kind: Kind) -> usize {
        self.held(kind).len()
    }

    /// Records of `kind` this bake added.
    pub fn added_len(&self, kind: Kind) -> usize {
        self.added(kind).len()
    }

    /// Lets go of the records this bake added (once the cache is written). The records read stay
    /// until the bake is done: they are read without a lock, and their files are the rows' own
    /// buffers; what they add is their index, 8 bytes a texel and kind.
    pub fn release(&self) {
        for l in [&self.added_hemicube, &self.added_emitters] {
            *l.lock().unwrap_or_else(|p| p.into_inner()) = Vec::new();
        }
    }
}

impl RowMemo for Memo {
    fn record(&self, kind: Kind, e: usize) -> Option<&[u8]> {
        self.held(kind).get(e)
    }

    fn files(&self, kind: Kind) -> Vec<std::sync::Arc<Vec<u8>>> {
        let r = self.held(kind);
        if !r.is_empty() && in_place(r) {
            r.files.clone()
        } else {
            Vec::new()
        }
    }

    fn row_at(&self, kind: Kind, e: usize) -> Option<(u32, u32)> {
        let r = self.held(kind);
        r.row_at(e).filter(|_| in_place(r))
    }

    fn has(&self, kind: Kind, e: usize) -> bool {
        self.held(kind).has(e)
    }

    fn add(&self, kind: Kind, added: Added) {
        self.added(kind).push(added);
    }
}

/// The unwrap and the texels made ready for the gather (relocated, patches split by visibility,
/// covered ones marked): geometry alone decides them. Their reflectance, emission and
/// transmittance are the bake's own, read off its materials where the texels' samples say
/// ([`crate::raster::resample`]).
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Geometry {
    /// Lightmap UVs and atlases.
    pub unwrap: crate::unwrap::Unwrap,
    /// Elements and patches as the form-factor pass reads them.
    pub texels: crate::raster::Texels,
}

/// What a bake found in its cache.
pub struct Opened {
    /// "hit", "miss" or "off".
    pub state: &'static str,
    /// Why, in one line.
    pub why: String,
    /// The cache's rows (empty on a miss).
    pub memo: Memo,
    /// The cache's unwrap and prepared texels (taken by the bake on a hit).
    pub geometry: Option<Geometry>,
    /// The cache's folder, where it was read (files with nothing added are linked from it).
    pub dir: Option<PathBuf>,
    /// Interpolation's estimate of the last bake, under the judged light it was made for
    /// ([`crate::shard::lighting`]).
    pub estimate: Option<(String, crate::formfactor::Estimated)>,
    files: Vec<FileEntry>,
}

impl Opened {
    /// No cache.
    pub fn off(why: &str) -> Opened {
        Opened {
            state: "off",
            why: why.into(),
            memo: Memo::default(),
            geometry: None,
            dir: None,
            estimate: None,
            files: Vec::new(),
        }
    }

    /// A miss, saying why.
    pub fn miss(why: String) -> Opened {
        Opened { state: "miss", ..Opened::off(&why) }
    }

    /// The same, with `geometry` for the bake to take in place of its unwrap.
    pub fn with_geometry(self, geometry: Option<Geometry>) -> Opened {
        Opened { geometry, ..self }
    }
}

const GEOMETRY: &str = "geometry.bin";

/// Interpolation's estimate and the judged light it was made for ([`Opened::estimate`]).
const ESTIMATE: &str = "estimate.bin";

/// Reads the cache in `dir` for a bake with `key`; a missing, stale, foreign, truncated or corrupt
/// one is a miss saying why.
pub fn open(dir: &Path, key: &Key, input: &Path) -> Opened {
    match read(dir, key, input) {
        Ok((memo, geometry, estimate, files)) => {
            let why = format!(
                "the unwrap, {} texels, {} hemicube and {} emitter row(s) read from {}",
                geometry.texels.elements.len(),
                memo.len(Kind::Hemicube),
                memo.len(Kind::Emitters),
                dir.display()
            );
            Opened { state: "hit", why, memo, geometry: Some(geometry), dir: Some(dir.to_path_buf()), estimate, files }
        }
        // A cache that is there but cannot be used is rebuilt; the messages say what was wrong.
        Err(why) if dir.join("manifest.json").exists() => Opened::miss(format!("{why}; rebuilt")),
        Err(why) => Opened::miss(why),
    }
}

/// The plan's line for the cache: what a bake will reuse, or why it will build it.
pub fn plan_effect(state: &str, why: &str, dir: &Path) -> crate::plan::Effect {
    let reason = match state {
        "hit" => format!(
            "reuse: {why} (a bake of the same geometry and unwrap and form-factor settings); direct light, the rows a new light asks for, and the solve run"
        ),
        "miss" => format!("build: {why}; the unwrap, the texels and every row cast are kept in {} for the next bake", dir.display()),
        _ => format!("off: {why}"),
    };
    crate::plan::Effect { name: "cache", on: state != "off", reason }
}

/// What [`open`] would find, from the manifest alone (for `--plan`): `Ok` with what it holds where
/// the key matches.
pub fn peek(dir: &Path, key: &Key, input: &Path) -> Result<String, String> {
    let m = manifest(dir, key, input)?;
    let records = |name: &str| m.files.iter().find(|f| f.name == name).map_or(0, |f| f.records);
    Ok(format!(
        "the unwrap, {} texels, {} hemicube and {} emitter row(s) in {}",
        m.elements,
        records(file(Kind::Hemicube)),
        records(file(Kind::Emitters)),
        dir.display()
    ))
}

/// The manifest in `dir`, where it is of this format and `key`.
fn manifest(dir: &Path, key: &Key, input: &Path) -> Result<Manifest, String> {
    let path = dir.join("manifest.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(format!("no cache in {} yet", dir.display())),
        Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
    };
    let m: Manifest = serde_json::from_str(&text).map_err(|e| format!("{} is corrupt ({e})", path.display()))?;
    if m.format != FORMAT {
        return Err(format!("the cache is of format {} (this build reads {FORMAT})", m.format));
    }
    if m.key.geometry != key.geometry && m.input != input.display().to_string() {
        return Err(format!("the cache was made for another scene ({})", m.input));
    }
    let changed: Vec<&str> = [
        (m.key.geometry != key.geometry, "geometry"),
        (m.key.surfaces != key.surfaces, "alpha masks, transmittance or which surfaces emit"),
        (m.key.settings != key.settings, "unwrap or form-factor settings"),
    ]
    .into_iter()
    .filter_map(|(c, what)| c.then_some(what))
    .collect();
    if !changed.is_empty() {
        return Err(format!("stale: the {} changed since it was made", changed.join(" and the ")));
    }
    Ok(m)
}

/// A file of the cache, its size and checksum checked against the manifest's.
fn checked(dir: &Path, f: &FileEntry) -> Result<Vec<u8>, String> {
    let p = dir.join(&f.name);
    let bytes = std::fs::read(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    if (bytes.len() as u64) < f.bytes {
        return Err(format!("{} is truncated ({} of {} bytes)", p.display(), bytes.len(), f.bytes));
    }
    if bytes.len() as u64 != f.bytes || blake3::hash(&bytes).to_hex().as_str() != f.blake3 {
        return Err(format!("{} is corrupt (its checksum does not match)", p.display()));
    }
    Ok(bytes)
}

/// What [`read`] reads: the rows, the geometry, interpolation's estimate, the files.
type Read = (Memo, Geometry, Option<(String, crate::formfactor::Estimated)>, Vec<FileEntry>);

fn read(dir: &Path, key: &Key, input: &Path) -> Result<Read, String> {
    let m = manifest(dir, key, input)?;
    let path = dir.join("manifest.json");
    let g = m.files.iter().find(|f| f.name == GEOMETRY).ok_or(format!("{} lists no {GEOMETRY}", path.display()))?;
    let elements = m.elements as usize;
    // The geometry is decoded while the rows are read and checked.
    let (geometry, rest) = rayon::join(
        || -> Result<Geometry, String> {
            postcard::from_bytes(&checked(dir, g)?)
                .map_err(|e| format!("{} is corrupt ({e})", dir.join(GEOMETRY).display()))
        },
        || -> Result<(Memo, Option<(String, crate::formfactor::Estimated)>), String> {
            let mut memo = Memo::default();
            for kind in [Kind::Hemicube, Kind::Emitters] {
                let Some(f) = m.files.iter().find(|f| f.name == file(kind)) else { continue };
                let r = Records::parse(checked(dir, f)?, kind, elements)?;
                match kind {
                    Kind::Hemicube => memo.hemicube = r,
                    Kind::Emitters => memo.emitters = r,
                }
            }
            let estimate = match m.files.iter().find(|f| f.name == ESTIMATE) {
                Some(f) => Some(
                    postcard::from_bytes(&checked(dir, f)?)
                        .map_err(|e| format!("{} is corrupt ({e})", dir.join(ESTIMATE).display()))?,
                ),
                None => None,
            };
            Ok((memo, estimate))
        },
    );
    let geometry = geometry?;
    if geometry.texels.elements.len() != elements {
        return Err(format!(
            "{} is corrupt (it holds {} texels, the manifest {elements})",
            dir.join(GEOMETRY).display(),
            geometry.texels.elements.len()
        ));
    }
    let (memo, estimate) = rest?;
    Ok((memo, geometry, estimate, m.files))
}

/// The shards of a split bake as read and checked ([`read_shards`]).
pub struct Shards {
    /// Their rows, as one cache's (a hit), with the geometry.
    pub opened: Opened,
    /// Shards per round.
    pub count: u32,
    /// Rounds read.
    pub rounds: u32,
    /// What every shard was cast under ([`ShardInfo::lighting`]); none where no shard was read.
    pub lighting: Option<(String, String)>,
}

/// `round-R.shard-I-of-N`: a shard's folder.
pub fn shard_name(round: u32, index: u32, count: u32) -> String {
    format!("round-{round}.shard-{index}-of-{count}")
}

/// The folder of the split bake's unwrap and prepared texels (written by `bake --shard-prepare`, or
/// else by round 0's first shard).
pub const SHARD_GEOMETRY: &str = "geometry";

fn parse_shard_name(name: &str) -> Option<(u32, u32, u32)> {
    let rest = name.strip_prefix("round-")?;
    let (r, rest) = rest.split_once(".shard-")?;
    let (i, n) = rest.split_once("-of-")?;
    Some((r.parse().ok()?, i.parse().ok()?, n.parse().ok()?))
}

/// The split bake's unwrap and prepared texels in `dir` (`bake --shard-prepare`'s, or round 0's
/// first shard's), checked against `key` and its checksum; `None` where there are none.
pub fn read_geometry(dir: &Path, key: &Key, input: &Path) -> Result<Option<Geometry>, String> {
    let gdir = dir.join(SHARD_GEOMETRY);
    if !gdir.join("manifest.json").exists() {
        return Ok(None);
    }
    let gm = manifest(&gdir, key, input).map_err(|m| format!("{}: {m}", gdir.display()))?;
    let g = gm.files.iter().find(|f| f.name == GEOMETRY).ok_or(format!("{} lists no {GEOMETRY}", gdir.display()))?;
    let geometry = postcard::from_bytes(&checked(&gdir, g)?)
        .map_err(|e| format!("{} is corrupt ({e})", gdir.join(GEOMETRY).display()))?;
    Ok(Some(geometry))
}

/// Reads the split bake's shards in `dir` for a bake with `key`: its geometry and every shard of
/// the rounds before `upto` (a shard of round `upto`), or of every round there is (the merge),
/// `count` to a round (or as many as the shards say). A missing, duplicated, foreign, stale or
/// corrupt shard is an error naming it.
pub fn read_shards(
    dir: &Path,
    key: &Key,
    input: &Path,
    count: Option<u32>,
    upto: Option<u32>,
) -> Result<Shards, String> {
    let geometry = read_geometry(dir, key, input)?
        .ok_or(format!("{} is missing (bake --shard-prepare writes it)", dir.join(SHARD_GEOMETRY).display()))?;
    let elements = geometry.texels.elements.len();
    let mut found: Vec<(u32, u32, u32, PathBuf)> = Vec::new();
    let listing = std::fs::read_dir(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    for entry in listing.flatten() {
        let name = entry.file_name().to_string_lossy().to_string();
        if let Some((r, i, n)) = parse_shard_name(&name) {
            found.push((r, i, n, entry.path()));
        }
    }
    found.sort();
    let count = match count {
        Some(c) => c,
        None => found.first().map_or(1, |f| f.2),
    };
    let rounds = match upto {
        Some(u) => u,
        None => found.iter().map(|f| f.0 + 1).max().unwrap_or(0),
    };
    if let Some(other) = found.iter().find(|f| f.2 != count && f.0 < rounds) {
        return Err(format!(
            "{} is of a {}-way split, the bake {count}-way: shards of two splits are mixed in {}",
            other.3.display(),
            other.2,
            dir.display()
        ));
    }
    let mut lighting: Option<(String, String)> = None;
    let mut files: [Vec<(PathBuf, Vec<u8>)>; 2] = [Vec::new(), Vec::new()];
    for r in 0..rounds {
        for i in 1..=count {
            let path = dir.join(shard_name(r, i, count));
            let name = path.display().to_string();
            if !path.join("manifest.json").exists() {
                return Err(format!("{name} is missing: run round {r}'s shard {i} of {count}"));
            }
            let m = manifest(&path, key, input).map_err(|m| format!("{name}: {m}"))?;
            match &m.shard {
                Some(s) if (s.round, s.index, s.count) == (r, i, count) => {}
                Some(s) => {
                    return Err(format!(
                        "{name} says it is round {}'s shard {} of {} (a copied or renamed shard)",
                        s.round, s.index, s.count
                    ))
                }
                None => return Err(format!("{name} is not a shard (its manifest says no round)")),
            }
            let info = m.shard.as_ref().expect("checked above");
            if m.elements as usize != elements {
                return Err(format!("{name} is of {} texels, the geometry {elements}", m.elements));
            }
            match &lighting {
                Some((l, first)) if *l != info.lighting => {
                    return Err(format!("{name} was cast under other light or interpolation than {first}"))
                }
                Some(_) => {}
                None => lighting = Some((info.lighting.clone(), name.clone())),
            }
            for (k, kind) in [Kind::Hemicube, Kind::Emitters].into_iter().enumerate() {
                let Some(f) = m.files.iter().find(|f| f.name == file(kind)) else { continue };
                files[k].push((path.clone(), checked(&path, f)?));
            }
        }
    }
    let mut memo = Memo::default();
    for (k, kind) in [Kind::Hemicube, Kind::Emitters].into_iter().enumerate() {
        let union = Records::union(kind, elements, std::mem::take(&mut files[k]))?;
        match kind {
            Kind::Hemicube => memo.hemicube = union,
            Kind::Emitters => memo.emitters = union,
        }
    }
    let why = format!(
        "{rounds} round(s) of {count} shard(s) read from {}: {} hemicube and {} emitter row(s)",
        dir.display(),
        memo.len(Kind::Hemicube),
        memo.len(Kind::Emitters)
    );
    let opened =
        Opened { state: "hit", why, memo, geometry: Some(geometry), dir: None, estimate: None, files: Vec::new() };
    Ok(Shards { opened, count, rounds, lighting })
}

/// A writer that counts and hashes what goes through it.
struct Hashed<W: std::io::Write> {
    w: W,
    h: blake3::Hasher,
    n: u64,
}

impl<W: std::io::Write> std::io::Write for Hashed<W> {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let k = self.w.write(b)?;
        self.h.update(&b[..k]);
        self.n += k as u64;
        Ok(k)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

/// The cache being written, file by file, into a folder of its own (moved into place with the
/// output); the manifest, written last, makes it whole.
pub struct Writer {
    dir: PathBuf,
    files: Vec<FileEntry>,
    shard: Option<ShardInfo>,
}

impl Writer {
    /// Starts an empty cache in `dir` (what was there is removed).
    pub fn new(dir: &Path) -> Result<Writer, String> {
        let _ = std::fs::remove_dir_all(dir);
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        Ok(Writer { dir: dir.to_path_buf(), files: Vec::new(), shard: None })
    }

    /// The folder it writes.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Streams a file through `fill`; returns its entry.
    fn file(
        &mut self,
        name: &str,
        records: u64,
        elements: usize,
        fill: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
    ) -> Result<(), String> {
        let path = self.dir.join(name);
        let err = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
        let f = std::fs::File::create(&path).map_err(err)?;
        let mut w = Hashed { w: std::io::BufWriter::new(f), h: blake3::Hasher::new(), n: 0 };
        fill(&mut w).map_err(err)?;
        std::io::Write::flush(&mut w).map_err(err)?;
        let last = elements.saturating_sub(1) as u64;
        let blake3 = w.h.finalize().to_hex().to_string();
        self.files.push(FileEntry { name: name.into(), bytes: w.n, records, first: 0, last, blake3 });
        Ok(())
    }

    /// A shard's rows: those this bake added alone (`raw` as for [`Writer::rows`]), each file
    /// noting the elements it spans; the manifest, written by [`Writer::finish`], says `info`.
    pub fn shard_rows<'r>(
        &mut self,
        memo: &Memo,
        elements: usize,
        raw: &dyn Fn(Kind, usize, usize) -> Option<&'r [u8]>,
        info: ShardInfo,
    ) -> Result<(), String> {
        for kind in [Kind::Hemicube, Kind::Emitters] {
            let mut added = std::mem::take(&mut *memo.added(kind));
            added.sort_unstable_by_key(|a| a.e);
            let span = (added.first().map_or(0, |a| a.e as u64), added.last().map_or(0, |a| a.e as u64));
            let records = added.len() as u64;
            let raw = |e: usize, len: usize| raw(kind, e, len);
            self.file(file(kind), records, elements, |w| {
                Records::default().write_with(kind, elements, &mut added, &raw, w)
            })?;
            if let Some(f) = self.files.last_mut() {
                (f.first, f.last) = span;
            }
        }
        self.shard = Some(info);
        Ok(())
    }

    /// Links `name` from the cache that was read, where nothing in it changed; false where it
    /// cannot be.
    fn link(&mut self, opened: &Opened, name: &str) -> bool {
        let (Some(from), Some(entry)) = (&opened.dir, opened.files.iter().find(|f| f.name == name)) else {
            return false;
        };
        let (src, dst) = (from.join(name), self.dir.join(name));
        if std::fs::hard_link(&src, &dst).is_ok() || std::fs::copy(&src, &dst).is_ok() {
            self.files.push(entry.clone());
            return true;
        }
        false
    }

    /// The unwrap and the prepared texels: linked from the cache read on a hit, written otherwise.
    pub fn geometry(
        &mut self,
        opened: &Opened,
        unwrap: &crate::unwrap::Unwrap,
        texels: &crate::raster::Texels,
    ) -> Result<(), String> {
        if opened.state == "hit" && self.link(opened, GEOMETRY) {
            return Ok(());
        }
        #[derive(serde::Serialize)]
        struct GeometryRef<'a> {
            unwrap: &'a crate::unwrap::Unwrap,
            texels: &'a crate::raster::Texels,
        }
        let n = texels.elements.len();
        self.file(GEOMETRY, n as u64, n, |w| {
            postcard::to_io(&GeometryRef { unwrap, texels }, w).map(|_| ()).map_err(std::io::Error::other)
        })
    }

    /// The rows read and those this bake added (`raw(kind, e, len)`: an added row's encoding as
    /// the pass kept it); a file with nothing added is linked.
    pub fn rows<'r>(
        &mut self,
        opened: &Opened,
        elements: usize,
        raw: &dyn Fn(Kind, usize, usize) -> Option<&'r [u8]>,
    ) -> Result<(), String> {
        let memo = &opened.memo;
        for kind in [Kind::Hemicube, Kind::Emitters] {
            let mut added = std::mem::take(&mut *memo.added(kind));
            let old = memo.held(kind);
            if old.is_empty() && added.is_empty() {
                continue;
            }
            if added.is_empty() && opened.state == "hit" && self.link(opened, file(kind)) {
                continue;
            }
            let records = (old.len() + added.len()) as u64;
            let raw = |e: usize, len: usize| raw(kind, e, len);
            self.file(file(kind), records, elements, |w| old.write_with(kind, elements, &mut added, &raw, w))?;
        }
        Ok(())
    }

    /// Interpolation's estimate under the judged light `lighting`: linked from the cache read
    /// where it is the one that was read, written otherwise.
    pub fn estimate(
        &mut self,
        opened: &Opened,
        lighting: &str,
        estimated: &crate::formfactor::Estimated,
        elements: usize,
    ) -> Result<(), String> {
        if opened.estimate.as_ref().is_some_and(|(l, e)| l == lighting && e == estimated) && self.link(opened, ESTIMATE)
        {
            return Ok(());
        }
        self.file(ESTIMATE, 1, elements, |w| {
            postcard::to_io(&(lighting, estimated), w).map(|_| ()).map_err(std::io::Error::other)
        })
    }

    /// Writes the manifest; returns the cache's bytes.
    pub fn finish(self, key: &Key, input: &Path, elements: usize) -> Result<u64, String> {
        let m = Manifest {
            format: FORMAT,
            version: env!("CARGO_PKG_VERSION").into(),
            input: input.display().to_string(),
            key: key.clone(),
            elements: elements as u64,
            files: self.files,
            shard: self.shard,
        };
        let text = serde_json::to_string_pretty(&m).map_err(|e| e.to_string())?;
        std::fs::write(self.dir.join("manifest.json"), &text)
            .map_err(|e| format!("cannot write the cache's manifest: {e}"))?;
        Ok(m.files.iter().map(|f| f.bytes).sum::<u64>() + text.len() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_read_back_bit_for_bit_and_files_merge_in_element_order() {
        let seen = Seen {
            escaped: 0.1,
            lost: 1.0 / 3.0,
            sky: DVec3::new(1e-300, 2.0, f64::MIN_POSITIVE),
            sampled: 0.25,
            escaped_through: DVec3::splat(0.7),
            lost_through: DVec3::new(0.0, -0.0, 5.0),
            ..Seen::default()
        };
        let tinted = [(3u32, DVec3::new(0.1, 0.2, 0.3)), (9, DVec3::splat(1.0 / 7.0))];
        let rec = hemicube_record(&[1, 2, 3], 2, &seen, &tinted);
        let (b, n, s, t) = read_hemicube(&rec);
        assert_eq!((b, n, &t[..]), (&[1u8, 2, 3][..], 2, &tinted[..]));
        assert_eq!(format!("{s:?}"), format!("{seen:?}"));
        assert_eq!(s.lost_through.y.to_bits(), (-0.0f64).to_bits());
        let rec = emitter_record(&[7], 1, u64::MAX - 5, &[]);
        assert_eq!(read_emitter(&rec), (&[7u8][..], 1, u64::MAX - 5, Vec::new()));

        let rows: [&[u8]; 5] = [&[7], &[], &[], &[9, 9], &[8, 8, 8]];
        let raw = |e: usize, len: usize| Some(&rows[e][..len]);
        let added =
            |e: u32| Added { e, entries: 1, len: rows[e as usize].len() as u32, tail: Box::from(&[e as u8][..]) };
        let old =
            Records::parse(Records::default().file_with(Kind::Hemicube, 5, &mut [added(3)], &raw), Kind::Hemicube, 5)
                .unwrap();
        let file = old.file_with(Kind::Hemicube, 5, &mut [added(4), added(0)], &raw);
        let r = Records::parse(file.clone(), Kind::Hemicube, 5).unwrap();
        // Each record: entry count, row length, the row, the tail.
        let rec = |e: u8, row: &[u8]| [&[1u8, 0, 0, 0], &[row.len() as u8, 0, 0, 0][..], row, &[e]].concat();
        assert_eq!((r.len(), r.get(1), r.get(2)), (3, None, None));
        assert_eq!(r.get(0), Some(&rec(0, &[7])[..]));
        assert_eq!(r.get(3), Some(&rec(3, &[9, 9])[..]));
        assert_eq!(r.get(4), Some(&rec(4, &[8, 8, 8])[..]));
        // A cut file and a foreign header are refused.
        assert!(Records::parse(file[..file.len() - 1].to_vec(), Kind::Hemicube, 5).is_err());
        assert!(Records::parse(file.clone(), Kind::Emitters, 5).is_err());
        assert!(Records::parse(file, Kind::Hemicube, 6).is_err());
    }
}
