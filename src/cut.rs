//! Contact cuts: a surface's triangles cut along the lines where other surfaces stand on it, before
//! the unwrap.
//!
//! A floor modelled as one quad under the walls of a room (a ground plane under a building, a
//! level's floor under its partitions) is one flat chart running under every wall. A wall thinner
//! than a texel leaves no texel between the rooms: the texels along its foot hold the light of
//! one side or the other, and a filtered read within half a texel of the foot mixes both, which
//! shows as a bright line along the dark side of the wall (or a dark one along the lit side).
//!
//! The cut finds, for every triangle that gets new lightmap UVs, the segments where an opaque
//! surface that is not parallel to it meets its plane from its front side (standing on it within
//! [`CONTACT`] of a texel, or passing through it), splits the triangle along those segments'
//! lines into convex pieces, and marks the pieces' edges along a contact (and up to [`BRIDGE`]
//! texels past its ends, across a doorway's threshold) as barriers, which the chart builder
//! ([`crate::charts`]) does not join faces across. With [`ContactCuts::Through`] the rest of each
//! cut line is marked too, and becomes a barrier where a contact's two sides would still share a
//! chart round its end. A neighbour of a cut triangle whose shared edge
//! gained a vertex is split at it too, so the mesh stays free of T-junctions.
//!
//! New vertices are blends of the file's (the cut triangle's corners, by barycentric weight):
//! the export writes every attribute of theirs as the same blend of the file's values (see
//! [`crate::scene::Cut`]). An instance with a `TEXCOORD_1` of its own is cut only under
//! `--unwrap always`; triangles under [`MIN_AREA`] texels and facets of curved surfaces never are.

use crate::scene::{Alpha, Blend, Cut, Instance, Scene};
use crate::settings::{ContactCuts, UnwrapMode, UnwrapSettings};
use glam::{DVec2, DVec3, Vec2, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;

/// How close to a plane (in texels) a surface's edge counts as standing on it.
pub const CONTACT: f64 = 0.05;
/// How far past a contact's ends (in texels) its barrier reaches along the cut: across a
/// doorway's threshold between two walls' feet, so the rooms on either side become charts of
/// their own.
pub const BRIDGE: f64 = 2.0;
/// The smallest triangle cut (texels of area): smaller ones, a curved surface's facets, have no
/// floor to part, and xatlas (which charts curved surfaces) is not given slivers.
pub const MIN_AREA: f64 = 4.0;
/// The shortest contact that cuts (texels).
pub const MIN_CONTACT: f64 = 0.5;
/// The most cut lines one triangle takes (the longest contacts).
const MAX_LINES: usize = 32;
/// Surfaces closer to parallel than this (cosine) are not cuts: they lie on the plane or over it.
const PARALLEL: f64 = 0.996;

/// What the cut did, for the plan and the report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CutSummary {
    /// The file's triangles cut along a contact.
    pub cut: usize,
    /// The file's triangles split only where a cut neighbour's new vertex lies on their edge.
    pub conformed: usize,
    /// Triangles all those became.
    pub pieces: usize,
    /// Instances whose triangles changed.
    pub instances: usize,
}

/// Tolerances, in world units.
#[derive(Clone, Copy)]
struct Tol {
    contact: f64,
    min_len: f64,
    bridge: f64,
    /// Whether the cut's edges past the bridge are marked (as barriers where needed).
    through: bool,
    /// The smallest triangle cut, and the shortest contact that cuts it: a triangle under a few
    /// texels (a curved surface's facet) has no floor to part, and xatlas charts those.
    min_area: f64,
    min_contact: f64,
}

/// Cuts every eligible instance of `scene` along its contacts (nothing when
/// `s.contact_cuts` is off) and says what it did.
pub fn cut_contacts(scene: &mut Scene, s: &UnwrapSettings) -> CutSummary {
    if s.contact_cuts == ContactCuts::Off {
        return CutSummary::default();
    }
    // Only instances that get new lightmap UVs are cut: without one, no blocker grid is built.
    let eligible: Vec<usize> = (0..scene.instances.len())
        .filter(|&i| s.mode == UnwrapMode::Always || scene.instances[i].texcoords.len() < 2)
        .collect();
    if eligible.is_empty() {
        return CutSummary::default();
    }
    let through = s.contact_cuts == ContactCuts::Through;
    let Ok((tpu, _)) = crate::unwrap::scene_density(scene, s) else { return CutSummary::default() };
    let texel = 1.0 / tpu as f64;
    let tol = Tol {
        contact: CONTACT * texel,
        min_len: 0.01 * texel,
        bridge: BRIDGE * texel,
        through,
        min_area: MIN_AREA * texel * texel,
        min_contact: MIN_CONTACT * texel,
    };
    let opaque = scene.instances.iter().filter(|i| {
        let m = &scene.materials[i.material];
        m.alpha == Alpha::Opaque && !m.transmits()
    });
    let tris = opaque.flat_map(|i| (0..i.triangle_count()).map(move |t| i.triangle(t).map(|p| p.as_dvec3())));
    let blockers = Blockers::new(tris, (scene.extent() as f64 / 128.0).max(2.0 * texel));
    for ii in eligible {
        let inst = &scene.instances[ii];
        let curved = curved_triangles(inst);
        let lines: Vec<Vec<Line>> = (0..inst.triangle_count())
            .into_par_iter()
            .map(|t| if curved[t] { Vec::new() } else { blockers.lines_on(inst, t, tol) })
            .collect();
        if lines.iter().all(Vec::is_empty) {
            continue;
        }
        scene.instances[ii] = rebuild(inst, &lines, tol);
    }
    summary(scene)
}

/// What the contact cuts did to `scene`'s instances.
pub fn summary(scene: &Scene) -> CutSummary {
    let mut s = CutSummary::default();
    for (inst, c) in scene.instances.iter().filter_map(|i| i.cut.as_ref().map(|c| (i, c))) {
        s.cut += c.cut;
        s.conformed += c.conformed;
        s.pieces += inst.triangle_count() - (c.file_triangles - c.cut - c.conformed);
        s.instances += 1;
    }
    s
}

/// Per triangle of `inst`, whether it meets a neighbour (across a shared edge) at an angle
/// between 1° and 45°: a facet of a curved surface, which xatlas charts and the cut leaves whole.
fn curved_triangles(inst: &Instance) -> Vec<bool> {
    let n = inst.triangle_count();
    let mut by_edge: HashMap<([u32; 3], [u32; 3]), Vec<u32>> = HashMap::new();
    for t in 0..n {
        for k in 0..3 {
            let (a, b) = (inst.indices[3 * t + k], inst.indices[3 * t + (k + 1) % 3]);
            let (a, b) = (bits(inst.positions[a as usize]), bits(inst.positions[b as usize]));
            by_edge.entry(if a <= b { (a, b) } else { (b, a) }).or_default().push(t as u32);
        }
    }
    let mut curved = vec![false; n];
    for faces in by_edge.values() {
        for (i, &a) in faces.iter().enumerate() {
            for &b in &faces[i + 1..] {
                let c = inst.face_normal(a as usize).dot(inst.face_normal(b as usize));
                if (SMOOTH_COS..COPLANAR_COS).contains(&c) {
                    curved[a as usize] = true;
                    curved[b as usize] = true;
                }
            }
        }
    }
    curved
}

/// Cosines bounding the angle at which two faces meet on a curved surface: 45° and 1°.
const SMOOTH_COS: f32 = std::f32::consts::FRAC_1_SQRT_2;
const COPLANAR_COS: f32 = 0.99985;

/// One cut line in a triangle's plane frame: a point, a unit direction, and the parameter
/// ranges along it where contacts lie.
#[derive(Clone, Debug)]
struct Line {
    p: DVec2,
    d: DVec2,
    ranges: Vec<(f64, f64)>,
}

impl Line {
    /// Signed distance of `q` from the line (positive on its left).
    fn side(&self, q: DVec2) -> f64 {
        self.d.perp_dot(q - self.p)
    }

    /// Whether the point at parameter `s` lies on a contact, or within `bridge` of one.
    fn barrier_at(&self, s: f64, bridge: f64) -> bool {
        self.ranges.iter().any(|&(a, b)| s >= a - bridge && s <= b + bridge)
    }

    fn total(&self) -> f64 {
        self.ranges.iter().map(|(a, b)| b - a).sum()
    }
}

/// A triangle's plane frame: corner 0 at the origin, corner 1 on the +x axis, corner 2 above it
/// (counter-clockwise in the frame, whatever side is the front).
struct Frame {
    o: DVec3,
    e1: DVec3,
    e2: DVec3,
    /// Geometric normal (e1 × e2).
    ng: DVec3,
    /// The front side's normal (the geometric one turned over where the node mirrors).
    front: DVec3,
    c: [DVec2; 3],
}

impl Frame {
    fn new(inst: &Instance, t: usize) -> Option<Frame> {
        let [a, b, c] = inst.triangle(t).map(|p| p.as_dvec3());
        let ng = (b - a).cross(c - a).try_normalize()?;
        let e1 = (b - a).normalize();
        let e2 = ng.cross(e1);
        let to = |p: DVec3| DVec2::new((p - a).dot(e1), (p - a).dot(e2));
        let front = if inst.mirrored { -ng } else { ng };
        Some(Frame { o: a, e1, e2, ng, front, c: [DVec2::ZERO, to(b), to(c)] })
    }

    fn to2(&self, p: DVec3) -> DVec2 {
        DVec2::new((p - self.o).dot(self.e1), (p - self.o).dot(self.e2))
    }

    /// Barycentric weights of a point of the frame.
    fn weights(&self, q: DVec2) -> [f64; 3] {
        let [a, b, c] = self.c;
        let area = (b - a).perp_dot(c - a);
        let wb = (q - a).perp_dot(c - a) / area;
        let wc = (b - a).perp_dot(q - a) / area;
        [1.0 - wb - wc, wb, wc]
    }
}

/// The opaque triangles of the scene in a uniform grid: what can stand on a surface.
struct Blockers {
    tris: Vec<([DVec3; 3], DVec3)>,
    cell: f64,
    grid: HashMap<(i64, i64, i64), Vec<u32>>,
    /// Triangles spanning too many cells to list in each: checked against every query.
    big: Vec<u32>,
}

/// The most grid cells one triangle is listed in.
const MAX_CELLS: i64 = 4096;

impl Blockers {
    fn new(tris: impl Iterator<Item = [DVec3; 3]>, cell: f64) -> Blockers {
        let mut b = Blockers { tris: Vec::new(), cell, grid: HashMap::new(), big: Vec::new() };
        for p in tris {
            let Some(n) = (p[1] - p[0]).cross(p[2] - p[0]).try_normalize() else { continue };
            let k = b.tris.len() as u32;
            b.tris.push((p, n));
            let (lo, hi) = b.cells(p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
            if (hi.0 - lo.0 + 1) * (hi.1 - lo.1 + 1) * (hi.2 - lo.2 + 1) > MAX_CELLS {
                b.big.push(k);
                continue;
            }
            for key in cell_range(lo, hi) {
                b.grid.entry(key).or_default().push(k);
            }
        }
        b
    }

    fn cells(&self, lo: DVec3, hi: DVec3) -> ((i64, i64, i64), (i64, i64, i64)) {
        let c = |p: DVec3| {
            ((p.x / self.cell).floor() as i64, (p.y / self.cell).floor() as i64, (p.z / self.cell).floor() as i64)
        };
        (c(lo), c(hi))
    }

    /// The blockers whose boxes may reach the box `lo`–`hi`, in increasing order.
    fn near(&self, lo: DVec3, hi: DVec3) -> Vec<u32> {
        let (a, b) = self.cells(lo, hi);
        let mut out = self.big.clone();
        if (b.0 - a.0 + 1) * (b.1 - a.1 + 1) * (b.2 - a.2 + 1) > MAX_CELLS * 16 {
            out = (0..self.tris.len() as u32).collect();
        } else {
            for key in cell_range(a, b) {
                if let Some(list) = self.grid.get(&key) {
                    out.extend_from_slice(list);
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The cut lines of triangle `t` of `inst`: every contact on it, merged by line, the longest
    /// [`MAX_LINES`] kept.
    fn lines_on(&self, inst: &Instance, t: usize, tol: Tol) -> Vec<Line> {
        let Some(f) = Frame::new(inst, t) else { return Vec::new() };
        if 0.5 * f.c[1].perp_dot(f.c[2]) < tol.min_area {
            return Vec::new();
        }
        let p = inst.triangle(t).map(|p| p.as_dvec3());
        let pad = DVec3::splat(tol.contact);
        let mut lines: Vec<Line> = Vec::new();
        for k in self.near(p[0].min(p[1]).min(p[2]) - pad, p[0].max(p[1]).max(p[2]) + pad) {
            let (u, nu) = &self.tris[k as usize];
            if let Some((a, b)) = contact(&f, u, *nu, tol) {
                add_contact(&mut lines, a, b, tol.min_len);
            }
        }
        if lines.len() > MAX_LINES {
            lines.sort_by(|a, b| b.total().total_cmp(&a.total()));
            lines.truncate(MAX_LINES);
        }
        lines
    }
}

fn cell_range(a: (i64, i64, i64), b: (i64, i64, i64)) -> impl Iterator<Item = (i64, i64, i64)> {
    (a.2..=b.2).flat_map(move |z| (a.1..=b.1).flat_map(move |y| (a.0..=b.0).map(move |x| (x, y, z))))
}

/// Where triangle `u` (unit normal `nu`) meets the plane of frame `f` from its front side, clipped
/// to the frame's triangle: a segment in the frame, or `None`.
fn contact(f: &Frame, u: &[DVec3; 3], nu: DVec3, tol: Tol) -> Option<(DVec2, DVec2)> {
    if nu.dot(f.ng).abs() > PARALLEL {
        return None;
    }
    let d = u.map(|p| (p - f.o).dot(f.front));
    let (lo, hi) = (d[0].min(d[1]).min(d[2]), d[0].max(d[1]).max(d[2]));
    if hi <= tol.contact || lo > tol.contact {
        return None;
    }
    let mut pts: Vec<DVec3> = Vec::new();
    for i in 0..3 {
        if d[i].abs() <= tol.contact {
            pts.push(u[i] - f.front * d[i]);
        }
        let j = (i + 1) % 3;
        if (d[i] > tol.contact && d[j] < -tol.contact) || (d[i] < -tol.contact && d[j] > tol.contact) {
            pts.push(u[i].lerp(u[j], d[i] / (d[i] - d[j])));
        }
    }
    let pts: Vec<DVec2> = pts.into_iter().map(|p| f.to2(p)).collect();
    let (mut a, mut b, mut far) = (DVec2::ZERO, DVec2::ZERO, -1.0);
    for (i, p) in pts.iter().enumerate() {
        for q in &pts[i + 1..] {
            if p.distance_squared(*q) > far {
                (a, b, far) = (*p, *q, p.distance_squared(*q));
            }
        }
    }
    if far < tol.min_len * tol.min_len {
        return None;
    }
    clip_to_triangle(f.c, a, b, tol.min_len).filter(|(p, q)| p.distance(*q) >= tol.min_contact)
}

/// The part of segment `a`–`b` inside the counter-clockwise triangle `c`, unless it is shorter
/// than `min_len` or lies along one of the triangle's edges.
fn clip_to_triangle(c: [DVec2; 3], a: DVec2, b: DVec2, min_len: f64) -> Option<(DVec2, DVec2)> {
    let (mut s0, mut s1) = (0.0f64, 1.0f64);
    for k in 0..3 {
        let (p, q) = (c[k], c[(k + 1) % 3]);
        let e = (q - p).normalize();
        let (fa, fb) = (e.perp_dot(a - p), e.perp_dot(b - p));
        if fa.abs() <= min_len && fb.abs() <= min_len {
            return None;
        }
        if fa < 0.0 && fb < 0.0 {
            return None;
        }
        if fa < 0.0 {
            s0 = s0.max(fa / (fa - fb));
        } else if fb < 0.0 {
            s1 = s1.min(fa / (fa - fb));
        }
    }
    let (p, q) = (a.lerp(b, s0), a.lerp(b, s1));
    (s1 > s0 && p.distance(q) >= min_len).then_some((p, q))
}

/// Adds the contact `a`–`b` to the line it lies on, or as a new line.
fn add_contact(lines: &mut Vec<Line>, a: DVec2, b: DVec2, min_len: f64) {
    let d = (b - a).normalize();
    for l in lines.iter_mut() {
        if l.d.perp_dot(d).abs() < 1e-6 && l.side(a).abs() < min_len && l.side(b).abs() < min_len {
            let (sa, sb) = ((a - l.p).dot(l.d), (b - l.p).dot(l.d));
            l.ranges.push((sa.min(sb), sa.max(sb)));
            return;
        }
    }
    lines.push(Line { p: a, d, ranges: vec![(0.0, a.distance(b))] });
}

/// A polygon corner: where it is in the triangle's frame, and which file vertices it blends.
#[derive(Clone, Copy, Debug)]
struct Pt {
    xy: DVec2,
    blend: Blend,
}

/// A convex piece of a triangle, counter-clockwise; `tag[i]` is the cut line edge `i` (from
/// corner `i` to `i + 1`) lies on, if any.
#[derive(Clone, Debug)]
struct Piece {
    pts: Vec<Pt>,
    tag: Vec<Option<u32>>,
}

/// The file vertices of an edge in a fixed order (by position, then index), so that two
/// triangles sharing it blend its points from the same vertices with the same weights.
type EdgeKey = ([u32; 3], [u32; 3]);

fn bits(p: Vec3) -> [u32; 3] {
    p.to_array().map(f32::to_bits)
}

/// Where each cut triangle's lines cross its edges: per edge (by its ends' positions, lower
/// first), the parameters from the lower end.
fn edge_points(inst: &Instance, lines: &[Vec<Line>]) -> HashMap<EdgeKey, Vec<f64>> {
    let mut out: HashMap<EdgeKey, Vec<f64>> = HashMap::new();
    for (t, ls) in lines.iter().enumerate() {
        let Some(f) = Frame::new(inst, t) else { continue };
        for l in ls {
            for k in 0..3 {
                let (i, j) = (inst.indices[3 * t + k], inst.indices[3 * t + (k + 1) % 3]);
                let (p, q) = (f.c[k], f.c[(k + 1) % 3]);
                let (sp, sq) = (l.side(p), l.side(q));
                if sp * sq >= 0.0 {
                    continue;
                }
                let s = sp / (sp - sq);
                if !(1e-9..=1.0 - 1e-9).contains(&s) {
                    continue;
                }
                let (bi, bj) = (bits(inst.positions[i as usize]), bits(inst.positions[j as usize]));
                let (key, s) = if bi <= bj { ((bi, bj), s) } else { ((bj, bi), 1.0 - s) };
                out.entry(key).or_default().push(s);
            }
        }
    }
    for v in out.values_mut() {
        v.sort_by(f64::total_cmp);
        v.dedup_by(|a, b| (*a - *b).abs() < 1e-7);
    }
    out
}

/// Triangle `t`'s starting piece: its corners, with the points `edges` holds on its edges.
fn start_piece(inst: &Instance, t: usize, f: &Frame, edges: &HashMap<EdgeKey, Vec<f64>>) -> Piece {
    let idx = [0, 1, 2].map(|k| inst.indices[3 * t + k]);
    let mut piece = Piece { pts: Vec::new(), tag: Vec::new() };
    for k in 0..3 {
        let (i, j) = (idx[k], idx[(k + 1) % 3]);
        piece.pts.push(Pt { xy: f.c[k], blend: Blend { of: [i, i, i], w: [1.0, 0.0, 0.0] } });
        piece.tag.push(None);
        let (bi, bj) = (bits(inst.positions[i as usize]), bits(inst.positions[j as usize]));
        let flip = bi > bj;
        let key = if flip { (bj, bi) } else { (bi, bj) };
        let Some(params) = edges.get(&key) else { continue };
        let (lo, hi) = if flip { (j, i) } else { (i, j) };
        let mut along: Vec<f64> = params.clone();
        if flip {
            along.reverse();
        }
        for s in along {
            let s_here = if flip { 1.0 - s } else { s };
            let xy = f.c[k].lerp(f.c[(k + 1) % 3], s_here);
            piece.pts.push(Pt { xy, blend: Blend { of: [lo, hi, lo], w: [(1.0 - s) as f32, s as f32, 0.0] } });
            piece.tag.push(None);
        }
    }
    piece
}

/// Splits `piece` by line `l` (number `id`): the parts on its two sides (one, if it does not
/// cross the piece). Points within `eps` of the line count as on it.
fn split(piece: &Piece, (l, id): (&Line, u32), (f, idx): (&Frame, [u32; 3]), eps: f64) -> Vec<Piece> {
    let n = piece.pts.len();
    let side: Vec<f64> = piece.pts.iter().map(|p| l.side(p.xy)).collect();
    let class = |s: f64| {
        if s > eps {
            1
        } else if s < -eps {
            -1
        } else {
            0
        }
    };
    if !side.iter().any(|&s| class(s) > 0) || !side.iter().any(|&s| class(s) < 0) {
        return vec![piece.clone()];
    }
    let mut parts = [Piece { pts: Vec::new(), tag: Vec::new() }, Piece { pts: Vec::new(), tag: Vec::new() }];
    for i in 0..n {
        let j = (i + 1) % n;
        let (ci, cj) = (class(side[i]), class(side[j]));
        let p = piece.pts[i];
        // Corner i goes to the side(s) it is on; an edge that crosses gets a point on the line.
        for (k, part) in parts.iter_mut().enumerate() {
            let want = if k == 0 { 1 } else { -1 };
            if ci == want || ci == 0 {
                part.pts.push(p);
                // The edge leaving a corner on the line towards the other side is the cut.
                let next_on_this_side = cj == want || (cj == 0 && ci == want);
                part.tag.push(if ci == 0 && !next_on_this_side { Some(id) } else { piece.tag[i] });
            }
        }
        if ci * cj < 0 {
            let s = side[i] / (side[i] - side[j]);
            let xy = p.xy.lerp(piece.pts[j].xy, s);
            let q = Pt { xy, blend: interior((f, idx), xy, (p, piece.pts[j]), s) };
            for (k, part) in parts.iter_mut().enumerate() {
                let want = if k == 0 { 1 } else { -1 };
                part.pts.push(q);
                // From the crossing, a part's next edge runs along the line if the edge's far
                // corner is on the other side.
                part.tag.push(if cj == want { piece.tag[i] } else { Some(id) });
            }
        }
    }
    parts.into_iter().filter(|p| p.pts.len() >= 3).collect()
}

/// The blend of a new point at parameter `s` of the edge `p`–`q`: on a file edge the two
/// corners' lerp (the same a neighbour makes), elsewhere the triangle's barycentric weights.
fn interior((f, idx): (&Frame, [u32; 3]), xy: DVec2, (p, q): (Pt, Pt), s: f64) -> Blend {
    let single = |b: &Blend| b.w[1] == 0.0 && b.w[2] == 0.0;
    if single(&p.blend) && single(&q.blend) {
        return Blend { of: [p.blend.of[0], q.blend.of[0], p.blend.of[0]], w: [(1.0 - s) as f32, s as f32, 0.0] };
    }
    Blend { of: idx, w: f.weights(xy).map(|x| x as f32) }
}

/// A triangle of a piece: its corners (indices into the piece's points; `None` is its centroid)
/// and the cut line each of its edges lies on.
type FanTriangle = ([Option<usize>; 3], [Option<u32>; 3]);

/// The counter-clockwise triangles of a convex piece (indices into its points; `None` is a point
/// added at its centroid), each with the line tags of its three edges. Fans from a corner whose
/// fan has no flat triangle, else from the centroid.
fn triangulate(piece: &Piece) -> Vec<FanTriangle> {
    let n = piece.pts.len();
    let area = |a: DVec2, b: DVec2, c: DVec2| (b - a).perp_dot(c - a);
    let scale = piece.pts.iter().map(|p| p.xy.length_squared()).fold(0.0, f64::max).max(1e-300);
    let flat = |a: usize, b: usize, c: usize| area(piece.pts[a].xy, piece.pts[b].xy, piece.pts[c].xy) <= 1e-12 * scale;
    for apex in 0..n {
        if (1..n - 1).all(|k| !flat(apex, (apex + k) % n, (apex + k + 1) % n)) {
            return (1..n - 1)
                .map(|k| {
                    let (b, c) = ((apex + k) % n, (apex + k + 1) % n);
                    let first = if k == 1 { piece.tag[apex] } else { None };
                    let last = if k == n - 2 { piece.tag[c] } else { None };
                    ([Some(apex), Some(b), Some(c)], [first, piece.tag[b], last])
                })
                .collect();
        }
    }
    (0..n).map(|i| ([None, Some(i), Some((i + 1) % n)], [None, piece.tag[i], None])).collect()
}

/// The triangles an instance is rebuilt from, and the vertices they add.
struct Rebuilt {
    blends: Vec<Blend>,
    index_of: HashMap<Vec<(u32, u32)>, u32>,
    indices: Vec<u32>,
    turned: Vec<u8>,
    barriers: Vec<u8>,
}

impl Rebuilt {
    /// The vertex of `b`: a file vertex where it weighs one alone, else a new vertex (one per
    /// distinct blend).
    fn vertex(&mut self, b: &Blend, file_vertices: usize) -> u32 {
        let mut key: Vec<(u32, u32)> = Vec::with_capacity(3);
        for k in 0..3 {
            if b.w[k] != 0.0 {
                match key.iter_mut().find(|e| e.0 == b.of[k]) {
                    Some(e) => e.1 = (f32::from_bits(e.1) + b.w[k]).to_bits(),
                    None => key.push((b.of[k], b.w[k].to_bits())),
                }
            }
        }
        key.sort_unstable();
        if key.len() == 1 {
            return key[0].0;
        }
        let next = (file_vertices + self.blends.len()) as u32;
        *self.index_of.entry(key).or_insert_with(|| {
            self.blends.push(*b);
            next
        })
    }

    /// Adds triangle `v` (counter-clockwise as the file's) with barrier bits `bar`, turned to
    /// start at its lowest vertex as the loader turns the file's.
    fn push(&mut self, mut v: [u32; 3], bar: u8) {
        let r = (0..3).min_by_key(|&k| v[k]).unwrap_or(0);
        v.rotate_left(r);
        let bar = (0..3).fold(0u8, |acc, k| acc | (((bar >> ((k + r) % 3)) & 9) << k));
        self.indices.extend_from_slice(&v);
        self.turned.push(0);
        self.barriers.push(bar);
    }
}

/// `inst` with its triangles cut along `lines` (per triangle) and its neighbours conformed;
/// returns it with the counts of triangles cut, conformed and the pieces they became.
fn rebuild(inst: &Instance, lines: &[Vec<Line>], tol: Tol) -> Instance {
    let edges = edge_points(inst, lines);
    let nv = inst.positions.len();
    let mut out = Rebuilt {
        blends: Vec::new(),
        index_of: HashMap::new(),
        indices: Vec::new(),
        turned: Vec::new(),
        barriers: Vec::new(),
    };
    let (mut cut, mut conformed) = (0, 0);
    for (t, lines_t) in lines.iter().enumerate() {
        let idx = [0, 1, 2].map(|k| inst.indices[3 * t + k]);
        let Some(f) = Frame::new(inst, t) else {
            out.indices.extend_from_slice(&idx);
            out.turned.push(inst.turned[t]);
            out.barriers.push(0);
            continue;
        };
        let start = start_piece(inst, t, &f, &edges);
        if lines_t.is_empty() && start.pts.len() == 3 {
            out.indices.extend_from_slice(&idx);
            out.turned.push(inst.turned[t]);
            out.barriers.push(0);
            continue;
        }
        let eps = 1e-9 * f.c.iter().map(|c| c.length()).fold(0.0, f64::max);
        let mut parts = vec![start];
        for (id, l) in lines_t.iter().enumerate() {
            parts = parts.iter().flat_map(|p| split(p, (l, id as u32), (&f, idx), eps)).collect();
        }
        if lines_t.is_empty() {
            conformed += 1;
        } else {
            cut += 1;
        }
        mark_ends(&mut parts, lines_t, tol.bridge, (&f, idx), eps);
        for part in &parts {
            emit(part, (&f, idx), (lines_t, tol), nv, &mut out);
        }
    }
    assemble(inst, out, (cut, conformed))
}

/// Puts a corner on the pieces' edges along each line where its barrier ends (a contact's ends,
/// `bridge` past them), so that every edge along a line is a barrier or not along all its length.
fn mark_ends(parts: &mut [Piece], lines: &[Line], bridge: f64, (f, idx): (&Frame, [u32; 3]), eps: f64) {
    for (id, l) in lines.iter().enumerate() {
        for s in l.ranges.iter().flat_map(|&(a, b)| [a - bridge, b + bridge]) {
            let xy = l.p + l.d * s;
            for part in parts.iter_mut() {
                let n = part.pts.len();
                let at = (0..n).find(|&i| {
                    let (t0, t1) = [part.pts[i].xy, part.pts[(i + 1) % n].xy].map(|q| (q - l.p).dot(l.d)).into();
                    part.tag[i] == Some(id as u32) && s > t0.min(t1) + eps && s < t0.max(t1) - eps
                });
                if let Some(i) = at {
                    let blend = Blend { of: idx, w: f.weights(xy).map(|x| x as f32) };
                    part.pts.insert(i + 1, Pt { xy, blend });
                    part.tag.insert(i + 1, Some(id as u32));
                }
            }
        }
    }
}

/// Adds the triangles of one piece of the triangle with frame `f` and corners `idx`.
fn emit(part: &Piece, (f, idx): (&Frame, [u32; 3]), (lines, tol): (&[Line], Tol), nv: usize, out: &mut Rebuilt) {
    let centroid = {
        let xy = part.pts.iter().map(|p| p.xy).sum::<DVec2>() / part.pts.len() as f64;
        Pt { xy, blend: Blend { of: idx, w: f.weights(xy).map(|x| x as f32) } }
    };
    for (corners, tags) in triangulate(part) {
        let pts = corners.map(|c| c.map_or(centroid, |i| part.pts[i]));
        if (pts[1].xy - pts[0].xy).perp_dot(pts[2].xy - pts[0].xy) <= 0.0 {
            continue;
        }
        let mut bar = 0u8;
        for k in 0..3 {
            let Some(id) = tags[k] else { continue };
            let l = &lines[id as usize];
            let mid = 0.5 * (pts[k].xy + pts[(k + 1) % 3].xy);
            if l.barrier_at((mid - l.p).dot(l.d), tol.bridge) {
                bar |= 1 << k;
            } else if tol.through {
                bar |= 8 << k;
            }
        }
        let v = pts.map(|p| out.vertex(&p.blend, nv));
        out.push(v, bar);
    }
}

/// The instance with the rebuilt triangles, and its new vertices' positions, normals and
/// texture coordinates blended from the file's.
fn assemble(inst: &Instance, out: Rebuilt, (cut, conformed): (usize, usize)) -> Instance {
    let mut positions = inst.positions.clone();
    let mut normals = inst.normals.clone();
    let mut texcoords = inst.texcoords.clone();
    for b in &out.blends {
        let mix3 = |v: &[Vec3]| (0..3).map(|k| v[b.of[k] as usize] * b.w[k]).sum::<Vec3>();
        positions.push(mix3(&inst.positions));
        if let (Some(n), Some(src)) = (normals.as_mut(), inst.normals.as_ref()) {
            n.push(mix3(src).normalize_or_zero());
        }
        for (set, src) in texcoords.iter_mut().zip(&inst.texcoords) {
            let at = |k: usize| src.get(b.of[k] as usize).copied().unwrap_or(Vec2::ZERO);
            set.push((0..3).map(|k| at(k) * b.w[k]).sum());
        }
    }
    let cut = Cut {
        file_vertices: inst.positions.len(),
        file_triangles: inst.triangle_count(),
        cut,
        conformed,
        blends: out.blends,
        barriers: out.barriers,
    };
    Instance {
        positions,
        normals,
        texcoords,
        indices: out.indices,
        turned: out.turned,
        cut: Some(Box::new(cut)),
        ..inst.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An instance of quads (corners counter-clockwise from the front), two triangles each.
    fn quads(quads: &[[Vec3; 4]]) -> Instance {
        let mut positions = Vec::new();
        let mut indices = Vec::new();
        for q in quads {
            let b = positions.len() as u32;
            positions.extend_from_slice(q);
            indices.extend_from_slice(&[b, b + 1, b + 2, b, b + 2, b + 3]);
        }
        let n = indices.len() / 3;
        Instance {
            node: 0,
            mesh: 0,
            primitive: 0,
            material: 0,
            positions,
            normals: None,
            texcoords: Vec::new(),
            indices,
            mirrored: false,
            turned: vec![0; n],
            cut: None,
        }
    }

    fn floor(size: f32) -> Instance {
        let v = Vec3::new;
        quads(&[[v(0., 0., 0.), v(0., 0., size), v(size, 0., size), v(size, 0., 0.)]])
    }

    /// A wall plane at x = `x` from z0 to z1, 3 high, facing −x.
    fn wall(x: f32, z0: f32, z1: f32) -> Instance {
        let v = Vec3::new;
        quads(&[[v(x, 0., z1), v(x, 0., z0), v(x, 3., z0), v(x, 3., z1)]])
    }

    fn cut_floor(floor: &Instance, others: &[&Instance]) -> Instance {
        let tris = [floor]
            .into_iter()
            .chain(others.iter().copied())
            .flat_map(|i| (0..i.triangle_count()).map(move |t| i.triangle(t).map(|p| p.as_dvec3())));
        let blockers = Blockers::new(tris, 1.0);
        let tol = Tol { contact: 0.01, min_len: 0.001, bridge: 0.5, through: true, min_area: 0.1, min_contact: 0.05 };
        let lines: Vec<Vec<Line>> = (0..floor.triangle_count()).map(|t| blockers.lines_on(floor, t, tol)).collect();
        rebuild(floor, &lines, tol)
    }

    fn area(inst: &Instance) -> f64 {
        (0..inst.triangle_count())
            .map(|t| {
                let [a, b, c] = inst.triangle(t).map(|p| p.as_dvec3());
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    #[test]
    fn a_wall_standing_on_a_floor_cuts_it_along_its_foot_into_pieces_of_the_same_area() {
        let f = floor(10.0);
        let cut = cut_floor(&f, &[&wall(4.0, 2.0, 8.0)]);
        assert!(cut.triangle_count() > f.triangle_count());
        assert!((area(&cut) - area(&f)).abs() < 1e-9 * area(&f), "{} against {}", area(&cut), area(&f));
        // Every piece faces up, every new vertex lies on the floor and is its blend.
        let c = cut.cut.as_ref().unwrap();
        for t in 0..cut.triangle_count() {
            assert!(cut.face_normal(t).y > 0.999);
        }
        for (k, b) in c.blends.iter().enumerate() {
            let p = cut.positions[c.file_vertices + k];
            let mixed: Vec3 = (0..3).map(|i| f.positions[b.of[i] as usize] * b.w[i]).sum();
            assert!(p.y.abs() < 1e-6 && p.distance(mixed) < 1e-5);
            assert!((b.w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        // The barrier edges lie on x = 4, between z = 2 − bridge and 8 + bridge, and exist.
        let mut barrier_length = 0.0;
        for t in 0..cut.triangle_count() {
            for k in 0..3 {
                if cut.barriers(t) >> k & 1 == 1 {
                    let [a, b] =
                        [cut.indices[3 * t + k], cut.indices[3 * t + (k + 1) % 3]].map(|i| cut.positions[i as usize]);
                    assert!((a.x - 4.0).abs() < 1e-5 && (b.x - 4.0).abs() < 1e-5, "{a} {b}");
                    assert!(a.z.min(b.z) >= 1.5 - 1e-4 && a.z.max(b.z) <= 8.5 + 1e-4, "{a} {b}");
                    barrier_length += a.distance(b);
                }
            }
        }
        // Both sides' pieces carry the barrier: twice the wall's length and its bridges.
        assert!((barrier_length - 2.0 * 7.0).abs() < 1e-3, "{barrier_length}");
    }

    /// The charts the chart builder makes of `inst`'s triangles: per triangle, its chart.
    fn charts_of(inst: &Instance) -> Vec<usize> {
        let tris: Vec<crate::charts::Tri> = (0..inst.triangle_count())
            .map(|t| crate::charts::Tri { slot: 0, tri: t as u32, p: inst.triangle(t), barrier: inst.barriers(t) })
            .collect();
        let charting = crate::charts::build(&tris, 4.0, 20.0, 60.0);
        let mut chart_of = vec![usize::MAX; tris.len()];
        for (c, chart) in charting.charts.iter().enumerate() {
            for &m in &chart.members {
                chart_of[m as usize] = c;
            }
        }
        chart_of
    }

    #[test]
    fn a_wall_across_a_floor_parts_its_two_sides_into_charts_of_their_own() {
        let f = floor(10.0);
        for (z0, z1, why) in [
            (0.0, 10.0, "a wall across"),
            (0.4, 10.0, "a doorway 0.4 wide at one end, bridged"),
            (2.0, 10.0, "a doorway 2 wide, wider than the bridge"),
        ] {
            let cut = cut_floor(&f, &[&wall(4.0, z0, z1)]);
            let chart_of = charts_of(&cut);
            let side = |t: usize| {
                let [a, b, c] = cut.triangle(t);
                (a.x + b.x + c.x) / 3.0 < 4.0
            };
            for t in 0..cut.triangle_count() {
                for o in 0..cut.triangle_count() {
                    if side(t) != side(o) {
                        assert_ne!(chart_of[t], chart_of[o], "{why}: triangles {t} and {o} share a chart");
                    }
                }
            }
        }
        // Without the cut, one chart.
        let chart_of = charts_of(&f);
        assert_eq!(chart_of[0], chart_of[1]);
    }
}
