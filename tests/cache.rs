//! The bake cache: a re-bake after a change of light, emission, colour or sky reads the
//! form-factor rows instead of casting them and writes the same bytes as a full bake; a change of
//! what the rows depend on, or a damaged cache, is a miss that says why, and never a wrong answer.

mod common;

use common::{Mat, SceneBuilder};
use glam::{Quat, Vec3};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a variant of the test scene changes.
#[derive(Clone, Copy)]
struct Lighting {
    light: f32,
    emission: f32,
    floor: f32,
    /// Moves the emitter (geometry).
    lift: f32,
}

const BASE: Lighting = Lighting { light: 8.0, emission: 5.0, floor: 0.5, lift: 0.0 };

/// A textured floor and a wall under an emitter and a point light, written to `dir/scene.gltf`.
fn scene(dir: &Path, l: Lighting) -> PathBuf {
    let img = image::RgbaImage::from_fn(16, 16, |x, y| {
        let c = if (x / 4 + y / 4) % 2 == 0 { 230 } else { 90 };
        image::Rgba([c, 200, 255 - c / 2, 255])
    });
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(l.floor));
    let wall = sb.material(Mat::diffuse(0.7));
    let light = sb.material(Mat::emitter(l.emission, 0.0));
    sb.texture(floor, png);
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 2);
    sb.quad([v(-2., 0., -2.), v(2., 0., -2.), v(2., 2., -2.), v(-2., 2., -2.)], wall, 2);
    let h = 2.0 + l.lift;
    sb.quad([v(-0.5, h, -0.5), v(0.5, h, -0.5), v(0.5, h, 0.5), v(-0.5, h, 0.5)], light, 1);
    sb.light(json!({"type": "point", "intensity": l.light}), v(1.0, 1.0, 1.0), Quat::IDENTITY);
    std::fs::create_dir_all(dir).unwrap();
    sb.write(dir, "scene.gltf")
}

fn settings(sky: f32) -> bake::Settings {
    let mut s = common::bakeable::quick();
    s.sky = [sky; 3];
    s
}

/// Every file under `dir` but the report (its timings differ) and the cache, by relative path.
fn output(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    common::output_files(dir)
}

/// A full bake of `input` into a folder of its own, with no cache.
fn full(input: &Path, s: &bake::Settings, out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut s = s.clone();
    s.cache = bake::cache::Location::Off;
    let r = bake::bake(input, out, &s).unwrap();
    assert_eq!(r.cache.state, "off");
    assert!(!out.join(".cache").exists(), "--no-cache writes no cache");
    output(out)
}

fn same(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>, what: &str) {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{what}: the same files");
    for (k, v) in a {
        assert!(v == &b[k], "{what}: {} differs from a full bake's", k.display());
    }
}

#[test]
fn a_rebake_after_a_light_emission_colour_or_sky_change_reads_the_cache_and_writes_a_full_bakes_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    let first = bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    assert_eq!(first.cache.state, "miss");
    assert!(first.cache.why.contains("no cache"), "{}", first.cache.why);
    assert!(first.cache.bytes > 0 && out.join(".cache/manifest.json").exists());
    let changes = [
        ("a light's intensity", Lighting { light: 30.0, ..BASE }, 1.0),
        ("an emissive strength", Lighting { emission: 2.0, ..BASE }, 1.0),
        ("a base colour factor", Lighting { floor: 0.9, ..BASE }, 1.0),
        ("the sky", BASE, 0.25),
    ];
    for (k, (what, l, sky)) in changes.into_iter().enumerate() {
        let input = scene(&src, l);
        let r = bake::bake(&input, &out, &settings(sky)).unwrap();
        assert_eq!(r.cache.state, "hit", "after {what}: {}", r.cache.why);
        let reference = full(&input, &settings(sky), &dir.path().join(format!("full{k}")));
        same(&output(&out), &reference, &format!("after {what}"));
    }
}

#[test]
fn a_hit_casts_no_ray_the_cache_holds_and_one_the_light_newly_asks_for_is_cast_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    let again = bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    assert_eq!(again.cache.state, "hit");
    assert!(again.cache.why.contains("nothing cast"), "the same light needs the same rows: {}", again.cache.why);
    assert!(again.cache.why.ends_with("interpolation's estimate read (the same judged light)"), "{}", again.cache.why);
    // A much brighter point light moves where interpolation refines: the rows it newly wants are cast
    // and added, and the bake after it needs none.
    let bright = Lighting { light: 400.0, ..BASE };
    let r = bake::bake(&scene(&src, bright), &out, &settings(1.0)).unwrap();
    assert_eq!(r.cache.state, "hit");
    assert!(r.cache.why.contains("hemicube and 0 emitter row(s) cast and added"), "{}", r.cache.why);
    // Another balance of the point light against the emitter and the sky: estimated again.
    assert!(!r.cache.why.contains("estimate read"), "{}", r.cache.why);
    same(&output(&out), &full(&scene(&src, bright), &settings(1.0), &dir.path().join("bright")), "with added rows");
    let r = bake::bake(&scene(&src, bright), &out, &settings(1.0)).unwrap();
    assert!(r.cache.why.contains("nothing cast"), "{}", r.cache.why);
    let r = bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    assert!(r.cache.why.contains("nothing cast"), "the cache holds both lightings' rows: {}", r.cache.why);
    let reference = full(&scene(&src, BASE), &settings(1.0), &dir.path().join("full"));
    same(&output(&out), &reference, "after the cache grew");
}

#[test]
fn a_material_change_casts_nothing_interpolation_judges_every_surface_by_one_grey() {
    // Which texels cast depends on the geometry and the light alone (interpolation judges every
    // surface at the judged reflectance, not its own): a floor going from 0.5 to 0.9, then to 0.1,
    // reads every row, and the bake writes a full bake's bytes.
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    for floor in [0.9, 0.1] {
        let input = scene(&src, Lighting { floor, ..BASE });
        let r = bake::bake(&input, &out, &settings(1.0)).unwrap();
        assert_eq!(r.cache.state, "hit");
        assert!(r.cache.why.contains("nothing cast"), "floor {floor}: {}", r.cache.why);
        assert!(r.cache.why.contains("estimate read"), "floor {floor}: {}", r.cache.why);
        same(&output(&out), &full(&input, &settings(1.0), &dir.path().join(format!("floor{floor}"))), "a darker floor");
    }
}

/// A floor and a wall, with an emitter above them of `emission` (none at zero).
fn single_source(dir: &Path, emission: f32) -> PathBuf {
    let mut sb = SceneBuilder::default();
    let floor = sb.material(Mat::diffuse(0.5));
    let wall = sb.material(Mat::diffuse(0.7));
    let v = Vec3::new;
    sb.quad([v(-2., 0., -2.), v(-2., 0., 2.), v(2., 0., 2.), v(2., 0., -2.)], floor, 2);
    sb.quad([v(-2., 0., -2.), v(2., 0., -2.), v(2., 2., -2.), v(-2., 2., -2.)], wall, 2);
    if emission > 0.0 {
        let light = sb.material(Mat::emitter(emission, 0.0));
        sb.quad([v(-0.5, 2., -0.5), v(0.5, 2., -0.5), v(0.5, 2., 0.5), v(-0.5, 2., 0.5)], light, 1);
    }
    std::fs::create_dir_all(dir).unwrap();
    sb.write(dir, &format!("single-{emission}.gltf"))
}

#[test]
fn one_source_of_another_colour_or_strength_reads_interpolations_estimate_and_writes_a_full_bakes_bytes() {
    // Interpolation judges the channels' mean over the brightest source's: with one source, a sky
    // of another colour or an emitter of another strength is judged by the same numbers, so the
    // cache's estimate serves it.
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    let open = single_source(&src, 0.0);
    let sky = |rgb: [f32; 3]| bake::Settings { sky: rgb, ..settings(1.0) };
    assert_eq!(bake::bake(&open, &out, &sky([1.0; 3])).unwrap().cache.state, "miss");
    for (k, rgb) in [[0.8, 0.9, 1.0], [3.1, 2.2, 0.7]].into_iter().enumerate() {
        let r = bake::bake(&open, &out, &sky(rgb)).unwrap();
        assert!(r.cache.why.contains("estimate read"), "sky {rgb:?}: {}", r.cache.why);
        same(&output(&out), &full(&open, &sky(rgb), &dir.path().join(format!("sky{k}"))), "another sky");
    }
    let (out, lamp) = (dir.path().join("lamp"), single_source(&src, 5.0));
    assert_eq!(bake::bake(&lamp, &out, &settings(0.0)).unwrap().cache.state, "miss");
    for emission in [3.7, 11.0] {
        let input = single_source(&src, emission);
        let r = bake::bake(&input, &out, &settings(0.0)).unwrap();
        assert!(r.cache.why.contains("estimate read"), "emission {emission}: {}", r.cache.why);
        let reference = full(&input, &settings(0.0), &dir.path().join(format!("lamp{emission}")));
        same(&output(&out), &reference, "another emission");
    }
}

#[test]
fn a_geometry_or_settings_change_misses_naming_what_changed_and_a_foreign_cache_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    bake::bake(&scene(&src, BASE), &out, &settings(1.0)).unwrap();
    let moved = scene(&src, Lighting { lift: 0.3, ..BASE });
    let r = bake::bake(&moved, &out, &settings(1.0)).unwrap();
    assert_eq!(r.cache.state, "miss");
    assert!(r.cache.why.starts_with("stale: the geometry changed"), "{}", r.cache.why);
    same(&output(&out), &full(&moved, &settings(1.0), &dir.path().join("full0")), "after the move");

    let mut finer = settings(1.0);
    finer.hemicube_resolution = 10;
    let r = bake::bake(&moved, &out, &finer).unwrap();
    assert_eq!(r.cache.state, "miss");
    assert!(r.cache.why.contains("unwrap or form-factor settings changed"), "{}", r.cache.why);
    same(&output(&out), &full(&moved, &finer, &dir.path().join("full1")), "after the settings change");

    // One --cache folder shared by two scenes: the second finds the first's.
    let shared = dir.path().join("shared-cache");
    let mut s = settings(1.0);
    s.cache = bake::cache::Location::Dir(shared.clone());
    bake::bake(&moved, &dir.path().join("a"), &s).unwrap();
    assert!(shared.join("manifest.json").exists() && !dir.path().join("a/.cache").exists());
    std::fs::create_dir_all(dir.path().join("other")).unwrap();
    let other = common::bakeable::instanced_scene(&dir.path().join("other"));
    let r = bake::bake(&other, &dir.path().join("b"), &s).unwrap();
    assert_eq!(r.cache.state, "miss");
    assert!(r.cache.why.starts_with("the cache was made for another scene"), "{}", r.cache.why);
    let r = bake::bake(&other, &dir.path().join("b"), &s).unwrap();
    assert_eq!(r.cache.state, "hit", "rebuilt for the other scene: {}", r.cache.why);
}

/// Something done to a cache folder.
type Damage<'a> = &'a dyn Fn(&Path);

#[test]
fn a_truncated_corrupt_or_foreign_format_cache_is_rebuilt_saying_why_and_the_output_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src"), dir.path().join("out"));
    let input = scene(&src, BASE);
    let reference = full(&input, &settings(1.0), &dir.path().join("full"));
    bake::bake(&input, &out, &settings(1.0)).unwrap();
    let cache = out.join(".cache");
    let damages: [(&str, Damage, &str); 7] = [
        (
            "a flipped byte in the geometry",
            &|c| {
                let mut b = std::fs::read(c.join("geometry.bin")).unwrap();
                b[100] ^= 1;
                std::fs::write(c.join("geometry.bin"), &b).unwrap();
            },
            "geometry.bin is corrupt (its checksum does not match)",
        ),
        (
            "truncated",
            &|c| {
                let b = std::fs::read(c.join("hemicube.rows")).unwrap();
                std::fs::write(c.join("hemicube.rows"), &b[..b.len() / 2]).unwrap();
            },
            "is truncated",
        ),
        (
            "a flipped byte",
            &|c| {
                let mut b = std::fs::read(c.join("hemicube.rows")).unwrap();
                let k = b.len() - 3;
                b[k] ^= 0x10;
                std::fs::write(c.join("hemicube.rows"), &b).unwrap();
            },
            "checksum does not match",
        ),
        (
            "a garbled manifest",
            &|c| std::fs::write(c.join("manifest.json"), "{\"format\": ").unwrap(),
            "manifest.json is corrupt",
        ),
        (
            "another format",
            &|c| {
                let m = std::fs::read_to_string(c.join("manifest.json")).unwrap();
                let m = m.replace(&format!("\"format\": {}", bake::cache::FORMAT), "\"format\": 999");
                std::fs::write(c.join("manifest.json"), m).unwrap();
            },
            "of format 999",
        ),
        ("a missing row file", &|c| std::fs::remove_file(c.join("emitters.rows")).unwrap(), "cannot read"),
        (
            "a flipped byte in interpolation's estimate",
            &|c| {
                let mut b = std::fs::read(c.join("estimate.bin")).unwrap();
                let k = b.len() - 5;
                b[k] ^= 0x04;
                std::fs::write(c.join("estimate.bin"), &b).unwrap();
            },
            "estimate.bin is corrupt (its checksum does not match)",
        ),
    ];
    for (what, damage, says) in damages {
        damage(&cache);
        let r = bake::bake(&input, &out, &settings(1.0)).unwrap();
        assert_eq!(r.cache.state, "miss", "{what}");
        assert!(r.cache.why.contains(says) && r.cache.why.ends_with("rebuilt"), "{what}: {}", r.cache.why);
        same(&output(&out), &reference, what);
        let r = bake::bake(&input, &out, &settings(1.0)).unwrap();
        assert_eq!(r.cache.state, "hit", "rebuilt after {what}: {}", r.cache.why);
    }
}

#[test]
fn a_cache_folder_inside_the_output_or_holding_it_is_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let input = scene(&dir.path().join("src"), BASE);
    let out = dir.path().join("out");
    for cache in [out.clone(), out.join("rows"), dir.path().to_path_buf()] {
        let mut s = settings(1.0);
        s.cache = bake::cache::Location::Dir(cache.clone());
        let e = bake::bake(&input, &out, &s).unwrap_err();
        assert_eq!(e.exit_code(), 4, "{e}");
        assert!(e.to_string().contains("--cache must lie outside the output folder"), "{e}");
        assert!(!out.exists() && !cache.join("manifest.json").exists(), "nothing written for {}", cache.display());
    }
}

#[test]
fn a_cache_that_cannot_be_written_leaves_the_bake_whole_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let input = scene(&dir.path().join("src"), BASE);
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, b"not a folder").unwrap();
    let mut s = settings(1.0);
    s.cache = bake::cache::Location::Dir(blocker.join("cache"));
    let out = dir.path().join("out");
    let r = bake::bake(&input, &out, &s).unwrap();
    assert!(r.cache.why.contains("no cache written") && r.cache.bytes == 0, "{}", r.cache.why);
    assert!(r.warnings.iter().any(|w| w.starts_with("the bake cache was not written")), "{:?}", r.warnings);
    same(&output(&out), &full(&input, &settings(1.0), &dir.path().join("full")), "without a cache");
}
