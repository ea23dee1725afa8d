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

fn bevy_lights_a_sphere_from_probes_ktx2_as_its_ambient_cubes_say() {
    let work = std::env::temp_dir().join(format!("bake-bevy-sphere-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    bake(&root().join("fixtures/cornell_box/CornellBox.glb"), &work, &["--quiet", "--probes", "150"]);
    let sphere = common::sphere::Sphere::of(&work);
    let picture = render(&work.join("CornellBox.gltf"), &work.join("sphere.png"), &["--sphere", &sphere.at()]);
    let (got, _) = sphere.centre_pixels(&picture);
    // Bevy reads the volume where the fragment is: the sphere's point facing the camera (its
    // radius is a twelfth of the volume's least side), trilinear over the nodes' ambient cubes,
    // blended by the normal's squared components (Valve's ambient cube).
    let set: serde_json::Value = serde_json::from_slice(&std::fs::read(work.join("probes.json")).unwrap()).unwrap();
    let g = &set["grid"];
    let num = |v: &serde_json::Value| v.as_f64().unwrap() as f32;
    let (origin, spacing) =
        (glam::Vec3::new(num(&g["origin"][0]), num(&g["origin"][1]), num(&g["origin"][2])), num(&g["spacing"]));
    let counts: [usize; 3] = serde_json::from_value(g["counts"].clone()).unwrap();
    let radius = counts.iter().map(|&c| c as f32 * spacing).fold(f32::INFINITY, f32::min) / 12.0;
    let n = sphere.towards_eye;
    let at = sphere.centre + n * radius;
    let file = std::fs::read(work.join("probes.ktx2")).unwrap();
    let ktx = ktx2::Reader::new(&file[..]).unwrap();
    let data = ktx.levels().next().unwrap().data.to_vec();
    let [rx, ry, rz] = counts;
    let texel =
        |x: usize, t: usize, p: usize| {
            let i = ((p * 2 * ry + t) * rx + x) * 8;
            glam::Vec3::from([0, 1, 2].map(|c| {
                exr::prelude::f16::from_bits(u16::from_le_bytes([data[i + 2 * c], data[i + 2 * c + 1]])).to_f32()
            }))
        };
    let f = ((at - origin) / spacing).to_array();
    let mut radiance = glam::Vec3::ZERO;
    for axis in 0..3 {
        let t_off = if n[axis] < 0.0 { ry } else { 0 };
        let mut side = glam::Vec3::ZERO;
        for corner in 0..8 {
            let (mut idx, mut w) = ([0usize; 3], 1.0);
            for a in 0..3 {
                let v = f[a].clamp(0.0, counts[a] as f32 - 1.0);
                let i0 = (v.floor() as usize).min(counts[a].saturating_sub(2));
                let frac = v - i0 as f32;
                let up = (corner >> a) & 1 == 1;
                idx[a] = (i0 + up as usize).min(counts[a] - 1);
                w *= if up { frac } else { 1.0 - frac };
            }
            side += texel(idx[0], idx[1] + t_off, idx[2] + axis * rz) * w;
        }
        radiance += side * n[axis] * n[axis];
    }
    sphere.check("Bevy", got, sphere.shown(radiance));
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
        (
            "bevy_lights_a_sphere_from_probes_ktx2_as_its_ambient_cubes_say",
            bevy,
            bevy_lights_a_sphere_from_probes_ktx2_as_its_ambient_cubes_say,
        ),
    ])
}
