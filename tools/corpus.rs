//! `cargo run --release --example corpus`: bakes every scene in ../shared/scenes at the default
//! settings and prints tools/README.md's corpus table (baked or refused, why, triangles, texels, the
//! energy audit's balance error, time).
//! A scene with nothing that emits light is baked again under a uniform white sky (`--sky 1`),
//! the way such a scene is meant to be baked.

use bake::{bake, Settings};
use std::path::Path;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes");
    let files = bake::scene::gltf_files(&root);
    let tmp = std::env::temp_dir().join(format!("bake-corpus-{}", std::process::id()));
    println!("| scene | result | triangles | texels | audit | time |");
    println!("|---|---|---|---|---|---|");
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
            Ok(rep) => println!(
                "| `{name}` | {how} | {} | {} | {:.2} % | {secs:.2} s |",
                rep.triangles,
                rep.elements,
                100.0 * rep.energy.balance_error
            ),
            Err(e) => {
                let why = e.to_string();
                let why = why.strip_prefix(&format!("{}: ", f.display())).unwrap_or(&why).replace('|', "\\|");
                println!("| `{name}` | refused: {why} | | | | {secs:.2} s |");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
