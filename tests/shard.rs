//! A bake split across machines: shards cast the rows round by round, the merge writes the bytes
//! of a single-machine bake; a missing, duplicated, foreign or corrupt shard is a one-line error
//! naming it, and the merge then writes nothing.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn cornell() -> PathBuf {
    root().join("fixtures/cornell_box/CornellBox.glb")
}

fn bake(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bake")).args(args).output().expect("bake runs")
}

fn ok(args: &[&str]) {
    let o = bake(args);
    assert!(o.status.success(), "bake {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bake-shard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn rounds(input: &Path, flags: &[&str]) -> u32 {
    let mut args = vec![input.to_str().unwrap(), "--shard-rounds"];
    args.extend(flags);
    let o = bake(&args);
    assert!(o.status.success());
    String::from_utf8_lossy(&o.stdout).trim().parse().expect("a number of rounds")
}

/// Runs every round's `n` shards of `input` into `out` (one after another, as a job array would
/// run them side by side).
fn shards(input: &Path, out: &Path, n: u32, flags: &[&str]) {
    for r in 0..rounds(input, flags) {
        for i in 1..=n {
            let (shard, round) = (format!("{i}/{n}"), r.to_string());
            let mut args = vec![input.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
            args.extend(["--shard", &shard, "--round", &round]);
            args.extend(flags);
            ok(&args);
        }
    }
}

fn merge(input: &Path, out: &Path, flags: &[&str]) -> Output {
    let mut args = vec![input.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--merge"];
    args.extend(flags);
    bake(&args)
}

/// Every file of an output by relative path, the cache left out, report.json without what a run
/// cannot repeat (timings, memory, the input's path, the cache, the plan's cache line).
fn output(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = common::output_files(dir);
    let mut r: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    for k in ["timings", "stage_peak_mib", "peak_memory_mib", "input", "cache"] {
        r.as_object_mut().unwrap().remove(k);
    }
    if let Some(effects) = r["plan"]["effects"].as_array_mut() {
        effects.retain(|e| e["name"] != "cache");
    }
    files.insert(PathBuf::from("report.json"), serde_json::to_vec_pretty(&r).unwrap());
    files
}

fn assert_same(a: &Path, b: &Path) {
    let (x, y) = (output(a), output(b));
    assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>(), "the same files");
    for (k, v) in &x {
        assert!(v == &y[k], "{} differs between {} and {}", k.display(), a.display(), b.display());
    }
}

#[test]
fn merged_shards_write_the_bytes_of_a_local_bake_for_1_3_and_4_shards() {
    // The Cornell box: interpolation (3 rounds), sampled emitters (cast in round 0); the lamp
    // room: punctual lights, 6000 triangles.
    let lamp = root().join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf");
    let cases: Vec<(PathBuf, Vec<u32>)> =
        [(cornell(), vec![1, 3, 4]), (lamp.clone(), vec![3])].into_iter().filter(|(p, _)| p.exists()).collect();
    for (input, counts) in cases {
        let local = tmp("local");
        ok(&[input.to_str().unwrap(), "--out", local.to_str().unwrap(), "--quiet"]);
        for n in counts {
            let out = tmp(&format!("split{n}"));
            // Three shards after the prepare job; one and four as round 0's shard 1 writes the geometry.
            let prepared = (n == 3).then(|| prepare(&input, &out, &[]));
            shards(&input, &out, n, &[]);
            if let Some(inode) = prepared {
                assert_eq!(geometry_inode(&out), inode, "round 0 read the prepared geometry, and wrote none");
            }
            let o = merge(&input, &out, &[]);
            assert!(o.status.success(), "merge of {n}: {}", String::from_utf8_lossy(&o.stderr));
            assert_same(&local, &out);
            assert!(!out.join("shards").exists(), "the merged output replaces the shards");
            assert!(out.join(".cache/manifest.json").exists(), "and keeps their rows as the bake cache");
            // The cache it leaves is a whole one: a plain re-bake hits it and casts nothing.
            let again = bake(&[input.to_str().unwrap(), "--out", out.to_str().unwrap()]);
            let text = String::from_utf8_lossy(&again.stdout);
            assert!(text.contains("cache hit") && text.contains("nothing cast"), "{text}");
            let _ = std::fs::remove_dir_all(&out);
        }
        let _ = std::fs::remove_dir_all(&local);
    }
}

/// `bake --shard-prepare` into `out`; the inode of the geometry folder it wrote.
fn prepare(input: &Path, out: &Path, flags: &[&str]) -> u64 {
    let mut args = vec![input.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--shard-prepare"];
    args.extend(flags);
    ok(&args);
    geometry_inode(out)
}

fn geometry_inode(out: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(out.join("shards/geometry/manifest.json")).expect("the prepared geometry").ino()
}

#[test]
fn a_round_0_shard_refuses_a_geometry_prepared_under_other_settings_and_names_it() {
    let out = tmp("stale-geometry");
    prepare(&cornell(), &out, &["--texel-budget", "4096"]);
    let o = bake(&[cornell().to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--shard", "1/2"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains("shards/geometry") && err.contains("settings changed"), "{err}");
    let names: Vec<String> = std::fs::read_dir(out.join("shards"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into())
        .collect();
    assert_eq!(names, ["geometry"], "no shard written");
    let _ = std::fs::remove_dir_all(&out);
}

/// A 3-way split of the Cornell box with every round cast, ready to merge.
fn split(name: &str) -> PathBuf {
    let out = tmp(name);
    shards(&cornell(), &out, 3, &[]);
    out
}

/// The merge fails with one line on stderr holding `want`, and leaves `out` as it was.
fn refused(out: &Path, flags: &[&str], want: &str) {
    let before = listing(out);
    let o = merge(&cornell(), out, flags);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the merge should fail ({want})");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains(want), "{err:?} should say {want:?}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(listing(out), before, "nothing written");
}

fn listing(dir: &Path) -> Vec<(PathBuf, u64)> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p.clone());
            }
            v.push((p.clone(), std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0)));
        }
    }
    v.sort();
    v
}

#[test]
fn a_missing_shard_is_named_and_nothing_is_written() {
    let out = split("missing");
    std::fs::remove_dir_all(out.join("shards/round-1.shard-2-of-3")).unwrap();
    refused(&out, &[], "round-1.shard-2-of-3 is missing");
    // A later round cast before its predecessors' shards are all there is refused the same way.
    let o = bake(&[cornell().to_str().unwrap(), "--out", out.to_str().unwrap(), "--shard", "1/3", "--round", "2"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("round-1.shard-2-of-3 is missing"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_duplicated_or_renamed_shard_is_named_and_nothing_is_written() {
    let out = split("duplicated");
    let shards = out.join("shards");
    // A shard of another split left among these.
    copy_dir(&shards.join("round-0.shard-1-of-3"), &shards.join("round-0.shard-1-of-4"));
    refused(&out, &[], "round-0.shard-1-of-4 is of a 4-way split, the bake 3-way");
    std::fs::remove_dir_all(shards.join("round-0.shard-1-of-4")).unwrap();
    // Two shards swapped by name: each manifest says which it is.
    std::fs::rename(shards.join("round-1.shard-1-of-3"), shards.join("x")).unwrap();
    std::fs::rename(shards.join("round-1.shard-2-of-3"), shards.join("round-1.shard-1-of-3")).unwrap();
    std::fs::rename(shards.join("x"), shards.join("round-1.shard-2-of-3")).unwrap();
    refused(&out, &[], "says it is round 1's shard 2 of 3");
    std::fs::rename(shards.join("round-1.shard-1-of-3"), shards.join("x")).unwrap();
    std::fs::rename(shards.join("round-1.shard-2-of-3"), shards.join("round-1.shard-1-of-3")).unwrap();
    std::fs::rename(shards.join("x"), shards.join("round-1.shard-2-of-3")).unwrap();
    // A shard's rows passed off as another's (its manifest edited to say so): its texels are
    // then in two shards.
    let (r0, r1) = (shards.join("round-0.shard-1-of-3"), shards.join("round-1.shard-1-of-3"));
    std::fs::remove_dir_all(&r1).unwrap();
    copy_dir(&r0, &r1);
    let manifest = r1.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    m["shard"]["round"] = 1.into();
    std::fs::write(&manifest, serde_json::to_vec(&m).unwrap()).unwrap();
    refused(&out, &[], "row is in both");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_foreign_or_corrupt_shard_or_other_light_is_named_and_nothing_is_written() {
    let out = split("corrupt");
    let shard = out.join("shards/round-0.shard-2-of-3");
    // Corrupt: one byte of its rows flipped.
    let rows = shard.join("hemicube.rows");
    let good = std::fs::read(&rows).unwrap();
    let mut bad = good.clone();
    let at = bad.len() / 2;
    bad[at] ^= 0x10;
    std::fs::write(&rows, &bad).unwrap();
    refused(&out, &[], "round-0.shard-2-of-3/hemicube.rows is corrupt (its checksum does not match)");
    std::fs::write(&rows, &good[..good.len() - 7]).unwrap();
    refused(&out, &[], "is truncated");
    std::fs::write(&rows, &good).unwrap();
    // Cast under another light: the merge under a sky decides other texels than its shards did.
    refused(&out, &["--sky", "0.5,0.5,0.5"], "was cast under other light or interpolation");
    // Foreign: a shard of another scene.
    let other_scene = root().join("../shared/scenes/khronos_BoxTextured_glTF/BoxTextured.gltf");
    if other_scene.exists() {
        let other = tmp("foreign");
        shards(&other_scene, &other, 3, &["--sky", "1,1,1"]);
        std::fs::remove_dir_all(&shard).unwrap();
        copy_dir(&other.join("shards/round-0.shard-2-of-3"), &shard);
        refused(&out, &[], "was made for another scene");
        let _ = std::fs::remove_dir_all(&other);
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_shard_touches_nothing_of_the_output_but_its_own_folder() {
    let out = tmp("touch");
    ok(&[cornell().to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--no-preview"]);
    let before: Vec<_> = listing(&out).into_iter().filter(|(p, _)| !p.starts_with(out.join("shards"))).collect();
    ok(&[cornell().to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet", "--shard", "2/2"]);
    let after: Vec<_> = listing(&out).into_iter().filter(|(p, _)| !p.starts_with(out.join("shards"))).collect();
    assert_eq!(before, after);
    let made: Vec<String> = std::fs::read_dir(out.join("shards"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    // Shard 2 of round 0 writes its rows; the geometry is shard 1's to write.
    assert_eq!(made, vec!["round-0.shard-2-of-2".to_string()]);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("shards/round-0.shard-2-of-2/manifest.json")).unwrap()).unwrap();
    assert_eq!(
        (m["shard"]["round"].as_u64(), m["shard"]["index"].as_u64(), m["shard"]["count"].as_u64()),
        (Some(0), Some(2), Some(2))
    );
    let _ = std::fs::remove_dir_all(&out);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}
