//! Irradiance probes: the light a moving object takes from the baked scene.
//!
//! A probe is a point in the open space of the scene. It gathers, over a full sphere of rays, the
//! radiance the solve already knows: the solved radiosity of the texel each ray lands on (over π:
//! surfaces are Lambertian), the sky's radiance where a ray escapes, the small emitters the bake
//! samples directly by a shadow ray to each of their texels (their rays are left out), and the
//! direct light of every punctual light whose direct light the lightmaps hold (`extras.bake`
//! `"all"`), behind a shadow ray. No new solve runs: a probe costs one gather.
//!
//! The incident radiance is projected onto real spherical harmonics up to l = 2, in three.js's
//! `SphericalHarmonics3` order and normalisation ([`basis`]), so that the irradiance a surface of
//! normal n facing the probe receives is E(n) = Σ Â_l · c_lm · Y_lm(n) with Â = (π, 2π/3, π/4)
//! ([`irradiance`], three.js's `getIrradianceAt`). Axes are glTF's world axes; units are the
//! lightmaps' (irradiance, or irradiance over π under `--units radiance`).
//!
//! Rays leave the probe through the centres of a cube's faces ([`FACE`] × [`FACE`] cells each),
//! each weighted by its cell's solid angle, the weights summing to exactly 4π. A probe whose rays
//! meet back faces over more than [`INSIDE_SHARE`] of the sphere is inside geometry (in a wall,
//! under a floor, inside a closed object; judged on a coarser cube of [`INSIDE_FACE`]² cells a
//! face): a grid probe there is tried again a quarter of the spacing away along each axis in turn
//! and dropped when every try is inside too.
//!
//! Grid probes sit on the centres of a grid over the scene's bounds at the spacing `--probes`
//! gives, or that [`auto_spacing`] picks. A node whose `extras.bake` is `"probe"` gets a probe at
//! its world origin wherever it is, and is never moved or dropped.

use crate::formfactor::Caster;
use crate::scene::{PunctualLight, Scene};
use crate::settings::{ProbeSpacing, Units};
use glam::{DVec3, Vec3};
use rayon::prelude::*;
use serde::Serialize;

/// A cube face's cells per side: 6 × 16² = 1,536 rays a probe.
pub const FACE: usize = 16;

/// The share of a probe's sphere (by solid angle) meeting back faces above which it is inside
/// geometry.
pub const INSIDE_SHARE: f64 = 0.25;

/// Under `--probes auto`, one grid probe per this many texels of the bake (within
/// [`AUTO_PROBES`]): the probes' rays stay a small, fixed share of the bake's.
pub const TEXELS_PER_PROBE: usize = 256;

/// The fewest and the most grid probes `--probes auto` aims at.
pub const AUTO_PROBES: (usize, usize) = (64, 16384);

/// A probe: where it is, and its incident radiance's coefficients, nine RGB triples.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Probe {
    /// World position.
    pub position: [f32; 3],
    /// Coefficients c_lm of incident radiance, in [`basis`]'s order.
    pub sh: [[f32; 3]; 9],
    /// The node it was asked for at (`extras.bake` `"probe"`); none for a grid probe.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub node: Option<usize>,
}

/// The grid the grid probes sit on.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Grid {
    /// The first node's position (the centre of the cell at the scene's lowest corner).
    pub origin: [f32; 3],
    /// Distance between neighbouring nodes along each axis.
    pub spacing: f32,
    /// Nodes along x, y and z.
    pub counts: [u32; 3],
    /// Per node (x fastest, then y, then z), the index of its probe in `probes`, or −1 where the
    /// node was inside geometry and dropped.
    pub index: Vec<i64>,
    /// The same grid as Bevy's `IrradianceVolume` ([`ambient_cubes`]).
    pub bevy: BevyVolume,
}

/// Where Bevy's irradiance volume of the grid lies: its KTX2 file and the `Transform` that
/// stretches Bevy's unit cube (centred on the origin) over the grid's cells.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BevyVolume {
    /// The file beside probes.json.
    pub file: &'static str,
    /// The grid's centre.
    pub translation: [f32; 3],
    /// The grid's extent: counts × spacing (a voxel per cell, its centre on the node).
    pub scale: [f32; 3],
}

/// The volume's file name.
pub const BEVY_VOLUME: &str = "probes.ktx2";

/// The grid as Bevy's irradiance volume: a texture of (Rx, 2Ry, 3Rz) RGBA16F texels holding,
/// per node and per side S of ±X, ±Y, ±Z, the irradiance E(S) of its probe (clamped at zero)
/// divided by π, the light a white surface facing S sends (Bevy multiplies it by the diffuse
/// colour, as it does its lightmaps), whatever the lightmaps' units. Side S of node (x, y, z) is texel (x, y + Ry·[S negative],
/// z + Rz·axis(S)): where Bevy 0.19's shader reads it (`irradiance_volume.wgsl` adds half the
/// height for a normal's negative components), not where the comment in its `irradiance_volume`
/// module puts it (positive sides in the upper half). A dropped node takes its nearest kept
/// neighbour's values, so that Bevy's trilinear reads do not fade to black beside walls.
/// Width, height, depth and the texels, x fastest; none without a grid or a kept probe.
pub fn ambient_cubes(set: &ProbeSet) -> Option<([u32; 3], Vec<[f32; 4]>)> {
    let grid = set.grid.as_ref()?;
    let [rx, ry, rz] = grid.counts.map(|c| c as usize);
    let kept = fill_dropped(grid);
    // Bevy's E/π whatever the lightmaps' units (under `radiance` the coefficients are E/π's).
    let to_radiance = (set.units.intensity() / std::f64::consts::PI) as f32;
    let mut texels = vec![[0.0f32; 4]; rx * 2 * ry * 3 * rz];
    for (i, k) in kept.iter().enumerate() {
        let Some(k) = k else { continue };
        let (x, y, z) = (i % rx, i / rx % ry, i / (rx * ry));
        for (axis, sign) in (0..3).flat_map(|a| [(a, -1.0f32), (a, 1.0)]) {
            let mut n = Vec3::ZERO;
            n[axis] = sign;
            let e = irradiance(&set.probes[*k].sh, n).max(Vec3::ZERO) * to_radiance;
            let (t, p) = (y + if sign > 0.0 { 0 } else { ry }, z + axis * rz);
            texels[(p * 2 * ry + t) * rx + x] = [e.x, e.y, e.z, 1.0];
        }
    }
    Some(([rx as u32, (2 * ry) as u32, (3 * rz) as u32], texels))
}

/// Per grid node, the probe it shows: its own, or for a dropped node the nearest kept one's (by
/// steps through the grid, ties to the lower index); none when the grid kept no probe.
fn fill_dropped(grid: &Grid) -> Vec<Option<usize>> {
    let [rx, ry, rz] = grid.counts.map(|c| c as usize);
    let mut shown: Vec<Option<usize>> = grid.index.iter().map(|&k| (k >= 0).then_some(k as usize)).collect();
    let mut frontier: Vec<usize> = (0..shown.len()).filter(|&i| shown[i].is_some()).collect();
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for &i in &frontier {
            let (x, y, z) = (i % rx, i / rx % ry, i / (rx * ry));
            let steps = [
                (x > 0, i.wrapping_sub(1)),
                (x + 1 < rx, i + 1),
                (y > 0, i.wrapping_sub(rx)),
                (y + 1 < ry, i + rx),
                (z > 0, i.wrapping_sub(rx * ry)),
                (z + 1 < rz, i + rx * ry),
            ];
            for (ok, j) in steps {
                if ok && shown[j].is_none() {
                    shown[j] = shown[i];
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        next.dedup();
        frontier = next;
    }
    shown
}

/// What `probes.json` holds.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ProbeSet {
    /// `"sh2-radiance"`.
    pub basis: &'static str,
    /// The lightmaps' units (`"irradiance"` or `"radiance"`).
    pub units: Units,
    /// The probes: the grid's first, then the nodes'.
    pub probes: Vec<Probe>,
    /// The grid, where there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grid: Option<Grid>,
    /// Grid probes moved off geometry.
    #[serde(skip)]
    pub moved: usize,
    /// Grid nodes dropped inside geometry.
    #[serde(skip)]
    pub dropped: usize,
    /// Node probes whose sphere is mostly back faces (kept where the user put them).
    #[serde(skip)]
    pub nodes_inside: Vec<usize>,
    /// Rays cast, shadow rays included.
    #[serde(skip)]
    pub rays: u64,
    /// How the spacing was chosen.
    #[serde(skip)]
    pub rule: String,
}

/// The real spherical harmonics l ≤ 2 at unit direction `d`, in three.js's order: Y00, Y1−1 (y),
/// Y10 (z), Y11 (x), Y2−2 (xy), Y2−1 (yz), Y20 (3z² − 1), Y21 (xz), Y22 (x² − y²).
pub fn basis(d: Vec3) -> [f64; 9] {
    let (x, y, z) = (d.x as f64, d.y as f64, d.z as f64);
    [
        0.282095,
        0.488603 * y,
        0.488603 * z,
        0.488603 * x,
        1.092548 * x * y,
        1.092548 * y * z,
        0.315392 * (3.0 * z * z - 1.0),
        1.092548 * x * z,
        0.546274 * (x * x - y * y),
    ]
}

/// The cosine lobe's band factors Â_l per coefficient: π, 2π/3 (three), π/4 (five).
const BANDS: [f64; 9] = {
    use std::f64::consts::PI;
    [PI, 2.0 * PI / 3.0, 2.0 * PI / 3.0, 2.0 * PI / 3.0, PI / 4.0, PI / 4.0, PI / 4.0, PI / 4.0, PI / 4.0]
};

/// E(n) = Σ Â_l · c_lm · Y_lm(n): the irradiance on a surface of unit normal `n` at the probe.
pub fn irradiance(sh: &[[f32; 3]; 9], n: Vec3) -> Vec3 {
    let y = basis(n);
    let mut e = DVec3::ZERO;
    for k in 0..9 {
        e += Vec3::from(sh[k]).as_dvec3() * (BANDS[k] * y[k]);
    }
    e.as_vec3()
}

/// The probes' directions: a cube's cell centres, each with its solid angle (Σ = 4π exactly),
/// the cube turned by a fixed rotation off the axes: lined up with them, rays from a probe in
/// an axis-aligned room met its walls exactly on the edges between triangles and slipped through
/// (a closed box's probe near a corner lost 1.2 % of its light).
pub fn directions(face: usize) -> Vec<(Vec3, f64)> {
    let turn = glam::Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.5);
    let mut out = Vec::with_capacity(6 * face * face);
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            for j in 0..face {
                for i in 0..face {
                    let u = -1.0 + 2.0 * (i as f32 + 0.5) / face as f32;
                    let v = -1.0 + 2.0 * (j as f32 + 0.5) / face as f32;
                    let mut p = [0.0f32; 3];
                    p[axis] = sign;
                    p[(axis + 1) % 3] = u;
                    p[(axis + 2) % 3] = v;
                    let p = Vec3::from(p);
                    let r2 = p.length_squared() as f64;
                    out.push((p.normalize(), 1.0 / (r2 * r2.sqrt())));
                }
            }
        }
    }
    let total: f64 = out.iter().map(|d| d.1).sum();
    let scale = 4.0 * std::f64::consts::PI / total;
    out.iter().map(|&(d, w)| ((turn * d).normalize(), w * scale)).collect()
}

/// `--probes auto`'s spacing for a bake of `texels` texels over `bounds`: the cube root of the
/// bounds' volume over the probe count [`TEXELS_PER_PROBE`] texels each (within
/// [`AUTO_PROBES`]), every extent counted as at least a hundredth of the diagonal (a flat scene
/// gets one layer).
pub fn auto_spacing(bounds: (Vec3, Vec3), texels: usize) -> f32 {
    let ext = (bounds.1 - bounds.0).max(Vec3::ZERO).as_dvec3();
    let least = (ext.length() / 100.0).max(f64::MIN_POSITIVE);
    let e = ext.max(DVec3::splat(least));
    let count = (texels / TEXELS_PER_PROBE).clamp(AUTO_PROBES.0, AUTO_PROBES.1) as f64;
    ((e.x * e.y * e.z) / count).cbrt() as f32
}

/// What a probe's gather reads.
pub struct Inputs<'a> {
    /// The pass's caster (its BVH, and a hit's texel).
    pub caster: &'a Caster<'a>,
    /// Per element, its solved radiosity.
    pub radiosity: &'a [Vec3],
    /// Per patch, its elements' area-weighted mean radiosity (what a shadow ray to a sampled
    /// emitter's texel finds: [`crate::formfactor::patch_means`]).
    pub patch_radiosity: &'a [DVec3],
    /// The punctual lights whose direct light the lightmaps hold.
    pub lights: &'a [PunctualLight],
    /// Uniform sky radiance (ignored with a sky map, [`crate::formfactor::FormFactorSettings::sky`]).
    pub sky: Vec3,
    /// The lightmaps' units: the coefficients are divided by their [`Units::intensity`].
    pub units: Units,
}

/// One probe's gather: its coefficients and the share of its sphere meeting back faces.
fn gather(inp: &Inputs, p: Vec3, dirs: &[(Vec3, f64)]) -> ([DVec3; 9], f64) {
    let (caster, tracer) = (inp.caster, inp.caster.tracer);
    let offset = caster.settings.offset;
    let mut sh = [DVec3::ZERO; 9];
    let mut back = 0.0;
    for &(d, w) in dirs {
        let radiance = match tracer.closest(p, d) {
            None => match &caster.settings.sky {
                Some(map) => map.radiance(d).as_dvec3(),
                None => inp.sky.as_dvec3(),
            },
            Some(h) if d.dot(tracer.face_normals[h.tri as usize]) >= 0.0 => {
                back += w;
                DVec3::ZERO
            }
            Some(h) => {
                let at = p + d * h.t + tracer.face_normals[h.tri as usize] * offset;
                match caster.element_index_at_hit(&h, at) {
                    // Gathered below, by a shadow ray to each of its texels.
                    Some((_, true)) | None => DVec3::ZERO,
                    Some((e, false)) => inp.radiosity[e as usize].as_dvec3() / std::f64::consts::PI,
                }
            }
        };
        let y = basis(d);
        for k in 0..9 {
            sh[k] += radiance * (y[k] * w);
        }
    }
    add_emitters(inp, p, &mut sh);
    for light in inp.lights {
        add_light(inp, light, p, &mut sh);
    }
    (sh, back / (4.0 * std::f64::consts::PI))
}

/// The directly sampled emitters' texels ([`crate::formfactor::EmitterSampling`]) seen from `p`:
/// each one's radiance B/π over its solid angle A·cos θ / (r² + A/π) (bounded where r → 0),
/// towards it, behind a shadow ray. A small lamp seen through a cube of 1,536 fixed rays was off by
/// up to a tenth in the directions facing it (the Cornell box 200 units under its light).
fn add_emitters(inp: &Inputs, p: Vec3, sh: &mut [DVec3; 9]) {
    let (tracer, offset) = (inp.caster.tracer, inp.caster.settings.offset);
    for (at, n, area, patch) in inp.caster.emitters.sampled_texels() {
        let d = at + n * offset - p;
        let r2 = d.length_squared();
        if r2 <= 0.0 || !r2.is_finite() {
            continue;
        }
        let r = r2.sqrt();
        let dir = d / r;
        let cos = -n.dot(dir);
        if cos <= 0.0 {
            continue;
        }
        let omega = (area * cos) as f64 / (r2 as f64 + area as f64 / std::f64::consts::PI);
        let through = tracer.transmittance(p, dir, r * (1.0 - 1e-4));
        if through.max_element() <= 0.0 {
            continue;
        }
        let radiance = inp.patch_radiosity[patch as usize] * through.as_dvec3() / std::f64::consts::PI;
        let y = basis(dir);
        for k in 0..9 {
            sh[k] += radiance * (y[k] * omega);
        }
    }
}

/// A punctual light's direct light at `p`: radiance E⊥ · δ(ω − ω_l), whose coefficients are
/// E⊥ · Y_lm(ω_l), where its shadow ray clears (dimmed by transmissive surfaces).
fn add_light(inp: &Inputs, light: &PunctualLight, p: Vec3, sh: &mut [DVec3; 9]) {
    let towards = match light.kind {
        crate::scene::LightKind::Directional => -light.direction,
        _ => (light.position - p).normalize_or_zero(),
    };
    let Some((e, l, dist)) = crate::lights::unoccluded(light, p, towards) else { return };
    let tmax = if dist.is_finite() { dist * (1.0 - 1e-4) } else { f32::INFINITY };
    let through = inp.caster.tracer.transmittance(p, l, tmax);
    let y = basis(l);
    for k in 0..9 {
        sh[k] += (e * through).as_dvec3() * y[k];
    }
}

/// The most grid nodes: a finer spacing is widened until the grid holds at most this many.
pub const MAX_GRID: usize = 1 << 20;

/// The grid's nodes over `bounds` at `spacing` (widened to hold at most [`MAX_GRID`]): the cells'
/// centres, the grid centred in the bounds. Its origin, counts and spacing.
fn grid_nodes(bounds: (Vec3, Vec3), spacing: f32) -> ([f32; 3], [u32; 3], f32) {
    let ext = (bounds.1 - bounds.0).max(Vec3::ZERO);
    let mut s = spacing;
    loop {
        let counts = ext.to_array().map(|e| ((e / s).ceil() as u32).max(1));
        if counts.iter().map(|&c| c as usize).product::<usize>() <= MAX_GRID {
            let centre = (bounds.0 + bounds.1) * 0.5;
            let span = Vec3::new(counts[0] as f32 - 1.0, counts[1] as f32 - 1.0, counts[2] as f32 - 1.0) * s;
            return ((centre - span * 0.5).to_array(), counts, s);
        }
        s *= 1.25;
    }
}

/// The nodes whose `extras.bake` is `"probe"`, with their world origins.
pub fn probe_nodes(scene: &Scene) -> Vec<(usize, Vec3)> {
    scene
        .node_origins
        .iter()
        .filter(|(n, _)| {
            scene.json.pointer(&format!("/nodes/{n}/extras/bake")).and_then(|v| v.as_str()) == Some("probe")
        })
        .copied()
        .collect()
}

/// The spacing `setting` asks for over this bake, and how it was chosen; none for `off`.
pub fn spacing(setting: ProbeSpacing, bounds: (Vec3, Vec3), texels: usize) -> Option<(f32, String)> {
    match setting {
        ProbeSpacing::Off => None,
        ProbeSpacing::Every(s) => Some((s, format!("--probes {s}"))),
        ProbeSpacing::Auto => {
            let s = auto_spacing(bounds, texels);
            Some((s, format!("--probes auto: one per {TEXELS_PER_PROBE} texels over the scene's bounds")))
        }
    }
}

/// The cube face's cells per side of the test for inside geometry: 6 × 4² = 96 rays.
pub const INSIDE_FACE: usize = 4;

/// The share of the sphere, by solid angle, whose rays from `p` meet back faces.
fn back_share(inp: &Inputs, p: Vec3, dirs: &[(Vec3, f64)]) -> f64 {
    let tracer = inp.caster.tracer;
    let back: f64 = dirs
        .iter()
        .filter(|(d, _)| tracer.closest(p, *d).is_some_and(|h| d.dot(tracer.face_normals[h.tri as usize]) >= 0.0))
        .map(|(_, w)| w)
        .sum();
    back / (4.0 * std::f64::consts::PI)
}

/// A grid probe at `p`, or a quarter of the spacing away along an axis where `p` is inside
/// geometry (judged on `coarse`'s 96 rays first, so that a node inside a wall costs 7 × 96 rays,
/// not 7 gathers): its probe and the tries it took; none when every try is inside.
fn placed(inp: &Inputs, p: Vec3, spacing: f32, (dirs, coarse): Dirs) -> Result<(Probe, usize), usize> {
    let q = spacing * 0.25;
    let tries = [Vec3::ZERO, Vec3::Y * q, -Vec3::Y * q, Vec3::X * q, -Vec3::X * q, Vec3::Z * q, -Vec3::Z * q];
    for (k, &off) in tries.iter().enumerate() {
        if back_share(inp, p + off, coarse) <= INSIDE_SHARE {
            let (sh, _) = gather(inp, p + off, dirs);
            return Ok((probe(inp, p + off, sh, None), k + 1));
        }
    }
    Err(tries.len())
}

/// A probe's full set of directions and the coarse set of the inside test.
type Dirs<'a> = (&'a [(Vec3, f64)], &'a [(Vec3, f64)]);

fn probe(inp: &Inputs, p: Vec3, sh: [DVec3; 9], node: Option<usize>) -> Probe {
    Probe { position: p.to_array(), sh: sh.map(|c| (c / inp.units.intensity()).as_vec3().to_array()), node }
}

/// The probes of `scene`: a grid at `spacing` (with the rule that chose it) where one is asked
/// for, and one at each node in `nodes`.
pub fn bake(inp: &Inputs, scene: &Scene, spacing: Option<(f32, String)>, nodes: &[(usize, Vec3)]) -> ProbeSet {
    let (dirs, coarse) = (directions(FACE), directions(INSIDE_FACE));
    let mut set = ProbeSet {
        basis: "sh2-radiance",
        units: inp.units,
        probes: Vec::new(),
        grid: None,
        moved: 0,
        dropped: 0,
        nodes_inside: Vec::new(),
        rays: 0,
        rule: String::new(),
    };
    let mut tries = 0;
    if let Some((s, rule)) = spacing.filter(|(s, _)| s.is_finite() && *s > 0.0) {
        tries = grid_probes(inp, scene.bounds, s, (&dirs, &coarse), &mut set);
        set.rule = rule;
    }
    let from_nodes: Vec<([DVec3; 9], f64)> = nodes.par_iter().map(|&(_, p)| gather(inp, p, &dirs)).collect();
    for (&(node, p), (sh, back)) in nodes.iter().zip(from_nodes) {
        if back > INSIDE_SHARE {
            set.nodes_inside.push(node);
        }
        set.probes.push(probe(inp, p, sh, Some(node)));
    }
    let shadow = inp.lights.len() + inp.caster.emitters.texels();
    set.rays = (set.probes.len() * (dirs.len() + shadow) + tries * coarse.len()) as u64;
    set
}

/// The grid's probes over `bounds` at `spacing`, into `set` (its probes, grid, moved and dropped
/// counts); returns the inside tests cast.
fn grid_probes(inp: &Inputs, bounds: (Vec3, Vec3), spacing: f32, dirs: Dirs, set: &mut ProbeSet) -> usize {
    let (origin, counts, s) = grid_nodes(bounds, spacing);
    let [cx, cy, _] = counts.map(|c| c as usize);
    let at =
        |i: usize| Vec3::from(origin) + Vec3::new((i % cx) as f32, (i / cx % cy) as f32, (i / (cx * cy)) as f32) * s;
    let n = counts.iter().map(|&c| c as usize).product::<usize>();
    let found: Vec<Result<(Probe, usize), usize>> =
        (0..n).into_par_iter().map(|i| placed(inp, at(i), s, dirs)).collect();
    let (mut index, mut tries) = (Vec::with_capacity(n), 0);
    for f in found {
        match f {
            Ok((p, took)) => {
                index.push(set.probes.len() as i64);
                set.moved += (took > 1) as usize;
                set.probes.push(p);
                tries += took;
            }
            Err(took) => {
                index.push(-1);
                set.dropped += 1;
                tries += took;
            }
        }
    }
    let scale = counts.map(|c| c as f32 * s);
    let translation = (Vec3::from(origin) + (Vec3::from(scale) - Vec3::splat(s)) * 0.5).to_array();
    let bevy = BevyVolume { file: BEVY_VOLUME, translation, scale };
    set.grid = Some(Grid { origin, spacing: s, counts, index, bevy });
    tries
}

/// The plan's line for probes.
pub fn plan_effect(setting: ProbeSpacing, nodes: usize) -> crate::plan::Effect {
    let grid = match setting {
        ProbeSpacing::Off => "no grid (--probes off)".to_string(),
        ProbeSpacing::Auto => format!("a grid at one probe per {TEXELS_PER_PROBE} texels (--probes auto)"),
        ProbeSpacing::Every(s) => format!("a grid every {s} (--probes {s})"),
    };
    let on = setting != ProbeSpacing::Off || nodes > 0;
    let reason = format!("{grid}; {nodes} node(s) with extras.bake \"probe\"");
    crate::plan::Effect { name: "probes", on, reason }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_directions_weigh_the_sphere_and_its_first_moments_vanish() {
        let dirs = directions(FACE);
        assert_eq!(dirs.len(), 6 * FACE * FACE);
        let total: f64 = dirs.iter().map(|d| d.1).sum();
        assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-9);
        let first: DVec3 = dirs.iter().map(|&(d, w)| d.as_dvec3() * w).sum();
        assert!(first.length() < 1e-9, "{first}");
        assert!(dirs.iter().all(|(d, _)| (d.length() - 1.0).abs() < 1e-6));
    }

    /// Radiance a + b·z projects to E(n) = π·a + (2π/3)·b·n_z (a linear radiance lies in l ≤ 1),
    /// and a cosine-squared lobe's l = 2 part is what three.js's bands give.
    #[test]
    fn projection_of_a_linear_radiance_gives_its_exact_irradiance() {
        let dirs = directions(FACE);
        let (a, b) = (2.0, 1.5);
        let mut sh = [[0.0f32; 3]; 9];
        for &(d, w) in &dirs {
            let l = a + b * d.z as f64;
            for (k, y) in basis(d).iter().enumerate() {
                sh[k] = (Vec3::from(sh[k]) + Vec3::splat((l * y * w) as f32)).to_array();
            }
        }
        for n in [Vec3::Z, -Vec3::Z, Vec3::X, Vec3::new(0.6, 0.0, 0.8), Vec3::new(0.0, -0.8, 0.6)] {
            let want = std::f64::consts::PI * a + 2.0 * std::f64::consts::PI / 3.0 * b * n.z as f64;
            let got = irradiance(&sh, n).x as f64;
            assert!((got - want).abs() < 2e-3 * want.abs().max(1.0), "n {n}: {got} against {want}");
        }
    }

    #[test]
    fn auto_spacing_aims_at_one_probe_per_256_texels_within_bounds() {
        let cube = (Vec3::ZERO, Vec3::splat(8.0));
        // 512 texels → the fewest, 64 probes: 2 m.
        assert!((auto_spacing(cube, 512) - 2.0).abs() < 1e-5);
        // 256 × 512 texels → 512 probes: 1 m.
        assert!((auto_spacing(cube, 256 * 512) - 1.0).abs() < 1e-5);
        // A flat scene counts its thickness as a hundredth of its diagonal and gets one layer.
        let flat = (Vec3::ZERO, Vec3::new(10.0, 0.0, 10.0));
        let s = auto_spacing(flat, 256 * 100);
        let (_, counts, _) = grid_nodes(flat, s);
        assert_eq!(counts[1], 1);
        assert!(s.is_finite() && s > 0.0);
    }

    /// A probe whose radiance is `l` from the +x half-space only.
    fn probe_lit_from_plus_x(l: f32) -> Probe {
        let mut sh = [[0.0f32; 3]; 9];
        for (d, w) in directions(FACE).into_iter().filter(|(d, _)| d.x > 0.0) {
            for (k, y) in basis(d).iter().enumerate() {
                sh[k] = (Vec3::from(sh[k]) + Vec3::new(l, 0.0, 0.0) * (y * w) as f32).to_array();
            }
        }
        Probe { position: [0.0; 3], sh, node: None }
    }

    #[test]
    fn ambient_cubes_lay_each_side_where_bevy_reads_it_and_fill_dropped_nodes() {
        let volume = BevyVolume { file: BEVY_VOLUME, translation: [0.0; 3], scale: [3.0, 1.0, 1.0] };
        let grid = Grid { origin: [0.0; 3], spacing: 1.0, counts: [3, 1, 1], index: vec![0, -1, 1], bevy: volume };
        let dim = Probe { position: [2.0, 0.0, 0.0], sh: [[0.0; 3]; 9], node: None };
        let set = ProbeSet {
            basis: "sh2-radiance",
            units: Units::Irradiance,
            probes: vec![probe_lit_from_plus_x(1.0), dim],
            grid: Some(grid),
            moved: 0,
            dropped: 1,
            nodes_inside: Vec::new(),
            rays: 0,
            rule: String::new(),
        };
        let ([w, h, d], texels) = ambient_cubes(&set).unwrap();
        assert_eq!([w, h, d], [3, 2, 3]);
        let at = |x: usize, t: usize, p: usize| texels[(p * 2 + t) * 3 + x];
        // Node 0, +X (t = 0, p = 0): a half-space of radiance 1 gives E/π = 1 (up to SH's
        // truncation); −X (t = Ry) sees little of it.
        let (plus, minus) = (at(0, 0, 0)[0], at(0, 1, 0)[0]);
        assert!((plus - irradiance(&set.probes[0].sh, Vec3::X).x / std::f32::consts::PI).abs() < 1e-6);
        assert!(plus > 0.8 && minus < 0.15, "+X {plus}, −X {minus}");
        // ±Y and ±Z (p = Rz and 2Rz) see the half-space edge-on: half of +X's.
        assert!((at(0, 0, 1)[0] - 0.5).abs() < 0.05 && (at(0, 1, 2)[0] - 0.5).abs() < 0.05);
        // The dropped node 1 shows its nearer kept neighbour, node 0 (ties to the lower index).
        assert_eq!(at(1, 0, 0), at(0, 0, 0));
        assert_eq!(at(2, 0, 0), [0.0, 0.0, 0.0, 1.0]);
        // Under --units radiance the coefficients are E/π's: the volume is the same.
        let mut radiance = set.clone();
        radiance.units = Units::Radiance;
        for p in &mut radiance.probes {
            p.sh = p.sh.map(|c| (Vec3::from(c) / std::f32::consts::PI).to_array());
        }
        let (_, same) = ambient_cubes(&radiance).unwrap();
        assert!(same.iter().zip(&texels).all(|(a, b)| (0..4).all(|c| (a[c] - b[c]).abs() < 1e-6)));
    }

    #[test]
    fn grid_nodes_are_centred_in_the_bounds() {
        let (origin, counts, s) = grid_nodes((Vec3::ZERO, Vec3::new(4.0, 1.0, 2.5)), 1.0);
        assert_eq!((counts, s), ([4, 1, 3], 1.0));
        assert_eq!(origin, [0.5, 0.5, 0.25]);
        // Too fine a spacing is widened to at most MAX_GRID nodes.
        let (_, counts, s) = grid_nodes((Vec3::ZERO, Vec3::splat(100.0)), 0.01);
        assert!(counts.iter().map(|&c| c as usize).product::<usize>() <= MAX_GRID && s > 0.01);
    }
}
