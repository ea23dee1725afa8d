//! tools/reference.py (Mitsuba 3) checked against closed-form answers before it is trusted as the
//! reference of the accuracy–time curve. `.ci/run` installs it (tools/.venv-ref); without it the
//! tests that run it show as ignored (in CI, where `CI` is set, they fail instead).

mod common;

use bake::{bake, Settings};
use common::{point_to_polygon, Mat, SceneBuilder};
use glam::{Quat, Vec3};
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The reference's Python (tools/.venv-ref).
fn python() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/.venv-ref/bin/python")
}

struct Texel {
    point: Vec3,
    reference: f64,
    error: f64,
    bake: f64,
}

/// Bakes `scene`, runs the reference on it and returns its per-texel results (red channel).
fn reference(py: &Path, scene: &Path, spp: u32, budget: u32) -> (Vec<Texel>, Value) {
    let out = scene.parent().unwrap().join("baked");
    let mut s = Settings::default();
    s.unwrap.texel_budget = budget;
    s.hemicube_resolution = 16;
    s.preview = false;
    bake(scene, &out, &s).unwrap();
    let gltf = out.join(format!("{}.gltf", scene.file_stem().unwrap().to_string_lossy()));
    let json_path = out.join("reference.json");
    let o = Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/reference.py"))
        .arg(&gltf)
        .args(["--spp", &spp.to_string(), "--json"])
        .arg(&json_path)
        .output()
        .unwrap();
    assert!(o.status.success(), "reference.py failed: {}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    let t = &v["texels"];
    let n = t["reference"].as_array().unwrap().len();
    let texels = (0..n)
        .map(|i| {
            let p = &t["point"][i];
            Texel {
                point: Vec3::new(
                    p[0].as_f64().unwrap() as f32,
                    p[1].as_f64().unwrap() as f32,
                    p[2].as_f64().unwrap() as f32,
                ),
                reference: t["reference"][i][0].as_f64().unwrap(),
                error: t["standard_error"][i][0].as_f64().unwrap(),
                bake: t["bake"][i][0].as_f64().unwrap(),
            }
        })
        .collect();
    (texels, v)
}

/// Every texel within 5 standard errors (plus `slack` × expected) of `expected(point)`, and the
/// mean within `mean_tol`.
fn check(texels: &[Texel], expected: impl Fn(Vec3) -> f64, slack: f64, mean_tol: f64, what: &str) {
    assert!(texels.len() > 50, "{what}: only {} texels", texels.len());
    let (mut sum_ref, mut sum_exp) = (0.0, 0.0);
    let mut outside = 0;
    for t in texels {
        let e = expected(t.point);
        sum_ref += t.reference;
        sum_exp += e;
        if (t.reference - e).abs() > 5.0 * t.error + slack * e.abs() {
            outside += 1;
        }
    }
    let mean_err = (sum_ref - sum_exp).abs() / sum_exp;
    eprintln!("{what}: mean off by {:.3} %, {outside} of {} texels outside 5σ", 100.0 * mean_err, texels.len());
    assert!(mean_err < mean_tol, "{what}: reference mean off by {:.3} %", 100.0 * mean_err);
    // 5σ: a fair estimator with a known σ leaves one texel in ~10⁶ outside; σ is itself estimated
    // from the samples and comes out low where a few long paths carry the light, so allow 2 %.
    assert!(outside <= texels.len() / 50, "{what}: {outside} texels outside 5σ");
}

fn furnace(rho: f32) {
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let l = 2.0f32;
    let m = sb.material(Mat::emitter(l, rho));
    sb.cube(Vec3::ZERO, Vec3::ONE, m, true, 2);
    let path = sb.write(dir.path(), "furnace.gltf");
    let (texels, _) = reference(&py, &path, 256, 384);
    let exact = PI * l as f64 / (1.0 - rho as f64);
    check(&texels, |_| exact, 1e-3, 0.01, &format!("furnace ρ = {rho}"));
    // And what the tool is for: the bake (0.01 % off here) agrees with it.
    let (b, r): (f64, f64) =
        texels.iter().map(|t| (t.bake, t.reference)).fold((0.0, 0.0), |a, x| (a.0 + x.0, a.1 + x.1));
    assert!((b / r - 1.0).abs() < 0.01, "bake / reference = {}", b / r);
}

fn reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_5() {
    furnace(0.5);
}

fn reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_95_without_roulette_bias() {
    furnace(0.95);
}

fn reference_gives_lamberts_contour_formula_under_an_emitting_square() {
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let light = sb.material(Mat::emitter(1.0, 0.0));
    let v = Vec3::new;
    sb.quad([v(0., 0., 0.), v(1., 0., 0.), v(1., 1., 0.), v(0., 1., 0.)], black, 1);
    let emitter = [v(0., 0., 1.), v(0., 1., 1.), v(1., 1., 1.), v(1., 0., 1.)];
    sb.quad(emitter, light, 1);
    let path = sb.write(dir.path(), "plates.gltf");
    let (texels, _) = reference(&py, &path, 256, 1024);
    // The receiver's texels (the emitter's own face the black receiver and get nothing).
    let receiver: Vec<Texel> = texels.into_iter().filter(|t| t.point.z.abs() < 1e-4).collect();
    check(&receiver, |p| PI * point_to_polygon(p, Vec3::Z, &emitter), 1e-3, 0.005, "plates");
}

fn reference_gives_i_cos_over_d_squared_under_a_point_light() {
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    let mut sb = SceneBuilder::default();
    let black = sb.material(Mat::diffuse(0.0));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], black, 2);
    let (i_cd, light) = (100.0f64, v(0.3, 1.5, -0.2));
    sb.light(json!({"type": "point", "intensity": i_cd}), light, Quat::IDENTITY);
    let path = sb.write(dir.path(), "point.gltf");
    let (texels, _) = reference(&py, &path, 16, 1024);
    let expected = |p: Vec3| {
        let d = (light - p).as_dvec3();
        i_cd * d.y / d.length().powi(3)
    };
    check(&texels, expected, 1e-4, 1e-4, "point light");
}

fn curve_tool_writes_the_csv_plot_and_table_and_sampling_the_light_directly_lowers_the_error() {
    let py = python();
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/curve.py"))
        .args(["--quick", "--scenes", "cornell", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "curve.py failed: {}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(dir.path().join("accuracy_time.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (knob, value, error, seconds) = (col("knob"), col("value"), col("error"), col("seconds"));
    for r in &rows {
        let (e, s): (f64, f64) = (r[error].parse().unwrap(), r[seconds].parse().unwrap());
        assert!(e.is_finite() && e > 0.0 && s > 0.0, "{r:?}");
    }
    let err_at = |k: &str, v: &str| -> f64 {
        rows.iter().find(|r| r[knob] == k && r[value] == v).unwrap_or_else(|| panic!("no row {k} {v}"))[error]
            .parse()
            .unwrap()
    };
    // Through the medium preset's 16² hemicube alone the small ceiling light aliases (about 7 % on
    // the Cornell box); sampled directly, the error is the texel density's (under 1 %).
    assert!(
        err_at("emitter-sampling", "off") > 2.0 * err_at("preset", "medium"),
        "emitter sampling off {} against medium {}",
        err_at("emitter-sampling", "off"),
        err_at("preset", "medium")
    );
    let png = image::open(dir.path().join("accuracy_time.png")).unwrap();
    assert!(png.width() > 400 && png.height() > 200);
    assert!(std::fs::read_to_string(dir.path().join("accuracy_time.md")).unwrap().lines().count() == rows.len() + 2);
}

fn curve_tool_sweeps_around_the_medium_preset_that_the_baker_uses() {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/curve.py")).unwrap();
    let line = text.lines().find(|l| l.starts_with("MEDIUM = {")).expect("MEDIUM in tools/curve.py");
    let num = |key: &str| -> f64 {
        let rest = &line[line.find(&format!("\"{key}\": ")).unwrap() + key.len() + 4..];
        rest[..rest.find([',', '}']).unwrap()].trim().parse().unwrap()
    };
    let k = bake::Quality::Medium.knobs();
    assert_eq!(num("texel-budget"), k.texel_budget as f64);
    assert_eq!(num("hemicube"), k.hemicube as f64);
    assert_eq!(num("patch-size"), k.patch_size as f64);
    assert_eq!(num("tolerance"), k.tolerance);
    assert_eq!(num("interpolate") as f32, k.interpolate);
}

/// Bakes `scene` with `flags` (and `--probes`), keeps the probes `pick` chooses from probes.json,
/// runs `reference.py --probes` on them and returns its per-probe results.
fn probes_against_mitsuba(scene: &Path, flags: &[&str], pick: impl Fn(&[Value]) -> Vec<Value>) -> Vec<Value> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    common::bake_cli(scene, &out, &[&["--quiet", "--no-preview"], flags].concat());
    let mut set: Value = serde_json::from_slice(&std::fs::read(out.join("probes.json")).unwrap()).unwrap();
    let chosen = pick(set["probes"].as_array().unwrap());
    assert!(!chosen.is_empty(), "no probe chosen from {}", scene.display());
    set["probes"] = Value::Array(chosen);
    let few = out.join("few.json");
    std::fs::write(&few, serde_json::to_string(&set).unwrap()).unwrap();
    let stem = scene.file_stem().unwrap().to_string_lossy().to_string();
    let json_path = out.join("probes-reference.json");
    let o = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/reference.py"))
        .arg(out.join(format!("{stem}.gltf")))
        .args(["--probes", few.to_str().unwrap(), "--directions", "400000", "--spp", "4096", "--json"])
        .arg(&json_path)
        .output()
        .unwrap();
    assert!(o.status.success(), "reference.py --probes: {}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let v: Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    v["probes"].as_array().unwrap().clone()
}

/// The mean over probes of one of reference.py's per-probe figures.
fn mean_of(probes: &[Value], key: &str) -> f64 {
    probes.iter().map(|p| p[key].as_f64().unwrap()).sum::<f64>() / probes.len() as f64
}

fn probes_in_the_cornell_box_give_mitsubas_projected_irradiance_within_3_percent() {
    let cornell = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/cornell_box/CornellBox.glb");
    // The eight grid nodes nearest the box's centre (the box spans about 556 × 549 × 559).
    let probes = probes_against_mitsuba(&cornell, &["--probes", "150"], |all| {
        let mut v = all.to_vec();
        let d = |p: &Value| {
            let q: [f32; 3] = serde_json::from_value(p["position"].clone()).unwrap();
            (Vec3::from(q) - Vec3::new(-278.0, 274.0, -279.0)).length()
        };
        v.sort_by(|a, b| d(a).total_cmp(&d(b)));
        v.truncate(8);
        v
    });
    let (gather, truncation) =
        (mean_of(&probes, "bake_against_projected"), mean_of(&probes, "projected_against_exact"));
    eprintln!("Cornell box, 8 probes: bake against Mitsuba's SH projection {:.2} %, the projection against Mitsuba's irradiance {:.2} %", 100.0 * gather, 100.0 * truncation);
    assert!(probes.iter().all(|p| p["bake_against_projected"].as_f64().unwrap() < 0.03), "{probes:?}");
    // L2 truncation under a small ceiling light costs several per cent (about 7 % at the centre).
    assert!((0.03..0.12).contains(&truncation), "truncation {truncation}");
}

fn probes_inside_the_level_give_mitsubas_projected_irradiance_within_3_percent() {
    let pandora = common::shared_scenes().join("calinou_pandora/pandora.gltf");
    // Six of the probes that see the sky only in part (c00 between 0.2 and 1.5 where the open sky
    // gives 3.5), every so many in the file's order.
    let probes = probes_against_mitsuba(&pandora, &["--sky", "1,1,1", "--probes", "auto"], |all| {
        let inside: Vec<Value> =
            all.iter().filter(|p| (0.2..1.5).contains(&p["sh"][0][0].as_f64().unwrap())).cloned().collect();
        let step = (inside.len() / 6).max(1);
        inside.into_iter().step_by(step).take(6).collect()
    });
    let gather = mean_of(&probes, "bake_against_projected");
    eprintln!("pandora, {} probes: bake against Mitsuba's SH projection {:.2} %, the projection against Mitsuba's irradiance {:.2} %", probes.len(), 100.0 * gather, 100.0 * mean_of(&probes, "projected_against_exact"));
    assert!(gather < 0.03, "mean {gather}: {probes:?}");
}

fn main() {
    use common::trials::{run, Tool};
    let tool = |what, found| -> &'static Tool { Box::leak(Box::new(Tool { what, found })) };
    let mitsuba = tool("Mitsuba 3 (pip mitsuba in tools/.venv-ref)", python().is_file());
    let none = tool("nothing", true);
    run(vec![
        (
            "reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_5",
            mitsuba,
            reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_5,
        ),
        (
            "reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_95_without_roulette_bias",
            mitsuba,
            reference_gives_the_white_furnace_pi_l_over_one_minus_rho_at_rho_0_95_without_roulette_bias,
        ),
        (
            "reference_gives_lamberts_contour_formula_under_an_emitting_square",
            mitsuba,
            reference_gives_lamberts_contour_formula_under_an_emitting_square,
        ),
        (
            "reference_gives_i_cos_over_d_squared_under_a_point_light",
            mitsuba,
            reference_gives_i_cos_over_d_squared_under_a_point_light,
        ),
        (
            "curve_tool_writes_the_csv_plot_and_table_and_sampling_the_light_directly_lowers_the_error",
            mitsuba,
            curve_tool_writes_the_csv_plot_and_table_and_sampling_the_light_directly_lowers_the_error,
        ),
        (
            "probes_in_the_cornell_box_give_mitsubas_projected_irradiance_within_3_percent",
            mitsuba,
            probes_in_the_cornell_box_give_mitsubas_projected_irradiance_within_3_percent,
        ),
        (
            "probes_inside_the_level_give_mitsubas_projected_irradiance_within_3_percent",
            mitsuba,
            probes_inside_the_level_give_mitsubas_projected_irradiance_within_3_percent,
        ),
        (
            "curve_tool_sweeps_around_the_medium_preset_that_the_baker_uses",
            none,
            curve_tool_sweeps_around_the_medium_preset_that_the_baker_uses,
        ),
    ])
}
