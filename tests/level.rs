//! A real game level: pandora (a Cube 2 map, 60,694 triangles, 206 materials, vertices split at
//! every seam, lengths in metres; no lights, baked under a sky).

mod common;

use bake::{bake_in_memory, Quality};
use common::shared_scenes;

/// The default preset's unwrap and texels under a sky; a coarse hemicube keeps the pass to seconds
/// (the audit balances at any resolution: each row is normalised).
fn settings() -> bake::Settings {
    let mut s = Quality::Medium.settings();
    s.hemicube_resolution = 4;
    s.sky = [1.0; 3];
    s
}

#[test]
fn pandora_gets_surface_charts_tight_atlases_a_balanced_audit_and_a_preview_from_inside() {
    let path = shared_scenes().join("calinou_pandora/pandora.gltf");
    let s = settings();
    let b = bake_in_memory(&path, &s).expect("pandora bakes");
    let r = &b.report;
    // A level gets the preset's level density (71,000 m² at 3.2 texels per metre take fewer texels
    // than LEVEL_BUDGET_FACTOR budgets).
    let area: f64 = r.materials.iter().map(|m| m.area).sum();
    let level = bake::unwrap::level_density(s.unwrap.texel_budget);
    assert!(area * (level as f64).powi(2) < bake::unwrap::LEVEL_BUDGET_FACTOR * s.unwrap.texel_budget as f64);
    assert_eq!(r.texels_per_unit, level);
    // A level casts at most the preset's level hemicube; one set lower stays lower.
    assert!(r.level);
    assert_eq!((r.hemicube_resolution, s.hemicube_for(true), s.hemicube_for(false)), (4, 4, 4));
    // It interpolates on the level's wider cells with the level's wider spread.
    assert_eq!(r.interpolation, s.interpolation_for(true));
    assert!(r.interpolation.stride > s.interpolate_stride && r.interpolation.spread > s.interpolate);
    assert!(r.rows.interpolated > 0);
    // Charts that follow surfaces fill their atlases.
    let (mut covered, mut texels, mut elements) = (0u64, 0u64, 0u64);
    for m in &r.materials {
        let a = m.atlas.as_ref().expect("pandora has no lightmap UVs of its own");
        covered += a.covered_texels;
        texels += m.width as u64 * m.height as u64;
        elements += m.texels as u64;
    }
    // The packer counts covered texels in the chart's own frame, the rasterizer in the atlas's:
    // the same texels up to float rounding on slivers at the 10⁻⁶ texel limit.
    assert!(covered.abs_diff(elements) * 1000 <= elements, "packer {covered}, rasterizer {elements}");
    let utilization = covered as f64 / texels as f64;
    assert!(utilization > 0.8, "utilization {utilization:.3}");
    // Their borders cost at most 30 % more texels than the surface's area × density².
    let called_for: f64 =
        r.materials.iter().filter_map(|m| m.atlas.as_ref()).map(|a| a.covered_texels as f64 / a.border_overhead).sum();
    assert!(covered as f64 <= 1.3 * called_for, "covered {covered}, area × density² {called_for:.0}");
    // Every atlas of at least 32×32 is at least 70 % covered.
    for m in r.materials.iter().filter(|m| m.width >= 32 && m.height >= 32) {
        let u = m.atlas.as_ref().unwrap().utilization;
        assert!(u >= 0.7, "{} ({}×{}): utilization {u:.3}", m.name, m.width, m.height);
    }
    // What comes in is what goes out, within half a percent.
    assert!(r.energy.balance_error < 0.005, "energy balance {:.4}", r.energy.balance_error);
    // Seen from outside, a closed level shows the back of its hull: the preview looks from inside.
    let (view, picture) = b.preview(&s);
    assert!(view.source.starts_with("automatic, inside"), "{}", view.source);
    let lit = picture.pixels.iter().filter(|p| p.max_element() > 0.0).count();
    assert!(lit as f64 > 0.9 * picture.pixels.len() as f64, "{lit} of {} pixels lit", picture.pixels.len());
}

#[test]
fn pandora_in_shared_pages_fills_one_page_that_every_material_names_and_keeps_its_light() {
    let path = shared_scenes().join("calinou_pandora/pandora.gltf");
    let mut s = settings();
    s.preview = false;
    s.unwrap.max_resolution = 2048;
    let own = bake_in_memory(&path, &s).expect("pandora bakes");
    s.unwrap.atlas = bake::unwrap::AtlasMode::Shared;
    let dir = tempfile::tempdir().unwrap();
    bake::bake(&path, dir.path(), &s).expect("pandora bakes into shared pages");
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(f)).unwrap()).unwrap()
    };
    let (r, doc) = (read("report.json"), read("pandora.gltf"));
    // 920,000 covered texels fit one page of 2048²: all 206 materials share it.
    let pages = r["pages"].as_array().unwrap();
    assert_eq!(pages.len(), 1, "{pages:?}");
    let page = &pages[0];
    let file = page["lightmap"].as_str().unwrap();
    let mats = r["materials"].as_array().unwrap();
    assert_eq!(mats.len(), 206);
    assert_eq!(page["materials"].as_array().unwrap().len(), 206);
    let (w, h) = (page["width"].as_u64().unwrap(), page["height"].as_u64().unwrap());
    assert!(w <= 2048 && h <= 2048, "{w}×{h}");
    // Packed together the charts leave fewer holes than 206 atlases do (95 % there).
    let u = page["atlas"]["utilization"].as_f64().unwrap();
    assert!(u > 0.9, "page utilization {u:.3}");
    // Over all its charts, the median chart (point charts left out) holds at least 16 texels.
    let median = page["atlas"]["median_chart_texels"].as_f64().unwrap();
    assert!(median >= 16.0, "median chart {median} texels");
    let (pw, ph, _) = bake::lightmap::read_exr(&dir.path().join(file)).unwrap();
    assert_eq!((pw as u64, ph as u64), (w, h));
    // Every material's MOZ_lightmap names the page's image.
    for m in mats {
        assert_eq!(m["lightmap"].as_str(), Some(file), "{}", m["name"]);
        let gi = m["gltf_index"].as_u64().unwrap() as usize;
        let tex = doc["materials"][gi]["extensions"]["MOZ_lightmap"]["index"].as_u64().unwrap() as usize;
        let img = doc["textures"][tex]["source"].as_u64().unwrap() as usize;
        assert_eq!(doc["images"][img]["uri"].as_str(), Some(file), "{}", m["name"]);
    }
    assert!(r["energy"]["balance_error"].as_f64().unwrap() < 0.005, "{}", r["energy"]["balance_error"]);
    // The same charts at the same density, placed elsewhere: only which texels form a sending
    // patch changes (patches are 4×4 blocks of the page), so each material's incident power stays
    // within that discretization (1.0 % measured at hemicube 4) and the whole scene's closer still
    // (0.12 %).
    let area: f64 = own.report.materials.iter().map(|m| m.area).sum();
    let (mut total, mut total_own) = (0.0, 0.0);
    for (m, o) in mats.iter().zip(&own.report.materials) {
        assert_eq!(m["name"].as_str(), Some(o.name.as_str()));
        let e = m["energy"][0].as_f64().unwrap();
        (total, total_own) = (total + e, total_own + o.energy[0]);
        if o.area > 0.01 * area {
            assert!((e / o.energy[0] - 1.0).abs() < 0.025, "{}: {e} vs {} in its own atlas", o.name, o.energy[0]);
        }
    }
    assert!((total / total_own - 1.0).abs() < 0.005, "incident power {total} vs {total_own}");
}
