//! Every scene in the shared corpus either bakes or fails with one clear line naming the file;
//! the broken ones always fail, and nothing panics.

mod common;

use bake::{bake, Error, Settings};
use common::corpus_files;

#[test]
fn every_corpus_scene_bakes_or_fails_with_one_line_naming_the_file() {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 2048;
    s.hemicube_resolution = 8;
    let dir = tempfile::tempdir().unwrap();
    let all = corpus_files();
    assert!(all.len() > 50, "the shared corpus is present ({} files)", all.len());
    let (mut baked, mut refused) = (0, 0);
    for (i, p) in all.iter().enumerate() {
        let out = dir.path().join(format!("out{i}"));
        let r = std::panic::catch_unwind(|| bake(p, &out, &s)).unwrap_or_else(|_| panic!("{} panicked", p.display()));
        let broken = common::is_broken(p);
        match r {
            Ok(report) => {
                assert!(!broken, "{} is broken but baked", p.display());
                assert!(report.elements > 0);
                assert!(out.join("report.json").is_file());
                baked += 1;
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with(&p.display().to_string()), "message names the file: {msg}");
                assert!(!msg.contains('\n'), "one line: {msg}");
                assert!(msg.len() > p.display().to_string().len() + 10, "says what is wrong: {msg}");
                if broken {
                    assert!(matches!(e, Error::Input { .. }), "{msg}");
                }
                assert!(!out.exists(), "a failed bake leaves no output folder ({})", p.display());
                refused += 1;
            }
        }
    }
    eprintln!("{baked} baked, {refused} refused");
    assert!(baked >= 5);
    // Inputs that once crashed the loader under the fuzzer (tools/fuzz) load or fail cleanly.
    let kept = common::fixtures().join("fuzz");
    for p in std::fs::read_dir(&kept).into_iter().flatten().flatten().map(|e| e.path()) {
        let r =
            std::panic::catch_unwind(|| bake::load_scene(&p)).unwrap_or_else(|_| panic!("{} panicked", p.display()));
        if let Err(e) = r {
            let msg = e.to_string();
            assert!(msg.starts_with(&p.display().to_string()) && !msg.contains('\n'), "{msg}");
        }
    }
}
