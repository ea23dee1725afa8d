//! A split bake through a real Slurm: tools/slurm/submit.sh submits the prepare job, one job
//! array per round and the merge after them (`sbatch --array`, `--dependency=afterok`); one
//! shard's bake is killed (SIGKILL) and run again alone; the output it leaves is the bytes of a
//! local bake. Needs a running Slurm (`sinfo` answers; `.ci/run` starts a one-node
//! cluster with tools/slurm/local-cluster.sh): ignored without one, and in CI a failure.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn slurm_up() -> bool {
    Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).lines().any(|l| !l.contains("down")))
}

/// A stand-in for `bake` that kills itself (SIGKILL, as the OOM killer would) the first time it
/// runs round 1's shard 2 of 4, leaving `killed` beside it, and is `bake` otherwise.
fn flaky_bake(work: &std::path::Path, exe: &std::path::Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let (script, mark) = (work.join("flaky-bake"), work.join("killed"));
    let text = format!(
        "#!/bin/sh\ncase \"$*\" in *\"--shard 2/4 --round 1 \"*)\n  if [ ! -e '{m}' ]; then touch '{m}'; kill -9 $$; fi ;;\nesac\nexec '{e}' \"$@\"\n",
        m = mark.display(),
        e = exe.display()
    );
    std::fs::write(&script, text).unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    script
}

fn a_four_shard_bake_submitted_through_sbatch_writes_the_bytes_of_a_local_bake_though_one_shard_is_killed() {
    let input = root().join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf");
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_bake"));
    let work = std::env::temp_dir().join(format!("bake-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let (local, split) = (work.join("local"), work.join("split"));
    let flags = ["--quiet", "--quality", "draft"];
    let o = Command::new(&exe).arg(&input).arg("--out").arg(&local).args(flags).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(root().join("tools/slurm/submit.sh"))
        .current_dir(&work)
        .env("BAKE", flaky_bake(&work, &exe))
        .arg(&input)
        .arg(&split)
        .arg("4")
        .args(flags)
        .output()
        .unwrap();
    assert!(o.status.success(), "submit.sh: {}", String::from_utf8_lossy(&o.stderr));
    let merge = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(merge.parse::<u64>().is_ok(), "submit.sh prints the merge's job id, not {merge:?}");
    // Wait for the merge to leave the queue, then ask Slurm how it ended.
    let start = Instant::now();
    loop {
        let q = Command::new("squeue").args(["-h", "-j", &merge]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(600), "the merge job {merge} is still queued after 10 minutes");
        std::thread::sleep(Duration::from_millis(500));
    }
    let job = Command::new("scontrol").args(["show", "job", &merge]).output().unwrap();
    let job = String::from_utf8_lossy(&job.stdout);
    let logs: Vec<String> = std::fs::read_dir(&work)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".out"))
        .map(|e| {
            format!("{}: {}", e.file_name().to_string_lossy(), std::fs::read_to_string(e.path()).unwrap_or_default())
        })
        .collect();
    assert!(job.contains("JobState=COMPLETED"), "the merge job: {job}\nlogs:\n{}", logs.join("\n"));
    let rounds = logs.iter().filter(|l| l.starts_with("bake-round-")).count();
    assert!(rounds >= 4, "one log per shard and round: {logs:?}");
    assert_eq!(logs.iter().filter(|l| l.starts_with("bake-prepare-")).count(), 1, "one prepare job: {logs:?}");
    assert!(work.join("killed").exists(), "round 1's shard 2 was killed once");
    let again: Vec<&String> = logs.iter().filter(|l| l.contains("bake was killed (exit 137)")).collect();
    assert!(again.len() == 1 && again[0].starts_with("bake-round-1-"), "and run again alone: {logs:?}");
    let (a, b) = (common::output_files(&local), common::output_files(&split));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, x) in &a {
        assert!(x == &b[name], "{} differs from the local bake's", name.display());
    }
    eprintln!(
        "slurm: {} shard logs, merge job {merge} COMPLETED, {} files identical to the local bake",
        rounds,
        a.len()
    );
    let _ = std::fs::remove_dir_all(&work);
}

fn main() {
    use common::trials::{run, Tool};
    let slurm: &'static Tool = Box::leak(Box::new(Tool {
        what: "a running Slurm (slurm-wlm and munge; tools/slurm/local-cluster.sh start)",
        found: slurm_up(),
    }));
    run(vec![(
        "a_four_shard_bake_submitted_through_sbatch_writes_the_bytes_of_a_local_bake_though_one_shard_is_killed",
        slurm,
        a_four_shard_bake_submitted_through_sbatch_writes_the_bytes_of_a_local_bake_though_one_shard_is_killed,
    )])
}
