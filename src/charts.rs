//! Charts that follow surfaces: the triangles of one material are welded by position, coplanar
//! faces that touch (a shared edge, a T-junction, a gap under a quarter texel) merge into one flat
//! chart projected onto its plane, and what is curved goes to xatlas. Islands smaller than a texel
//! share one texel each instead of costing a padded texel per face.
//!
//! Level geometry is the case this is for: brushes meet at T-junctions, not shared vertices, and a
//! converter splits vertices at every normal and UV0 seam, so charts grown along shared edges stay
//! one or two triangles each. Merging by plane and contact is what level tools do (q3map2's
//! lightmap surface merging).

use glam::{DVec3, Vec2, Vec3};
use std::collections::HashMap;

/// How a chart got its UVs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChartKind {
    /// Coplanar faces projected onto their plane (no distortion).
    Planar,
    /// A curved region charted and parameterized by xatlas.
    Curved,
    /// An island under a texel: all its triangles map into one texel.
    Point,
    /// A chart thinner than a texel (a trim, the edge of a step): its thin side squeezed to within
    /// [`POINT_HALF`] of one row of texel centres, so it takes one row instead of two.
    Strip,
}

/// One chart in texel units, before packing.
#[derive(Clone, Debug)]
pub struct Chart {
    /// How the UVs were made.
    pub kind: ChartKind,
    /// Member triangles (indices into the group's triangle list).
    pub members: Vec<u32>,
    /// Texel-space corners per member triangle, with the chart's bounding box starting at (0, 0).
    pub uv: Vec<[Vec2; 3]>,
    /// Surface area in texels (world area × density²).
    pub texel_area: f64,
}

impl Chart {
    /// Width and height of the UV bounding box (texels).
    pub fn extent(&self) -> Vec2 {
        self.uv.iter().flatten().fold(Vec2::ZERO, |m, p| m.max(*p))
    }

    /// Translates the UVs so that their bounding box starts at the origin.
    pub fn normalize(&mut self) {
        let lo = self.uv.iter().flatten().fold(Vec2::splat(f32::INFINITY), |m, p| m.min(*p));
        if lo.is_finite() {
            self.uv.iter_mut().flatten().for_each(|p| *p -= lo);
        }
    }
}

/// One triangle of the group in world space.
pub struct Tri {
    /// Instance slot in the group.
    pub slot: u32,
    /// Triangle within the instance.
    pub tri: u32,
    /// Corners (world space).
    pub p: [Vec3; 3],
    /// Bit k set where the edge from corner k to corner k + 1 lies along a contact (see
    /// [`crate::cut`]): faces on its two sides are never one chart. Bit k + 3 set where it lies
    /// along the contact's cut further on: a barrier only where the contact's two sides would
    /// otherwise share a chart.
    pub barrier: u8,
}

/// Tolerances, all derived from the density and the group's size.
struct Tol {
    /// Vertices closer than this are one.
    weld: f64,
    /// Coplanar faces closer than this touch (a quarter texel).
    gap: f64,
    /// Largest distance of a vertex from the other face's plane.
    plane: f64,
    /// Cosine of the largest angle between coplanar faces' normals.
    cos_coplanar: f64,
    /// Cosine of the largest normal spread inside one flat chart.
    cos_flat: f64,
    /// Cosine of the hard-edge angle: faces meeting at a sharper angle are never one chart.
    cos_hard: f64,
}

/// Cosine of the angle (degrees).
fn cosd(deg: f64) -> f64 {
    deg.to_radians().cos()
}

/// Disjoint sets over 0..n (union by the smaller root, path halving).
pub(crate) struct Dsu(Vec<u32>);

impl Dsu {
    /// Every element its own set.
    pub(crate) fn new(n: usize) -> Self {
        Dsu((0..n as u32).collect())
    }
    /// The root of `x`'s set.
    pub(crate) fn find(&mut self, mut x: u32) -> u32 {
        while self.0[x as usize] != x {
            self.0[x as usize] = self.0[self.0[x as usize] as usize];
            x = self.0[x as usize];
        }
        x
    }
    /// Joins the sets of `a` and `b` (the smaller root stays the root).
    pub(crate) fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            self.0[a.max(b) as usize] = a.min(b);
        }
    }
}

/// Welds corner positions closer than `eps`: returns a welded id per corner (3 per triangle) and
/// the welded positions.
pub(crate) fn weld(tris: impl IntoIterator<Item = [Vec3; 3]>, eps: f64) -> (Vec<u32>, Vec<DVec3>) {
    let cell = |p: DVec3| ((p.x / eps).floor() as i64, (p.y / eps).floor() as i64, (p.z / eps).floor() as i64);
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    let mut points: Vec<DVec3> = Vec::new();
    let mut ids = Vec::new();
    for t in tris {
        for p in t {
            let p = p.as_dvec3();
            let c = cell(p);
            let mut found = None;
            'search: for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(list) = grid.get(&(c.0 + dx, c.1 + dy, c.2 + dz)) {
                            if let Some(&i) = list.iter().find(|&&i| points[i as usize].distance(p) <= eps) {
                                found = Some(i);
                                break 'search;
                            }
                        }
                    }
                }
            }
            let id = found.unwrap_or_else(|| {
                points.push(p);
                let i = (points.len() - 1) as u32;
                grid.entry(c).or_default().push(i);
                i
            });
            ids.push(id);
        }
    }
    (ids, points)
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    p.distance(a + ab * t)
}

/// An orthonormal basis of the plane with normal `n`.
fn plane_basis(n: DVec3) -> (DVec3, DVec3) {
    // The axis least aligned with the normal seeds the first tangent (deterministic, no branches
    // on tiny components).
    let a = n.abs();
    let seed = if a.x <= a.y && a.x <= a.z {
        DVec3::X
    } else if a.y <= a.z {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let t = (seed - n * seed.dot(n)).normalize();
    (t, n.cross(t))
}

/// Convex hull of 2D points (Andrew's monotone chain), counter-clockwise.
fn hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut h: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], p) <= 0.0 {
                h.pop();
            }
            h.push(p);
        }
        h.pop();
    }
    h
}

/// The rotation (cos, sin) that gives the points' smallest-area bounding rectangle, from the
/// directions of their convex hull's edges; the axis-aligned frame wins ties.
fn best_rotation(pts: &[[f64; 2]]) -> (f64, f64) {
    let h = hull(pts.to_vec());
    let area = |c: f64, s: f64| {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &h {
            let q = [c * p[0] + s * p[1], -s * p[0] + c * p[1]];
            for k in 0..2 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        (hi[0] - lo[0]) * (hi[1] - lo[1])
    };
    let mut best = (1.0, 0.0, area(1.0, 0.0));
    for i in 0..h.len() {
        let (a, b) = (h[i], h[(i + 1) % h.len()]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if len <= 0.0 {
            continue;
        }
        let (c, s) = (dx / len, dy / len);
        let ar = area(c, s);
        if ar < best.2 * (1.0 - 1e-9) {
            best = (c, s, ar);
        }
    }
    (best.0, best.1)
}

/// What [`build`] decided, before curved triangles are charted by xatlas.
pub struct Charting {
    /// Flat and point charts, UVs in texels.
    pub charts: Vec<Chart>,
    /// Triangles (indices into the group's triangle list) left for xatlas: curved regions.
    pub curved: Vec<u32>,
    /// Triangles with no area (they get a UV but no texel).
    pub degenerate: Vec<u32>,
}

/// Charts the group's triangles at `tpu` texels per unit. `extent` is the group's bounding-box
/// diagonal (tolerances are relative to it and to the texel).
pub fn build(tris: &[Tri], tpu: f64, extent: f64, hard_angle_deg: f64) -> Charting {
    let texel = 1.0 / tpu;
    let weld_eps = (1e-6 * extent).max(f64::MIN_POSITIVE).min(0.01 * texel);
    let tol = Tol {
        weld: weld_eps,
        gap: (0.25 * texel).max(weld_eps),
        plane: (0.02 * texel).max(4.0 * weld_eps),
        cos_coplanar: cosd(1.0),
        cos_flat: cosd(5.0),
        cos_hard: cosd(hard_angle_deg),
    };
    let mut mesh = Welded::new(tris, tol);
    let n = tris.len();
    let degenerate: Vec<u32> = (0..n as u32).filter(|&t| !mesh.live(t as usize)).collect();
    let mut flat = mesh.flat_union(texel);
    let (mut regions, mut region_of) = mesh.regions(&mut flat);
    // A contact whose two sides still meet round its end (a doorway wider than the cut's bridge)
    // leaves a slit in one chart: its cut's extension through the triangles it crossed parts them.
    if mesh.extend_slits(&regions, &region_of, &mut flat) {
        let mut flat = mesh.flat_union(texel);
        (regions, region_of) = mesh.regions(&mut flat);
    }
    let tpu2 = tpu * tpu;
    let (flat_regions, mut curved) = mesh.classify(&regions, &region_of, tpu2);
    let (islands, in_point) = mesh.point_islands(tpu);
    curved.retain(|&t| !in_point[t as usize]);

    let mut charts: Vec<Chart> = Vec::new();
    for (ri, rn) in flat_regions {
        let members: Vec<u32> = regions[ri as usize].iter().copied().filter(|&t| !in_point[t as usize]).collect();
        if !members.is_empty() {
            mesh.flat_charts(members, rn, tpu, &mut charts);
        }
    }
    for members in &islands {
        charts.push(point_chart(tris, members, tpu2));
    }
    Charting { charts, curved, degenerate }
}

/// Triangles with their corners welded by position: face normals and areas, the faces at each
/// welded vertex, and the faces at each welded edge.
struct Welded<'a> {
    tris: &'a [Tri],
    tol: Tol,
    /// Welded vertex of each triangle corner.
    ids: Vec<u32>,
    points: Vec<DVec3>,
    /// Unit face normal (zero for a degenerate face).
    normal: Vec<DVec3>,
    area: Vec<f64>,
    faces_of: Vec<Vec<u32>>,
    edges: HashMap<(u32, u32), Vec<u32>>,
    /// Per welded vertex on a barrier edge: the barrier lines through it (a point and a direction).
    barriers_at: HashMap<u32, Vec<(DVec3, DVec3)>>,
}

impl<'a> Welded<'a> {
    fn new(tris: &'a [Tri], tol: Tol) -> Welded<'a> {
        let (ids, points) = weld(tris.iter().map(|t| t.p), tol.weld);
        let n = tris.len();
        let normal: Vec<DVec3> = (0..n)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|k| points[ids[3 * t + k] as usize]);
                let raw = (b - a).cross(c - a);
                if raw.length() > 0.0 && raw.is_finite() {
                    raw.normalize()
                } else {
                    DVec3::ZERO
                }
            })
            .collect();
        let area: Vec<f64> = tris.iter().map(tri_area).collect();
        // Faces by welded vertex, and edges by welded vertex pair.
        let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); points.len()];
        let mut edges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
        for t in (0..n).filter(|&t| normal[t] != DVec3::ZERO) {
            for k in 0..3 {
                let (a, b) = (ids[3 * t + k], ids[3 * t + (k + 1) % 3]);
                faces_of[a as usize].push(t as u32);
                edges.entry((a.min(b), a.max(b))).or_default().push(t as u32);
            }
        }
        for list in faces_of.iter_mut() {
            list.dedup();
        }
        let mut w = Welded { tris, tol, ids, points, normal, area, faces_of, edges, barriers_at: HashMap::new() };
        for (t, tri) in tris.iter().enumerate().filter(|(_, tri)| tri.barrier & 7 != 0) {
            for k in (0..3).filter(|k| tri.barrier >> k & 1 == 1) {
                w.add_barrier(t, k);
            }
        }
        w
    }

    /// Makes edge `k` of triangle `t` a barrier.
    fn add_barrier(&mut self, t: usize, k: usize) {
        let (a, b) = (self.ids[3 * t + k], self.ids[3 * t + (k + 1) % 3]);
        let line = (self.points[a as usize], self.points[b as usize] - self.points[a as usize]);
        self.barriers_at.entry(a).or_default().push(line);
        self.barriers_at.entry(b).or_default().push(line);
    }

    /// Where a barrier edge has faces of one region on both sides (a slit), makes the cut's
    /// extension edges along the same line in that region barriers too; returns whether any were.
    fn extend_slits(&mut self, regions: &[Vec<u32>], region_of: &[u32], flat: &mut Dsu) -> bool {
        let on = |(p, d): (DVec3, DVec3), q: DVec3| (q - p).cross(d).length() <= self.tol.plane;
        let mut slits: Vec<(u32, DVec3, DVec3)> = Vec::new();
        for t in self.lives() {
            for k in (0..3).filter(|k| self.tris[t].barrier >> k & 1 == 1) {
                let (a, b) = (self.ids[3 * t + k], self.ids[3 * t + (k + 1) % 3]);
                let across = &self.edges[&(a.min(b), a.max(b))];
                if across.iter().any(|&o| o as usize != t && flat.find(o) == flat.find(t as u32)) {
                    let (pa, pb) = (self.points[a as usize], self.points[b as usize]);
                    let (r, d) = (region_of[t], (pb - pa).normalize());
                    // One entry per line and region: a wall's foot is many edges.
                    if !slits.iter().any(|&(r2, p, d2)| r2 == r && on((p, d2), pa) && on((p, d2), pb)) {
                        slits.push((r, pa, d));
                    }
                }
            }
        }
        let mut found = Vec::new();
        for (r, p, d) in &slits {
            for &t in &regions[*r as usize] {
                for k in (0..3).filter(|k| self.tris[t as usize].barrier >> (k + 3) & 1 == 1) {
                    let (a, b) = (self.corner(t as usize, k), self.corner(t as usize, (k + 1) % 3));
                    if on((*p, *d), a) && on((*p, *d), b) {
                        found.push((t as usize, k));
                    }
                }
            }
        }
        found.sort_unstable();
        found.dedup();
        for &(t, k) in &found {
            self.add_barrier(t, k);
        }
        !found.is_empty()
    }

    /// Whether faces `a` and `b`, touching at welded vertex `v` (and, for a T-junction, along
    /// `a`'s edge `line`), lie on two sides of a barrier through it.
    fn apart(&self, a: usize, b: usize, v: u32, line: Option<(DVec3, DVec3)>) -> bool {
        let lines = self.barriers_at.get(&v);
        if lines.is_none() && line.is_none() {
            return false;
        }
        let centre = |t: usize| (0..3).map(|k| self.corner(t, k)).sum::<DVec3>() / 3.0;
        let (ca, cb, n) = (centre(a), centre(b), self.normal[a]);
        let side = |(p, d): (DVec3, DVec3), c: DVec3| d.cross(c - p).dot(n);
        lines.into_iter().flatten().copied().chain(line).any(|l| {
            let (sa, sb) = (side(l, ca), side(l, cb));
            let eps = 1e-9 * l.1.length_squared().max(f64::MIN_POSITIVE);
            (sa > eps && sb < -eps) || (sa < -eps && sb > eps)
        })
    }

    /// Whether triangle `t`'s edge between welded vertices `a` and `b` is a barrier.
    fn edge_is_barrier(&self, t: usize, a: u32, b: u32) -> bool {
        let bar = self.tris[t].barrier;
        bar != 0
            && (0..3).any(|k| {
                let (p, q) = (self.ids[3 * t + k], self.ids[3 * t + (k + 1) % 3]);
                bar >> k & 1 == 1 && ((p, q) == (a, b) || (p, q) == (b, a))
            })
    }

    fn live(&self, t: usize) -> bool {
        self.normal[t] != DVec3::ZERO
    }

    fn lives(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.tris.len()).filter(|&t| self.live(t))
    }

    fn corner(&self, t: usize, k: usize) -> DVec3 {
        self.points[self.ids[3 * t + k] as usize]
    }

    fn coplanar(&self, a: usize, b: usize) -> bool {
        let normal = &self.normal;
        if normal[a].dot(normal[b]) < self.tol.cos_coplanar {
            return false;
        }
        let (na, pa) = (normal[a], self.corner(a, 0));
        let (nb, pb) = (normal[b], self.corner(b, 0));
        let plane = self.tol.plane;
        (0..3)
            .all(|k| (self.corner(b, k) - pa).dot(na).abs() <= plane && (self.corner(a, k) - pb).dot(nb).abs() <= plane)
    }

    /// Flat regions: coplanar faces sharing a welded vertex, or one face's vertex on the other's
    /// edge (T-junctions, gaps below a quarter texel).
    fn flat_union(&self, texel: f64) -> Dsu {
        let mut flat = Dsu::new(self.tris.len());
        for t in self.lives() {
            for k in 0..3 {
                let v = self.ids[3 * t + k];
                for &o in &self.faces_of[v as usize] {
                    if o as usize != t && self.coplanar(t, o as usize) && !self.apart(t, o as usize, v, None) {
                        flat.union(t as u32, o);
                    }
                }
            }
        }
        self.join_across_t_junctions(texel, &mut flat);
        flat
    }

    /// Joins coplanar faces where a vertex of one lies on (within the gap of) an edge of the other.
    fn join_across_t_junctions(&self, texel: f64, flat: &mut Dsu) {
        let points = &self.points;
        // Vertex grid for the vertex-on-edge search.
        let mut edge_list: Vec<(u32, u32)> = self.edges.keys().copied().collect();
        edge_list.sort_unstable();
        // Summed in a fixed order: the same cell size, run after run.
        let mean_edge = if edge_list.is_empty() {
            texel
        } else {
            edge_list.iter().map(|&(a, b)| points[a as usize].distance(points[b as usize])).sum::<f64>()
                / edge_list.len() as f64
        };
        let cell = (4.0 * self.tol.gap).max(mean_edge).max(f64::MIN_POSITIVE);
        let key = |p: DVec3| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
        let mut vgrid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            if !self.faces_of[i].is_empty() {
                vgrid.entry(key(*p)).or_default().push(i as u32);
            }
        }
        let mut cells_seen: Vec<(i64, i64, i64)> = Vec::new();
        for &(a, b) in &edge_list {
            let (pa, pb) = (points[a as usize], points[b as usize]);
            let steps = (pa.distance(pb) / cell).ceil().max(1.0) as usize;
            cells_seen.clear();
            for s in 0..=steps {
                let c = key(pa.lerp(pb, s as f64 / steps as f64));
                for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            cells_seen.push((c.0 + dx, c.1 + dy, c.2 + dz));
                        }
                    }
                }
            }
            cells_seen.sort_unstable();
            cells_seen.dedup();
            let owners = &self.edges[&(a, b)];
            let barrier = |t: u32| self.edge_is_barrier(t as usize, a, b).then_some((pa, pb - pa));
            for c in &cells_seen {
                let Some(list) = vgrid.get(c) else { continue };
                for &v in list {
                    if v == a || v == b || segment_distance(points[v as usize], pa, pb) > self.tol.gap {
                        continue;
                    }
                    for &o in &self.faces_of[v as usize] {
                        for &t in owners {
                            if t != o
                                && self.coplanar(t as usize, o as usize)
                                && !self.apart(t as usize, o as usize, v, barrier(t))
                            {
                                flat.union(t, o);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The flat regions' members, in order of their first triangle (deterministic), and each
    /// live triangle's region.
    fn regions(&self, flat: &mut Dsu) -> (Vec<Vec<u32>>, Vec<u32>) {
        let mut region_of = vec![u32::MAX; self.tris.len()];
        let mut regions: Vec<Vec<u32>> = Vec::new();
        let mut index_of_root: HashMap<u32, u32> = HashMap::new();
        for t in self.lives() {
            let r = flat.find(t as u32);
            let k = *index_of_root.entry(r).or_insert_with(|| {
                regions.push(Vec::new());
                (regions.len() - 1) as u32
            });
            regions[k as usize].push(t as u32);
            region_of[t] = k;
        }
        (regions, region_of)
    }

    /// The regions kept flat (with their normal) and the triangles of the others, sorted. A region
    /// is kept flat when its faces really are one plane (coplanarity chains can bend), and it is
    /// large or meets its neighbours at hard edges only; a small facet of a smooth surface is
    /// charted with its neighbours by xatlas.
    fn classify(&self, regions: &[Vec<u32>], region_of: &[u32], tpu2: f64) -> (Vec<(u32, DVec3)>, Vec<u32>) {
        let (normal, area, ids) = (&self.normal, &self.area, &self.ids);
        let region_normal = |members: &[u32]| -> DVec3 {
            let s: DVec3 = members.iter().map(|&t| normal[t as usize] * area[t as usize]).sum();
            if s.length() > 0.0 {
                s.normalize()
            } else {
                normal[members[0] as usize]
            }
        };
        let mut curved: Vec<u32> = Vec::new();
        let mut flat_regions: Vec<(u32, DVec3)> = Vec::new();
        for (ri, members) in regions.iter().enumerate() {
            let rn = region_normal(members);
            let really_flat = members.iter().all(|&t| normal[t as usize].dot(rn) >= self.tol.cos_flat);
            let texels: f64 = members.iter().map(|&t| area[t as usize]).sum::<f64>() * tpu2;
            let smooth_neighbour = || {
                members.iter().any(|&t| {
                    (0..3).any(|k| {
                        let (a, b) = (ids[3 * t as usize + k], ids[3 * t as usize + (k + 1) % 3]);
                        self.edges[&(a.min(b), a.max(b))].iter().any(|&o| {
                            region_of[o as usize] != ri as u32
                                && normal[o as usize].dot(normal[t as usize]) > self.tol.cos_hard
                        })
                    })
                })
            };
            if really_flat && (texels >= 16.0 || !smooth_neighbour()) {
                flat_regions.push((ri as u32, rn));
            } else {
                curved.extend_from_slice(members);
            }
        }
        curved.sort_unstable();
        (flat_regions, curved)
    }

    /// Islands under a texel (bolts, trims, detail props): connected by welded vertices at any
    /// angle, smaller than a texel in area and under two texels across. Each becomes one point
    /// chart, whatever its faces' charts would have been. Returns the islands' triangles (in order
    /// of their first triangle) and which triangles lie in one.
    fn point_islands(&self, tpu: f64) -> (Vec<Vec<u32>>, Vec<bool>) {
        let n = self.tris.len();
        let tpu2 = tpu * tpu;
        let mut island = Dsu::new(n);
        for list in &self.faces_of {
            for w in list.windows(2) {
                island.union(w[0], w[1]);
            }
        }
        let mut island_area: HashMap<u32, f64> = HashMap::new();
        let mut island_box: HashMap<u32, (DVec3, DVec3)> = HashMap::new();
        for t in self.lives() {
            let r = island.find(t as u32);
            *island_area.entry(r).or_default() += self.area[t];
            let e = island_box.entry(r).or_insert((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)));
            for k in 0..3 {
                e.0 = e.0.min(self.corner(t, k));
                e.1 = e.1.max(self.corner(t, k));
            }
        }
        let is_point_island = |r: u32| -> bool {
            let (lo, hi) = island_box[&r];
            island_area[&r] * tpu2 < 1.0 && (hi - lo).length() * tpu < 2.0
        };
        let mut slot_of: HashMap<u32, usize> = HashMap::new();
        let mut islands: Vec<Vec<u32>> = Vec::new();
        let mut in_point = vec![false; n];
        for t in self.lives() {
            let r = island.find(t as u32);
            if is_point_island(r) {
                in_point[t] = true;
                let k = *slot_of.entry(r).or_insert_with(|| {
                    islands.push(Vec::new());
                    islands.len() - 1
                });
                islands[k].push(t as u32);
            }
        }
        (islands, in_point)
    }

    /// The charts of one flat region (`members`, normal `rn`): its faces projected on its plane,
    /// rotated to their tightest box, split where faces overlap and where the region is concave.
    fn flat_charts(&self, members: Vec<u32>, rn: DVec3, tpu: f64, charts: &mut Vec<Chart>) {
        let (tu, tv) = plane_basis(rn);
        let flat2 = |p: DVec3| [p.dot(tu) * tpu, p.dot(tv) * tpu];
        let pts: Vec<[f64; 2]> = members
            .iter()
            .flat_map(|&t| (0..3).map(move |k| (t, k)))
            .map(|(t, k)| flat2(self.corner(t as usize, k)))
            .collect();
        let (c, s) = best_rotation(&pts);
        let uv: Vec<[Vec2; 3]> = members
            .iter()
            .map(|&t| {
                [0, 1, 2].map(|k| {
                    // Unwelded corners: the projection of the triangle's own vertex.
                    let p = flat2(self.tris[t as usize].p[k].as_dvec3());
                    Vec2::new((c * p[0] + s * p[1]) as f32, (-s * p[0] + c * p[1]) as f32)
                })
            })
            .collect();
        // Overlapping faces (a tile lying on a floor, a coplanar duplicate) never share a chart:
        // their texels would hold both areas. What overlaps the faces before it starts another
        // chart of the same plane, and so on.
        let (mut members, mut uv) = (members, uv);
        loop {
            let (keep, rest) = split_overlaps(&members, &uv);
            let take = |idx: &[usize]| -> (Vec<u32>, Vec<[Vec2; 3]>) {
                (idx.iter().map(|&i| members[i]).collect(), idx.iter().map(|&i| uv[i]).collect())
            };
            let (km, ku) = take(&keep);
            let (rm, ru) = take(&rest);
            split_concave(km, ku, &self.area, tpu * tpu, 0, charts);
            if rm.is_empty() {
                break;
            }
            (members, uv) = (rm, ru);
        }
    }
}

/// Footprint-box texels of triangles in texel coordinates: (w + 1) × (h + 1) of their box.
fn box_cost(uv: &[[Vec2; 3]]) -> f64 {
    let lo = uv.iter().flatten().fold(Vec2::splat(f32::INFINITY), |m, p| m.min(*p));
    let hi = uv.iter().flatten().fold(Vec2::splat(f32::NEG_INFINITY), |m, p| m.max(*p));
    let e = (hi - lo).max(Vec2::ZERO);
    (e.x.ceil() as f64 + 1.0) * (e.y.ceil() as f64 + 1.0)
}

/// Pushes a flat chart, cut in two first where that saves texels: a concave chart (an L, a ring
/// round a pillar) holds an empty box corner that no other chart of a small atlas may fill. Cuts
/// run along the chart's axes between its triangles (each triangle goes to the side of its
/// centroid) and are kept when the two boxes take under 85 % of the one; at most four levels.
fn split_concave(members: Vec<u32>, uv: Vec<[Vec2; 3]>, area: &[f64], tpu2: f64, depth: u32, out: &mut Vec<Chart>) {
    let whole = box_cost(&uv);
    let mut best: Option<(f64, Vec<usize>, Vec<usize>)> = None;
    if depth < 4 && members.len() >= 2 && whole >= 64.0 {
        let centroid: Vec<Vec2> = uv.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
        for axis in 0..2 {
            let mut cuts: Vec<f32> = uv.iter().flatten().map(|p| p[axis]).collect();
            cuts.sort_by(f32::total_cmp);
            cuts.dedup();
            // Up to 64 candidate positions, evenly through the sorted coordinates.
            let step = cuts.len().div_ceil(64).max(1);
            for &c in cuts.iter().step_by(step) {
                let (a, b): (Vec<usize>, Vec<usize>) = (0..uv.len()).partition(|&i| centroid[i][axis] < c);
                if a.is_empty() || b.is_empty() {
                    continue;
                }
                let pick = |idx: &[usize]| idx.iter().map(|&i| uv[i]).collect::<Vec<_>>();
                let cost = box_cost(&pick(&a)) + box_cost(&pick(&b));
                if cost < 0.85 * whole && best.as_ref().is_none_or(|x| cost < x.0) {
                    best = Some((cost, a, b));
                }
            }
        }
    }
    match best {
        Some((_, a, b)) => {
            for side in [a, b] {
                let m = side.iter().map(|&i| members[i]).collect();
                let u = side.iter().map(|&i| uv[i]).collect();
                split_concave(m, u, area, tpu2, depth + 1, out);
            }
        }
        None => {
            let texel_area = members.iter().map(|&t| area[t as usize]).sum::<f64>() * tpu2;
            let mut chart = Chart { kind: ChartKind::Planar, members, uv, texel_area };
            chart.normalize();
            out.push(chart);
        }
    }
}

/// Splits a flat chart's triangles (texel coordinates) into those that overlap no earlier one and
/// the rest: a texel's summed coverage may not pass 1 (plus float rounding).
fn split_overlaps(members: &[u32], uv: &[[Vec2; 3]]) -> (Vec<usize>, Vec<usize>) {
    let lo = uv.iter().flatten().fold(Vec2::splat(f32::INFINITY), |m, p| m.min(*p)).floor();
    let hi = uv.iter().flatten().fold(Vec2::splat(f32::NEG_INFINITY), |m, p| m.max(*p));
    let (w, h) = (((hi.x - lo.x).ceil() as u32).max(1), ((hi.y - lo.y).ceil() as u32).max(1));
    let mut cover: HashMap<(u32, u32), f32> = HashMap::new();
    let (mut keep, mut rest) = (Vec::new(), Vec::new());
    let mut pieces: Vec<(u32, u32, f32)> = Vec::new();
    for (i, t) in uv.iter().enumerate() {
        let local = t.map(|p| p - lo);
        pieces.clear();
        crate::texel::for_each_covered(local, w, h, |x, y, a, _| pieces.push((x, y, a)));
        let overlaps = pieces.iter().any(|&(x, y, a)| cover.get(&(x, y)).copied().unwrap_or(0.0) + a > 1.0 + 1e-3);
        if overlaps {
            rest.push(i);
        } else {
            for &(x, y, a) in &pieces {
                *cover.entry((x, y)).or_default() += a;
            }
            keep.push(i);
        }
    }
    debug_assert_eq!(keep.len() + rest.len(), members.len());
    (keep, rest)
}

/// Half the side of the square around a texel's centre that a point chart's triangles stay in: a
/// bilinear read there weighs the neighbouring texels by at most this much.
pub const POINT_HALF: f32 = 1.0 / 64.0;

/// One texel for a whole island: every triangle maps to the same small triangle around the
/// texel's centre, scaled by the square root of its share of the island's largest face (so the
/// largest face holds the sample point), never below a tenth of it (so none falls under the
/// rasterizer's sliver limit and loses its area).
pub fn point_chart(tris: &[Tri], members: &[u32], tpu2: f64) -> Chart {
    let area: Vec<f64> = members.iter().map(|&t| tri_area(&tris[t as usize])).collect();
    let largest = area.iter().copied().fold(0.0f64, f64::max).max(f64::MIN_POSITIVE);
    let uv = area
        .iter()
        .map(|&a| {
            let f = ((a / largest).sqrt() as f32).clamp(0.1, 1.0) * POINT_HALF;
            // Around the centre of a one-texel chart; the packer places the texel's corner.
            [Vec2::new(0.5 - f, 0.5 - f), Vec2::new(0.5 + f, 0.5 - f), Vec2::new(0.5, 0.5 + f)]
        })
        .collect();
    Chart { kind: ChartKind::Point, members: members.to_vec(), uv, texel_area: area.iter().sum::<f64>() * tpu2 }
}

/// Turns charts thinner than a texel into strips: the thin side along v, squeezed into
/// [0.5 − POINT_HALF, 0.5 + POINT_HALF] (the rasterizer still gives each triangle its true area).
pub fn strips_for_thin(charts: &mut [Chart]) {
    for c in charts.iter_mut() {
        if !matches!(c.kind, ChartKind::Planar | ChartKind::Curved) {
            continue;
        }
        let e = c.extent();
        if e.min_element() >= 1.0 {
            continue;
        }
        if e.x < e.y {
            c.uv.iter_mut().flatten().for_each(|p| *p = Vec2::new(p.y, p.x));
        }
        let thick = e.min_element();
        let f = if thick > 2.0 * POINT_HALF { 2.0 * POINT_HALF / thick } else { 1.0 };
        c.uv.iter_mut().flatten().for_each(|p| p.y = 0.5 - POINT_HALF + p.y * f);
        c.kind = ChartKind::Strip;
    }
}

/// Shrinks each chart side whose length is a whole number of texels and up to a half (2.4) to the
/// whole number (2): placed with its box corner on a texel centre, a chart of 2.4 texels covers 3
/// texels but is read in 4 (see [`crate::pack`]); at 2 it covers and is read in 3. The density of
/// that side falls by at most a third (1.5 → 1), the texels the chart covers stay the same, and
/// the rasterizer still gives every triangle its true area.
pub fn snap_extents(charts: &mut [Chart]) {
    for c in charts.iter_mut() {
        if !matches!(c.kind, ChartKind::Planar | ChartKind::Curved | ChartKind::Strip) {
            continue;
        }
        let e = c.extent();
        let axes = if c.kind == ChartKind::Strip { 1 } else { 2 };
        for k in 0..axes {
            let (whole, frac) = (e[k].floor(), e[k] - e[k].floor());
            if whole >= 1.0 && frac > 0.0 && frac <= 0.5 {
                let f = whole / e[k];
                c.uv.iter_mut().flatten().for_each(|p| p[k] *= f);
            }
        }
    }
}

/// World-space area of a triangle.
pub fn tri_area(t: &Tri) -> f64 {
    let [a, b, c] = t.p.map(|p| p.as_dvec3());
    0.5 * (b - a).cross(c - a).length()
}

/// Turns charts under a texel in area and under two texels across into point charts (xatlas's
/// small curved charts, flat faces too small to matter).
pub fn points_for_tiny(charts: &mut [Chart], tris: &[Tri], tpu2: f64) {
    for c in charts.iter_mut() {
        let e = c.extent();
        if c.kind != ChartKind::Point && c.texel_area < 1.0 && e.max_element() < 2.0 {
            *c = point_chart(tris, &c.members, tpu2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad_grid(n: usize) -> Vec<Tri> {
        // An n×n grid of unit quads on z = 0, every quad with its own four vertices.
        let mut out = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f32, j as f32);
                let q = [
                    Vec3::new(x, y, 0.0),
                    Vec3::new(x + 1.0, y, 0.0),
                    Vec3::new(x + 1.0, y + 1.0, 0.0),
                    Vec3::new(x, y + 1.0, 0.0),
                ];
                out.push(Tri { slot: 0, tri: out.len() as u32, p: [q[0], q[1], q[2]], barrier: 0 });
                out.push(Tri { slot: 0, tri: out.len() as u32, p: [q[0], q[2], q[3]], barrier: 0 });
            }
        }
        out
    }

    #[test]
    fn a_plane_of_unwelded_quads_is_one_flat_chart() {
        let tris = quad_grid(6);
        let c = build(&tris, 4.0, 8.5, 88.0);
        assert_eq!(c.charts.len(), 1);
        assert_eq!(c.charts[0].kind, ChartKind::Planar);
        assert!(c.curved.is_empty());
        let e = c.charts[0].extent();
        assert!((e.x - 24.0).abs() < 1e-3 && (e.y - 24.0).abs() < 1e-3, "{e}");
    }

    #[test]
    fn coplanar_faces_meeting_at_a_t_junction_merge() {
        // A 3×1 rectangle with three 1×1 squares on its long edge: the squares' corners at x = 1
        // and 2 lie on that edge, where the rectangle has no vertex.
        let v = |x: f32, y: f32| Vec3::new(x, y, 0.0);
        let mut tris = vec![
            Tri { slot: 0, tri: 0, p: [v(0.0, 0.0), v(3.0, 0.0), v(3.0, 1.0)], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [v(0.0, 0.0), v(3.0, 1.0), v(0.0, 1.0)], barrier: 0 },
        ];
        for i in 0..3 {
            let x = i as f32;
            let k = tris.len() as u32;
            tris.push(Tri { slot: 0, tri: k, p: [v(x, 1.0), v(x + 1.0, 1.0), v(x + 1.0, 2.0)], barrier: 0 });
            tris.push(Tri { slot: 0, tri: k + 1, p: [v(x, 1.0), v(x + 1.0, 2.0), v(x, 2.0)], barrier: 0 });
        }
        // The squares touch the rectangle at (0, 1) and (3, 1) too: shift them by a hundredth of
        // a texel so that only the T-junctions can join them.
        for t in &mut tris[2..] {
            t.p.iter_mut().for_each(|p| p.x += 0.01 / 8.0);
        }
        let c = build(&tris, 8.0, 3.6, 88.0);
        assert_eq!(c.charts.len(), 1, "one chart");
        // Lifted off the rectangle's plane by a texel, the squares are another chart.
        let mut lifted = tris;
        for t in &mut lifted[2..] {
            t.p.iter_mut().for_each(|p| p.z += 1.0 / 8.0);
        }
        assert_eq!(build(&lifted, 8.0, 3.6, 88.0).charts.len(), 2);
    }

    #[test]
    fn faces_at_a_hard_edge_and_opposite_faces_stay_apart() {
        let v = Vec3::new;
        let tris = vec![
            // Floor and a wall standing on its edge (90°).
            Tri { slot: 0, tri: 0, p: [v(0.0, 0.0, 0.0), v(4.0, 0.0, 0.0), v(4.0, 4.0, 0.0)], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [v(0.0, 0.0, 0.0), v(4.0, 0.0, 0.0), v(4.0, 0.0, 4.0)], barrier: 0 },
            // The floor's back face, the same plane facing down.
            Tri { slot: 0, tri: 2, p: [v(0.0, 0.0, 0.0), v(4.0, 4.0, 0.0), v(4.0, 0.0, 0.0)], barrier: 0 },
        ];
        let c = build(&tris, 4.0, 8.0, 88.0);
        assert_eq!(c.charts.len(), 3);
    }

    #[test]
    fn an_island_under_a_texel_is_one_point_chart() {
        // A tiny tetrahedron (a bolt): 4 faces, each a few hundredths of a texel.
        let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z) * 0.05;
        let (a, b, c, d) = (v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0));
        let tris = vec![
            Tri { slot: 0, tri: 0, p: [a, c, b], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [a, b, d], barrier: 0 },
            Tri { slot: 0, tri: 2, p: [a, d, c], barrier: 0 },
            Tri { slot: 0, tri: 3, p: [b, c, d], barrier: 0 },
        ];
        let c = build(&tris, 4.0, 1.0, 88.0);
        assert_eq!(c.charts.len(), 1);
        assert_eq!(c.charts[0].kind, ChartKind::Point);
        assert_eq!(c.charts[0].members.len(), 4);
        // Every triangle stays inside the texel's centre square.
        assert!(c.charts[0]
            .uv
            .iter()
            .flatten()
            .all(|p| (p.x - 0.5).abs() <= POINT_HALF && (p.y - 0.5).abs() <= POINT_HALF));
    }

    #[test]
    fn a_rotated_rectangle_is_turned_onto_the_texel_axes() {
        // A 4×1 rectangle rotated by 30° in its plane: its chart's box is 4×1 texels (at 1 texel
        // per unit), not the rotated box.
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let r = |x: f32, y: f32| Vec3::new(c * x - s * y, s * x + c * y, 0.0) * 4.0;
        let tris = vec![
            Tri { slot: 0, tri: 0, p: [r(0.0, 0.0), r(4.0, 0.0), r(4.0, 1.0)], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [r(0.0, 0.0), r(4.0, 1.0), r(0.0, 1.0)], barrier: 0 },
        ];
        let ch = build(&tris, 1.0, 17.0, 88.0);
        let e = ch.charts[0].extent();
        let (lo, hi) = (e.x.min(e.y), e.x.max(e.y));
        assert!((lo - 4.0).abs() < 1e-3 && (hi - 16.0).abs() < 1e-3, "{e}");
    }

    #[test]
    fn a_tile_lying_on_a_floor_is_a_chart_of_its_own() {
        // A 4×4 floor and a 1×1 tile on it, in the same plane: one chart would hold both areas
        // in the tile's texels.
        let v = |x: f32, y: f32| Vec3::new(x, y, 0.0);
        let tris = vec![
            Tri { slot: 0, tri: 0, p: [v(0.0, 0.0), v(4.0, 0.0), v(4.0, 4.0)], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [v(0.0, 0.0), v(4.0, 4.0), v(0.0, 4.0)], barrier: 0 },
            Tri { slot: 0, tri: 2, p: [v(1.0, 1.0), v(2.0, 1.0), v(2.0, 2.0)], barrier: 0 },
            Tri { slot: 0, tri: 3, p: [v(1.0, 1.0), v(2.0, 2.0), v(1.0, 2.0)], barrier: 0 },
        ];
        // The tile's corner (2, 2) lies on the floor's diagonal: they touch.
        let c = build(&tris, 4.0, 6.0, 88.0);
        assert_eq!(c.charts.len(), 2);
        assert_eq!(c.charts[0].members, vec![0, 1]);
        assert_eq!(c.charts[1].members, vec![2, 3]);
    }

    #[test]
    fn a_chart_thinner_than_a_texel_becomes_a_one_row_strip() {
        // A 10 × 0.1 m trim at 4 texels per metre: 40 × 0.4 texels.
        let v = |x: f32, y: f32| Vec3::new(x, y, 0.0);
        let tris = vec![
            Tri { slot: 0, tri: 0, p: [v(0.0, 0.0), v(10.0, 0.0), v(10.0, 0.1)], barrier: 0 },
            Tri { slot: 0, tri: 1, p: [v(0.0, 0.0), v(10.0, 0.1), v(0.0, 0.1)], barrier: 0 },
        ];
        let mut c = build(&tris, 4.0, 10.0, 88.0).charts;
        strips_for_thin(&mut c);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].kind, ChartKind::Strip);
        assert!(c[0].uv.iter().flatten().all(|p| (p.y - 0.5).abs() <= POINT_HALF + 1e-6));
        let f = crate::pack::footprint(&c[0], false, 0);
        assert_eq!((f.w, f.h, f.covered), (41, 1, 41));
    }
}
