//! `cargo run --release --example corpus`: bakes every scene in ../shared/scenes at the default
//! settings and prints tools/README.md's corpus table (baked or refused, why, triangles, texels, the
//! energy audit's balance error, time).
//! A scene with nothing that emits light is baked again under a uniform white sky (`--sky 1`),
//! the way such a scene is meant to be baked. After the table, how many files baked (with their
//! own light or under the sky), had nothing to bake, or were refused, with the reasons counted.

use bake::{bake, Settings};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// A refusal's reason without what names one file's parts: the message past a leading "mesh M
/// primitive P:" or "material M:", up to its first colon, each run of digits as `#`.
fn reason_class(why: &str) -> String {
    let mut w = why;
    for prefix in ["mesh ", "material "] {
        if w.starts_with(prefix) {
            if let Some((_, rest)) = w.split_once(": ") {
                w = rest;
            }
        }
    }
    let head = w.split(':').next().unwrap_or(w);
    let mut out = String::new();
    for c in head.chars() {
        if !c.is_ascii_digit() {
            out.push(c);
        } else if !out.ends_with('#') {
            out.push('#');
        }
    }
    out
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes");
    let files = bake::scene::gltf_files(&root);
    let tmp = std::env::temp_dir().join(format!("bake-corpus-{}", std::process::id()));
    println!("| scene | result | triangles | texels | audit | time |");
    println!("|---|---|---|---|---|---|");
    let (mut lit, mut under_sky) = (0, 0);
    let (mut nothing, mut refused): (BTreeMap<String, usize>, BTreeMap<String, usize>) = Default::default();
    for (i, f) in files.iter().enumerate() {
        let name = f.strip_prefix(&root).unwrap_or(f).display().to_string();
        let t = Instant::now();
        let mut r = bake(f, &tmp.join(i.to_string()), &Settings::default());
        let mut how = "baked";
        if matches!(&r, Err(bake::Error::NothingToBake { message, .. }) if message.contains("emits light")) {
            let sky = Settings { sky: [1.0; 3], ..Settings::default() };
            r = bake(f, &tmp.join(i.to_string()), &sky);
            how = "no light in the scene: baked under `--sky 1`";
        }
        let secs = t.elapsed().as_secs_f64();
        match r {
            Ok(rep) => {
                if how == "baked" {
                    lit += 1;
                } else {
                    under_sky += 1;
                }
                println!(
                    "| `{name}` | {how} | {} | {} | {:.2} % | {secs:.2} s |",
                    rep.triangles,
                    rep.elements,
                    100.0 * rep.energy.balance_error
                )
            }
            Err(e) => {
                let kind = if matches!(e, bake::Error::NothingToBake { .. }) { "nothing to bake" } else { "refused" };
                let why = e.to_string();
                let why = why.strip_prefix(&format!("{}: ", f.display())).unwrap_or(&why).to_string();
                let tally = if kind == "refused" { &mut refused } else { &mut nothing };
                *tally.entry(reason_class(&why)).or_default() += 1;
                println!("| `{name}` | {kind}: {} | | | | {secs:.2} s |", why.replace('|', "\\|"));
            }
        }
    }
    let count = |m: &BTreeMap<String, usize>| m.values().sum::<usize>();
    println!();
    println!(
        "{} files: {lit} baked with their own light, {under_sky} baked under `--sky 1` (no light in the scene), {} with nothing to bake, {} refused.",
        files.len(),
        count(&nothing),
        count(&refused)
    );
    println!();
    for (what, m) in [("nothing to bake", &nothing), ("refused", &refused)] {
        for (why, n) in m {
            println!("* {what}, {n}: {why}");
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
