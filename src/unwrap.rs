//! Lightmap UVs: one atlas per material, from xatlas or from a valid existing TEXCOORD_1.
//!
//! The atlas size comes from a texel budget spread evenly over the scene's surface area, so a
//! scene in millimetres and the same scene in kilometres get the same number of texels.

use crate::raster::for_each_covered;
use crate::scene::Scene;
use crate::xatlas;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;

/// How to decide between existing lightmap UVs and a new unwrap.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum UnwrapMode {
    /// Keep a valid existing TEXCOORD_1, unwrap otherwise.
    Auto,
    /// Always compute new lightmap UVs.
    Always,
}

/// Atlas sizing knobs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct UnwrapSettings {
    /// Total lightmap texels to spread over the scene's surface (ignored when `texels_per_unit` is set).
    pub texel_budget: u32,
    /// Fixed texel density (texels per world unit); overrides the budget.
    pub texels_per_unit: Option<f32>,
    /// Largest atlas side in texels.
    pub max_resolution: u32,
    /// Empty texels kept between charts (bilinear filtering reads one texel around a chart).
    pub padding: u32,
    /// Keep or replace existing TEXCOORD_1.
    pub mode: UnwrapMode,
}

/// The lightmap UVs of one instance.
#[derive(Clone, Debug)]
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

/// One lightmap atlas: the image that a material's instances share.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AtlasInfo {
    /// Index into `Scene::materials`.
    pub material: usize,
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
}

/// The unwrap of a whole scene.
#[derive(Clone, Debug)]
pub struct Unwrap {
    /// One atlas per material that has triangles.
    pub atlases: Vec<AtlasInfo>,
    /// Per scene instance.
    pub uvs: Vec<InstanceUv>,
    /// Atlas index per scene instance.
    pub atlas_of_instance: Vec<usize>,
    /// The texel density used.
    pub texels_per_unit: f32,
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

/// Checks that `uvs` are a usable lightmap layout at `w`×`h`: inside [0,1], no zero-area triangle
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

/// Unwraps every material's instances into its own atlas.
pub fn unwrap(scene: &Scene, s: &UnwrapSettings) -> Result<Unwrap, String> {
    let total_area: f64 = scene
        .instances
        .iter()
        .flat_map(|inst| (0..inst.triangle_count()).map(move |t| inst.triangle(t)))
        .map(|[a, b, c]| tri_area(a, b, c) as f64)
        .sum();
    if total_area.is_nan() || total_area <= 0.0 || !total_area.is_finite() {
        return Err("the scene's triangles have no surface area".into());
    }
    let tpu = s.texels_per_unit.unwrap_or_else(|| (s.texel_budget as f64 / total_area).sqrt() as f32);
    let mut uvs: Vec<Option<InstanceUv>> = vec![None; scene.instances.len()];
    let mut atlas_of_instance = vec![usize::MAX; scene.instances.len()];
    let mut atlases = Vec::new();
    // Materials unwrap independently (xatlas is built single-threaded, see .cargo/config.toml);
    // collecting in material order keeps the result the same whatever the thread count.
    let groups: Vec<(usize, Vec<usize>)> = (0..scene.materials.len())
        .map(|mi| (mi, (0..scene.instances.len()).filter(|&i| scene.instances[i].material == mi).collect()))
        .filter(|(_, insts): &(usize, Vec<usize>)| !insts.is_empty())
        .collect();
    // Existing layouts first (cheap); what needs xatlas is unwrapped once per shape: materials whose
    // instances are the same meshes up to a translation (a sample board of one sphere in 98
    // materials) share one unwrap.
    type Layout = (Vec<InstanceUv>, u32, u32);
    type Chosen = (Option<Layout>, Option<String>);
    let existing: Vec<Chosen> = groups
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
        .collect();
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
    let unwrapped: Vec<Result<Layout, String>> =
        shapes.par_iter().map(|&g| xatlas_unwrap(scene, &groups[g].1, tpu, s)).collect();
    let mut results: Vec<Result<(Vec<InstanceUv>, AtlasInfo), String>> = Vec::new();
    for (g, ((mi, insts), (chosen, note))) in groups.into_iter().zip(existing).enumerate() {
        results.push(match chosen {
            Some((list, w, h)) => Ok((
                list,
                AtlasInfo { material: mi, width: w, height: h, instances: insts, kept_existing_uvs: true, note },
            )),
            None => match &unwrapped[shape_of[g]] {
                Ok((list, w, h)) => Ok((
                    list.clone(),
                    AtlasInfo { material: mi, width: *w, height: *h, instances: insts, kept_existing_uvs: false, note },
                )),
                Err(e) => Err(e.clone()),
            },
        });
    }
    for r in results {
        let (list, info) = r?;
        let ai = atlases.len();
        for (k, &ii) in info.instances.iter().enumerate() {
            uvs[ii] = Some(list[k].clone());
            atlas_of_instance[ii] = ai;
        }
        atlases.push(info);
    }
    Ok(Unwrap {
        atlases,
        uvs: uvs.into_iter().map(|u| u.expect("every instance has a material")).collect(),
        atlas_of_instance,
        texels_per_unit: tpu,
    })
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

/// Texels of a packed w×h atlas that some triangle overlaps with positive area (xatlas UVs are in
/// texels; faces it left out are skipped).
fn covered_texels(meshes: &[(Vec<xatlas::Vertex>, Vec<u32>)], w: u32, h: u32) -> usize {
    let mut covered = vec![false; w as usize * h as usize];
    for (verts, idx) in meshes {
        for t in idx.chunks_exact(3) {
            let v = [0, 1, 2].map(|k| &verts[t[k] as usize]);
            if v.iter().any(|v| v.atlasIndex < 0) {
                continue;
            }
            let p = v.map(|v| Vec2::new(v.uv[0], v.uv[1]));
            let orient = (p[1] - p[0]).perp_dot(p[2] - p[0]);
            if orient.abs() < 1e-12 {
                continue;
            }
            let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
            let eps = 1e-3;
            let (x0, y0) = ((lo.x + eps).floor().max(0.0) as u32, (lo.y + eps).floor().max(0.0) as u32);
            let (x1, y1) = ((hi.x - eps).ceil().min(w as f32) as u32, (hi.y - eps).ceil().min(h as f32) as u32);
            for y in y0..y1 {
                for x in x0..x1 {
                    // Separating axes: the texel is outside when all four corners lie beyond one edge.
                    let inside = (0..3).all(|k| {
                        let (a, b) = (p[k], p[(k + 1) % 3]);
                        let e = b - a;
                        let len = e.length();
                        [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].iter().any(|&(dx, dy)| {
                            let c = Vec2::new(x as f32 + dx, y as f32 + dy);
                            e.perp_dot(c - a) * orient.signum() > eps * len
                        })
                    });
                    if inside {
                        covered[(y * w + x) as usize] = true;
                    }
                }
            }
        }
    }
    covered.iter().filter(|&&c| c).count()
}

fn xatlas_unwrap(
    scene: &Scene,
    insts: &[usize],
    tpu: f32,
    s: &UnwrapSettings,
) -> Result<(Vec<InstanceUv>, u32, u32), String> {
    let atlas = xatlas::AtlasHandle::new();
    // xatlas prints to stdout by default; a bake's output is its own. The setting is a global, set
    // once before any atlas exists so parallel unwraps never write it.
    static QUIET: std::sync::Once = std::sync::Once::new();
    // SAFETY: a null print function is checked for before every call.
    QUIET.call_once(|| unsafe { xatlas::SetPrint(None, false) });
    // xatlas has absolute epsilons (degenerate faces, chart areas): a millimetre-sized scene lost
    // its small charts, and small objects in a large scene had their finely tessellated parts taken
    // for degenerate (the 0.7 mm spheres of MetalRoughSpheres on their board: the faces around a
    // pole parameterized 10⁴ times too large). It sees these instances scaled to a unit
    // diagonal, with the density to match.
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for &ii in insts {
        for p in &scene.instances[ii].positions {
            (lo, hi) = (lo.min(*p), hi.max(*p));
        }
    }
    let extent = (hi - lo).length();
    let extent = if extent.is_finite() && extent > 0.0 { extent } else { scene.extent().max(f32::MIN_POSITIVE) };
    let origin = if lo.is_finite() { lo } else { scene.bounds.0 };
    let tpu = tpu * extent;
    let mut positions: Vec<Vec<[f32; 3]>> = Vec::new();
    for &ii in insts {
        let inst = &scene.instances[ii];
        positions.push(inst.positions.iter().map(|p| ((*p - origin) / extent).to_array()).collect());
        let decl = xatlas::MeshDecl {
            vertexCount: inst.positions.len() as u32,
            vertexPositionData: positions.last().unwrap().as_ptr() as *const _,
            vertexPositionStride: 12,
            vertexNormalData: std::ptr::null(),
            vertexNormalStride: 0,
            vertexUvData: std::ptr::null(),
            vertexUvStride: 0,
            indexCount: inst.indices.len() as u32,
            indexData: inst.indices.as_ptr() as *const _,
            indexOffset: 0,
            indexFormat: xatlas::INDEX_FORMAT_UINT32,
            faceIgnoreData: std::ptr::null(),
        };
        // SAFETY: the decl's pointers stay alive (positions, inst.indices) until the atlas is done.
        let e = unsafe { xatlas::AddMesh(atlas.0, &decl) };
        if e != 0 {
            return Err(format!("xatlas rejected node {} (error {e})", inst.node));
        }
    }
    // Bounding chart area keeps xatlas's 2019 chart growth fast on big flat meshes.
    let chart_opts = xatlas::ChartOptions { maxChartArea: 256.0 * 256.0 / (tpu * tpu), ..Default::default() };
    // SAFETY: atlas is valid; null callbacks are allowed.
    unsafe {
        xatlas::ComputeCharts(atlas.0, chart_opts, None, std::ptr::null_mut());
        xatlas::ParameterizeCharts(atlas.0, None, None, std::ptr::null_mut());
    }
    let mut density = tpu;
    let (mut w, mut h);
    // Texels these instances should cover at the requested density (their share of the budget).
    let target = instances_area(scene, insts) * (tpu as f64 / extent as f64).powi(2);
    let mut covered_before = f64::INFINITY;
    let mut refits = 0;
    loop {
        let pack = xatlas::PackOptions {
            texelsPerUnit: density,
            resolution: 0,
            maxChartSize: s.max_resolution,
            conservative: true,
            padding: s.padding,
            ..Default::default()
        };
        // SAFETY: as above.
        unsafe { xatlas::PackCharts(atlas.0, pack, None, std::ptr::null_mut()) };
        w = atlas.get().width.max(1);
        h = atlas.get().height.max(1);
        if w > s.max_resolution || h > s.max_resolution {
            density *= 0.95 * s.max_resolution as f32 / w.max(h) as f32;
            continue;
        }
        // Under a texel budget, charts cover more texels than their area: every texel a chart
        // touches counts, so a mesh of many small charts (an engine of 3000 parts) took several
        // times its share. Past 1.5 times the share (what the border texels of a few charts cost) the
        // density is lowered towards the share until the covered texels come within 1.5 times it,
        // or stop falling (each chart covers at least a texel).
        if s.texels_per_unit.is_some() || refits == 4 {
            break;
        }
        let covered = covered_texels(&atlas.meshes(), w, h) as f64;
        if covered <= 1.5 * target.max(16.0) || covered > 0.9 * covered_before {
            break;
        }
        covered_before = covered;
        density *= 0.98 * (target.max(16.0) / covered).sqrt() as f32;
        refits += 1;
    }
    let size = Vec2::new(w as f32, h as f32);
    let mut out = Vec::new();
    let mut next_chart = 0;
    for (k, (verts, idx)) in atlas.meshes().into_iter().enumerate() {
        let inst = &scene.instances[insts[k]];
        if idx.len() != inst.indices.len() {
            return Err(format!(
                "xatlas returned {} indices for node {}, expected {}",
                idx.len(),
                inst.node,
                inst.indices.len()
            ));
        }
        let mut uv = verts
            .iter()
            .map(|v| if v.atlasIndex < 0 { Vec2::ZERO } else { Vec2::new(v.uv[0], v.uv[1]) / size })
            .collect::<Vec<_>>();
        let mut xref = verts.iter().map(|v| v.xref).collect::<Vec<_>>();
        let mut idx = idx;
        // xatlas merges the corners of the zero-area faces it ignores; the input's triangle had three
        // distinct vertices and keeps them (a viewer drops index-degenerate triangles).
        for t in 0..idx.len() / 3 {
            let input = &inst.indices[3 * t..3 * t + 3];
            for k in 0..3 {
                for j in 0..k {
                    if idx[3 * t + k] == idx[3 * t + j] && input[k] != input[j] {
                        uv.push(uv[idx[3 * t + k] as usize]);
                        xref.push(input[k]);
                        idx[3 * t + k] = (uv.len() - 1) as u32;
                    }
                }
            }
        }
        let chart = charts_by_shared_vertices(&idx, &uv, next_chart);
        next_chart = chart.iter().max().map_or(next_chart, |m| m + 1);
        out.push(InstanceUv { uv, xref, indices: idx, chart });
    }
    Ok((out, w, h))
}
