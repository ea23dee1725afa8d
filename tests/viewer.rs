//! The three.js viewer (tools/viewer) in a real browser: `node tools/viewer/render.mjs` renders a
//! bake in headless Chromium through the MOZ_lightmap plugin, from report.json's preview camera
//! and exposure, and the picture is preview.png's. Needs Node with tools/node_modules (three,
//! puppeteer-core: `npm install` in tools/) and Debian's chromium: ignored without them, and in
//! CI a failure.

mod common;

use common::{bake_cli as bake, picture_difference as difference};

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn chromium() -> PathBuf {
    std::env::var_os("CHROMIUM").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"))
}

fn ready() -> bool {
    let modules = root().join("tools/node_modules");
    modules.join("three/build/three.module.js").is_file()
        && modules.join("puppeteer-core").is_dir()
        && chromium().is_file()
        && Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success())
}

/// Renders `gltf` with the viewer; returns the picture.
fn render(gltf: &Path, png: &Path) -> image::RgbImage {
    let o = Command::new("node").arg(root().join("tools/viewer/render.mjs")).arg(gltf).arg(png).output().unwrap();
    assert!(o.status.success(), "render.mjs {}: {}", gltf.display(), String::from_utf8_lossy(&o.stderr));
    image::open(png).unwrap().to_rgb8()
}

fn the_viewer_in_headless_chromium_shows_the_bake_as_preview_png_does() {
    let work = std::env::temp_dir().join(format!("bake-viewer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let cornell = work.join("cornell");
    bake(&root().join("fixtures/cornell_box/CornellBox.glb"), &cornell, &["--quiet", "--web"]);
    let textured = work.join("textured");
    let boxed = root().join("../shared/scenes/khronos_BoxTextured_glTF/BoxTextured.gltf");
    bake(&boxed, &textured, &["--quiet", "--sky", "1,1,1"]);
    // EXR lightmaps on the Cornell box, a base colour texture under the sky, the --web variant's
    // sRGB PNG lightmaps with their intensities.
    let cases = [
        ("Cornell box (EXR)", cornell.join("CornellBox.gltf"), cornell.join("preview.png")),
        ("BoxTextured under the sky (EXR)", textured.join("BoxTextured.gltf"), textured.join("preview.png")),
        ("Cornell box --web (PNG)", cornell.join("CornellBox.web.gltf"), cornell.join("preview.png")),
    ];
    for (name, gltf, preview) in cases {
        let ours = render(&gltf, &work.join("three.png"));
        let theirs = image::open(&preview).unwrap().to_rgb8();
        assert_eq!(ours.dimensions(), theirs.dimensions(), "{name}: the preview's size");
        let (m_three, m_preview, median, p99) = difference(&ours, &theirs);
        eprintln!("{name}: mean {m_three:.2} vs preview.png {m_preview:.2}, |difference| median {median}, 99th percentile {p99}");
        assert!(m_three > 5.0, "{name}: the picture is black");
        assert!((m_three / m_preview - 1.0).abs() <= 0.03, "{name}: mean {m_three:.2} against {m_preview:.2}");
        assert!(median <= 3 && p99 <= 12, "{name}: pictures differ (median {median}, 99th percentile {p99})");
    }
    let _ = std::fs::remove_dir_all(&work);
}

fn the_viewer_readmes_light_group_snippet_mixes_the_full_lightmap_the_right_way_up() {
    let work = std::env::temp_dir().join(format!("bake-snippet-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let lamp = root().join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf");
    bake(&lamp, &work, &["--quiet", "--light-groups", "--no-preview"]);
    let o = Command::new("node")
        .arg(root().join("tools/viewer/snippet.mjs"))
        .arg(root().join("tools/viewer/README.md"))
        .arg(work.join("LightsPunctualLamp.gltf"))
        .output()
        .unwrap();
    assert!(o.status.success(), "snippet.mjs: {}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (worst, peak) = (r["worst"].as_f64().unwrap(), r["peak"].as_f64().unwrap());
    eprintln!(
        "tools/viewer/README.md snippet: every group at 1 against the full lightmap: worst {worst} of peak {peak} ({:.1e})",
        worst / peak
    );
    assert!(peak > 0.0);
    // The groups and the full lightmap are each rounded to half floats in their EXRs.
    assert!(worst <= 2e-3 * peak, "the mixed lightmap is not the full one: worst {worst} of {peak}");
    assert_eq!(r["channel"], 1, "read through TEXCOORD_1");
    let _ = std::fs::remove_dir_all(&work);
}

fn three_js_light_probes_read_from_probes_json_give_the_bakes_own_irradiance() {
    let work = std::env::temp_dir().join(format!("bake-probes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    bake(&root().join("fixtures/cornell_box/CornellBox.glb"), &work, &["--quiet", "--no-preview", "--probes", "auto"]);
    let mut dirs = Vec::new();
    for (x, y, z) in (0..27).map(|i| (i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1)).filter(|&d| d != (0, 0, 0)) {
        dirs.push(glam::Vec3::new(x as f32, y as f32, z as f32).normalize());
    }
    let list = serde_json::to_string(&dirs.iter().map(|d| d.to_array()).collect::<Vec<_>>()).unwrap();
    let o = Command::new("node").arg(root().join("tools/viewer/probes.mjs")).arg(&work).arg(&list).output().unwrap();
    assert!(o.status.success(), "probes.mjs: {}", String::from_utf8_lossy(&o.stderr));
    let three: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(work.join("probes.json")).unwrap()).unwrap();
    let probes = file["probes"].as_array().unwrap();
    assert!(probes.len() >= 64, "{} probes", probes.len());
    let (mut worst, mut peak) = (0.0f64, 0.0f64);
    for (p, values) in probes.iter().zip(three["values"].as_array().unwrap()) {
        let sh: [[f32; 3]; 9] = serde_json::from_value(p["sh"].clone()).unwrap();
        let values: Vec<[f64; 3]> =
            values.as_array().unwrap().iter().map(|v| serde_json::from_value(v.clone()).unwrap()).collect();
        // Against the probe's brightest direction: where the SH sum nearly cancels (a dark side),
        // three.js's six-digit constants leave a difference that is small only against that.
        let scale = values.iter().flatten().fold(0.0f64, |m, t| m.max(t.abs()));
        peak = peak.max(scale);
        for (d, v) in dirs.iter().zip(&values) {
            let ours = bake::probes::irradiance(&sh, *d);
            for (c, t) in ours.to_array().iter().zip(v) {
                worst = worst.max((*c as f64 - t).abs() / scale.max(1e-9));
            }
        }
    }
    eprintln!("three.js LightProbe against bake's E(n), {} probes × 26 directions: worst {worst:.1e} of the probe's brightest", probes.len());
    assert!(peak > 0.1, "every probe is dark");
    assert!(worst <= 1e-3, "three.js reads the probes otherwise: worst relative difference {worst}");
    let _ = std::fs::remove_dir_all(&work);
}

fn the_viewer_lights_a_sphere_from_the_probes_as_three_js_light_probes_do() {
    let work = std::env::temp_dir().join(format!("bake-sphere-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    bake(&root().join("fixtures/cornell_box/CornellBox.glb"), &work, &["--quiet", "--probes", "150"]);
    let sphere = common::sphere::Sphere::of(&work);
    let o = Command::new("node")
        .arg(root().join("tools/viewer/render.mjs"))
        .arg(work.join("CornellBox.gltf"))
        .arg(work.join("sphere.png"))
        .arg(format!("sphere={}", sphere.at()))
        .output()
        .unwrap();
    assert!(o.status.success(), "render.mjs: {}", String::from_utf8_lossy(&o.stderr));
    let (got, _) = sphere.centre_pixels(&image::open(work.join("sphere.png")).unwrap().to_rgb8());
    // Facing the camera there: E(n)/π of the node's probe.
    let e = bake::probes::irradiance(&sphere.sh, sphere.towards_eye) / std::f32::consts::PI;
    sphere.check("three.js", got, sphere.shown(e));
    let _ = std::fs::remove_dir_all(&work);
}

fn main() {
    use common::trials::{run, Tool};
    let browser: &'static Tool = Box::leak(Box::new(Tool {
        what: "Node with tools/node_modules (`cd tools && npm install`) and Debian's chromium",
        found: ready(),
    }));
    run(vec![
        (
            "the_viewer_in_headless_chromium_shows_the_bake_as_preview_png_does",
            browser,
            the_viewer_in_headless_chromium_shows_the_bake_as_preview_png_does,
        ),
        (
            "the_viewer_readmes_light_group_snippet_mixes_the_full_lightmap_the_right_way_up",
            browser,
            the_viewer_readmes_light_group_snippet_mixes_the_full_lightmap_the_right_way_up,
        ),
        (
            "the_viewer_lights_a_sphere_from_the_probes_as_three_js_light_probes_do",
            browser,
            the_viewer_lights_a_sphere_from_the_probes_as_three_js_light_probes_do,
        ),
        (
            "three_js_light_probes_read_from_probes_json_give_the_bakes_own_irradiance",
            browser,
            three_js_light_probes_read_from_probes_json_give_the_bakes_own_irradiance,
        ),
    ])
}
