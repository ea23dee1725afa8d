//! The plan: what a scene calls for, printed before the work, and counters that show nothing else ran.

mod common;

use bake::{bake_in_memory, Settings};
use common::{fixtures, shared_scenes, Mat, SceneBuilder};
use glam::Vec3;
use std::process::Command;

fn cheap() -> Settings {
    let mut s = Settings::default();
    s.unwrap.texel_budget = 1024;
    s.hemicube_resolution = 8;
    s
}

fn effect<'a>(b: &'a bake::Baked, name: &str) -> &'a bake::plan::Effect {
    b.report.plan.effects.iter().find(|e| e.name == name).unwrap()
}

#[test]
fn a_scene_without_lights_textures_or_masks_casts_no_shadow_ray_decodes_no_image_and_tests_no_alpha() {
    let b = bake_in_memory(&fixtures().join("cornell_box/CornellBox.glb"), &cheap()).unwrap();
    let c = &b.report.counters;
    assert_eq!((c.shadow_rays, c.textures_decoded, c.alpha_tests), (0, 0, 0));
    assert!(!effect(&b, "punctual lights").on && !effect(&b, "textures").on);
    assert!(effect(&b, "emissive surfaces").on && effect(&b, "hemicube gather").on);
    assert!(c.hemicube_rays > 0 && c.bounce_sweeps > 0);
    // The box is open at the front: once measured, the plan says a sky would matter.
    let open = b.report.plan.openness.as_deref().unwrap();
    assert!(open.contains("the scene is open, a --sky would light it"), "{open}");
}

#[test]
fn a_closed_room_is_reported_closed_once_its_hemicubes_have_measured_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let m = sb.material(Mat::emitter(1.0, 0.5));
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 1);
    let path = sb.write(dir.path(), "room.gltf");
    let b = bake_in_memory(&path, &cheap()).unwrap();
    let closed = b.report.plan.openness.as_deref().unwrap();
    assert!(closed.starts_with("closed: 0.00 %"), "{closed}");
}

#[test]
fn a_textured_scene_decodes_exactly_the_images_its_materials_read() {
    let mut s = cheap();
    s.sky = [1.0; 3];
    let b = bake_in_memory(&shared_scenes().join("khronos_BoxTextured_glTF/BoxTextured.gltf"), &s).unwrap();
    assert_eq!(b.report.counters.textures_decoded, 1);
    assert!(effect(&b, "textures").on && effect(&b, "textures").reason.contains("base colour of"));
}

#[test]
fn black_surfaces_under_an_emitter_get_one_gather_and_no_bounce_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let light = sb.material(Mat::emitter(5.0, 0.0));
    let v = Vec3::new;
    sb.quad([v(-1., 0., -1.), v(-1., 0., 1.), v(1., 0., 1.), v(1., 0., -1.)], black, 2);
    sb.quad([v(-0.5, 1., -0.5), v(0.5, 1., -0.5), v(0.5, 1., 0.5), v(-0.5, 1., 0.5)], light, 1);
    let path = sb.write(dir.path(), "black.gltf");
    let b = bake_in_memory(&path, &cheap()).unwrap();
    assert_eq!((b.report.counters.solver_sweeps, b.report.counters.bounce_sweeps), (1, 0));
    assert!(!effect(&b, "bounces").on && effect(&b, "bounces").reason.contains("black"));
    assert_eq!(b.report.plan.bounces, 0);
}

fn bake_cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bake"))
}

#[test]
fn every_bake_prints_its_plan_first_and_writes_it_into_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let o = bake_cli()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .args(["--texel-budget", "512", "--hemicube", "8", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(lines[0].starts_with("plan for "), "{stdout}");
    for name in ["emissive surfaces", "punctual lights", "sky", "textures", "alpha mask", "hemicube gather", "bounces"]
    {
        let line =
            lines.iter().find(|l| l.trim_start().starts_with(name)).unwrap_or_else(|| panic!("{name}: {stdout}"));
        assert!(line.contains(" on ") || line.contains(" off "), "{line}");
    }
    assert!(lines.last().unwrap().starts_with("baked "));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(report["plan"]["effects"].as_array().unwrap().len() >= 7);
    assert_eq!(report["counters"]["shadow_rays"], 0);
}

#[test]
fn plan_flag_prints_the_plan_and_bakes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let o = bake_cli()
        .arg("--plan")
        .arg(shared_scenes().join("khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("punctual lights    on   5 point"), "{stdout}");
    assert!(!out.exists() && std::fs::read_dir(dir.path()).unwrap().next().is_none());
    // A scene with nothing emitting says so in its plan.
    let o = bake_cli().arg("--plan").arg(shared_scenes().join("khronos_Box_glTF-Binary/Box.glb")).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && stdout.contains("hemicube gather    off  nothing emits light"), "{stdout}");
}

#[test]
fn the_sky_outline_casts_only_under_a_sky_and_its_rays_are_counted() {
    let cornell = fixtures().join("cornell_box/CornellBox.glb");
    let rays = |sky: f32, outline: u32| {
        let mut s = cheap();
        s.sky = [sky; 3];
        s.sky_outline = outline;
        let b = bake_in_memory(&cornell, &s).unwrap();
        (b.report.counters.hemicube_rays, effect(&b, "sky outline").on)
    };
    // Without a sky nothing escapes that carries light: not one ray more, and the plan says so.
    let (dark, dark_on) = rays(0.0, 2);
    assert_eq!((dark, dark_on), (rays(0.0, 0).0, false));
    // Under one the box's open front is the sky's edge: its cells cast their parts.
    let ((lit, lit_on), (plain, plain_on)) = (rays(1.0, 2), rays(1.0, 0));
    assert!(lit_on && !plain_on);
    assert!(lit > plain, "{lit} rays with the outline, {plain} without");
}
