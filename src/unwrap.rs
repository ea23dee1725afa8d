//! Lightmap UVs: one atlas per material, from xatlas or from a valid existing TEXCOORD_1.
//!
//! The atlas size comes from a texel budget spread evenly over the scene's surface area, so a
//! scene in millimetres and the same scene in kilometres get the same number of texels.

use crate::charts::{self, Chart, ChartKind};
use crate::pack;
use crate::scene::Scene;
pub use crate::settings::{level_density, AtlasMode, UnwrapMode, UnwrapSettings, LEVEL_DENSITY};
use crate::texel::for_each_covered;
use crate::xatlas;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;

/// The lightmap UVs of one instance.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct InstanceUv {
    /// Lightmap UV per output vertex, normalized to [0, 1] (glTF convention, v down).
    pub uv: Vec<Vec2>,
    /// Output vertex → instance vertex it was split from.
    pub xref: Vec<u32>,
    /// Output triangle list; triangle `t` is the instance's triangle `t`.
    pub indices: Vec<u32>,
    /// Chart id (unique within the atlas) per triangle.
    pub chart: Vec<u32>,
}

impl InstanceUv {
    /// The lightmap UVs of triangle `t`'s three corners.
    #[inline]
    pub fn corners(&self, t: usize) -> [Vec2; 3] {
        [0, 1, 2].map(|k| self.uv[self.indices[3 * t + k] as usize])
    }
}

/// One lightmap atlas (a page): the image that one material's instances share, or, with
/// [`AtlasMode::Shared`], several materials'.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AtlasInfo {
    /// Indices into `Scene::materials`, in increasing order.
    pub materials: Vec<usize>,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Indices into `Scene::instances`.
    pub instances: Vec<usize>,
    /// Whether the artist's TEXCOORD_1 was kept.
    pub kept_existing_uvs: bool,
    /// Why the existing UVs were not kept, if there were any.
    pub note: Option<String>,
    /// Charts, utilization and density of a new unwrap, over the whole page (None for kept UVs).
    pub stats: Option<AtlasStats>,
    /// The same figures per material, in `materials` order (empty for kept UVs); `utilization` is
    /// the page's.
    pub material_stats: Vec<AtlasStats>,
    /// Per texel, the chart whose footprint holds it (u32::MAX: none), row-major; empty for kept
    /// UVs. Dilation fills a footprint's uncovered texels from its own chart only.
    pub owner: Vec<u32>,
    /// Per chart id, whether its texels are squeezed (point charts and strips: a texel
    /// holds faces squeezed within [`charts::POINT_HALF`] of its centre row, so a point of the
    /// texel off that row is on no face); empty for kept UVs.
    pub squeezed: Vec<bool>,
}

/// The unwrap of a whole scene.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Unwrap {
    /// One atlas per material that has triangles.
    pub atlases: Vec<AtlasInfo>,
    /// Per scene instance.
    pub uvs: Vec<InstanceUv>,
    /// Atlas index per scene instance.
    pub atlas_of_instance: Vec<usize>,
    /// The texel density used.
    pub texels_per_unit: f32,
    /// Whether the scene is of a level's scale (see [`is_level_scale`]).
    pub level: bool,
}

fn tri_area(a: glam::Vec3, b: glam::Vec3, c: glam::Vec3) -> f32 {
    0.5 * (b - a).cross(c - a).length()
}

fn uv_area(a: Vec2, b: Vec2, c: Vec2) -> f32 {
    0.5 * ((b - a).perp_dot(c - a)).abs()
}

/// Connected components of triangles that share a corner in UV space (the same vertex, or
/// vertices with bit-identical UVs): the charts of a layout whose seams have distinct UVs.
pub fn charts_by_shared_vertices(indices: &[u32], uv: &[Vec2], first_id: u32) -> Vec<u32> {
    let nt = indices.len() / 3;
    // Weld vertices with identical UVs so that unwelded meshes still form one chart per island.
    let mut weld: HashMap<(u32, u32), u32> = HashMap::new();
    let canon: Vec<u32> =
        uv.iter().enumerate().map(|(i, p)| *weld.entry((p.x.to_bits(), p.y.to_bits())).or_insert(i as u32)).collect();
    let vertex_count = uv.len();
    let mut parent: Vec<u32> = (0..nt as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    let mut owner = vec![u32::MAX; vertex_count];
    for t in 0..nt {
        for k in 0..3 {
            let v = canon[indices[3 * t + k] as usize] as usize;
            if owner[v] == u32::MAX {
                owner[v] = t as u32;
            } else {
                let (a, b) = (find(&mut parent, owner[v]), find(&mut parent, t as u32));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    let mut id = vec![u32::MAX; nt];
    let mut next = first_id;
    (0..nt)
        .map(|t| {
            let r = find(&mut parent, t as u32) as usize;
            if id[r] == u32::MAX {
                id[r] = next;
                next += 1;
            }
            id[r]
        })
        .collect()
}

/// Checks that `uvs` are a usable lightmap layout at `w`×`h`: inside \[0,1\], no zero-area triangle
/// where the surface has area, and no texel covered by two different charts.
pub fn validate_layout(scene: &Scene, insts: &[usize], uvs: &[InstanceUv], w: u32, h: u32) -> Result<(), String> {
    let mut owner = vec![u32::MAX; (w * h) as usize];
    let size = Vec2::new(w as f32, h as f32);
    for (k, &ii) in insts.iter().enumerate() {
        let inst = &scene.instances[ii];
        let u = &uvs[k];
        for t in 0..u.indices.len() / 3 {
            let c = u.corners(t);
            if c.iter().any(|p| !(0.0..=1.0).contains(&p.x) || !(0.0..=1.0).contains(&p.y)) {
                return Err(format!("node {} has lightmap UVs outside [0, 1]", inst.node));
            }
            let [a, b, cc] = inst.triangle(t);
            if uv_area(c[0], c[1], c[2]) <= 0.0 && tri_area(a, b, cc) > 0.0 {
                return Err(format!("node {} has a triangle with zero lightmap UV area", inst.node));
            }
            let chart = u.chart[t];
            let mut clash = false;
            for_each_covered([c[0] * size, c[1] * size, c[2] * size], w, h, |x, y, _, _| {
                let o = &mut owner[(y * w + x) as usize];
                if *o == u32::MAX {
                    *o = chart;
                } else if *o != chart {
                    clash = true;
                }
            });
            if clash {
                return Err(format!("charts overlap at {w}×{h} (node {})", inst.node));
            }
        }
    }
    Ok(())
}

/// Surface area of these instances' triangles (world units²).
fn instances_area(scene: &Scene, insts: &[usize]) -> f64 {
    insts
        .iter()
        .flat_map(|&i| {
            let inst = &scene.instances[i];
            (0..inst.triangle_count()).map(move |t| inst.triangle(t))
        })
        .map(|[a, b, c]| tri_area(a, b, c) as f64)
        .sum()
}

/// Surface area (m²) past which a scene of many triangles is of a level's scale.
pub const LEVEL_AREA: f64 = 4096.0;

/// How many times the texel budget a level's surface may take at its level density; past that,
/// the texels of this many budgets are spread over it.
pub const LEVEL_BUDGET_FACTOR: f64 = 48.0;

/// The density without `--texels-per-unit` (glTF lengths are metres), and whether it is a
/// level's. The budget is spread over the surface, except in a scene of a level's scale
/// ([`is_level_scale`]) with a level density set: it gets that density, up to
/// [`LEVEL_BUDGET_FACTOR`] times the budget over its surface (past which the factor's texels are
/// spread over it), and never less than the budget spread. A box in millimetres or a small object
/// never counts as a level: too few triangles, or too little surface.
pub fn default_density(budget: u32, level_density: Option<f32>, area: f64, triangles: usize) -> (f32, bool) {
    let spread = (budget as f64 / area).sqrt();
    match level_density {
        Some(d) if is_level_scale(area, triangles) => {
            let capped = (d as f64).min((LEVEL_BUDGET_FACTOR * budget as f64 / area).sqrt());
            (capped.max(spread) as f32, true)
        }
        _ => (spread as f32, false),
    }
}

/// Triangles past which a scene of over [`LEVEL_AREA`] is of a level's scale (a quarter of the
/// default budget): see [`is_level_scale`].
pub const LEVEL_TRIANGLES: usize = 4096;

/// Whether the scene is of a level's scale: over 4096 m² of surface in more than 4096 triangles.
/// Such a scene gets the preset's level density (`UnwrapSettings::level_density`), casts its
/// level hemicube (`Settings::level_hemicube`) and interpolates as a level does
/// (`Settings::level_interpolation`).
pub fn is_level_scale(area: f64, triangles: usize) -> bool {
    area > LEVEL_AREA && triangles > LEVEL_TRIANGLES
}

/// Unwraps every material's instances into its own atlas (or, with `AtlasMode::Shared`, into
/// shared pages).
pub fn unwrap(scene: &Scene, s: &UnwrapSettings) -> Result<Unwrap, String> {
    let (tpu, refit, level) = density(scene, s)?;
    let groups = material_groups(scene);
    let existing = existing_layouts(scene, &groups, tpu, s);
    let mut pages = new_pages(scene, &groups, &existing, tpu, refit, s)?;
    for (g, (chosen, _)) in existing.iter().enumerate() {
        if let Some((list, w, h)) = chosen {
            let page = PageLayout {
                uvs: vec![list.clone()],
                width: *w,
                height: *h,
                stats: None,
                material_stats: Vec::new(),
                owner: Vec::new(),
                squeezed: Vec::new(),
            };
            pages.push((vec![g], page));
        }
    }
    let mut u = assemble(scene, &groups, &existing, pages, tpu);
    u.level = level;
    Ok(u)
}

/// The scene's density (texels per unit), whether materials refit theirs to the budget, and
/// whether the scene is of a level's scale.
/// The density (texels per unit) a scene is unwrapped at where its charts fit their share (the
/// first try of the budget rule), and whether it is a level.
pub fn scene_density(scene: &Scene, s: &UnwrapSettings) -> Result<(f32, bool), String> {
    density(scene, s).map(|(tpu, _, level)| (tpu, level))
}

fn density(scene: &Scene, s: &UnwrapSettings) -> Result<(f32, bool, bool), String> {
    let total_area: f64 = scene
        .instances
        .iter()
        .flat_map(|inst| (0..inst.triangle_count()).map(move |t| inst.triangle(t)))
        .map(|[a, b, c]| tri_area(a, b, c) as f64)
        .sum();
    if total_area.is_nan() || total_area <= 0.0 || !total_area.is_finite() {
        return Err("the scene's triangles have no surface area".into());
    }
    // The file's triangles: a contact cut does not make a scene a level.
    let triangles: usize = scene.instances.iter().map(|i| i.file_triangle_count()).sum();
    let (density, level_rule) = default_density(s.texel_budget, s.level_density, total_area, triangles);
    let tpu = s.texels_per_unit.unwrap_or(density);
    // Under the budget rule a material whose charts cover far more texels than its share gets a
    // lower density; a fixed density, or a level's, stays the same on every material.
    let refit = s.texels_per_unit.is_none() && !level_rule;
    Ok((tpu, refit, is_level_scale(total_area, triangles)))
}

/// Each material's instances, for the materials that have any.
fn material_groups(scene: &Scene) -> Vec<(usize, Vec<usize>)> {
    // Materials unwrap independently (xatlas is built single-threaded, see .cargo/config.toml);
    // collecting in material order keeps the result the same whatever the thread count.
    (0..scene.materials.len())
        .map(|mi| (mi, (0..scene.instances.len()).filter(|&i| scene.instances[i].material == mi).collect()))
        .filter(|(_, insts): &(usize, Vec<usize>)| !insts.is_empty())
        .collect()
}

/// A layout kept from the input: per instance its UVs, and the atlas size.
type Layout = (Vec<InstanceUv>, u32, u32);
/// Per material group, its kept layout or why it has none.
type Chosen = (Option<Layout>, Option<String>);

/// Per group, the input's own TEXCOORD_1 layout where it can be kept (or why not).
fn existing_layouts(scene: &Scene, groups: &[(usize, Vec<usize>)], tpu: f32, s: &UnwrapSettings) -> Vec<Chosen> {
    groups
        .par_iter()
        .map(|(_, insts)| {
            if s.mode != UnwrapMode::Auto {
                return (None, None);
            }
            match existing_layout(scene, insts, instances_area(scene, insts), tpu, s.max_resolution) {
                Ok(v) => (Some(v), None),
                Err(why) => (None, Some(why)),
            }
        })
        .collect()
}

/// The pages of the groups without a kept layout: each charted once per shape (materials whose
/// instances are the same meshes up to a translation, a sample board of one sphere in 98
/// materials, share one unwrap), then packed one page per material or into shared pages.
/// Returns per page the groups on it, in order, and its layout.
fn new_pages(
    scene: &Scene,
    groups: &[(usize, Vec<usize>)],
    existing: &[Chosen],
    tpu: f32,
    refit: bool,
    s: &UnwrapSettings,
) -> Result<Vec<(Vec<usize>, PageLayout)>, String> {
    let mut shape_of = vec![usize::MAX; groups.len()];
    let mut shapes: Vec<usize> = Vec::new();
    for g in (0..groups.len()).filter(|&g| existing[g].0.is_none()) {
        shape_of[g] = match shapes.iter().position(|&r| congruent(scene, &groups[r].1, &groups[g].1)) {
            Some(k) => k,
            None => {
                shapes.push(g);
                shapes.len() - 1
            }
        };
    }
    let unwrapped: Vec<Result<(Charted, pack::Packed), String>> =
        shapes.par_iter().map(|&g| chart_unwrap(scene, &groups[g].1, tpu, refit, s)).collect();
    let mut pages: Vec<(Vec<usize>, PageLayout)> = Vec::new();
    let mut fresh: Vec<usize> = Vec::new();
    for (g, (chosen, _)) in existing.iter().enumerate() {
        if chosen.is_none() {
            if let Err(e) = &unwrapped[shape_of[g]] {
                return Err(e.clone());
            }
            fresh.push(g);
        }
    }
    let charted = |g: usize| match &unwrapped[shape_of[g]] {
        Ok(v) => v,
        Err(_) => unreachable!("errors returned above"),
    };
    match s.atlas {
        AtlasMode::PerMaterial => {
            let made: Vec<(usize, PageLayout)> = fresh
                .par_iter()
                .map(|&g| {
                    let (c, packed) = charted(g);
                    (g, layout(scene, &[(&groups[g].1, c)], packed, s.padding))
                })
                .collect();
            pages.extend(made.into_iter().map(|(g, l)| (vec![g], l)));
        }
        AtlasMode::Shared => {
            let parts: Vec<(&[usize], &Charted, &pack::Packed)> =
                fresh.iter().map(|&g| (&groups[g].1[..], &charted(g).0, &charted(g).1)).collect();
            for (members, page) in share_pages(scene, &parts, s) {
                pages.push((members.iter().map(|&k| fresh[k]).collect(), page));
            }
        }
    }
    Ok(pages)
}

/// The unwrap from its pages: atlases in the order of their first material, each instance's UVs.
fn assemble(
    scene: &Scene,
    groups: &[(usize, Vec<usize>)],
    existing: &[Chosen],
    mut pages: Vec<(Vec<usize>, PageLayout)>,
    tpu: f32,
) -> Unwrap {
    let mut uvs: Vec<Option<InstanceUv>> = vec![None; scene.instances.len()];
    let mut atlas_of_instance = vec![usize::MAX; scene.instances.len()];
    let mut atlases = Vec::new();
    // Pages in the order of their first material (kept layouts and new ones interleave).
    pages.sort_by_key(|(gs, _)| gs[0]);
    for (gs, page) in pages {
        let ai = atlases.len();
        let mut instances = Vec::new();
        for (k, &g) in gs.iter().enumerate() {
            for (j, &ii) in groups[g].1.iter().enumerate() {
                uvs[ii] = Some(page.uvs[k][j].clone());
                atlas_of_instance[ii] = ai;
                instances.push(ii);
            }
        }
        let kept = page.stats.is_none();
        atlases.push(AtlasInfo {
            materials: gs.iter().map(|&g| groups[g].0).collect(),
            width: page.width,
            height: page.height,
            instances,
            kept_existing_uvs: kept,
            note: if gs.len() == 1 { existing[gs[0]].1.clone() } else { None },
            stats: page.stats,
            material_stats: page.material_stats,
            owner: page.owner,
            squeezed: page.squeezed,
        });
    }
    Unwrap {
        atlases,
        uvs: uvs.into_iter().map(|u| u.expect("every instance has a material")).collect(),
        atlas_of_instance,
        texels_per_unit: tpu,
        level: false,
    }
}

/// Groups materials into shared pages: first fit, largest first, into pages whose charts'
/// covered texels stay under 85 % of a `max_resolution` square; a page whose charts do not pack
/// hands materials on (its largest-numbered ones) until it is 8 % lighter, and those are grouped
/// again the same way. Returns each page's members (indices into `parts`, increasing) and its
/// layout.
fn share_pages(
    scene: &Scene,
    parts: &[(&[usize], &Charted, &pack::Packed)],
    s: &UnwrapSettings,
) -> Vec<(Vec<usize>, PageLayout)> {
    let capacity = 0.85 * (s.max_resolution as f64).powi(2);
    let load = |k: usize| parts[k].2.covered as f64;
    let mut out = Vec::new();
    let mut pending: Vec<usize> = (0..parts.len()).collect();
    while !pending.is_empty() {
        pending.sort_by(|&a, &b| load(b).total_cmp(&load(a)).then(a.cmp(&b)));
        let mut bins: Vec<(f64, Vec<usize>)> = Vec::new();
        for &k in &pending {
            match bins.iter_mut().find(|b| b.0 + load(k) <= capacity) {
                Some(b) => {
                    b.0 += load(k);
                    b.1.push(k);
                }
                None => bins.push((load(k), vec![k])),
            }
        }
        pending.clear();
        for (mut weight, mut take) in bins {
            take.sort_unstable();
            loop {
                let members: Vec<(&[usize], &Charted)> = take.iter().map(|&k| (parts[k].0, parts[k].1)).collect();
                if take.len() == 1 {
                    // Alone, a material packs as it did when its density was chosen.
                    out.push((take.clone(), layout(scene, &members, parts[take[0]].2, s.padding)));
                    break;
                }
                let all: Vec<Chart> = members.iter().flat_map(|(_, c)| c.charts.iter().cloned()).collect();
                if let Some(packed) = pack::pack(&all, s.padding, s.max_resolution) {
                    out.push((take.clone(), layout(scene, &members, &packed, s.padding)));
                    break;
                }
                // Too full: materials go on to another page until this one is 8 % lighter (one at
                // a time, a nearly full page would be packed again for each).
                let target = 0.92 * weight;
                while take.len() > 1 && weight > target {
                    let k = take.pop().expect("more than one");
                    weight -= load(k);
                    pending.push(k);
                }
            }
        }
    }
    out
}

/// Whether two materials' instances are the same triangles up to one translation: same index
/// lists and vertex positions that differ by a common offset (within 1e-6 of the scene's size), so
/// one unwrap serves both.
fn congruent(scene: &Scene, a: &[usize], b: &[usize]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let tol = 1e-6 * scene.extent();
    let mut offset = None;
    for (&ia, &ib) in a.iter().zip(b) {
        let (x, y) = (&scene.instances[ia], &scene.instances[ib]);
        if x.indices != y.indices || x.positions.len() != y.positions.len() || x.positions.is_empty() {
            return false;
        }
        let d = *offset.get_or_insert(y.positions[0] - x.positions[0]);
        if x.positions.iter().zip(&y.positions).any(|(p, q)| (*q - *p - d).abs().max_element() > tol) {
            return false;
        }
    }
    true
}

fn existing_layout(
    scene: &Scene,
    insts: &[usize],
    area: f64,
    tpu: f32,
    max_res: u32,
) -> Result<(Vec<InstanceUv>, u32, u32), String> {
    let mut list = Vec::new();
    let mut uv_total = 0.0f64;
    let mut next_chart = 0;
    for &ii in insts {
        let inst = &scene.instances[ii];
        let Some(set) = inst.texcoords.get(1) else {
            return Err(format!("node {} has no TEXCOORD_1", inst.node));
        };
        let chart = charts_by_shared_vertices(&inst.indices, set, next_chart);
        next_chart = chart.iter().max().map_or(next_chart, |m| m + 1);
        for t in 0..inst.triangle_count() {
            let i = &inst.indices[3 * t..3 * t + 3];
            uv_total += uv_area(set[i[0] as usize], set[i[1] as usize], set[i[2] as usize]) as f64;
        }
        list.push(InstanceUv {
            uv: set.clone(),
            xref: (0..inst.positions.len() as u32).collect(),
            indices: inst.indices.clone(),
            chart,
        });
    }
    if uv_total <= 0.0 {
        return Err("TEXCOORD_1 has no area".into());
    }
    // The side at which the existing layout gets the requested texel density.
    let side = (tpu as f64 * (area / uv_total).sqrt()).ceil() as u32;
    let side = side.clamp(8, max_res);
    validate_layout(scene, insts, &list, side, side).map(|_| (list, side, side))
}
/// Charts the curved triangles (`curved`, indices into `tris`) with xatlas at `tpu` texels per
/// unit: xatlas sees every instance of the group with the other faces ignored, and its charts come
/// back in texels, to be packed with the flat ones. Faces xatlas leaves out come back as `orphans`.
fn xatlas_charts(
    scene: &Scene,
    insts: &[usize],
    tris: &[charts::Tri],
    curved: &[u32],
    tpu: f32,
) -> Result<(Vec<Chart>, Vec<u32>), String> {
    let mesh = run_xatlas(scene, insts, tris, curved, tpu)?;
    Ok(charts_of(&mesh, tris, curved, tpu))
}

/// xatlas's output vertices, and three output indices per curved face (in the order given).
type XatlasMesh = (Vec<xatlas::Vertex>, Vec<u32>);

/// xatlas's charts of the curved triangles, parameterized and scaled to `tpu`. xatlas sees them
/// as one mesh welded by position (every instance of the group together, the flat faces left
/// out): the input's vertices are split at every normal and UV0 seam, and xatlas grows charts
/// over shared vertices only, so unwelded it charted each facet of a smooth pillar alone.
fn run_xatlas(
    scene: &Scene,
    insts: &[usize],
    tris: &[charts::Tri],
    curved: &[u32],
    tpu: f32,
) -> Result<XatlasMesh, String> {
    let atlas = xatlas::AtlasHandle::new();
    // xatlas prints to stdout by default; a bake's output is its own. The setting is a global, set
    // once before any atlas exists so parallel unwraps never write it.
    static QUIET: std::sync::Once = std::sync::Once::new();
    // SAFETY: a null print function is checked for before every call.
    QUIET.call_once(|| unsafe { xatlas::SetPrint(None, false) });
    // xatlas has absolute epsilons (degenerate faces, chart areas): a millimetre-sized scene lost
    // its small charts, and small objects in a large scene had their finely tessellated parts taken
    // for degenerate. It sees these faces scaled to a unit diagonal, with the density to match.
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for &g in curved {
        for p in tris[g as usize].p {
            (lo, hi) = (lo.min(p), hi.max(p));
        }
    }
    let extent = (hi - lo).length();
    let extent = if extent.is_finite() && extent > 0.0 { extent } else { scene.extent().max(f32::MIN_POSITIVE) };
    let origin = if lo.is_finite() { lo } else { scene.bounds.0 };
    let tpu_x = tpu * extent;
    // Welded as the flat charts are: 10⁻⁶ of the faces' size, at most 1/100 texel.
    let eps = (1e-6 * extent as f64).max(f64::MIN_POSITIVE).min(0.01 / tpu as f64);
    let (ids, points) = charts::weld(curved.iter().map(|&g| tris[g as usize].p), eps);
    let origin = origin.as_dvec3();
    let positions: Vec<[f32; 3]> =
        points.iter().map(|p| ((*p - origin) / extent as f64).as_vec3().to_array()).collect();
    let decl = xatlas::MeshDecl {
        vertexCount: positions.len() as u32,
        vertexPositionData: positions.as_ptr() as *const _,
        vertexPositionStride: 12,
        vertexNormalData: std::ptr::null(),
        vertexNormalStride: 0,
        vertexUvData: std::ptr::null(),
        vertexUvStride: 0,
        indexCount: ids.len() as u32,
        indexData: ids.as_ptr() as *const _,
        indexOffset: 0,
        indexFormat: xatlas::INDEX_FORMAT_UINT32,
        faceIgnoreData: std::ptr::null(),
    };
    // SAFETY: the decl's pointers (positions, ids) stay alive until the atlas is done.
    let e = unsafe { xatlas::AddMesh(atlas.0, &decl) };
    if e != 0 {
        let node = scene.instances[insts[0]].node;
        return Err(format!("xatlas rejected the curved faces of node {node}'s material (error {e})"));
    }
    // Bounding chart area keeps xatlas's chart growth fast on big meshes.
    let chart_opts = xatlas::ChartOptions { maxChartArea: 256.0 * 256.0 / (tpu_x * tpu_x), ..Default::default() };
    // Packing here only fixes the scale; the charts are packed again with the flat ones.
    let pack = xatlas::PackOptions { texelsPerUnit: tpu_x, attempts: 1, maxChartSize: 1 << 14, ..Default::default() };
    // SAFETY: atlas is valid; null callbacks are allowed.
    unsafe {
        xatlas::ComputeCharts(atlas.0, chart_opts, None, std::ptr::null_mut());
        xatlas::ParameterizeCharts(atlas.0, None, None, std::ptr::null_mut());
        xatlas::PackCharts(atlas.0, pack, None, std::ptr::null_mut());
    }
    Ok(atlas.meshes().into_iter().next().unwrap_or_default())
}

/// The charts of xatlas's output: faces connected through its output vertices (split along its
/// seams), each scaled back to the requested density; faces it left out or flattened are orphans.
fn charts_of(mesh: &XatlasMesh, tris: &[charts::Tri], curved: &[u32], tpu: f32) -> (Vec<Chart>, Vec<u32>) {
    let (verts, idx) = mesh;
    let mut sets = charts::Dsu::new(verts.len());
    let mut orphans = Vec::new();
    let mut faces: Vec<(u32, [u32; 3], [Vec2; 3])> = Vec::new();
    for (k, &g) in curved.iter().enumerate() {
        let vi = [0, 1, 2].map(|c| idx.get(3 * k + c).copied().unwrap_or(u32::MAX));
        if vi.iter().any(|&v| v as usize >= verts.len() || verts[v as usize].atlasIndex < 0) {
            orphans.push(g);
            continue;
        }
        let uv = vi.map(|v| Vec2::from(verts[v as usize].uv));
        if (uv[1] - uv[0]).perp_dot(uv[2] - uv[0]).abs() < 1e-9 {
            orphans.push(g);
            continue;
        }
        sets.union(vi[0], vi[1]);
        sets.union(vi[0], vi[2]);
        faces.push((g, vi, uv));
    }
    let mut chart_of_root: HashMap<u32, usize> = HashMap::new();
    let mut out: Vec<Chart> = Vec::new();
    let tpu2 = (tpu as f64).powi(2);
    for (g, gv, uv) in faces {
        let r = sets.find(gv[0]);
        let c = *chart_of_root.entry(r).or_insert_with(|| {
            out.push(Chart { kind: ChartKind::Curved, members: Vec::new(), uv: Vec::new(), texel_area: 0.0 });
            out.len() - 1
        });
        out[c].members.push(g);
        out[c].uv.push(uv);
        out[c].texel_area += charts::tri_area(&tris[g as usize]) * tpu2;
    }
    for c in &mut out {
        // xatlas stretches every chart to whole texels in each direction; a uniform scale brings
        // the chart back to the requested density (its UV area to its surface area × density²).
        let uv_area: f64 = c.uv.iter().map(|t| uv_area(t[0], t[1], t[2]) as f64).sum();
        if uv_area > 0.0 && c.texel_area > 0.0 {
            let f = (c.texel_area / uv_area).sqrt() as f32;
            c.uv.iter_mut().flatten().for_each(|p| *p *= f);
        }
        c.normalize();
    }
    (out, orphans)
}

/// The hard-edge angle (degrees): faces meeting at a sharper angle never share a chart (Unity's
/// lightmap UV default).
pub const HARD_ANGLE: f64 = 88.0;

/// Unwraps one material's instances: flat charts by plane and contact, curved regions by xatlas,
/// islands under a texel in one texel each, then all of them packed into one atlas.
fn chart_unwrap(
    scene: &Scene,
    insts: &[usize],
    tpu: f32,
    refit: bool,
    s: &UnwrapSettings,
) -> Result<(Charted, pack::Packed), String> {
    let mut tris: Vec<charts::Tri> = Vec::new();
    for (k, &ii) in insts.iter().enumerate() {
        let inst = &scene.instances[ii];
        for t in 0..inst.triangle_count() {
            tris.push(charts::Tri { slot: k as u32, tri: t as u32, p: inst.triangle(t), barrier: inst.barriers(t) });
        }
    }
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for t in &tris {
        for p in t.p {
            (lo, hi) = (lo.min(p), hi.max(p));
        }
    }
    let extent = (hi - lo).length() as f64;
    let extent = if extent.is_finite() && extent > 0.0 { extent } else { scene.extent().max(f32::MIN_POSITIVE) as f64 };
    let area = instances_area(scene, insts);
    let mut density = tpu;
    let mut refits = 0;
    // xatlas's charts of the curved faces at the density they were made for: a refit at another
    // density with the same curved faces scales them instead of charting again (xatlas's
    // parameterization does not depend on the density).
    let mut curved_cache: Option<CurvedCharts> = None;
    loop {
        let tpu2 = (density as f64).powi(2);
        let charting = charts::build(&tris, density as f64, extent, HARD_ANGLE);
        let mut all = charting.charts;
        if !charting.curved.is_empty() {
            let hit = curved_cache.as_ref().filter(|c| c.0 == charting.curved);
            let (curved, orphans) = match hit {
                Some((_, made_at, charts, orphans)) => {
                    let f = density / made_at;
                    let scaled = charts
                        .iter()
                        .map(|c| {
                            let mut c = c.clone();
                            c.uv.iter_mut().flatten().for_each(|p| *p *= f);
                            c.texel_area *= (f as f64).powi(2);
                            c
                        })
                        .collect();
                    (scaled, orphans.clone())
                }
                None => {
                    let (c, o) = xatlas_charts(scene, insts, &tris, &charting.curved, density)?;
                    curved_cache = Some((charting.curved.clone(), density, c.clone(), o.clone()));
                    (c, o)
                }
            };
            all.extend(curved);
            all.extend(orphans.iter().map(|&g| charts::point_chart(&tris, &[g], tpu2)));
        }
        charts::points_for_tiny(&mut all, &tris, tpu2);
        charts::strips_for_thin(&mut all);
        charts::snap_extents(&mut all);
        let Some(packed) = pack::pack(&all, s.padding, s.max_resolution) else {
            // Too large for the largest atlas: a lower density for this material, down to a
            // thousandth of the scene's (past that, point charts alone overflow the atlas).
            density *= 0.9;
            if density < 1e-3 * tpu {
                let node = scene.instances[insts[0]].node;
                return Err(format!(
                    "the charts of node {node}'s material do not fit a {}×{} atlas (raise --max-resolution)",
                    s.max_resolution, s.max_resolution
                ));
            }
            continue;
        };
        // Under a texel budget, charts cover more texels than their area (their border texels and
        // point charts): past 1.5 times the share, the density is lowered by the square root of
        // the excess over 1.5 times.
        let target = (area * (density as f64).powi(2)).max(16.0);
        let covered = packed.covered as f64;
        if refit && refits < 3 && covered > 1.5 * target && density > 0.5 * tpu {
            // At most three times, and never below half the density: border texels do not shrink
            // with the area, so chasing the share further turns small charts into point charts
            // (the spheres of MetalRoughSpheres fell to one texel per xatlas chart).
            density = (density * (1.5 * target / covered).sqrt() as f32).max(0.5 * tpu);
            refits += 1;
            continue;
        }
        let charted = Charted { tris, charts: all, degenerate: charting.degenerate, density, area };
        return Ok((charted, packed));
    }
}

/// xatlas's charts of a set of curved faces: (the faces, the density, the charts, the faces it
/// left out).
type CurvedCharts = (Vec<u32>, f32, Vec<Chart>, Vec<u32>);

/// One material's charts at the density it got, before they are placed.
struct Charted {
    /// The material's triangles (`slot` indexes its instances).
    tris: Vec<charts::Tri>,
    /// Its charts, in texels, unplaced.
    charts: Vec<Chart>,
    /// Triangles with no area (indices into `tris`).
    degenerate: Vec<u32>,
    /// Texels per unit.
    density: f32,
    /// Surface area (world units²).
    area: f64,
}

/// A page's layout: UVs per member material and instance, size, figures, footprint owners.
struct PageLayout {
    uvs: Vec<Vec<InstanceUv>>,
    width: u32,
    height: u32,
    stats: Option<AtlasStats>,
    material_stats: Vec<AtlasStats>,
    owner: Vec<u32>,
    squeezed: Vec<bool>,
}

/// Per-atlas figures for the report and the bench.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct AtlasStats {
    /// Charts (flat, curved and point charts).
    pub charts: u32,
    /// Flat charts (coplanar faces projected onto their plane).
    pub flat_charts: u32,
    /// Curved charts (xatlas).
    pub curved_charts: u32,
    /// Point charts (islands under a texel, one texel each).
    pub point_charts: u32,
    /// Strips (charts thinner than a texel, one row each).
    pub strip_charts: u32,
    /// Texels that surface covers.
    pub covered_texels: u64,
    /// Covered texels over atlas texels.
    pub utilization: f64,
    /// Median covered texels per chart, point charts left out (they hold one texel by design).
    pub median_chart_texels: f64,
    /// Covered texels over surface area × density²: what the charts' borders cost.
    pub border_overhead: f64,
    /// Texels per unit this atlas got (lower than the scene's when it did not fit).
    pub texels_per_unit: f32,
}

/// Figures over some charts of a page: `prints` are their footprints, `texel_area` their
/// surface area × density², `area` their surface area.
fn figures(kinds: &[ChartKind], prints: &[pack::Footprint], texel_area: f64, area: f64, w: u32, h: u32) -> AtlasStats {
    let covered: u64 = prints.iter().map(|f| f.covered as u64).sum();
    let mut texels: Vec<u32> =
        kinds.iter().zip(prints).filter(|(k, _)| **k != ChartKind::Point).map(|(_, f)| f.covered).collect();
    texels.sort_unstable();
    let count = |k: ChartKind| kinds.iter().filter(|&&c| c == k).count() as u32;
    AtlasStats {
        charts: kinds.len() as u32,
        flat_charts: count(ChartKind::Planar),
        curved_charts: count(ChartKind::Curved),
        point_charts: count(ChartKind::Point),
        strip_charts: count(ChartKind::Strip),
        covered_texels: covered,
        utilization: covered as f64 / (w as f64 * h as f64),
        median_chart_texels: texels.get(texels.len() / 2).copied().unwrap_or(0) as f64,
        border_overhead: covered as f64 / texel_area.max(f64::MIN_POSITIVE),
        texels_per_unit: (texel_area / area.max(f64::MIN_POSITIVE)).sqrt() as f32,
    }
}

/// Places the members' charts as `packed` says (its placements follow the members' charts in
/// order) and writes their UVs: one page.
fn layout(scene: &Scene, members: &[(&[usize], &Charted)], packed: &pack::Packed, pad: u32) -> PageLayout {
    let (w, h) = (packed.width, packed.height);
    let size = Vec2::new(w as f32, h as f32);
    let total_charts: usize = members.iter().map(|(_, c)| c.charts.len()).sum();
    let mut owner = vec![u32::MAX; (w * h) as usize];
    let mut uvs = Vec::new();
    let mut material_stats = Vec::new();
    let mut base = 0usize;
    for (mk, (insts, c)) in members.iter().enumerate() {
        // Per instance: output vertices keyed by (input vertex, UV bits); per triangle its corners
        // and chart.
        let mut verts: Vec<HashMap<(u32, u32, u32), u32>> = vec![HashMap::new(); insts.len()];
        let mut out: Vec<InstanceUv> = insts
            .iter()
            .map(|&ii| {
                let n = scene.instances[ii].triangle_count();
                InstanceUv { uv: Vec::new(), xref: Vec::new(), indices: vec![0; 3 * n], chart: vec![0; n] }
            })
            .collect();
        let mut put = |slot: usize, tri: usize, corners: [Vec2; 3], chart: u32| {
            let inst = &scene.instances[insts[slot]];
            let o = &mut out[slot];
            for (k, corner) in corners.iter().enumerate() {
                let src = inst.indices[3 * tri + k];
                let uv = *corner / size;
                let key = (src, uv.x.to_bits(), uv.y.to_bits());
                let v = *verts[slot].entry(key).or_insert_with(|| {
                    o.uv.push(uv);
                    o.xref.push(src);
                    (o.uv.len() - 1) as u32
                });
                o.indices[3 * tri + k] = v;
            }
            o.chart[tri] = chart;
        };
        let n = c.charts.len();
        let (placed, prints) = (&packed.placements[base..base + n], &packed.footprints[base..base + n]);
        for (k, ((chart, at), f)) in c.charts.iter().zip(placed).zip(prints).enumerate() {
            let ci = (base + k) as u32;
            for (m, uv) in chart.members.iter().zip(&chart.uv) {
                let t = &c.tris[*m as usize];
                put(t.slot as usize, t.tri as usize, uv.map(|p| pack::place(chart.kind, p, *at, pad)), ci);
            }
            for y in 0..f.h {
                for x in 0..f.w {
                    if f.mask[(y * f.w + x) as usize] {
                        owner[((at.y + y) * w + at.x + x) as usize] = ci;
                    }
                }
            }
        }
        // Faces with no area: a UV at the atlas corner, a chart of their own, no texel.
        for &g in &c.degenerate {
            let t = &c.tris[g as usize];
            put(t.slot as usize, t.tri as usize, [Vec2::ZERO; 3], (total_charts + mk) as u32);
        }
        let kinds: Vec<ChartKind> = c.charts.iter().map(|c| c.kind).collect();
        material_stats.push(figures(&kinds, prints, c.area * (c.density as f64).powi(2), c.area, w, h));
        uvs.push(out);
        base += n;
    }
    let kinds: Vec<ChartKind> = members.iter().flat_map(|(_, c)| c.charts.iter().map(|c| c.kind)).collect();
    let texel_area: f64 = members.iter().map(|(_, c)| c.area * (c.density as f64).powi(2)).sum();
    let area: f64 = members.iter().map(|(_, c)| c.area).sum();
    let stats = figures(&kinds, &packed.footprints, texel_area, area, w, h);
    for m in &mut material_stats {
        m.utilization = stats.utilization;
    }
    // Chart ids: the members' charts in order, then one per member for its faces with no area.
    let mut squeezed: Vec<bool> = members
        .iter()
        .flat_map(|(_, c)| c.charts.iter().map(|c| matches!(c.kind, ChartKind::Point | ChartKind::Strip)))
        .collect();
    squeezed.resize(total_charts + members.len(), false);
    PageLayout { uvs, width: w, height: h, stats: Some(stats), material_stats, owner, squeezed }
}
