//! `cargo run --release --example bench`: throughput of the form-factor pass against raw obvhs
//! traversal of the very same rays, and wall time per stage, for the Cornell box and a larger
//! shared scene; then how cost grows with texel count (five sizes of the Cornell box, the fitted
//! exponent) and peak memory per texel (each size baked by the `bake` binary, which reports its
//! own peak); last the large scenes (two shared objects, the shared pandora level and the
//! synthetic level of tools/make_level.py) at the default preset: time and peak memory per stage,
//! and their unwrap (utilization, charts, median chart, covered texels over what the surface
//! calls for, the unwrap's share of the bake, the peak). Prints markdown tables; medians of 5
//! interleaved runs (3 for the sizes, 1 for the large scenes). `--pass` prints the throughput
//! table alone, `--large` the large scenes' tables alone, `--production` pandora from the default
//! density to production density (1.25 M texels), `--directional` what direction maps add,
//! `--direction-encodings` what each direction encoding loses at tilted normals
//! ([`bake::direction::study`]), `--rooms` the hard rooms of tools/make_room.py and a level in one
//! material-less mesh (audit, what shading normals add, peaks, the unwrap's share), `--level-error`
//! pandora and the synthetic level at the default preset against a bake of the same unwrap in
//! which every texel casts a hemicube of 48 (texel error mean, p95, p99; the same and the time
//! ratio for `--sky-outline 0`, baked in the same run (medians of three, interleaved); and hemicube 32 against it, to show how
//! converged it is; both references kept in target/bench-reference; `--pictures` also writes
//! tools/curve/NAME_against_converged.png, the default's preview beside the converged bake's), `--probes`
//! what `--probes auto` and `--probes 2` add to pandora's and the synthetic level's bake.

use bake::formfactor::{self, ElementFrame};
use bake::hemicube::Hemicube;
use bake::trace::Tracer;
use bake::{bake_in_memory, form_factor_settings, raster, scene, unwrap, Settings};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The `bake` binary of this build (target/<profile>/bake, beside the examples folder).
fn bake_exe() -> PathBuf {
    let me = std::env::current_exe().expect("own path");
    let dir = me.parent().expect("examples folder");
    let exe = dir.parent().unwrap_or(dir).join("bake");
    assert!(exe.is_file(), "{} missing: `cargo build --release` first", exe.display());
    exe
}

/// Least-squares slope of (log texels, log time) points.
fn log_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / points.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// A scene's texels, unwrap, BVH and form-factor settings, prepared as a bake prepares them
/// (visibility-split patches, straddling texels marked), with emitter sampling off so that the
/// hemicube casts every ray a raw traversal of the same texels does.
fn prepared(
    path: &Path,
    settings: &Settings,
) -> (scene::Scene, raster::Texels, unwrap::Unwrap, Tracer, formfactor::FormFactorSettings) {
    let sc = scene::load(path).expect("scene loads");
    let uw = unwrap::unwrap(&sc, &settings.unwrap).expect("unwraps");
    let mut tx = raster::build(&sc, &uw, settings.patch_size);
    let tracer = Tracer::build(&sc);
    let mut ff = form_factor_settings(&sc, settings);
    ff.sample_emitters = false;
    raster::prepare_for_gather(&mut tx, &sc, &uw, &tracer, ff.offset);
    (sc, tx, uw, tracer, ff)
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // `--large`: the large scenes' tables alone (stage times and peaks, the unwrap's figures).
    if std::env::args().any(|a| a == "--large") {
        large(root);
        return;
    }
    // `--level-error`: levels at the default preset against a converged bake of the same unwrap.
    if std::env::args().any(|a| a == "--level-error") {
        level_error(root);
        return;
    }
    // `--rooms`: the hard rooms of tools/make_room.py and a level in one material-less mesh.
    if std::env::args().any(|a| a == "--rooms") {
        rooms(root);
        return;
    }
    // `--coherence`: raw traversal of a level's hemicube rays, a texel's at a time or a
    // direction's for a run of neighbouring texels at a time.
    if std::env::args().any(|a| a == "--coherence") {
        coherence(root);
        return;
    }
    // `--probes`: what `--probes auto` (and 2 m) adds to a level's bake.
    if std::env::args().any(|a| a == "--probes") {
        probes(root);
        return;
    }
    // `--production`: pandora from the default density to production density (1.25 M texels).
    if std::env::args().any(|a| a == "--production") {
        production(root);
        return;
    }
    // `--shards`: a split bake of pandora, 1, 2 and 4 shards a round, shard by shard.
    if std::env::args().any(|a| a == "--shards") {
        shards(root);
        return;
    }
    // `--relight`: a full bake against re-bakes through the cache after a light-only and a
    // material-only change.
    if std::env::args().any(|a| a == "--relight") {
        relight(root);
        return;
    }
    // `--direction-encodings`: what one direction vector loses against one per channel and L1 SH
    // per channel, at tilted shading normals ([`bake::direction::study`]).
    if std::env::args().any(|a| a == "--direction-encodings") {
        direction_encodings(root);
        return;
    }
    // `--directional`: what direction maps add, in time and memory, on normal-mapped scenes.
    if std::env::args().any(|a| a == "--directional") {
        directional(root);
        return;
    }
    let scenes: Vec<PathBuf> = vec![
        root.join("fixtures/cornell_box/CornellBox.glb"),
        root.join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf"),
    ];
    let settings = Settings::default();
    println!(
        "threads: {}, hemicube {}, texel budget {}\n",
        rayon::current_num_threads(),
        settings.hemicube_resolution,
        settings.unwrap.texel_budget
    );
    println!("| scene | triangles | texels | rays | form-factor pass | raw traversal | pass / raw |");
    println!("|---|---|---|---|---|---|---|");
    let mut stage_rows = Vec::new();
    for path in &scenes {
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let (sc, tx, uw, tracer, ff) = prepared(path, &settings);
        let cube = Hemicube::new(settings.hemicube_resolution);
        let (mut pass, mut raw, mut raw2) = (Vec::new(), Vec::new(), Vec::new());
        let mut rays = 0u64;
        for _ in 0..5 {
            let t = Instant::now();
            let caster = formfactor::Caster::new(&sc, &tx, &uw, &tracer, &cube, &ff);
            let rows = formfactor::compute(&caster, None, None, &|_| {});
            pass.push(t.elapsed().as_secs_f64());
            rays = rows.rays;
            // Every texel's hemicube rays traced by `trace`, which returns the hits it found.
            let timed = |trace: &(dyn Fn(&ElementFrame) -> u64 + Sync)| {
                let t = Instant::now();
                let hits: u64 =
                    tx.elements.par_iter().with_min_len(16).map(|e| trace(&ElementFrame::new(e, &ff))).sum();
                (t.elapsed().as_secs_f64(), hits)
            };
            let (seconds, hits) = timed(&|f| {
                cube.directions.iter().filter(|d| tracer.closest(f.origin, f.direction(**d)).is_some()).count() as u64
            });
            raw.push(seconds);
            assert!(hits <= rays);
            let (seconds, hits2) = timed(&|f| {
                let mut n = 0u64;
                tracer.closest_from(f.origin, cube.directions.iter().map(|d| f.direction(*d)), |_, _, h| {
                    n += h.is_some() as u64
                });
                n
            });
            raw2.push(seconds);
            assert_eq!(hits, hits2, "the two raw forms trace the same rays");
        }
        // Raw traversal at its fastest: a ray at a time or the pass's own loop, whichever ran faster.
        let (p, r) = (median(pass), median(raw).min(median(raw2)));
        println!(
            "| {name} | {} | {} | {rays} | {:.3} s, {:.2} Mray/s | {:.3} s, {:.2} Mray/s | {:.0} % |",
            tracer.tris.len(),
            tx.elements.len(),
            p,
            rays as f64 / p / 1e6,
            r,
            rays as f64 / r / 1e6,
            100.0 * r / p
        );
        let b = bake_in_memory(path, &settings).expect("bakes");
        stage_rows.push((name, b.report.timings));
    }
    // `--pass`: the throughput table alone (for profiling the form-factor pass).
    if !std::env::args().any(|a| a == "--pass") {
        scaling(root);
        large(root);
    }
    println!("\n| scene | load | unwrap | texels | BVH | form factors | solve |");
    println!("|---|---|---|---|---|---|---|");
    for (name, t) in stage_rows {
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            t.load, t.unwrap, t.texels, t.bvh, t.form_factors, t.solve
        );
    }
}

/// Five sizes of the Cornell box, an eighth of the default budget to twice it, at the default hemicube: bake time against texels (log-log slope)
/// and the bake binary's own peak memory per texel.
fn scaling(root: &Path) {
    let input = root.join("fixtures/cornell_box/CornellBox.glb");
    let exe = bake_exe();
    let out = std::env::temp_dir().join(format!("bake-bench-{}", std::process::id()));
    println!("\n| texel budget | texels | bake (median of 3) | form factors | rows | peak memory | per texel |");
    println!("|---|---|---|---|---|---|---|");
    let mut points = Vec::new();
    let mut memory = Vec::new();
    // Around the default budget: an eighth of it to twice it.
    let d = Settings::default().unwrap.texel_budget;
    for budget in [d / 8, d / 4, d / 2, d, 2 * d] {
        let mut walls = Vec::new();
        let mut last = serde_json::Value::Null;
        for _ in 0..3 {
            let t = Instant::now();
            let status = std::process::Command::new(&exe)
                .arg(&input)
                .args(["--quiet", "--no-preview", "--texel-budget", &budget.to_string(), "--out"])
                .arg(&out)
                .status()
                .expect("bake runs");
            walls.push(t.elapsed().as_secs_f64());
            assert!(status.success(), "bake failed");
            last = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        }
        let texels = last["elements"].as_f64().unwrap();
        let ff = last["timings"]["form_factors"].as_f64().unwrap();
        let peak = last["peak_memory_mib"].as_f64().unwrap_or(f64::NAN);
        let rows = last["rows"]["mib"].as_f64().unwrap_or(f64::NAN);
        let wall = median(walls);
        println!(
            "| {budget} | {texels} | {wall:.2} s | {ff:.2} s | {rows:.1} MiB | {peak:.1} MiB | {:.2} KiB |",
            peak * 1024.0 / texels
        );
        points.push((texels.ln(), wall.ln()));
        memory.push((texels, peak));
    }
    // The default bake as it is run, preview included (the table leaves the preview out: its fixed
    // cost would flatten the slope).
    let mut peaks = Vec::new();
    let mut texels = 0.0;
    for _ in 0..3 {
        let status = std::process::Command::new(&exe)
            .arg(&input)
            .args(["--quiet", "--out"])
            .arg(&out)
            .status()
            .expect("bake runs");
        assert!(status.success(), "bake failed");
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        texels = r["elements"].as_f64().unwrap();
        peaks.push(r["peak_memory_mib"].as_f64().unwrap_or(f64::NAN));
    }
    let peak = median(peaks);
    println!(
        "\nthe default bake as run (preview on, median of 3): peak {peak:.1} MiB for {texels} texels, {:.2} KiB per texel",
        peak * 1024.0 / texels
    );
    let _ = std::fs::remove_dir_all(&out);
    let slope = log_slope(&points);
    println!("\ncost grows as texels^{slope:.2} (least-squares slope of log time against log texels)");
    // What each texel adds: the step in peak memory from the smallest size to the default one,
    // leaving out what the process holds whatever the scene (code, libraries, thread stacks).
    let (small, default) = (memory[0], memory[3]);
    println!(
        "memory per texel at the default budget: {:.2} KiB above the {:.1} MiB the smallest bake peaks at ({:.2} KiB with it)",
        (default.1 - small.1) * 1024.0 / (default.0 - small.0),
        small.1,
        default.1 * 1024.0 / default.0
    );
}

/// The large shared scenes at the default preset (under `--sky 1`: they hold no light): wall
/// time and peak memory after every stage, from one bake each by the `bake` binary.
fn large(root: &Path) {
    let exe = bake_exe();
    let out = std::env::temp_dir().join(format!("bake-bench-large-{}", std::process::id()));
    println!("\n| scene (default preset, --sky 1) | triangles | texels | load | unwrap | texels | BVH | form factors | solve | write | total |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut unwrap_rows = Vec::new();
    let mut shared_rows = Vec::new();
    // The synthetic level of tools/make_level.py (64 rooms, 90,880 triangles, 195 materials).
    std::fs::create_dir_all(&out).expect("temporary folder");
    let level = out.join("level.gltf");
    let made = made_by(root, "make_level.py", &level, &[]);
    let shared = |s: &str| root.join("../shared/scenes").join(s);
    let mut inputs = vec![
        shared("khronos_MetalRoughSpheresNoTextures_glTF-Binary/MetalRoughSpheresNoTextures.glb"),
        shared("khronos_2CylinderEngine/2CylinderEngine.gltf"),
        shared("calinou_pandora/pandora.gltf"),
    ];
    if made {
        inputs.push(level);
    } else {
        eprintln!("tools/make_level.py did not run (python3 missing?): the synthetic level is left out");
    }
    for input in inputs {
        let bake_out = out.join("baked");
        let t = Instant::now();
        let status = std::process::Command::new(&exe)
            .arg(&input)
            .args(["--quiet", "--sky", "1", "--out"])
            .arg(&bake_out)
            .status()
            .expect("bake runs");
        let wall = t.elapsed().as_secs_f64();
        assert!(status.success(), "bake of {} failed", input.display());
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(bake_out.join("report.json")).unwrap()).unwrap();
        let cell = |stage: &str| {
            format!(
                "{:.2} s, {:.0} MiB",
                r["timings"][stage].as_f64().unwrap_or(f64::NAN),
                r["stage_peak_mib"][stage].as_f64().unwrap_or(f64::NAN)
            )
        };
        let name = input.file_name().unwrap().to_string_lossy().to_string();
        println!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {wall:.1} s |",
            r["triangles"],
            r["elements"],
            cell("load"),
            cell("unwrap"),
            cell("texels"),
            cell("bvh"),
            cell("form_factors"),
            cell("solve"),
            cell("write")
        );
        unwrap_rows.push((name.clone(), unwrap_figures(&r)));
        // The unwrap alone, in this process: one atlas per material, then shared pages.
        let sc = scene::load(&input).expect("scene loads");
        let mut s = Settings::default();
        let t = Instant::now();
        unwrap::unwrap(&sc, &s.unwrap).expect("unwraps");
        let own = t.elapsed().as_secs_f64();
        s.unwrap.atlas = unwrap::AtlasMode::Shared;
        let t = Instant::now();
        let uw = unwrap::unwrap(&sc, &s.unwrap).expect("unwraps into shared pages");
        let pages = t.elapsed().as_secs_f64();
        shared_rows.push((name, shared_figures(&uw, own, pages)));
    }
    println!(
        "\n| scene | texels per metre | utilization (all atlases) | worst atlas ≥ 32×32 | charts (flat / curved / strip / point) | median over atlases of the median chart texels | covered / area·density² | unwrap share | peak |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, row) in unwrap_rows {
        println!("| {name} | {row} |");
    }
    println!(
        "\n| scene (`--atlas shared`, unwrap alone) | pages | page sizes | utilization | median chart texels (all charts, points left out) | unwrap per material | unwrap into pages |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, row) in shared_rows {
        println!("| {name} | {row} |");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Whether `python3 tools/TOOL OUT ARGS…` wrote its scene (false where python3 is missing).
fn made_by(root: &Path, tool: &str, out: &Path, args: &[&str]) -> bool {
    std::process::Command::new("python3")
        .arg(root.join("tools").join(tool))
        .arg(out)
        .args(args)
        .stdout(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The rooms of tools/make_room.py (a slab flush under a ceiling, smooth-shaded and flat; a panel on
/// a wall, half pressed into it, 3 cm and 1 mm off it; the flush room with both; the glass-lit chapel; the house lit from within) and the
/// level of tools/make_level.py as one mesh of 60 k triangles without materials (under --sky 1), at
/// the default preset: audit, what shading normals add, peak, the unwrap's peak and share.
fn rooms(root: &Path) {
    let exe = bake_exe();
    let out = std::env::temp_dir().join(format!("bake-bench-rooms-{}", std::process::id()));
    std::fs::create_dir_all(&out).expect("temporary folder");
    let cases: [(&str, &str, &[&str], &[&str]); 11] = [
        ("smooth", "make_room.py", &["smooth"], &[]),
        ("flat", "make_room.py", &["smooth", "--flat"], &[]),
        ("panel", "make_room.py", &["panel"], &[]),
        ("panel half in the wall", "make_room.py", &["panel", "--gap", "-0.01"], &[]),
        ("panel 3 cm off the wall", "make_room.py", &["panel", "--gap", "0.03"], &[]),
        ("panel 1 mm off the wall", "make_room.py", &["panel", "--gap", "0.001"], &[]),
        ("flush", "make_room.py", &["flush"], &[]),
        ("chapel", "make_room.py", &["chapel"], &[]),
        ("house", "make_room.py", &["house"], &[]),
        ("level", "make_level.py", &["--rooms", "6x7", "--one-mesh"], &["--sky", "1"]),
        (
            "level, --quality high",
            "make_level.py",
            &["--rooms", "6x7", "--one-mesh"],
            &["--sky", "1", "--quality", "high"],
        ),
    ];
    println!("\n| scene (default preset) | triangles | texels | audit | shading normals: gathered, escaped | peak | unwrap peak | unwrap share | total |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, tool, args, flags) in cases {
        let input = out.join(format!("{}.gltf", name.split(',').next().unwrap_or(name)));
        let made = made_by(root, tool, &input, args);
        if !made {
            eprintln!("tools/{tool} did not run (python3 missing?): {name} is left out");
            continue;
        }
        let baked = out.join("baked");
        let t = Instant::now();
        let status = std::process::Command::new(&exe)
            .arg(&input)
            .args(["--quiet", "--no-cache", "--out"])
            .arg(&baked)
            .args(flags)
            .status()
            .expect("bake runs");
        let wall = t.elapsed().as_secs_f64();
        assert!(status.success(), "bake of {name} failed");
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(baked.join("report.json")).unwrap()).unwrap();
        let e = &r["energy"];
        let shading = match e.get("shading_normals") {
            Some(s) => format!(
                "{:+.2} %, {:+.2} % ({} texels, up to {:.0}°)",
                100.0 * s["gathered_share"].as_f64().unwrap_or(f64::NAN),
                100.0 * s["escaped_share"].as_f64().unwrap_or(f64::NAN),
                s["texels"],
                s["max_tilt_degrees"].as_f64().unwrap_or(f64::NAN)
            ),
            None => "–".into(),
        };
        let t = &r["timings"];
        let total: f64 = t
            .as_object()
            .map_or(0.0, |o| o.iter().filter(|(k, _)| *k != "preview").filter_map(|(_, v)| v.as_f64()).sum());
        println!(
            "| {name} | {} | {} | {:.2} % | {shading} | {:.0} MiB | {:.0} MiB | {:.1} % | {wall:.1} s |",
            r["triangles"],
            r["elements"],
            100.0 * e["balance_error"].as_f64().unwrap_or(f64::NAN),
            r["peak_memory_mib"].as_f64().unwrap_or(f64::NAN),
            r["stage_peak_mib"]["unwrap"].as_f64().unwrap_or(f64::NAN),
            100.0 * t["unwrap"].as_f64().unwrap_or(0.0) / total.max(f64::MIN_POSITIVE),
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The converged gather a level's default bake is measured against: every texel casts its own
/// hemicube of `hemicube` (48: 3 · 48² rays) through every round, no interpolation.
fn converged_settings(s: &Settings, hemicube: u32) -> Settings {
    Settings {
        hemicube_resolution: hemicube,
        level_hemicube: None,
        refine_hemicube: None,
        interpolate: 0.0,
        level_interpolation: None,
        ..s.clone()
    }
}

/// The irradiance of `baked`'s texels under [`converged_settings`] at `hemicube`, and the seconds
/// that bake took, kept in `target/bench-reference/NAME-HEMICUBE.f32` (element count, a checksum
/// of their sample points, the seconds, then RGB per element, little-endian) and baked again when
/// the texels differ.
fn converged(
    root: &Path,
    (name, path): (&str, &Path),
    s: &Settings,
    baked: &bake::Baked,
    hemicube: u32,
) -> (Vec<[f32; 3]>, f64) {
    let file = root.join("target/bench-reference").join(format!("{name}-{hemicube}.f32"));
    let check: f64 = baked.texels.elements.iter().map(|e| e.position.dot(glam::Vec3::new(1.0, 2.0, 3.0)) as f64).sum();
    let n = baked.texels.elements.len();
    if let Ok(bytes) = std::fs::read(&file) {
        let word = |k: usize| f64::from_le_bytes(bytes[k * 8..k * 8 + 8].try_into().unwrap());
        if bytes.len() == 24 + n * 12 && word(0) as usize == n && word(1) == check {
            let rgb = bytes[24..]
                .chunks_exact(12)
                .map(|c| [0, 1, 2].map(|k| f32::from_le_bytes(c[k * 4..k * 4 + 4].try_into().unwrap())))
                .collect();
            return (rgb, word(2));
        }
    }
    let t = Instant::now();
    let reference = bake_in_memory(path, &converged_settings(s, hemicube)).expect("converged bake");
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(reference.texels.elements.len(), n, "the converged bake has other texels");
    let rgb: Vec<[f32; 3]> = reference.solution.irradiance.iter().map(|v| v.to_array()).collect();
    let mut out = Vec::with_capacity(24 + n * 12);
    for w in [n as f64, check, secs] {
        out.extend_from_slice(&w.to_le_bytes());
    }
    for v in &rgb {
        for c in v {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    std::fs::create_dir_all(file.parent().unwrap()).expect("target/bench-reference");
    std::fs::write(&file, out).expect("reference written");
    (rgb, secs)
}

/// Per texel of `baked`, |t − c| / max(c, 5 % of its material's mean c) on luminance (the mean of
/// R, G, B) between `test` and `reference` irradiance, over the texels not covered: mean, 95th and
/// 99th percentiles.
fn texel_errors(baked: &bake::Baked, test: &dyn Fn(usize) -> [f32; 3], reference: &[[f32; 3]]) -> (f64, f64, f64) {
    let lum = |v: [f32; 3]| (v[0] as f64 + v[1] as f64 + v[2] as f64) / 3.0;
    let material = |e: &raster::Element| baked.scene.instances[e.instance as usize].material;
    let mut sums = vec![(0.0f64, 0usize); baked.scene.materials.len()];
    for (e, c) in baked.texels.elements.iter().zip(reference) {
        if !e.hidden {
            let m = &mut sums[material(e)];
            m.0 += lum(*c);
            m.1 += 1;
        }
    }
    let mut errors: Vec<f64> = baked
        .texels
        .elements
        .iter()
        .zip(reference)
        .enumerate()
        .filter(|(_, (e, _))| !e.hidden)
        .map(|(i, (e, c))| {
            let (sum, count) = sums[material(e)];
            let floor = 0.05 * sum / count.max(1) as f64;
            (lum(test(i)) - lum(*c)).abs() / lum(*c).max(floor).max(f64::MIN_POSITIVE)
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    let at = |q: f64| errors[((errors.len() - 1) as f64 * q) as usize];
    (errors.iter().sum::<f64>() / errors.len().max(1) as f64, at(0.95), at(0.99))
}

/// Pandora and the synthetic level of tools/make_level.py under `--sky 1`, at the default preset,
/// against [`converged_settings`] of the same unwrap at hemicube 48 (kept between runs, see
/// [`converged`]): the texels' error, the default's time and the converged bake's, the same for the
/// default without the sky's outline (`--sky-outline 0`, timed in the same run); and, to show
/// how converged it is, the same bake at hemicube 32 against it (hemicube 24 against 32 differed
/// by 5.2 % at the 95th percentile on pandora: 32 is no reference for a 3 % target).
fn level_error(root: &Path) {
    const REFERENCE: u32 = 48;
    const CHECK: u32 = 32;
    let out = std::env::temp_dir().join(format!("bake-bench-level-{}", std::process::id()));
    std::fs::create_dir_all(&out).expect("temporary folder");
    let level = out.join("level.gltf");
    let made = made_by(root, "make_level.py", &level, &[]);
    let mut scenes = vec![("pandora", root.join("../shared/scenes/calinou_pandora/pandora.gltf"))];
    if made {
        scenes.push(("level", level));
    } else {
        eprintln!("tools/make_level.py did not run (python3 missing?): the synthetic level is left out");
    }
    println!(
        "\n| scene (`--sky 1`) | texels | default | `--sky-outline 0` | time ratio | converged (hemicube {REFERENCE}, every texel) | default: mean, p95, p99 | `--sky-outline 0`: mean, p95, p99 | hemicube {CHECK}, every texel: mean, p95, p99 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let errors = |e: (f64, f64, f64)| format!("{:.2} %, {:.1} %, {:.1} %", 100.0 * e.0, 100.0 * e.1, 100.0 * e.2);
    for (name, path) in scenes {
        let s = Settings { sky: [1.0; 3], cache: bake::settings::Location::Off, ..Default::default() };
        let timed = |s: &Settings| {
            let t = Instant::now();
            let baked = bake_in_memory(&path, s).expect("default bake");
            (baked, t.elapsed().as_secs_f64())
        };
        // The bake before the sky's outline, timed in the same run: medians of three, interleaved.
        let plain_settings = Settings { sky_outline: 0, ..s.clone() };
        let (mut plain_times, mut times) = (Vec::new(), Vec::new());
        let (mut plain, mut baked) = (None, None);
        for _ in 0..3 {
            let (b, t) = timed(&plain_settings);
            plain_times.push(t);
            plain = Some(b);
            let (b, t) = timed(&s);
            times.push(t);
            baked = Some(b);
        }
        let (plain, baked) = (plain.expect("baked"), baked.expect("baked"));
        let (plain_secs, secs) = (median(plain_times), median(times));
        let (reference, ref_secs) = converged(root, (name, &path), &s, &baked, REFERENCE);
        let own = texel_errors(&baked, &|i| baked.solution.irradiance[i].to_array(), &reference);
        let before = texel_errors(&plain, &|i| plain.solution.irradiance[i].to_array(), &reference);
        let (near, near_secs) = converged(root, (name, &path), &s, &baked, CHECK);
        let check = texel_errors(&baked, &|i| near[i], &reference);
        println!(
            "| {name} | {} | {secs:.1} s | {plain_secs:.1} s | {:.2} | {ref_secs:.0} s | {} | {} | {} ({near_secs:.0} s) |",
            baked.texels.elements.len(),
            secs / plain_secs,
            errors(own),
            errors(before),
            errors(check)
        );
        if std::env::args().any(|a| a == "--pictures") {
            let file = root.join("tools/curve").join(format!("{name}_against_converged.png"));
            side_by_side(baked, &reference, &s, &file);
            println!("\n{} written", file.display());
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// `baked`'s preview.png beside the same view of `reference`'s irradiance (per element, written
/// into lightmaps as the bake writes its own) at the same exposure, into `file`.
fn side_by_side(mut baked: bake::Baked, reference: &[[f32; 3]], s: &Settings, file: &Path) {
    let (_, own) = baked.preview(s);
    let values: Vec<glam::Vec3> = reference.iter().map(|v| glam::Vec3::from(*v)).collect();
    let invalid = bake::filled_texels(&baked.texels, &baked.rows);
    let atlases = baked.unwrap.atlases.iter().enumerate();
    baked.lightmaps =
        atlases.map(|(ai, a)| bake::lightmap::build(ai, a, &baked.texels, &values, &invalid, s.dilate)).collect();
    let (_, mut converged) = baked.preview(s);
    converged.exposure = own.exposure;
    let (a, b) = (own.to_image(), converged.to_image());
    let mut both = image::RgbImage::new(a.width() + b.width() + 8, a.height().max(b.height()));
    image::imageops::replace(&mut both, &a, 0, 0);
    image::imageops::replace(&mut both, &b, (a.width() + 8) as i64, 0);
    both.save(file).expect("side-by-side picture written");
}

/// Raw closest-hit traversal of pandora's hemicube rays (hemicube 12, the first 200k texels at
/// the default density): every texel's rays in turn, against runs of `run` neighbouring texels
/// (element order follows the charts' rows) traced one direction at a time. Medians of 5
/// interleaved runs.
fn coherence(root: &Path) {
    let path = root.join("../shared/scenes/calinou_pandora/pandora.gltf");
    let settings = Settings { sky: [1.0; 3], ..Default::default() };
    let (_, tx, _, tracer, ff) = prepared(&path, &settings);
    let cube = Hemicube::new(12);
    let frames: Vec<ElementFrame> = tx.elements.iter().take(200_000).map(|e| ElementFrame::new(e, &ff)).collect();
    let rays = (frames.len() * cube.directions.len()) as f64;
    println!(
        "threads {}, {} texels, {} rays each\n",
        rayon::current_num_threads(),
        frames.len(),
        cube.directions.len()
    );
    println!("| order | hits | time | Mray/s |");
    println!("|---|---|---|---|");
    let runs = [1usize, 4, 16, 64];
    let mut times = vec![Vec::new(); runs.len()];
    let mut hits = vec![0u64; runs.len()];
    for _ in 0..5 {
        for (k, &run) in runs.iter().enumerate() {
            let t = Instant::now();
            hits[k] = frames
                .par_chunks(run)
                .with_min_len((64 / run).max(1))
                .map(|group| {
                    let mut n = 0u64;
                    for d in &cube.directions {
                        for f in group {
                            n += tracer.closest(f.origin, f.direction(*d)).is_some() as u64;
                        }
                    }
                    n
                })
                .sum();
            times[k].push(t.elapsed().as_secs_f64());
        }
    }
    for (k, &run) in runs.iter().enumerate() {
        let m = median(times[k].clone());
        let order =
            if run == 1 { "texel by texel".to_string() } else { format!("direction by direction over {run} texels") };
        println!("| {order} | {} | {m:.3} s | {:.2} |", hits[k], rays / m / 1e6);
    }
}

/// The shared level pandora under `--sky 1,1,1` from the default budget to production density
/// (`--texel-budget 1048576`: 1.25 M texels, 3.9 texels per metre): rays per texel, the stages'
/// times, the peak, and how the cost grows with the texels (one bake each).
/// Pandora and the synthetic level of tools/make_level.py under `--sky 1` at the default preset,
/// with `--probes auto` and `--probes 2`: the probes' count, rays and seconds against the bake's
/// (the probes' own stage, timed inside the bake; the bake's total without it).
fn probes(root: &Path) {
    let out = std::env::temp_dir().join(format!("bake-bench-probes-{}", std::process::id()));
    std::fs::create_dir_all(&out).expect("temporary folder");
    let level = out.join("level.gltf");
    let mut scenes = vec![("pandora", root.join("../shared/scenes/calinou_pandora/pandora.gltf"))];
    if made_by(root, "make_level.py", &level, &[]) {
        scenes.push(("synthetic level", level));
    }
    println!("\n| scene (`--sky 1`) | `--probes` | texels | bake rays | bake | probes (dropped) | spacing | probe rays | probes' time | share of the bake |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, path) in &scenes {
        for (word, spacing) in
            [("auto", bake::settings::ProbeSpacing::Auto), ("2", bake::settings::ProbeSpacing::Every(2.0))]
        {
            let s =
                Settings { sky: [1.0; 3], probes: spacing, cache: bake::settings::Location::Off, ..Default::default() };
            let t = Instant::now();
            let b = bake_in_memory(path, &s).expect("bake");
            let total = t.elapsed().as_secs_f64();
            let p = b.report.probes.as_ref().expect("probes");
            println!(
                "| {name} | {word} | {} | {:.1} M | {:.1} s | {} ({}) | {:.2} m | {:.1} M | {:.2} s | {:.1} % |",
                b.texels.elements.len(),
                b.report.rays as f64 / 1e6,
                total - p.seconds,
                p.count,
                p.dropped,
                p.spacing.unwrap_or(f32::NAN),
                p.rays as f64 / 1e6,
                p.seconds,
                100.0 * p.seconds / (total - p.seconds)
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

fn production(root: &Path) {
    let exe = bake_exe();
    let input = root.join("../shared/scenes/calinou_pandora/pandora.gltf");
    let out = std::env::temp_dir().join(format!("bake-bench-production-{}", std::process::id()));
    println!("\n| pandora, --sky 1,1,1 | texels | per metre | hemicube | hemicube rays per texel | interpolated | unwrap | BVH | form factors | solve (sweeps) | total | peak | per texel |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut points = Vec::new();
    // Budgets spread over the surface, and the default: a level's density (no budget given).
    for budget in [Some(131072u32), None, Some(1048576)] {
        let t = Instant::now();
        let flags: Vec<String> = budget.map(|b| vec!["--texel-budget".to_string(), b.to_string()]).unwrap_or_default();
        let status = std::process::Command::new(&exe)
            .arg(&input)
            .args(["--quiet", "--no-preview", "--sky", "1,1,1"])
            .args(&flags)
            .arg("--out")
            .arg(&out)
            .status()
            .expect("bake runs");
        let wall = t.elapsed().as_secs_f64();
        assert!(status.success(), "bake of pandora failed");
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        let texels = r["elements"].as_f64().unwrap();
        let time = |stage: &str| r["timings"][stage].as_f64().unwrap_or(f64::NAN);
        let peak = r["peak_memory_mib"].as_f64().unwrap_or(f64::NAN);
        println!(
            "| {} | {texels} | {:.2} | {} | {:.0} | {:.0} % | {:.1} s | {:.1} s | {:.1} s | {:.1} s ({}) | {wall:.1} s | {peak:.0} MiB | {:.2} KiB |",
            budget.map_or("default".to_string(), |b| format!("budget {b}")),
            r["texels_per_unit"].as_f64().unwrap_or(f64::NAN),
            r["hemicube_resolution"],
            r["rays"].as_f64().unwrap_or(f64::NAN) / texels,
            100.0 * r["rows"]["interpolated"].as_f64().unwrap_or(0.0) / texels,
            time("unwrap"),
            time("bvh"),
            time("form_factors"),
            time("solve"),
            r["solver"]["sweeps"],
            peak * 1024.0 / texels
        );
        points.push((texels.ln(), wall.ln()));
    }
    let _ = std::fs::remove_dir_all(&out);
    let slope = log_slope(&points);
    println!("\ncost grows as texels^{slope:.2} on pandora (least-squares slope of log time against log texels)");
}

/// A copy of the glTF document `input` (a .gltf with its buffer files, or a .glb) in `dir`, its
/// JSON changed by `edit`.
fn edited_copy(input: &Path, dir: &Path, edit: &dyn Fn(&mut serde_json::Value)) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let bytes = std::fs::read(input).unwrap();
    let out = dir.join(input.file_name().unwrap());
    if bytes.starts_with(b"glTF") {
        // GLB: header, JSON chunk, BIN chunk; the JSON is padded to 4 bytes with spaces.
        let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let mut json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + len]).unwrap();
        edit(&mut json);
        let mut text = serde_json::to_vec(&json).unwrap();
        while !text.len().is_multiple_of(4) {
            text.push(b' ');
        }
        let rest = &bytes[20 + len..];
        let mut glb = Vec::new();
        glb.extend_from_slice(&bytes[..8]);
        glb.extend_from_slice(&((12 + 8 + text.len() + rest.len()) as u32).to_le_bytes());
        glb.extend_from_slice(&(text.len() as u32).to_le_bytes());
        glb.extend_from_slice(b"JSON");
        glb.extend_from_slice(&text);
        glb.extend_from_slice(rest);
        std::fs::write(&out, glb).unwrap();
    } else {
        let mut json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        edit(&mut json);
        for b in json["buffers"].as_array().cloned().unwrap_or_default() {
            if let Some(uri) = b["uri"].as_str().filter(|u| !u.starts_with("data:")) {
                std::fs::copy(input.with_file_name(uri), dir.join(uri)).unwrap();
            }
        }
        std::fs::write(&out, serde_json::to_vec(&json).unwrap()).unwrap();
    }
    out
}

/// Scales every material's emissive factor (`emissive`) or base colour factor (otherwise) by `k`.
fn scale_materials(json: &mut serde_json::Value, emissive: bool, k: f64) {
    for m in json["materials"].as_array_mut().into_iter().flatten() {
        let (key, n, default) =
            if emissive { ("/emissiveFactor", 3, 0.0) } else { ("/pbrMetallicRoughness/baseColorFactor", 3, 1.0) };
        if emissive && m.pointer(key).is_none() {
            continue;
        }
        if m.pointer(key).is_none() {
            m["pbrMetallicRoughness"]["baseColorFactor"] = serde_json::json!([1.0, 1.0, 1.0, 1.0]);
        }
        let f = m.pointer_mut(key).and_then(|v| v.as_array_mut()).unwrap();
        for c in f.iter_mut().take(n) {
            *c = serde_json::json!(c.as_f64().unwrap_or(default) * k);
        }
    }
}

/// The cache's re-bake against a full bake: the Cornell box (medians of 15 interleaved runs) and
/// pandora under the sky (one run each), each change baked into the folder the full bake wrote
/// (and its cache), with `--no-preview` as the production table.
fn relight(root: &Path) {
    let exe = bake_exe();
    let tmp = std::env::temp_dir().join(format!("bake-bench-relight-{}", std::process::id()));
    println!("\n| scene | texels | full bake (miss) | after a light change (hit) | ratio | after a material change (hit) | ratio | solve | cache | peak full / hit |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let cornell = root.join("fixtures/cornell_box/CornellBox.glb");
    let pandora = root.join("../shared/scenes/calinou_pandora/pandora.gltf");
    // (name, input, flags, light change: another input or other flags, runs)
    let cases: [(&str, &Path, Vec<&str>, bool, usize); 2] = [
        ("Cornell box (emission × 0.5; base colours × 0.8)", &cornell, vec![], true, 15),
        ("pandora, --sky 1,1,1 (sky 0.8,0.9,1; base colours × 0.8)", &pandora, vec!["--sky", "1,1,1"], false, 1),
    ];
    for (name, input, flags, emissive, runs) in cases {
        let lit = if emissive {
            edited_copy(input, &tmp.join("light"), &|j| scale_materials(j, true, 0.5))
        } else {
            input.to_path_buf()
        };
        let painted = edited_copy(input, &tmp.join("paint"), &|j| scale_materials(j, false, 0.8));
        let bake = |input: &Path, flags: &[&str], out: &Path| -> serde_json::Value {
            let t = Instant::now();
            let status = std::process::Command::new(&exe)
                .arg(input)
                .args(["--quiet", "--no-preview"])
                .args(flags)
                .arg("--out")
                .arg(out)
                .status()
                .expect("bake runs");
            assert!(status.success(), "bake of {} failed", input.display());
            let mut r: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
            r["wall"] = serde_json::json!(t.elapsed().as_secs_f64());
            r
        };
        let light_flags: Vec<&str> = if emissive { flags.clone() } else { vec!["--sky", "0.8,0.9,1"] };
        let (mut full, mut light, mut paint, mut solve) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut last = (serde_json::Value::Null, serde_json::Value::Null);
        for k in 0..runs {
            let out = tmp.join(format!("out{k}"));
            let _ = std::fs::remove_dir_all(&out);
            let f = bake(input, &flags, &out);
            assert_eq!(f["cache"]["state"], "miss");
            let l = bake(&lit, &light_flags, &out);
            let p = bake(&painted, &flags, &out);
            assert!(l["cache"]["state"] == "hit" && p["cache"]["state"] == "hit", "{} / {}", l["cache"], p["cache"]);
            full.push(f["wall"].as_f64().unwrap());
            light.push(l["wall"].as_f64().unwrap());
            paint.push(p["wall"].as_f64().unwrap());
            solve.push(l["timings"]["solve"].as_f64().unwrap());
            last = (f, l);
        }
        let (f, l, p) = (median(full), median(light), median(paint));
        let (rf, rl) = last;
        println!(
            "| {name} | {} | {f:.2} s | {l:.2} s | {:.1} % | {p:.2} s | {:.1} % | {:.2} s | {:.0} MB | {:.0} / {:.0} MiB |",
            rf["elements"],
            100.0 * l / f,
            100.0 * p / f,
            median(solve),
            rf["cache"]["bytes"].as_f64().unwrap_or(0.0) / 1e6,
            rf["peak_memory_mib"].as_f64().unwrap_or(f64::NAN),
            rl["peak_memory_mib"].as_f64().unwrap_or(f64::NAN),
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A split bake of pandora under the sky at the default density (933k texels): the prepare job, then
/// N = 1, 2, 4 shards a round, the shards run one after another on this machine: per round the slowest
/// shard's time (what a round takes with one machine per shard) and its peak, the shards'
/// bytes per texel, the merge's time and peak; and a local bake to compare.
fn shards(root: &Path) {
    let exe = bake_exe();
    let input = root.join("../shared/scenes/calinou_pandora/pandora.gltf");
    let tmp = std::env::temp_dir().join(format!("bake-bench-shards-{}", std::process::id()));
    let flags = ["--sky", "1,1,1", "--quiet", "--no-preview", "--no-cache"];
    let run = |args: &[&str], out: &Path| -> (f64, f64) {
        let t = Instant::now();
        let o = std::process::Command::new("/usr/bin/time")
            .arg("-f")
            .arg("%M")
            .arg(&exe)
            .arg(&input)
            .arg("--out")
            .arg(out)
            .args(args)
            .output()
            .expect("bake runs");
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        let err = String::from_utf8_lossy(&o.stderr);
        let kib: f64 = err.lines().last().and_then(|l| l.trim().parse().ok()).unwrap_or(f64::NAN);
        (t.elapsed().as_secs_f64(), kib / 1024.0)
    };
    let local = tmp.join("local");
    let (t_local, m_local) = run(&flags, &local);
    let texels =
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(local.join("report.json")).unwrap())
            .unwrap()["elements"]
            .as_f64()
            .unwrap();
    println!("\nlocal bake: {t_local:.2} s, peak {m_local:.0} MiB, {texels} texels\n");
    println!("| shards a round | rounds | prepare | round 0 (slowest shard) | rounds 1.. (slowest each) | shards' bytes per texel | merge | peak prepare / shard / merge | wall with a machine per shard |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let rounds: u32 = {
        let o =
            std::process::Command::new(&exe).arg(&input).args(["--sky", "1,1,1", "--shard-rounds"]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).trim().parse().unwrap()
    };
    for n in [1u32, 2, 4] {
        let out = tmp.join(format!("split{n}"));
        let _ = std::fs::remove_dir_all(&out);
        let (mut slowest, mut peak) = (Vec::new(), 0.0f64);
        let mut args = vec!["--shard-prepare"];
        args.extend(flags);
        let (t_prepare, m_prepare) = run(&args, &out);
        for r in 0..rounds {
            let mut worst = 0.0f64;
            for i in 1..=n {
                let (shard, round) = (format!("{i}/{n}"), r.to_string());
                let mut args = vec!["--shard", &shard, "--round", &round];
                args.extend(flags);
                let (t, m) = run(&args, &out);
                worst = worst.max(t);
                peak = peak.max(m);
            }
            slowest.push(worst);
        }
        let bytes: u64 = std::fs::read_dir(out.join("shards"))
            .unwrap()
            .flatten()
            .flat_map(|d| std::fs::read_dir(d.path()).unwrap().flatten())
            .map(|f| f.metadata().unwrap().len())
            .sum();
        let mut args = vec!["--merge"];
        args.extend(flags);
        let (t_merge, m_merge) = run(&args, &out);
        let later: Vec<String> = slowest[1..].iter().map(|t| format!("{t:.1}")).collect();
        let wall = t_prepare + slowest.iter().sum::<f64>() + t_merge;
        println!(
            "| {n} | {rounds} | {t_prepare:.1} s | {:.1} s | {} s | {:.0} B | {t_merge:.1} s | {m_prepare:.0} / {peak:.0} / {m_merge:.0} MiB | {wall:.1} s |",
            slowest[0],
            later.join(" / "),
            bytes as f64 / texels
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// The shared-page columns: pages, their sizes, covered over page texels, the median chart over
/// all pages (the largest page's when there are several), both unwraps' seconds.
fn shared_figures(uw: &unwrap::Unwrap, own: f64, pages: f64) -> String {
    let covered: u64 = uw.atlases.iter().filter_map(|a| a.stats.as_ref()).map(|a| a.covered_texels).sum();
    let texels: u64 = uw.atlases.iter().map(|a| a.width as u64 * a.height as u64).sum();
    let sizes: Vec<String> = uw.atlases.iter().map(|a| format!("{}×{}", a.width, a.height)).collect();
    let sizes = if sizes.len() > 4 { format!("{}, …", sizes[..4].join(", ")) } else { sizes.join(", ") };
    let largest = uw.atlases.iter().max_by_key(|a| a.width as u64 * a.height as u64);
    let median = largest.and_then(|a| a.stats.as_ref()).map_or(f64::NAN, |a| a.median_chart_texels);
    format!(
        "{} | {sizes} | {:.1} % | {median:.0} | {own:.2} s | {pages:.2} s",
        uw.atlases.len(),
        100.0 * covered as f64 / texels.max(1) as f64
    )
}

/// The unwrap columns of one bake's report: density, utilization overall and of the worst atlas of
/// at least 32×32, charts by kind, the median of the atlases' median chart sizes, covered texels
/// over what the surface calls for, the unwrap's share of the bake's time, the peak.
fn unwrap_figures(r: &serde_json::Value) -> String {
    let mats = r["materials"].as_array().cloned().unwrap_or_default();
    let atlases: Vec<(u64, u64, &serde_json::Value)> = mats
        .iter()
        .filter(|m| m["atlas"].is_object())
        .map(|m| (m["width"].as_u64().unwrap_or(0), m["height"].as_u64().unwrap_or(0), &m["atlas"]))
        .collect();
    let f = |a: &serde_json::Value, k: &str| a[k].as_f64().unwrap_or(f64::NAN);
    let texels: f64 = atlases.iter().map(|(w, h, _)| (*w * *h) as f64).sum();
    let covered: f64 = atlases.iter().map(|(_, _, a)| f(a, "covered_texels")).sum();
    let called_for: f64 = atlases.iter().map(|(_, _, a)| f(a, "covered_texels") / f(a, "border_overhead")).sum();
    let worst = atlases
        .iter()
        .filter(|(w, h, _)| *w >= 32 && *h >= 32)
        .map(|(_, _, a)| f(a, "utilization"))
        .fold(f64::INFINITY, f64::min);
    let count = |k: &str| atlases.iter().map(|(_, _, a)| f(a, k)).sum::<f64>();
    let medians = median(atlases.iter().map(|(_, _, a)| f(a, "median_chart_texels")).collect());
    let t = &r["timings"];
    let total: f64 = ["load", "unwrap", "texels", "bvh", "lights", "form_factors", "solve", "write"]
        .iter()
        .map(|k| t[k].as_f64().unwrap_or(0.0))
        .sum();
    let worst = if worst.is_finite() { format!("{:.1} %", 100.0 * worst) } else { "–".into() };
    format!(
        "{:.2} | {:.1} % | {worst} | {:.0} ({:.0} / {:.0} / {:.0} / {:.0}) | {medians:.0} | {:.2} | {:.1} % | {:.0} MiB",
        r["texels_per_unit"].as_f64().unwrap_or(f64::NAN),
        100.0 * covered / texels,
        count("charts"),
        count("flat_charts"),
        count("curved_charts"),
        count("strip_charts"),
        count("point_charts"),
        covered / called_for,
        100.0 * t["unwrap"].as_f64().unwrap_or(0.0) / total,
        r["peak_memory_mib"].as_f64().unwrap_or(f64::NAN)
    )
}

/// Normal-mapped scenes baked with `--directional off` and `auto`, interleaved, medians of 3 runs:
/// wall time, the direction gather's own time, its rays and the peaks.
fn directional(root: &Path) {
    let exe = bake_exe();
    let tmp = std::env::temp_dir().join(format!("bake-bench-directional-{}", std::process::id()));
    let scenes = [
        ("fixtures/bumps (2 materials, 1 normal-mapped)", root.join("fixtures/bumps/bumps.gltf")),
        (
            "LightsPunctualLamp (3 normal-mapped)",
            root.join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf"),
        ),
    ];
    println!("\n| scene | texels | off | auto | added | direction gather | direction rays / hemicube rays | peak off / auto |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, input) in scenes {
        let mut wall = [Vec::new(), Vec::new()];
        let mut last = [serde_json::Value::Null, serde_json::Value::Null];
        for _ in 0..3 {
            for (k, mode) in ["off", "auto"].into_iter().enumerate() {
                let out = tmp.join(mode);
                let _ = std::fs::remove_dir_all(&out);
                let t = Instant::now();
                let status = std::process::Command::new(&exe)
                    .arg(&input)
                    .args(["--quiet", "--no-cache", "--directional", mode, "--out"])
                    .arg(&out)
                    .status()
                    .expect("bake runs");
                assert!(status.success(), "bake of {} failed", input.display());
                wall[k].push(t.elapsed().as_secs_f64());
                last[k] = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
            }
        }
        let (off, auto) = (median(wall[0].clone()), median(wall[1].clone()));
        let r = &last[1];
        println!(
            "| {name} | {} | {off:.2} s | {auto:.2} s | {:.2} s ({:+.0} %) | {:.2} s | {:.1} M / {:.1} M | {:.0} / {:.0} MiB |",
            r["elements"],
            auto - off,
            100.0 * (auto - off) / off,
            r["timings"]["directions"].as_f64().unwrap_or(0.0),
            r["counters"]["direction_rays"].as_f64().unwrap_or(0.0) / 1e6,
            r["counters"]["hemicube_rays"].as_f64().unwrap_or(0.0) / 1e6,
            last[0]["peak_memory_mib"].as_f64().unwrap_or(0.0),
            r["peak_memory_mib"].as_f64().unwrap_or(0.0),
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}

/// Per scene and tilt, what each direction encoding loses at tilted shading normals against the
/// texel's own incident light ([`bake::direction::study`]): every material gets a direction here
/// (`--directional on`), up to 20,000 flat texels, 8 azimuths each.
fn direction_encodings(root: &Path) {
    let scenes: [(&str, PathBuf, [f32; 3]); 4] = [
        ("Cornell box (red and green walls)", root.join("fixtures/cornell_box/CornellBox.glb"), [0.0; 3]),
        ("fixtures/bumps (one emitter)", root.join("fixtures/bumps/bumps.gltf"), [0.0; 3]),
        (
            "LightsPunctualLamp (punctual lights)",
            root.join("../shared/scenes/khronos_LightsPunctualLamp_glTF/LightsPunctualLamp.gltf"),
            [0.0; 3],
        ),
        ("pandora, --sky 1,1,1", root.join("../shared/scenes/calinou_pandora/pandora.gltf"), [1.0; 3]),
    ];
    println!("\n| scene | tilt | texels | encoding | values/texel | luminance error | RGB error | chromaticity error mean / p95 |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, input, sky) in scenes {
        if !input.exists() {
            println!("| {name} | (missing: {}) |", input.display());
            continue;
        }
        let settings = Settings {
            sky,
            preview: false,
            directional: bake::direction::Directional::On,
            direction_study: true,
            ..Settings::default()
        };
        let baked = bake_in_memory(&input, &settings).expect("bake runs");
        for study in &baked.direction_study {
            for e in &study.encodings {
                println!(
                    "| {name} | {:.0}° | {} | {} | {} | {:.2} % | {:.2} % | {:.4} / {:.4} |",
                    study.tilt_deg,
                    study.texels,
                    e.encoding,
                    e.values,
                    100.0 * e.luminance,
                    100.0 * e.rgb,
                    e.chroma_mean,
                    e.chroma_p95
                );
            }
        }
    }
}
