//! The command line: exit codes, one-line errors, and what is (not) written.

mod common;

use common::{fixtures, shared_scenes};
use std::process::Command;

fn bake() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bake"))
}

#[test]
fn broken_file_exits_with_code_1_and_one_line_naming_it_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let input = shared_scenes().join("assimp_gltf2_tests/IndexOutOfRange/IndexOutOfRange.gltf");
    let o = bake().arg(&input).arg("--out").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("IndexOutOfRange.gltf") && err.contains("out of range"), "{err}");
    assert!(!out.exists());
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none(), "no temporary leftovers");
}

#[test]
fn failed_bake_leaves_an_existing_output_folder_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "previous bake").unwrap();
    let o = bake()
        .arg(shared_scenes().join("assimp_gltf2_tests/RecursiveNodes/RecursiveNodes.gltf"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(std::fs::read_to_string(out.join("keep.txt")).unwrap(), "previous bake");
}

#[test]
fn scene_without_emitters_exits_with_code_3_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let o = bake()
        .arg(shared_scenes().join("khronos_Box_glTF-Binary/Box.glb"))
        .arg("--out")
        .arg(dir.path().join("b"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing in the scene emits light"));
}

#[test]
fn output_folder_holding_the_input_is_refused_and_the_input_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("CornellBox.glb");
    std::fs::copy(fixtures().join("cornell_box/CornellBox.glb"), &input).unwrap();
    let before = std::fs::read(&input).unwrap();
    let o = bake().arg(&input).arg("--out").arg(dir.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(4));
    assert_eq!(std::fs::read(&input).unwrap(), before);
}

#[test]
fn successful_bake_writes_gltf_bin_lightmaps_and_report_and_keeps_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixtures().join("cornell_box/CornellBox.glb");
    let before = std::fs::read(&input).unwrap();
    let out = dir.path().join("baked");
    let o = bake()
        .arg(&input)
        .args(["--texel-budget", "1024", "--hemicube", "8", "--quiet"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stdout.is_empty(), "--quiet prints nothing");
    for f in ["CornellBox.gltf", "CornellBox.bin", "report.json"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_eq!(std::fs::read_dir(out.join("lightmaps")).unwrap().count(), 5);
    assert_eq!(std::fs::read(&input).unwrap(), before);
}

#[test]
fn the_bundled_demo_prints_no_warning_and_says_its_expected_texel_conditions_on_information_lines() {
    // The README's first command: a correct bake, whose boxes stand on the floor.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let o = bake().arg(fixtures().join("cornell_box/CornellBox.glb")).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(!stderr.contains("warning:") && !stdout.contains("warning:"), "{stderr}{stdout}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["warnings"].as_array().unwrap().len(), 0, "{}", report["warnings"]);
    // Texels under the boxes: relocated, filled from neighbours, one under a coplanar face.
    let notes: Vec<&str> = report["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    for what in ["partly inside geometry", "filled from their valid neighbours", "under another surface"] {
        let note = notes.iter().find(|n| n.contains(what)).unwrap_or_else(|| panic!("no note of {what}: {notes:?}"));
        assert!(stdout.lines().any(|l| l.trim_start().starts_with("texels") && l.contains(note)), "{stdout}");
    }
}

#[test]
fn glb_flag_writes_one_binary_gltf_with_the_exr_lightmaps_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let o = bake()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .args(["--texel-budget", "1024", "--hemicube", "8", "--glb", "-q", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("CornellBox.glb").is_file());
    assert!(!out.join("CornellBox.gltf").exists() && !out.join("CornellBox.bin").exists());
    let g = gltf::Gltf::open(out.join("CornellBox.glb")).expect("a valid .glb");
    assert!(g.blob.is_some());
    let scene = bake::scene::load(&out.join("CornellBox.glb")).expect("loads back");
    let uris: Vec<String> =
        scene.json["images"].as_array().unwrap().iter().filter_map(|i| i["uri"].as_str().map(str::to_string)).collect();
    assert_eq!(uris.len(), 5);
    for u in uris {
        assert!(out.join(&u).is_file(), "{u} beside the .glb");
    }
}

#[test]
fn verbose_prints_one_line_per_stage_and_the_energy_audit() {
    let dir = tempfile::tempdir().unwrap();
    let o = bake()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .args(["--texel-budget", "512", "--hemicube", "8", "--verbose", "--out"])
        .arg(dir.path().join("b"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for stage in ["load", "unwrap", "texels", "bvh", "form factors", "solve", "write", "energy"] {
        assert!(out.lines().any(|l| l.trim_start().starts_with(stage)), "no {stage} line in:\n{out}");
    }
    assert!(out.lines().last().unwrap().starts_with("baked "), "the summary line comes last");
}

/// Every file under `dir`, by relative path.
fn snapshot(dir: &std::path::Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    files
}

fn leftovers(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(".baked."))
        .collect()
}

#[test]
fn bake_killed_while_writing_leaves_the_previous_output_intact_and_the_next_bake_tidies_up() {
    let dir = tempfile::tempdir().unwrap();
    let run = |hemicube: &str, out: &std::path::Path| {
        let mut c = bake();
        c.arg(fixtures().join("cornell_box/CornellBox.glb"))
            .args(["--texel-budget", "1024", "--hemicube", hemicube, "--quiet", "--out"])
            .arg(out);
        c
    };
    // What each setting writes when left alone (report.json holds timings, so it is left out).
    let without_report = |mut files: std::collections::BTreeMap<std::path::PathBuf, Vec<u8>>| {
        files.remove(std::path::Path::new("report.json"));
        files
    };
    let settings = ["8", "12"];
    let complete: Vec<_> = settings
        .iter()
        .map(|h| {
            let o = dir.path().join(format!("ref{h}"));
            assert!(run(h, &o).status().unwrap().success());
            without_report(snapshot(&o))
        })
        .collect();
    let out = dir.path().join("baked");
    assert!(run("8", &out).status().unwrap().success());
    let mut previous = snapshot(&out);
    // Kill the process the moment its temporary folder appears, i.e. while it writes or swaps.
    let mut caught = 0;
    for attempt in 0..40 {
        let k = (attempt + 1) % 2;
        let mut child = run(settings[k], &out).spawn().unwrap();
        loop {
            if !leftovers(dir.path()).is_empty() {
                let _ = child.kill();
                break;
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
        }
        child.wait().unwrap();
        let now = snapshot(&out);
        if now == previous {
            // Killed before the swap: its half-written folder is all it left.
            caught += 1;
            assert!(!leftovers(dir.path()).is_empty(), "attempt {attempt}: no temporary folder");
        } else {
            assert_eq!(without_report(now.clone()), complete[k], "attempt {attempt}: baked/ is neither old nor new");
            previous = now;
        }
        if caught >= 3 {
            break;
        }
    }
    assert!(caught >= 1, "never caught a bake while it wrote");
    assert!(run("8", &out).status().unwrap().success());
    assert_eq!(without_report(snapshot(&out)), complete[0]);
    assert!(
        leftovers(dir.path()).is_empty(),
        "the next bake removes what killed bakes left: {:?}",
        leftovers(dir.path())
    );
}

#[test]
fn sky_exr_that_is_not_an_exr_exits_with_code_1_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("sky.exr");
    std::fs::write(&bad, "not an image").unwrap();
    let out = dir.path().join("baked");
    let o = bake()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .arg("--sky-exr")
        .arg(&bad)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("sky.exr") && err.contains("EXR"), "{err}");
    assert!(!out.exists());
}

#[test]
fn units_radiance_writes_irradiance_over_pi_and_moz_lightmap_intensity_pi() {
    let dir = tempfile::tempdir().unwrap();
    let run = |units: &str| {
        let out = dir.path().join(units);
        let o = bake()
            .arg(fixtures().join("cornell_box/CornellBox.glb"))
            .args(["--texel-budget", "512", "--hemicube", "8", "--quiet", "--units", units, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let (irr, rad) = (run("irradiance"), run("radiance"));
    let doc = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("CornellBox.gltf")).unwrap()).unwrap()
    };
    let (di, dr) = (doc(&irr), doc(&rad));
    let mut compared = 0;
    for (mi, mr) in di["materials"].as_array().unwrap().iter().zip(dr["materials"].as_array().unwrap()) {
        let Some(moz) = mi["extensions"].get("MOZ_lightmap") else { continue };
        assert_eq!(moz["intensity"], 1.0);
        let pi = mr["extensions"]["MOZ_lightmap"]["intensity"].as_f64().unwrap();
        assert!((pi - std::f64::consts::PI).abs() < 1e-12);
        let uri = di["images"]
            [di["textures"][moz["index"].as_u64().unwrap() as usize]["source"].as_u64().unwrap() as usize]["uri"]
            .as_str()
            .unwrap()
            .to_string();
        let uri = urlencoding::decode(&uri).unwrap().to_string();
        let (_, _, a) = bake::lightmap::read_exr(&irr.join(&uri)).unwrap();
        let (_, _, b) = bake::lightmap::read_exr(&rad.join(&uri)).unwrap();
        for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
            assert!((y * std::f32::consts::PI - x).abs() <= 1e-5 * x.abs().max(1e-6), "{x} vs π·{y}");
        }
        compared += 1;
    }
    assert!(compared >= 5);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rad.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["units"], "radiance");
}

#[test]
fn help_explains_every_flag_the_readme_lists_and_the_readme_lists_every_flag() {
    let o = bake().arg("--help").output().unwrap();
    assert!(o.status.success());
    let help = String::from_utf8(o.stdout).unwrap();
    let flags = |text: &str| -> std::collections::BTreeSet<String> {
        text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .filter(|w| w.starts_with("--") && w.len() > 3 && w.as_bytes()[2].is_ascii_lowercase())
            .map(str::to_string)
            .collect()
    };
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let section = &readme[readme.find("## Command line").unwrap()..readme.find("### Exit codes").unwrap()];
    let mut in_help = flags(&help);
    in_help.remove("--help");
    in_help.remove("--version");
    let mut in_readme = flags(section);
    in_readme.remove("--help");
    assert_eq!(in_help, in_readme, "flags in `bake --help` vs the README's command-line section");
    for needle in ["Examples:", "Exit codes:", "3  nothing to bake"] {
        assert!(help.contains(needle), "--help lacks {needle:?}");
    }
}

#[test]
fn quality_preset_sets_the_five_knobs_and_an_explicit_flag_wins() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let o = bake()
            .arg(fixtures().join("cornell_box/CornellBox.glb"))
            .args(["--quiet", "--no-preview", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
    };
    let knobs = |r: &serde_json::Value| {
        let s = &r["settings"];
        bake::Knobs {
            texel_budget: s["unwrap"]["texel_budget"].as_u64().unwrap() as u32,
            hemicube: s["hemicube_resolution"].as_u64().unwrap() as u32,
            patch_size: s["patch_size"].as_u64().unwrap() as u32,
            tolerance: s["solve"]["tolerance"].as_f64().unwrap(),
            interpolate: s["interpolate"].as_f64().unwrap() as f32,
        }
    };
    let draft = run("draft", &["--quality", "draft"]);
    let k = bake::Quality::Draft.knobs();
    assert_eq!(knobs(&draft), k);
    assert_eq!(draft["settings"]["quality"], "draft");
    // Cost follows the preset: 3·N² rays per texel that casts its own hemicube.
    let elements = draft["elements"].as_u64().unwrap();
    let interpolated = draft["rows"]["interpolated"].as_u64().unwrap();
    assert!(elements as u32 <= k.texel_budget * 2);
    assert!(interpolated > 0 && interpolated < elements);
    assert_eq!(draft["rays"].as_u64().unwrap(), (elements - interpolated) * 3 * (k.hemicube * k.hemicube) as u64);
    let mixed = run("mixed", &["--quality", "draft", "--hemicube", "12", "--interpolate", "0"]);
    assert_eq!(knobs(&mixed), bake::Knobs { hemicube: 12, interpolate: 0.0, ..k });
    assert_eq!(mixed["rows"]["interpolated"].as_u64(), Some(0));
    // A box is no level: the preset's hemicube, which a level would cap; an explicit one lifts the cap.
    assert_eq!((draft["level"].as_bool(), draft["hemicube_resolution"].as_u64()), (Some(false), Some(16)));
    assert_eq!(draft["settings"]["level_hemicube"].as_u64(), Some(12));
    assert!(mixed["settings"]["level_hemicube"].is_null());
    // Nor does a box take a level's interpolation, which an explicit --interpolate clears.
    assert_eq!(draft["interpolation"]["stride"].as_u64(), Some(2));
    assert!((draft["interpolation"]["spread"].as_f64().unwrap() as f32 - k.interpolate).abs() < 1e-6);
    assert_eq!(draft["settings"]["level_interpolation"]["stride"].as_u64(), Some(4));
    assert!(mixed["settings"]["level_interpolation"].is_null());
    assert_eq!(bake::Quality::default(), bake::Quality::Medium);
    let d = bake::Settings::default();
    assert_eq!((d.hemicube_resolution, d.interpolate), (bake::Quality::Medium.knobs().hemicube, 0.1));
}

#[test]
fn max_memory_keeps_the_peak_under_the_limit_and_the_lightmaps_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixtures().join("cornell_box/CornellBox.glb");
    // Rows of 5 MiB over a 10 MiB base: half of them is a margin well above the noise of the
    // base's reading (at 8192 texels the rows were 2 MiB, and half of them came within the noise).
    let run = |out: &str, extra: &[&str]| {
        let o = bake()
            .arg(&input)
            .args(["--texel-budget", "16384", "--hemicube", "24", "--no-preview", "--out"])
            .arg(dir.path().join(out))
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(out).join("report.json")).unwrap()).unwrap();
        (String::from_utf8_lossy(&o.stdout).to_string(), report)
    };
    let (_, free) = run("free", &[]);
    let peak = free["peak_memory_mib"].as_f64().unwrap();
    let rows = free["rows"]["mib"].as_f64().unwrap();
    assert!(rows > 1.0, "rows take {rows} MiB");
    // Unlimited, the rows are also decoded for the sweeps, which a limit does not do: a limit
    // that holds half the rows is half of them below the peak without the decoded copy.
    let decoded = free["rows"]["decoded_mib"].as_f64().unwrap();
    assert!(decoded > 4.0 * rows, "decoded {decoded} MiB against {rows} encoded");
    let limit = (peak - decoded - rows / 2.0).floor() as u64;
    let (stdout, tight) = run("tight", &["--max-memory", &limit.to_string()]);
    let kept = tight["rows"]["kept"].as_u64().unwrap();
    let recast = tight["rows"]["recast"].as_u64().unwrap();
    assert!(kept > 0 && recast > 0, "{}", tight["rows"]);
    assert!(
        tight["peak_memory_mib"].as_f64().unwrap() <= limit as f64,
        "peak {} over {limit}",
        tight["peak_memory_mib"]
    );
    assert!(stdout.contains("cast again at every sweep"), "{stdout}");
    assert!(tight["warnings"].as_array().unwrap().iter().all(|w| !w.as_str().unwrap().contains("--max-memory")));
    for entry in std::fs::read_dir(dir.path().join("free/lightmaps")).unwrap() {
        let name = entry.unwrap().file_name();
        let a = std::fs::read(dir.path().join("free/lightmaps").join(&name)).unwrap();
        let b = std::fs::read(dir.path().join("tight/lightmaps").join(&name)).unwrap();
        assert!(a == b, "{name:?} differs");
    }
    // Below what the bake needs without any rows: it still bakes, and says so.
    let (_, floor) = run("floor", &["--max-memory", "1"]);
    assert_eq!(floor["rows"]["kept"].as_u64(), Some(0));
    assert!(floor["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().contains("over --max-memory 1")));
}

#[test]
fn atlas_shared_writes_one_page_for_the_cornell_box_that_all_its_materials_name() {
    // Unwrapped anew: a material whose own TEXCOORD_1 is kept keeps a page of its own.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("baked");
    let o = bake()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .args(["--quality", "draft", "--no-preview", "--atlas", "shared", "--unwrap", "always", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let files: Vec<String> = std::fs::read_dir(out.join("lightmaps"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into())
        .collect();
    assert_eq!(files, ["page_0.exr"]);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("CornellBox.gltf")).unwrap()).unwrap();
    let names: Vec<&str> = r["materials"].as_array().unwrap().iter().map(|m| m["name"].as_str().unwrap()).collect();
    assert_eq!(r["pages"][0]["materials"].as_array().unwrap().len(), names.len());
    assert!(names.len() > 1);
    let textures: std::collections::BTreeSet<u64> = doc["materials"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m["extensions"]["MOZ_lightmap"]["index"].as_u64())
        .collect();
    assert_eq!(textures.len(), 1, "every material names the one page");
    let image = doc["textures"][*textures.first().unwrap() as usize]["source"].as_u64().unwrap() as usize;
    assert_eq!(doc["images"][image]["uri"], "lightmaps/page_0.exr");
}

#[test]
fn a_second_bake_into_the_same_folder_says_cache_hit_in_its_plan_and_summary_and_no_cache_says_off() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = |extra: &[&str]| {
        let o = bake()
            .arg(fixtures().join("cornell_box/CornellBox.glb"))
            .args(["--quality", "draft", "--no-preview", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let plan_line =
        |s: &str| s.lines().find(|l| l.trim_start().starts_with("cache ") && l.contains(':')).unwrap_or("").to_string();
    let first = run(&[]);
    assert!(first.lines().last().unwrap().contains("cache miss"), "{first}");
    assert!(plan_line(&first).contains("build: no cache in"), "{first}");
    let second = run(&[]);
    assert!(second.lines().last().unwrap().contains("cache hit"), "{second}");
    assert!(plan_line(&second).contains("reuse: the unwrap"), "{second}");
    // --plan alone reads the manifest and says the same.
    let o = bake()
        .arg(fixtures().join("cornell_box/CornellBox.glb"))
        .args(["--quality", "draft", "--plan", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("reuse: the unwrap"), "{}", String::from_utf8_lossy(&o.stdout));
    let off = run(&["--no-cache"]);
    assert!(off.lines().last().unwrap().contains("cache off"), "{off}");
    assert!(!out.join(".cache").exists(), "--no-cache writes none and the folder it replaced had the only one");
}

/// Runs `bake` on `input` (into a fresh folder) and returns its exit code and stderr, or fails if
/// it has not ended in 60 s.
fn bake_within_a_minute(input: &std::path::Path, extra: &[&str]) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    let mut child = bake()
        .arg(input)
        .args(extra)
        .arg("--out")
        .arg(dir.path().join("out"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    for _ in 0..600 {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            assert!(!dir.path().join("out").exists(), "nothing is written");
            return (status.code(), err);
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let _ = child.kill();
    panic!("bake {} did not end: it reads forever", input.display());
}

#[test]
fn a_path_that_is_not_a_regular_file_is_refused_at_once_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("scene.gltf");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    for path in [std::path::PathBuf::from("/dev/zero"), fifo.clone(), dir.path().to_path_buf()] {
        let (code, err) = bake_within_a_minute(&path, &[]);
        assert_eq!(code, Some(1), "{}: {err}", path.display());
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains(&path.display().to_string()) && err.contains("regular file") || err.contains("folder"),
            "{err}"
        );
    }
    // A buffer whose URI names a FIFO is refused the same way.
    let mut doc = common::bakeable::lit_floor().json();
    doc["buffers"][0]["uri"] = serde_json::json!("scene.gltf");
    let gltf = dir.path().join("floor.gltf");
    std::fs::write(&gltf, serde_json::to_string(&doc).unwrap()).unwrap();
    let (code, err) = bake_within_a_minute(&gltf, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("buffer 0") && err.contains("regular file"), "{err}");
}

#[test]
fn a_file_without_a_scene_is_nothing_to_bake() {
    let dir = tempfile::tempdir().unwrap();
    let mut doc = common::bakeable::lit_floor().json();
    let o = doc.as_object_mut().unwrap();
    o.remove("scene");
    o.remove("scenes");
    let gltf = dir.path().join("no_scene.gltf");
    std::fs::write(&gltf, serde_json::to_string(&doc).unwrap()).unwrap();
    let (code, err) = bake_within_a_minute(&gltf, &[]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("has no scene"), "{err}");
}
