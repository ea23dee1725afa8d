//! Lightmap UVs from xatlas: the texel budget holds where charts are many or objects are small.

mod common;

use bake::{raster, scene, unwrap, Settings};
use common::shared_scenes;

#[test]
fn small_finely_tessellated_spheres_on_a_large_board_get_their_share_of_the_texel_budget() {
    // MetalRoughSpheres: 98 spheres of 0.35 mm radius (10.6k triangles each) on a board 100 times
    // their size. Scaled with the whole scene, xatlas took the faces round each pole for degenerate
    // and one chart per sphere came out up to 10⁴ times too large: 179k texels for a budget of 8192.
    let path = shared_scenes().join("khronos_MetalRoughSpheresNoTextures_glTF-Binary/MetalRoughSpheresNoTextures.glb");
    let sc = scene::load(&path).unwrap();
    let s = Settings::default();
    let uw = unwrap::unwrap(&sc, &s.unwrap).unwrap();
    let tx = raster::build(&sc, &uw, s.patch_size);
    let budget = s.unwrap.texel_budget as usize;
    let n = tx.elements.len();
    assert!(n <= budget * 3 / 2, "{n} texels for a budget of {budget}");
    // Per atlas (each sphere has its own material): covered texels against the atlas's share of the budget (area × density²).
    let tpu2 = (uw.texels_per_unit as f64).powi(2);
    for (a, info) in uw.atlases.iter().enumerate() {
        let area: f64 = info
            .instances
            .iter()
            .flat_map(|&i| {
                let inst = &sc.instances[i];
                (0..inst.triangle_count()).map(move |t| inst.triangle(t))
            })
            .map(|[p, q, r]| ((q - p).cross(r - p).length() * 0.5) as f64)
            .sum();
        let covered = tx.elements.iter().filter(|e| e.atlas as usize == a).count() as f64;
        // Below some 50 texels a share is ruled by the texel each chart covers at least (the
        // board's many small parts), not by the parameterization.
        if area * tpu2 >= 50.0 {
            assert!(covered <= 3.0 * area * tpu2, "atlas {a}: {covered} texels for a share of {:.0}", area * tpu2);
        }
    }
}
