//! A real game level: pandora (a Cube 2 map, 60,694 triangles, 206 materials, vertices split at
//! every seam, lengths in metres; no lights, baked under a sky).

mod common;

use bake::{bake_in_memory, Quality};
use common::shared_scenes;

#[test]
fn pandora_gets_surface_charts_tight_atlases_a_balanced_audit_and_a_preview_from_inside() {
    let path = shared_scenes().join("calinou_pandora/pandora.gltf");
    // The default preset's unwrap and texels; a coarse hemicube keeps the pass to seconds (the
    // audit balances at any resolution: each row is normalised).
    let mut s = Quality::Medium.settings();
    s.hemicube_resolution = 4;
    s.sky = [1.0; 3];
    let b = bake_in_memory(&path, &s).expect("pandora bakes");
    let r = &b.report;
    // A level keeps its density: 71,000 m² of surface take 12 times the budget.
    let area: f64 = r.materials.iter().map(|m| m.area).sum();
    let expected = (bake::unwrap::LEVEL_BUDGET_FACTOR * s.unwrap.texel_budget as f64 / area).sqrt();
    assert!((r.texels_per_unit as f64 / expected - 1.0).abs() < 0.02, "{} texels per metre", r.texels_per_unit);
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
