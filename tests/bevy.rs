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

/// A floor (reflectance 0.5) and a wall (0.8) beside a point light of 100 cd whose JSON gets
/// `extra`, written into `dir`.
fn lit_room(dir: &Path, name: &str, extra: serde_json::Value) -> PathBuf {
    use glam::{Quat, Vec3};
    let mut sb = common::SceneBuilder::default();
    let (floor, wall) = (sb.material(common::Mat::diffuse(0.5)), sb.material(common::Mat::diffuse(0.8)));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 4);
    sb.quad([v(2., 0., -2.), v(2., 0., 2.), v(2., 3., 2.), v(2., 3., -2.)], wall, 4);
    let mut light = serde_json::json!({"type": "point", "intensity": 100.0});
    light.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
    sb.light(light, v(0.5, 1.5, 0.2), Quat::IDENTITY);
    sb.write(dir, name)
}

fn bevy_draws_an_indirect_lights_direct_light_over_its_lightmap_as_the_all_lightmap_shows_it() {
    let work = std::env::temp_dir().join(format!("bake-bevy-lights-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).unwrap();
    let all = lit_room(&work, "all.gltf", serde_json::json!({}));
    let indirect = lit_room(&work, "indirect.gltf", serde_json::json!({"extras": {"bake": "indirect"}}));
    bake(&all, &work.join("all"), &["--quiet", "--no-cache"]);
    bake(&indirect, &work.join("indirect"), &["--quiet", "--no-cache"]);
    // One exposure for both: the "all" bake's preview's.
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(work.join("all/report.json")).unwrap()).unwrap();
    let exposure = report["pictures"]["preview"]["exposure"].as_f64().unwrap().to_string();
    let baked = render(&work.join("all/all.gltf"), &work.join("all.png"), &["--exposure", &exposure]);
    let drawn = render(
        &work.join("indirect/indirect.gltf"),
        &work.join("indirect.png"),
        &["--lights", "--exposure", &exposure],
    );
    let bounce = render(&work.join("indirect/indirect.gltf"), &work.join("bounce.png"), &["--exposure", &exposure]);
    let (m_drawn, m_baked, median, p99) = difference(&drawn, &baked);
    let (m_bounce, _, _, _) = difference(&bounce, &baked);
    eprintln!(
        "indirect lightmap + Bevy's light: mean {m_drawn:.2} vs the all lightmap alone {m_baked:.2} (the bounce alone {m_bounce:.2}), |difference| median {median}, 99th percentile {p99}"
    );
    // The direct light is most of the picture: without it the two differ plainly.
    assert!(m_bounce < 0.8 * m_baked, "the indirect lightmap alone is as bright as the full one");
    assert!((m_drawn / m_baked - 1.0).abs() <= 0.03, "mean {m_drawn:.2} against {m_baked:.2}");
    assert!(median <= 3 && p99 <= 12, "pictures differ (median {median}, 99th percentile {p99})");
    let _ = std::fs::remove_dir_all(&work);
}

fn main() {
    use common::trials::{run, Tool};
    let bevy: &'static Tool = Box::leak(Box::new(Tool {
        what: "tools/bevy built (`cargo build --release --manifest-path tools/bevy/Cargo.toml`) and a Vulkan device (mesa-vulkan-drivers, vulkan-tools)",
        found: ready(),
    }));
    run(vec![
        (
            "bevy_renders_the_cornell_box_boxtextured_and_pandora_as_preview_png_shows_them",
            bevy,
            bevy_renders_the_cornell_box_boxtextured_and_pandora_as_preview_png_shows_them,
        ),
        (
            "bevy_draws_an_indirect_lights_direct_light_over_its_lightmap_as_the_all_lightmap_shows_it",
            bevy,
            bevy_draws_an_indirect_lights_direct_light_over_its_lightmap_as_the_all_lightmap_shows_it,
        ),
    ])
}
