//! Bevy (tools/bevy) renders a bake headless, through its MozLightmapPlugin, from report.json's
//! preview camera and exposure, and the picture is preview.png's. Needs the tool built
//! (`cargo build --release --manifest-path tools/bevy/Cargo.toml`) and a Vulkan device (Debian's
//! `mesa-vulkan-drivers` gives lavapipe): ignored without them, and in CI a failure.

mod common;

use common::{bake_cli as bake, picture_difference as difference};

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tool() -> PathBuf {
    root().join("tools/bevy/target/release/bake-bevy")
}

/// The tool is built and some Vulkan device answers.
fn ready() -> bool {
    let vulkan = Command::new("vulkaninfo")
        .arg("--summary")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("deviceName"));
    tool().is_file() && vulkan
}

/// Renders `gltf` in Bevy; returns the picture.
fn render(gltf: &Path, png: &Path, flags: &[&str]) -> image::RgbImage {
    let o = Command::new(tool()).arg(gltf).arg(png).args(flags).output().unwrap();
    assert!(o.status.success(), "bake-bevy {}: {}", gltf.display(), String::from_utf8_lossy(&o.stderr));
    image::open(png).unwrap().to_rgb8()
}

fn bevy_renders_the_cornell_box_boxtextured_and_pandora_as_preview_png_shows_them() {
    let work = std::env::temp_dir().join(format!("bake-bevy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let scenes = root().join("../shared/scenes");
    let cases = [
        ("Cornell box", root().join("fixtures/cornell_box/CornellBox.glb"), "cornell", "CornellBox.gltf", vec![]),
        (
            "BoxTextured under the sky",
            scenes.join("khronos_BoxTextured_glTF/BoxTextured.gltf"),
            "textured",
            "BoxTextured.gltf",
            vec!["--sky", "1,1,1"],
        ),
        (
            "pandora under the sky",
            scenes.join("calinou_pandora/pandora.gltf"),
            "pandora",
            "pandora.gltf",
            vec!["--sky", "1,1,1"],
        ),
    ];
    for (name, input, dir, gltf, flags) in cases {
        let out = work.join(dir);
        let mut all = vec!["--quiet", "--no-cache"];
        all.extend(flags);
        bake(&input, &out, &all);
        let ours = render(&out.join(gltf), &work.join(format!("{dir}.bevy.png")), &[]);
        let theirs = image::open(out.join("preview.png")).unwrap().to_rgb8();
        assert_eq!(ours.dimensions(), theirs.dimensions(), "{name}: the preview's size");
        let (m_bevy, m_preview, median, p99) = difference(&ours, &theirs);
        eprintln!("{name}: mean {m_bevy:.2} vs preview.png {m_preview:.2}, |difference| median {median}, 99th percentile {p99}");
        assert!(m_bevy > 5.0, "{name}: the picture is black");
        assert!((m_bevy / m_preview - 1.0).abs() <= 0.03, "{name}: mean {m_bevy:.2} against {m_preview:.2}");
        assert!(median <= 3 && p99 <= 12, "{name}: pictures differ (median {median}, 99th percentile {p99})");
    }
    let _ = std::fs::remove_dir_all(&work);
}

fn main() {
    use common::trials::{run, Tool};
    let bevy: &'static Tool = Box::leak(Box::new(Tool {
        what: "tools/bevy built (`cargo build --release --manifest-path tools/bevy/Cargo.toml`) and a Vulkan device (mesa-vulkan-drivers, vulkan-tools)",
        found: ready(),
    }));
    run(vec![(
        "bevy_renders_the_cornell_box_boxtextured_and_pandora_as_preview_png_shows_them",
        bevy,
        bevy_renders_the_cornell_box_boxtextured_and_pandora_as_preview_png_shows_them,
    )])
}
