//! A bake split across machines: shards cast the form-factor rows by texel range, a merge solves.
//!
//! The form-factor pass is independent per texel, so it splits with no communication but one:
//! with interpolation (see [`crate::formfactor::Interpolate`]) which texels cast depends on
//! rows cast before. The first lattice's corners cast first; an estimate over *all* their rows
//! judges every interpolation cell, and the cells that fail have their midpoints cast next, judged
//! in turn, down to the finest cells and the leftovers. Those are the pass's **rounds**
//! ([`crate::formfactor::max_rounds`]: 4 on a level at the default preset, 3 on a box, 1 without
//! interpolation). A round's texels are known once every row before it is, and not sooner; a
//! shard deciding them from its own range alone would cast other texels than a local bake and
//! lose byte identity (a cell's estimate reads the whole scene's light).
//!
//! So a split bake runs round by round, each round an array of shards and each shard a process of
//! its own (a job array's task):
//!
//! 0. `bake IN --out OUT --shard-prepare` does the deterministic front half once (load, unwrap,
//!    texels, BVH and the texels' preparation for the gather) and writes `OUT/shards/geometry/`.
//! 1. `bake IN --out OUT --shard I/N --round R` reads that geometry (without the prepare job,
//!    round 0's shards unwrap, the same bytes on every machine, and shard 1 writes it; a geometry
//!    of another scene or settings is an error naming it), reads every row
//!    of rounds 0..R from `OUT/shards/`, replays the pass's decisions up to round R exactly as a
//!    local bake makes them, and casts its share of round R's texels: the round's list (in
//!    element order) cut in N runs of equal count, run I. The rows to the sampled emitters are
//!    cast in round 0, by element range. It writes `OUT/shards/round-R.shard-I-of-N/` and stops.
//!    A round past the pass's last (a scene that needed fewer) casts nothing.
//! 2. `bake IN --out OUT --merge` reads every round's shards, checks that each round has all N,
//!    that they agree with each other and with the input, replays the pass (casting nothing: a
//!    row no shard holds is an error), solves and writes the usual output, with the bake cache of
//!    all the rows in `OUT/.cache/`. The output replaces `OUT` whole, shards included: the cache
//!    holds their rows.
//!
//! A shard's folder is a bake cache's (see [`crate::cache`]): `manifest.json` (format, version,
//! input, the cache key, the element count, each file's bytes, records, element span and BLAKE3
//! checksum, and the shard's round, index, count, the round's texel count, its share, and the
//! [`lighting`] hash) and the record files `hemicube.rows` / `emitters.rows` holding only the rows
//! it cast. `OUT/shards/geometry/` holds the unwrap and prepared texels (`geometry.bin`). Every
//! folder is written beside its place and renamed into it ([`write()`], [`write_prepared`]): a shard
//! killed half way leaves nothing that is read, and is simply run again.
//!
//! What is checked, each a one-line error naming the shard, with nothing written: a round's shard
//! missing (`OUT/shards/round-1.shard-3-of-4 is missing`), a folder of another split mixed in
//! (`…-of-3` among `…-of-4`), a renamed or copied shard (its manifest says another round or
//! index), a texel's row in two shards, a shard of another scene or of other geometry or settings
//! (the cache key), cast under other light or interpolation (the lighting hash), a
//! truncated or corrupt file (size and checksum). Since every decision is replayed from the
//! same rows by the same code, the merged output is the bytes of a local bake (the tests check it
//! for 1, 3 and 4 shards).

use crate::cache::{Key, Memo, ShardInfo, Writer};
use crate::formfactor::memo::Kind;
use crate::formfactor::{Rows, Stopped};
use crate::raster::Texels;
use crate::report::Timings;
use crate::unwrap::Unwrap;
use std::path::{Path, PathBuf};

/// The folder of an output that holds its shards.
pub const DIR: &str = "shards";

/// The hash of what decides which texels cast a hemicube beyond the cache key: interpolation's
/// settings and the light it judges by ([`crate::formfactor::judged`]: each source's first bounce
/// at [`crate::formfactor::JUDGED_REFLECTANCE`], materials' reflectance does not decide, the
/// channels' mean over the brightest source's), and how this build judges (the judged reflectance,
/// the estimate's sweeps, the version). Every shard of a bake and its merge must agree on it, and
/// the bake cache's estimate serves a bake of the same.
pub fn lighting(j: &crate::formfactor::Judged, settings: &crate::settings::Settings, level: bool) -> String {
    let mut h = blake3::Hasher::new();
    h.update(b"lighting");
    // How this build judges (an estimate made by another rule must not be read).
    h.update(&crate::formfactor::JUDGED_REFLECTANCE.to_le_bytes());
    h.update(&(crate::formfactor::ESTIMATE_SWEEPS as u32).to_le_bytes());
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    let i = settings.interpolation_for(level);
    h.update(&i.spread.to_le_bytes());
    h.update(&i.stride.to_le_bytes());
    h.update(bytemuck::cast_slice(&[j.sky.x, j.map_scale]));
    for b0 in &j.b0 {
        h.update(&b0.x.to_le_bytes());
    }
    h.finalize().to_hex().to_string()
}

/// What a shard run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ShardReport {
    /// The shard's folder.
    pub dir: PathBuf,
    /// Its round, index and count.
    pub round: u32,
    /// Which shard (from 1).
    pub index: u32,
    /// Of how many.
    pub count: u32,
    /// Texels of the round, all shards together.
    pub of: usize,
    /// Hemicubes this shard cast.
    pub cast: usize,
    /// Rows to the sampled emitters this shard cast.
    pub emitter_rows: usize,
    /// Bytes of its folder.
    pub bytes: u64,
    /// Rounds the pass ran before stopping (fewer than `round` + 1: nothing was left to cast).
    pub rounds: u32,
    /// Seconds per stage.
    pub timings: Timings,
    /// Peak memory (MiB), where known.
    pub peak_memory_mib: Option<f64>,
}

/// Where and for what a shard writes.
pub struct Written<'a> {
    /// `OUT/shards`.
    pub dir: &'a Path,
    /// The cache key of the scene and settings.
    pub key: &'a Key,
    /// The input.
    pub input: &'a Path,
    /// [`lighting`].
    pub lighting: &'a str,
    /// The unwrap and prepared texels (round 0's shard 1 writes them, unless the prepare job did).
    pub geometry: Option<(&'a Unwrap, &'a Texels)>,
    /// Which shard (from 1).
    pub index: u32,
    /// Of how many.
    pub count: u32,
}

/// Writes a shard's rows (those `memo` added) into `dir/round-R.shard-I-of-N/`, each folder
/// written beside it and renamed into place, so a shard is there whole or not at all.
pub fn write(
    out: &Written,
    memo: &Memo,
    rows: &Rows,
    stopped: &Stopped,
    timings: &Timings,
) -> Result<ShardReport, String> {
    let (round, index, count) = (stopped.round, out.index, out.count);
    let elements = rows.escaped.len();
    let (cast, emitter_rows) = (memo.added_len(Kind::Hemicube), memo.added_len(Kind::Emitters));
    let mut bytes = 0;
    if let (Some(geometry), 1) = (out.geometry, index) {
        bytes += write_geometry(out.dir, (out.key, out.input), geometry)?;
    }
    let name = crate::cache::shard_name(round, index, count);
    let info = ShardInfo {
        round,
        index,
        count,
        of: stopped.of as u64,
        cast: stopped.share.len() as u64,
        lighting: out.lighting.to_string(),
    };
    let mut w = Writer::new(&tmp(out.dir, &name))?;
    w.shard_rows(memo, elements, &|kind, e, len| rows.raw(kind, e, len), info)?;
    bytes += place(w, out.dir, (out.key, out.input), elements, &name)?;
    Ok(ShardReport {
        dir: out.dir.join(&name),
        round,
        index,
        count,
        of: stopped.of,
        cast,
        emitter_rows,
        bytes,
        rounds: stopped.rounds,
        timings: timings.clone(),
        peak_memory_mib: crate::memory::peak_memory_mib(),
    })
}

/// What the prepare job (`bake --shard-prepare`) wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PrepareReport {
    /// `OUT/shards/geometry`.
    pub dir: PathBuf,
    /// Texels of the bake.
    pub elements: usize,
    /// Bytes of the folder.
    pub bytes: u64,
    /// Seconds per stage.
    pub timings: Timings,
    /// Peak memory (MiB), where known.
    pub peak_memory_mib: Option<f64>,
}

/// The prepare job's end: the unwrap and prepared texels written into `dir/geometry/` (beside it,
/// then renamed into place) for every shard and the merge to read instead of unwrapping.
pub fn write_prepared(
    dir: &Path,
    (key, input): (&Key, &Path),
    geometry: (&Unwrap, &Texels),
    timings: &Timings,
) -> Result<PrepareReport, String> {
    let bytes = write_geometry(dir, (key, input), geometry)?;
    Ok(PrepareReport {
        dir: dir.join(crate::cache::SHARD_GEOMETRY),
        elements: geometry.1.elements.len(),
        bytes,
        timings: timings.clone(),
        peak_memory_mib: crate::memory::peak_memory_mib(),
    })
}

/// Writes `dir/geometry/` whole; returns its bytes.
fn write_geometry(
    dir: &Path,
    (key, input): (&Key, &Path),
    (unwrap, texels): (&Unwrap, &Texels),
) -> Result<u64, String> {
    let name = crate::cache::SHARD_GEOMETRY;
    let mut w = Writer::new(&tmp(dir, name))?;
    w.geometry(&crate::cache::Opened::miss(String::new()), unwrap, texels)?;
    place(w, dir, (key, input), texels.elements.len(), name)
}

/// `.NAME.tmp-PID` in `dir`.
fn tmp(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Finishes `w` (its manifest) and renames its folder to `dir/name`, replacing one there.
fn place(w: Writer, dir: &Path, (key, input): (&Key, &Path), elements: usize, name: &str) -> Result<u64, String> {
    let from = w.dir().to_path_buf();
    let bytes = w.finish(key, input, elements)?;
    let to = dir.join(name);
    let _ = std::fs::remove_dir_all(&to);
    std::fs::rename(&from, &to).map_err(|e| format!("cannot move {} into place: {e}", to.display()))?;
    Ok(bytes)
}
