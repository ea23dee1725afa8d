//! The bake cache and a split bake's shards, for one bake: where they are read and written, what
//! the pass reads from them, and what it hands back to be kept.

use super::output::{absolute, swap_into_place, tidy_after_killed_bakes, Folder};
use super::stages::Pass;
use super::{Clock, Lap};
use crate::cache::{self, Location};
use crate::error::Error;
use crate::formfactor::{self, Rows};
use crate::raster::Texels;
use crate::scene::Scene;
use crate::settings::Settings;
use crate::unwrap::Unwrap;
use std::path::{Path, PathBuf};

/// Where a bake reads its cache and where it writes the next one (a folder of its own, moved into
/// place by the caller).
pub struct CacheIo {
    /// The cache to read.
    pub read: PathBuf,
    /// Where the new cache is written.
    pub write: PathBuf,
}

/// Where a bake into `folder` reads its cache and writes the next one: read from the output
/// folder (or `--cache DIR`) and written into the new one as the bake goes (or beside DIR), moved
/// into place with it.
pub(super) fn io(settings: &Settings, folder: &Folder) -> Option<CacheIo> {
    match &settings.cache {
        Location::Beside => Some(CacheIo { read: folder.out_abs.join(".cache"), write: folder.tmp.join(".cache") }),
        Location::Dir(d) => {
            let d = absolute(d);
            if let (Some(p), Some(n)) = (d.parent(), d.file_name()) {
                tidy_after_killed_bakes(p, &n.to_string_lossy(), &d);
            }
            Some(CacheIo { read: d.clone(), write: sibling(&d, "tmp") })
        }
        Location::Off => None,
    }
}

/// A bake in memory's cache: only `--cache DIR` (there is no output folder to keep one in), and
/// the folder it is moved into.
pub(super) fn own_cache(settings: &Settings) -> Option<(CacheIo, PathBuf)> {
    let Location::Dir(dir) = &settings.cache else { return None };
    let dir = absolute(dir);
    Some((CacheIo { read: dir.clone(), write: sibling(&dir, "tmp") }, dir))
}

/// The cache a bake reads and writes: a split bake's shards, or the bake cache, or none.
pub(super) fn open(
    scene: &Scene,
    input: &Path,
    settings: &Settings,
    io: Option<&CacheIo>,
    shards: Option<&Path>,
) -> Result<Option<CacheState>, Error> {
    match (settings.split, shards) {
        (Some(split), Some(dir)) => Ok(Some(open_shards(scene, input, settings, split, dir, io)?)),
        _ => open_cache(scene, input, settings, io),
    }
}

/// The cache's writer, which the pass's rows go into; where no gather runs, nothing is kept and
/// the cache is turned off.
pub(super) fn writer_for_the_pass(cache: Option<&mut CacheState>, gather: bool) -> Option<cache::Writer> {
    let c = cache?;
    if !gather {
        c.turn_off("no hemicube gather runs (see the plan): there are no form factors to keep");
    }
    c.writer.take()
}

/// A shard's rows written into the split bake's folder, where this run is a shard that stopped
/// after its round; `None` for any other bake, which goes on to the solve.
pub(super) fn write_shard(
    pass: &Pass,
    shards: Option<&Path>,
    cache: Option<&CacheState>,
    settings: &Settings,
    (unwrap, texels): (&Unwrap, &Texels),
    input: &Path,
    clock: &mut Clock,
) -> Result<Option<crate::shard::ShardReport>, Error> {
    let (Some(stopped), Some(dir), Some(c), Some(formfactor::Split::Shard { index, count, .. })) =
        (&pass.stopped, shards, cache, settings.split)
    else {
        return Ok(None);
    };
    let geometry = (stopped.round == 0 && !c.prepared).then_some((unwrap, texels));
    let out = crate::shard::Written { dir, key: &c.key, input, lighting: &pass.lighting, geometry, index, count };
    clock.lap(Lap::FormFactors);
    crate::shard::write(&out, &c.opened.memo, &pass.rows, stopped, &clock.timings)
        .map(Some)
        .map_err(|m| super::output::out_err(dir, m))
}

/// The prepare job's geometry written into the split bake's folder, where this run is the prepare
/// job (`bake --shard-prepare`); `None` for any other bake, which goes on to the pass.
pub(super) fn write_prepared(
    settings: &Settings,
    shards: Option<&Path>,
    cache: Option<&CacheState>,
    geometry: (&Unwrap, &Texels),
    input: &Path,
    clock: &Clock,
) -> Result<Option<crate::shard::PrepareReport>, Error> {
    let (Some(formfactor::Split::Prepare), Some(dir), Some(c)) = (settings.split, shards, cache) else {
        return Ok(None);
    };
    crate::shard::write_prepared(dir, (&c.key, input), geometry, &clock.timings)
        .map(Some)
        .map_err(|m| super::output::out_err(dir, m))
}

/// The pass's rows written into the cache (where one is written), and what the report and the
/// warnings say of it.
pub(super) fn write_rows(
    cache: Option<&CacheState>,
    writer: Option<cache::Writer>,
    pass: &Pass,
    elements: usize,
    input: &Path,
) -> (crate::report::CacheReport, Option<String>) {
    match cache {
        Some(c) => c.write_rows(writer, &pass.rows, elements, input, &pass.lighting, pass.reused),
        None => (crate::report::CacheReport { state: "off".into(), why: "--no-cache".into(), bytes: 0 }, None),
    }
}

/// `.<name>.<what>-<pid>` beside `path`.
pub(super) fn sibling(path: &Path, what: &str) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "cache".into());
    path.with_file_name(format!(".{name}.{what}-{}", std::process::id()))
}

/// Moves a `--cache DIR` written beside it into place once the bake succeeded (and the cache was
/// written), or removes it.
pub(super) fn finish_cache(io: &CacheIo, dir: &Path, ok: bool) -> Result<(), String> {
    if ok && io.write.join("manifest.json").exists() {
        return swap_into_place(&io.write, dir, &sibling(dir, "old"))
            .map_err(|e| format!("cannot move the cache into place: {e}"));
    }
    let _ = std::fs::remove_dir_all(&io.write);
    Ok(())
}

/// The bake cache for this scene and these settings: read where its key matches, a miss saying why
/// where it does not, off where the rows could not all be kept.
pub(super) fn open_cache(
    scene: &Scene,
    input: &Path,
    settings: &Settings,
    io: Option<&CacheIo>,
) -> Result<Option<CacheState>, Error> {
    let Some(io) = io else { return Ok(None) };
    let key =
        crate::cache::key(scene, settings).map_err(|message| Error::Input { path: input.to_path_buf(), message })?;
    if settings.max_memory.is_some() {
        let why = "--max-memory bounds what the rows may take, and the cache would hold them all";
        return Ok(Some(CacheState {
            opened: crate::cache::Opened::off(why),
            key,
            writer: None,
            dir: io.write.clone(),
            unwritten: None,
            lighting: None,
            prepared: false,
        }));
    }
    let opened = crate::cache::open(&io.read, &key, input);
    let (writer, unwritten) = match crate::cache::Writer::new(&io.write) {
        Ok(w) => (Some(w), None),
        Err(m) => (None, Some(m)),
    };
    Ok(Some(CacheState { opened, key, writer, dir: io.write.clone(), unwritten, lighting: None, prepared: false }))
}

/// A split bake's rows so far, in place of the cache: none for round 0's shards; the rounds
/// before its own for a later shard (which writes no cache); every round for the merge (which
/// writes the bake cache of them all, unless `--no-cache`). A missing, foreign or corrupt shard
/// is an error naming it.
pub(super) fn open_shards(
    scene: &Scene,
    input: &Path,
    settings: &Settings,
    split: formfactor::Split,
    dir: &Path,
    io: Option<&CacheIo>,
) -> Result<CacheState, Error> {
    let key =
        crate::cache::key(scene, settings).map_err(|message| Error::Input { path: input.to_path_buf(), message })?;
    let fail = |message: String| Error::Input { path: dir.to_path_buf(), message };
    let (count, upto) = match split {
        formfactor::Split::Shard { round, count, .. } => (Some(count), Some(round)),
        formfactor::Split::Merge => (None, None),
        formfactor::Split::Prepare => (None, Some(0)),
    };
    let mut prepared = false;
    let (opened, lighting) = if split == formfactor::Split::Prepare {
        (crate::cache::Opened::miss("the prepare job reads no shard".into()), None)
    } else if upto == Some(0) {
        // Round 0 unwraps, unless the prepare job did (a geometry of other settings is an error).
        let geometry = crate::cache::read_geometry(dir, &key, input).map_err(fail)?;
        prepared = geometry.is_some();
        let why = if prepared { "round 0 reads the prepared geometry" } else { "round 0 reads no shard" };
        (crate::cache::Opened::miss(why.into()).with_geometry(geometry), None)
    } else {
        let shards = crate::cache::read_shards(dir, &key, input, count, upto).map_err(fail)?;
        if shards.rounds == 0 {
            return Err(fail("holds no shard: run the shards first (bake --shard I/N)".into()));
        }
        (shards.opened, shards.lighting)
    };
    let (writer, unwritten, write_dir) = match (split, io) {
        (formfactor::Split::Merge, Some(io)) => match crate::cache::Writer::new(&io.write) {
            Ok(w) => (Some(w), None, io.write.clone()),
            Err(m) => (None, Some(m), io.write.clone()),
        },
        // Nothing to write (and nothing to remove where the cache is turned off).
        _ => (None, None, PathBuf::new()),
    };
    Ok(CacheState { opened, key, writer, dir: write_dir, unwritten, lighting, prepared })
}

/// The cache as read, and the one being written.
pub(super) struct CacheState {
    /// What was read.
    pub(super) opened: crate::cache::Opened,
    /// What this bake's rows depend on.
    key: crate::cache::Key,
    /// The cache being written, until the pass takes it.
    writer: Option<crate::cache::Writer>,
    /// Where it is written.
    dir: PathBuf,
    /// Why it could not be written.
    unwritten: Option<String>,
    /// With a split bake's shards: what they were cast under, and the first shard's folder.
    pub(super) lighting: Option<(String, String)>,
    /// A round-0 shard read the geometry `bake --shard-prepare` wrote (so it writes none).
    prepared: bool,
}

impl CacheState {
    /// Nothing is read or written, for `why`.
    pub(super) fn turn_off(&mut self, why: &str) {
        self.opened = crate::cache::Opened::off(why);
        self.writer = None;
        let _ = std::fs::remove_dir_all(&self.dir);
    }

    /// Writes the unwrap and the prepared texels; a cache that cannot be written is not a failed
    /// bake: it is left out, and the report says why.
    pub(super) fn write_geometry(&mut self, unwrap: &crate::unwrap::Unwrap, texels: &Texels) {
        let Some(w) = self.writer.as_mut() else { return };
        if let Err(m) = w.geometry(&self.opened, unwrap, texels) {
            self.writer = None;
            let _ = std::fs::remove_dir_all(&self.dir);
            self.unwritten = Some(m);
        }
    }

    /// Writes the rows and the manifest, lets go of the rows read, and reports.
    pub(super) fn write_rows(
        &self,
        writer: Option<crate::cache::Writer>,
        rows: &Rows,
        elements: usize,
        input: &Path,
        lighting: &str,
        reused: bool,
    ) -> (crate::report::CacheReport, Option<String>) {
        use crate::formfactor::memo::Kind;
        let memo = &self.opened.memo;
        let (h, e) = (memo.added_len(Kind::Hemicube), memo.added_len(Kind::Emitters));
        let why = match self.opened.state {
            "hit" if h + e > 0 => format!(
                "{}; {h} hemicube and {e} emitter row(s) cast and added (this light refines interpolation elsewhere)",
                self.opened.why
            ),
            "hit" => format!("{}; nothing cast", self.opened.why),
            _ => self.opened.why.clone(),
        };
        let why = if reused { format!("{why}; interpolation's estimate read (the same judged light)") } else { why };
        let mut bytes = 0;
        let mut unwritten = self.unwritten.clone();
        if let Some(mut w) = writer {
            let written = w
                .rows(&self.opened, elements, &|kind, e, len| rows.raw(kind, e, len))
                .and_then(|()| match &rows.estimated {
                    Some(est) => w.estimate(&self.opened, lighting, est, elements),
                    None => Ok(()),
                })
                .and_then(|()| w.finish(&self.key, input, elements));
            match written {
                Ok(b) => bytes = b,
                Err(m) => {
                    let _ = std::fs::remove_dir_all(&self.dir);
                    unwritten = Some(m);
                }
            }
        }
        self.opened.memo.release();
        let why = match &unwritten {
            Some(m) => format!("{why}; no cache written ({m})"),
            None => why,
        };
        let warning = unwritten.map(|m| format!("the bake cache was not written: {m}"));
        (crate::report::CacheReport { state: self.opened.state.into(), why, bytes }, warning)
    }
}
