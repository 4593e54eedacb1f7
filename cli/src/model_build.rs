//! Offline model building: weld an OBJ mesh, find its edges, derive the symmetric proxy, compute
//! the occlusion-aware contour-edge table and write the model blob that `grab_core::model` reads.
//!
//! * **Welding**: positions closer than 10⁻⁶ of the bounding-box diagonal become one vertex (a
//!   hash grid, searching the 27 neighbouring cells), so faces exported with duplicated corners
//!   share edges. Faces that collapse (repeated corner, zero area) are dropped and counted.
//! * **Edges**: one record per vertex pair with its first two faces; a single face makes an open
//!   boundary edge; a third face makes the edge non-manifold (counted, the extra faces ignored).
//! * **Table**: for every view cell, the contour edges seen from the cell's representative camera
//!   (the paper's rule: front/back silhouette, differently labelled visible faces, open
//!   boundaries), then **occlusion**: an edge is dropped when the segment from its midpoint to
//!   that camera hits another face of the mesh (ray casting through a bounding-volume hierarchy,
//!   in f64). The remaining edges are chained so consecutive edges share a vertex, and each cell
//!   stores its vertex list once, so every projected vertex is reused by its edges.
//! * **Symmetric proxy**: the radial profile r(h) about the up axis, as the median over 48 angular
//!   sectors of each sector's outermost surface sample — a handle fills only a few sectors, so the
//!   median drops it. The axis is found by iterating: start at the samples' median, then fit a
//!   circle (least squares) to the outermost samples of the sectors within a shrinking tolerance
//!   (30 % → 4 %) of their height's median radius. With a label named
//!   `body` (or one given), only that label's faces are sampled. The profile is simplified to the
//!   rings that matter (0.3 mm tolerance), split into bands of at most 1/8 of the height, and
//!   turned into a closed surface of revolution with 32 sectors; its side and caps get different labels so the rim's front edge is a contour edge.

use std::collections::HashMap;
use std::time::Instant;

use glam::{DVec3, Vec3};
use grab_core::crc32::crc32;
use grab_core::model::blob::{
    PartHeader, BLOCK, HEADER_LEN, MAGIC, MAX_VERTICES, NO_FACE, PARTS_OFFSET, PART_FIELDS, VERSION,
};
use grab_core::model::table::ViewTable;
use grab_hal_mock::render::Mesh;
use serde_json::{json, Value};

/// How to build a model.
#[derive(Clone, Debug, PartialEq)]
pub struct BuildOptions {
    /// The mesh axis that points up when the object stands.
    pub up: Vec3,
    /// Direction bins per cube-face side.
    pub bins: u32,
    /// Distance shells.
    pub shells: u32,
    /// Nearest camera distance the shells cover, m.
    pub near: f32,
    /// Farthest camera distance the shells cover, m.
    pub far: f32,
    /// Leave out self-occluded edges.
    pub occlusion: bool,
    /// Sample only this label's faces for the proxy (`None`: a label named `body` if there is one).
    pub proxy_label: Option<String>,
}

impl Default for BuildOptions {
    /// z up, 10 bins, 3 shells over 0.15–0.45 m, occlusion on.
    fn default() -> Self {
        BuildOptions {
            up: Vec3::Z,
            bins: 10,
            shells: 3,
            near: 0.15,
            far: 0.45,
            occlusion: true,
            proxy_label: None,
        }
    }
}

/// Parse `x`, `-x`, `y`, `-y`, `z`, `-z`.
pub fn parse_up_axis(s: &str) -> Result<Vec3, String> {
    Ok(match s.trim() {
        "x" | "+x" => Vec3::X,
        "-x" => -Vec3::X,
        "y" | "+y" => Vec3::Y,
        "-y" => -Vec3::Y,
        "z" | "+z" => Vec3::Z,
        "-z" => -Vec3::Z,
        other => {
            return Err(format!(
                "up axis must be one of x, -x, y, -y, z, -z; got {other:?}"
            ))
        }
    })
}

/// One mesh edge with up to two faces (`u32::MAX` = none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeRec {
    /// End points (smaller index first).
    pub vertices: [u32; 2],
    /// Adjacent faces.
    pub faces: [u32; 2],
}

/// One cell's contour edges: its vertex list and edges as positions in that list.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CellList {
    /// Mesh vertex indices.
    pub vertices: Vec<u16>,
    /// Edges as positions in `vertices`.
    pub edges: Vec<(u16, u16)>,
}

/// A welded mesh with its edges and (once built) its cell lists.
#[derive(Clone, Debug, Default)]
pub struct PartData {
    /// Vertices.
    pub vertices: Vec<Vec3>,
    /// Faces.
    pub faces: Vec<[u32; 3]>,
    /// Face labels.
    pub labels: Vec<u16>,
    /// Edges.
    pub edges: Vec<EdgeRec>,
    /// Edges with more than two faces.
    pub non_manifold: usize,
    /// One list per view cell.
    pub cells: Vec<CellList>,
}

/// Counts from welding.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WeldStats {
    /// Vertices before welding.
    pub input_vertices: usize,
    /// Faces before cleaning.
    pub input_faces: usize,
    /// Faces dropped as degenerate.
    pub degenerate_faces: usize,
    /// Vertices no face uses (dropped).
    pub unused_vertices: usize,
}

/// Weld duplicated positions and drop degenerate faces and unused vertices.
pub fn weld(mesh: &Mesh) -> Result<(PartData, WeldStats), String> {
    let mut stats = WeldStats {
        input_vertices: mesh.vertices.len(),
        input_faces: mesh.faces.len(),
        ..WeldStats::default()
    };
    let (lo, hi) = mesh.bounds();
    let diag = (hi - lo).length().max(1e-12);
    let eps = (diag * 1e-6) as f64;
    let key = |p: Vec3| {
        let q = p.as_dvec3() / eps;
        (q.x.floor() as i64, q.y.floor() as i64, q.z.floor() as i64)
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    let mut remap = vec![0u32; mesh.vertices.len()];
    let mut welded: Vec<Vec3> = Vec::new();
    for (i, &p) in mesh.vertices.iter().enumerate() {
        let (kx, ky, kz) = key(p);
        let mut found = None;
        'search: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = grid.get(&(kx + dx, ky + dy, kz + dz)) {
                        for &j in list {
                            if (welded[j as usize].as_dvec3() - p.as_dvec3()).length() <= eps {
                                found = Some(j);
                                break 'search;
                            }
                        }
                    }
                }
            }
        }
        remap[i] = match found {
            Some(j) => j,
            None => {
                welded.push(p);
                let j = welded.len() as u32 - 1;
                grid.entry((kx, ky, kz)).or_default().push(j);
                j
            }
        };
    }
    let min_area = (diag as f64 * 1e-7).powi(2);
    let mut faces = Vec::new();
    let mut labels = Vec::new();
    for (fi, f) in mesh.faces.iter().enumerate() {
        let g = f.map(|i| remap.get(i as usize).copied().unwrap_or(u32::MAX));
        if g.contains(&u32::MAX) {
            return Err(format!("face {fi} uses a vertex that does not exist"));
        }
        let [a, b, c] = g.map(|i| welded[i as usize].as_dvec3());
        if g[0] == g[1]
            || g[1] == g[2]
            || g[0] == g[2]
            || (b - a).cross(c - a).length() * 0.5 <= min_area
        {
            stats.degenerate_faces += 1;
            continue;
        }
        faces.push(g);
        labels.push(mesh.labels.get(fi).copied().unwrap_or(0));
    }
    // Drop unused vertices (keeps indices dense and counts honest).
    let mut used = vec![u32::MAX; welded.len()];
    let mut vertices = Vec::new();
    for f in faces.iter_mut() {
        for v in f.iter_mut() {
            if used[*v as usize] == u32::MAX {
                used[*v as usize] = vertices.len() as u32;
                vertices.push(welded[*v as usize]);
            }
            *v = used[*v as usize];
        }
    }
    stats.unused_vertices = welded.len() - vertices.len();
    if faces.is_empty() {
        return Err("the mesh has no faces with non-zero area".into());
    }
    if vertices.len() > MAX_VERTICES || faces.len() > MAX_VERTICES {
        return Err(format!(
            "too many vertices or faces after welding: {} vertices, {} faces (a model holds at most {MAX_VERTICES} of each)",
            vertices.len(),
            faces.len()
        ));
    }
    let mut part = PartData {
        vertices,
        faces,
        labels,
        ..PartData::default()
    };
    find_edges(&mut part);
    Ok((part, stats))
}

/// Fill `part.edges` from its faces (sorted by vertex pair, deterministic).
pub fn find_edges(part: &mut PartData) {
    let mut map: HashMap<(u32, u32), usize> = HashMap::new();
    let mut edges: Vec<EdgeRec> = Vec::new();
    let mut extra = vec![0usize; 0];
    for (fi, f) in part.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let key = (a.min(b), a.max(b));
            match map.get(&key) {
                None => {
                    map.insert(key, edges.len());
                    edges.push(EdgeRec {
                        vertices: [key.0, key.1],
                        faces: [fi as u32, u32::MAX],
                    });
                    extra.push(0);
                }
                Some(&e) => {
                    if edges[e].faces[1] == u32::MAX {
                        edges[e].faces[1] = fi as u32;
                    } else {
                        extra[e] += 1;
                    }
                }
            }
        }
    }
    part.non_manifold = extra.iter().filter(|&&x| x > 0).count();
    edges.sort_by_key(|e| e.vertices);
    part.edges = edges;
}

/// A bounding-volume hierarchy over triangles for segment occlusion queries.
pub struct Bvh {
    tris: Vec<[DVec3; 3]>,
    order: Vec<u32>,
    nodes: Vec<BvhNode>,
}

struct BvhNode {
    lo: DVec3,
    hi: DVec3,
    /// Leaf: first index into `order`; inner: index of the left child (right = left + 1).
    first: u32,
    /// Leaf: triangle count; inner: 0.
    count: u32,
}

impl Bvh {
    /// Build over a part's faces.
    pub fn new(part: &PartData) -> Self {
        let tris: Vec<[DVec3; 3]> = part
            .faces
            .iter()
            .map(|f| f.map(|i| part.vertices[i as usize].as_dvec3()))
            .collect();
        let mut bvh = Bvh {
            order: (0..tris.len() as u32).collect(),
            tris,
            nodes: Vec::new(),
        };
        bvh.nodes.push(BvhNode {
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            first: 0,
            count: 0,
        });
        let n = bvh.order.len();
        bvh.split(0, 0, n);
        bvh
    }

    fn split(&mut self, node: usize, start: usize, end: usize) {
        let (mut lo, mut hi) = (DVec3::MAX, DVec3::MIN);
        let (mut clo, mut chi) = (DVec3::MAX, DVec3::MIN);
        for &t in &self.order[start..end] {
            let tri = &self.tris[t as usize];
            for p in tri {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
            let c = (tri[0] + tri[1] + tri[2]) / 3.0;
            clo = clo.min(c);
            chi = chi.max(c);
        }
        // Pad so rounding can never prune a box a triangle test would hit.
        let pad = DVec3::splat(1e-9 + 1e-9 * (hi - lo).max_element());
        self.nodes[node].lo = lo - pad;
        self.nodes[node].hi = hi + pad;
        if end - start <= 4 {
            self.nodes[node].first = start as u32;
            self.nodes[node].count = (end - start) as u32;
            return;
        }
        let ext = chi - clo;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        let tris = &self.tris;
        let centre = |t: u32| {
            let tri = &tris[t as usize];
            (tri[0] + tri[1] + tri[2])[axis]
        };
        self.order[start..end].sort_by(|&a, &b| centre(a).total_cmp(&centre(b)).then(a.cmp(&b)));
        let mid = (start + end) / 2;
        let left = self.nodes.len();
        for _ in 0..2 {
            self.nodes.push(BvhNode {
                lo: DVec3::ZERO,
                hi: DVec3::ZERO,
                first: 0,
                count: 0,
            });
        }
        self.nodes[node].first = left as u32;
        self.split(left, start, mid);
        self.split(left + 1, mid, end);
    }

    /// Whether the segment `from → to` hits a triangle other than `skip`, with the hit parameter
    /// in `(T_MIN, 1)`.
    pub fn occluded(&self, from: DVec3, to: DVec3, skip: [u32; 2]) -> bool {
        let d = to - from;
        let inv = DVec3::ONE / d;
        let mut stack = [0u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !slab(node.lo, node.hi, from, inv) {
                continue;
            }
            if node.count > 0 {
                for &t in &self.order[node.first as usize..(node.first + node.count) as usize] {
                    if skip.contains(&t) {
                        continue;
                    }
                    if segment_hits(&self.tris[t as usize], from, d) {
                        return true;
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.first;
                stack[sp + 1] = node.first + 1;
                sp += 2;
            }
        }
        false
    }
}

fn slab(lo: DVec3, hi: DVec3, o: DVec3, inv: DVec3) -> bool {
    let t0 = (lo - o) * inv;
    let t1 = (hi - o) * inv;
    let tmin = t0.min(t1);
    let tmax = t0.max(t1);
    // NaN (0·∞ on an axis-parallel segment touching a face) must not prune: treat as "maybe".
    let enter = [tmin.x, tmin.y, tmin.z]
        .iter()
        .fold(0.0f64, |a, &b| if b > a { b } else { a });
    let exit = [tmax.x, tmax.y, tmax.z]
        .iter()
        .fold(1.0f64, |a, &b| if b < a { b } else { a });
    enter <= exit
}

/// Smallest segment parameter that counts as a hit (the start lies on the surface).
pub const T_MIN: f64 = 1e-4;

/// Möller–Trumbore: does the segment `o + t·d`, `t ∈ (T_MIN, 1)`, cross the triangle?
pub fn segment_hits(tri: &[DVec3; 3], o: DVec3, d: DVec3) -> bool {
    let e1 = tri[1] - tri[0];
    let e2 = tri[2] - tri[0];
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-18 {
        return false;
    }
    let inv = 1.0 / det;
    let s = o - tri[0];
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = e2.dot(q) * inv;
    t > T_MIN && t < 1.0
}

/// Whether edge `e` is a contour edge seen from `camera` (no occlusion): the same rule and the
/// same f32 arithmetic as `grab_core::model::raster::is_contour_edge`.
pub fn is_contour(part: &PartData, e: &EdgeRec, camera: Vec3) -> bool {
    if e.faces[1] == u32::MAX {
        return true;
    }
    let front = |f: u32| {
        let [a, b, c] = part.faces[f as usize].map(|v| part.vertices[v as usize]);
        (b - a).cross(c - a).dot(camera - a) > 0.0
    };
    let (f0, f1) = (front(e.faces[0]), front(e.faces[1]));
    if f0 != f1 {
        return true;
    }
    f0 && part.labels[e.faces[0] as usize] != part.labels[e.faces[1] as usize]
}

/// Whether an edge's midpoint is hidden from `camera` by the rest of the mesh.
pub fn is_occluded(part: &PartData, bvh: &Bvh, e: &EdgeRec, camera: Vec3) -> bool {
    let m = 0.5
        * (part.vertices[e.vertices[0] as usize].as_dvec3()
            + part.vertices[e.vertices[1] as usize].as_dvec3());
    bvh.occluded(m, camera.as_dvec3(), e.faces)
}

/// Chain edges (pairs of mesh vertices) so that consecutive edges share a vertex, and list each
/// vertex once in order of first use.
pub fn chain_edges(edges: &[[u32; 2]]) -> CellList {
    let mut at: HashMap<u32, Vec<usize>> = HashMap::new();
    for (i, e) in edges.iter().enumerate() {
        at.entry(e[0]).or_default().push(i);
        at.entry(e[1]).or_default().push(i);
    }
    let mut used = vec![false; edges.len()];
    let mut local: HashMap<u32, u16> = HashMap::new();
    let mut out = CellList::default();
    let mut index = |v: u32, out: &mut CellList| -> u16 {
        *local.entry(v).or_insert_with(|| {
            out.vertices.push(v as u16);
            (out.vertices.len() - 1) as u16
        })
    };
    // Start chains at vertices of odd degree first, so open chains are walked from an end.
    let degree = |v: u32, used: &[bool]| at[&v].iter().filter(|&&i| !used[i]).count();
    let mut starts: Vec<usize> = (0..edges.len()).collect();
    starts.sort_by_key(|&i| (degree(edges[i][0], &used) % 2 == 0, i));
    for s in starts {
        if used[s] {
            continue;
        }
        let e = edges[s];
        let (mut from, mut to) = (e[0], e[1]);
        if degree(from, &used) % 2 == 0 && degree(to, &used) % 2 == 1 {
            std::mem::swap(&mut from, &mut to);
        }
        let mut cur = s;
        loop {
            used[cur] = true;
            let a = index(from, &mut out);
            let b = index(to, &mut out);
            out.edges.push((a, b));
            let next = at[&to].iter().copied().find(|&i| !used[i]);
            match next {
                Some(n) => {
                    let ne = edges[n];
                    from = to;
                    to = if ne[0] == from { ne[1] } else { ne[0] };
                    cur = n;
                }
                None => break,
            }
        }
    }
    out
}

/// The view table for the options and a table centre.
pub fn view_table(opts: &BuildOptions, centre: Vec3) -> Result<ViewTable, String> {
    if !(opts.near.is_finite() && opts.far.is_finite() && opts.near > 0.0 && opts.far > opts.near) {
        return Err(format!("bad distance range {}..{} m", opts.near, opts.far));
    }
    let k = opts.shells.max(1) as usize;
    let ratio = (opts.far / opts.near) as f64;
    let at = |x: f64| (opts.near as f64 * ratio.powf(x / k as f64)) as f32;
    let limits: Vec<f32> = (1..k).map(|i| at(i as f64)).collect();
    let distances: Vec<f32> = (0..k).map(|i| at(i as f64 + 0.5)).collect();
    ViewTable::new(centre, opts.bins, &limits, &distances).map_err(|e| e.to_string())
}

/// Compute every cell's contour edges (occlusion-aware if asked).
pub fn build_cells(part: &mut PartData, table: &ViewTable, occlusion: bool) {
    let bvh = occlusion.then(|| Bvh::new(part));
    let mut cells = Vec::with_capacity(table.cell_count());
    for cell in 0..table.cell_count() {
        let cam = table.cell_camera(cell);
        let chosen: Vec<[u32; 2]> = part
            .edges
            .iter()
            .filter(|e| is_contour(part, e, cam))
            .filter(|e| bvh.as_ref().is_none_or(|b| !is_occluded(part, b, e, cam)))
            .map(|e| e.vertices)
            .collect();
        cells.push(chain_edges(&chosen));
    }
    part.cells = cells;
}

/// The symmetric proxy's profile.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// A point on the axis (the height origin).
    pub origin: Vec3,
    /// The up axis.
    pub up: Vec3,
    /// Rings `(height, radius)` bottom to top.
    pub rings: Vec<(f32, f32)>,
    /// Which faces were sampled.
    pub source: String,
}

/// Derive the profile of the proxy; `label` restricts the sampled faces.
pub fn symmetric_profile(
    part: &PartData,
    up: Vec3,
    label: Option<(u16, String)>,
) -> Result<Profile, String> {
    let up = up.normalize();
    let e1 = up.any_orthonormal_vector();
    let e2 = up.cross(e1);
    let (hb, ab) = (40usize, 48usize);
    let selected = |l: u16| label.as_ref().is_none_or(|(want, _)| *want == l);
    // Sample densely enough that every height bin and sector of a wall gets samples.
    let (mut vlo, mut vhi) = (Vec3::MAX, Vec3::MIN);
    for (f, _) in part
        .faces
        .iter()
        .zip(&part.labels)
        .filter(|(_, &l)| selected(l))
    {
        for &i in f {
            vlo = vlo.min(part.vertices[i as usize]);
            vhi = vhi.max(part.vertices[i as usize]);
        }
    }
    let size = (vhi - vlo).max(Vec3::ZERO);
    let step = ((size.dot(up).abs() / hb as f32)
        .min(size.max_element() * std::f32::consts::PI / ab as f32)
        / 1.5)
        .max(1e-6);
    let mut pts: Vec<(f32, f32, f32)> = Vec::new();
    for (f, &l) in part.faces.iter().zip(&part.labels) {
        if !selected(l) {
            continue;
        }
        let [a, b, c] = f.map(|i| part.vertices[i as usize]);
        let longest = (b - a).length().max((c - b).length()).max((a - c).length());
        let n = ((longest / step).ceil() as usize).clamp(1, 64);
        for i in 0..=n {
            for j in 0..=n - i {
                let p = a + (b - a) * (i as f32 / n as f32) + (c - a) * (j as f32 / n as f32);
                pts.push((p.dot(e1), p.dot(e2), p.dot(up)));
            }
        }
    }
    if pts.len() < 3 {
        return Err("no faces to derive the symmetric proxy from".into());
    }
    let (hmin, hmax) = pts.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p.2), hi.max(p.2))
    });
    if hmax - hmin <= 1e-6 {
        return Err("the mesh is flat along its up axis: no symmetric proxy".into());
    }
    let median = |mut v: Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let mut cx = median(pts.iter().map(|p| p.0).collect());
    let mut cy = median(pts.iter().map(|p| p.1).collect());
    let hbin = |h: f32| (((h - hmin) / (hmax - hmin) * hb as f32) as usize).min(hb - 1);
    // Per height bin and angular sector: the outermost sample about (cx, cy).
    let outermost = |cx: f32, cy: f32| -> Vec<Vec<Option<(f32, f32, f32)>>> {
        let mut best: Vec<Vec<Option<(f32, f32, f32)>>> = vec![vec![None; ab]; hb];
        for p in &pts {
            let (dx, dy) = (p.0 - cx, p.1 - cy);
            let r = (dx * dx + dy * dy).sqrt();
            let a = ((dy.atan2(dx) / std::f32::consts::TAU + 0.5) * ab as f32) as usize % ab;
            let cell = &mut best[hbin(p.2)][a];
            if cell.is_none_or(|c| r > c.0) {
                *cell = Some((r, p.0, p.1));
            }
        }
        best
    };
    let profile = |cx: f32, cy: f32| -> Vec<f32> {
        let best = outermost(cx, cy);
        let mut r: Vec<f32> = best
            .iter()
            .map(|row| {
                let v: Vec<f32> = row.iter().flatten().map(|c| c.0).collect();
                if v.is_empty() {
                    -1.0
                } else {
                    median(v)
                }
            })
            .collect();
        // Fill empty height bins from the nearest filled one.
        for i in 0..hb {
            if r[i] < 0.0 {
                let near = (1..hb).find_map(|d| {
                    [i.checked_sub(d), Some(i + d)]
                        .into_iter()
                        .flatten()
                        .find(|&j| j < hb && r[j] >= 0.0)
                });
                r[i] = near.map(|j| r[j]).unwrap_or(0.0);
            }
        }
        r
    };
    // Re-centre by a least-squares circle fit (Kåsa) to the outermost samples of the sectors
    // that agree with their height's median radius; a handle's sectors stick out and drop.
    for tol in [0.3f32, 0.15, 0.08, 0.04, 0.04] {
        let r = profile(cx, cy);
        let best = outermost(cx, cy);
        let mut m = [[0f64; 3]; 3];
        let mut v = [0f64; 3];
        for (h, row) in best.iter().enumerate() {
            for &(rr, x, y) in row.iter().flatten() {
                if (rr - r[h]).abs() > tol * r[h] + 1e-5 {
                    continue;
                }
                let (x, y) = (x as f64, y as f64);
                let row = [x, y, 1.0];
                let rhs = -(x * x + y * y);
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] += row[i] * row[j];
                    }
                    v[i] += row[i] * rhs;
                }
            }
        }
        let det3 = |m: &[[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det3(&m);
        if d.is_nan() || d.abs() <= 1e-30 {
            break;
        }
        let solve = |k: usize| {
            let mut mk = m;
            for i in 0..3 {
                mk[i][k] = v[i];
            }
            det3(&mk) / d
        };
        let (a, b) = (solve(0), solve(1));
        if !(a.is_finite() && b.is_finite()) {
            break;
        }
        cx = (-a / 2.0) as f32;
        cy = (-b / 2.0) as f32;
    }
    let r = profile(cx, cy);
    let dh = (hmax - hmin) / hb as f32;
    let mut rings = vec![(0.0, r[0])];
    for (i, &ri) in r.iter().enumerate() {
        rings.push(((i as f32 + 0.5) * dh, ri));
    }
    rings.push((hmax - hmin, r[hb - 1]));
    // Keep only the rings that matter: extend a straight piece while every skipped ring stays
    // within the tolerance of it.
    let tol = 3e-4f32.max(0.004 * r.iter().fold(0f32, |a, &b| a.max(b)));
    let mut kept = vec![rings[0]];
    let mut i = 0;
    while i < rings.len() - 1 {
        let mut j = i + 1;
        while j + 1 < rings.len() {
            let (h0, r0) = rings[i];
            let (h1, r1) = rings[j + 1];
            let ok = rings[i + 1..=j].iter().all(|&(h, rr)| {
                let t = (h - h0) / (h1 - h0);
                (r0 + t * (r1 - r0) - rr).abs() <= tol
            });
            if !ok {
                break;
            }
            j += 1;
        }
        kept.push(rings[j]);
        i = j;
    }
    Ok(Profile {
        origin: e1 * cx + e2 * cy + up * hmin,
        up,
        rings: kept,
        source: label
            .map(|(_, n)| format!("label {n:?}"))
            .unwrap_or_else(|| "all faces".into()),
    })
}

/// The proxy mesh of a profile (32 sectors, closed); side faces get `side_label`, caps `cap_label`.
pub fn proxy_mesh(p: &Profile, side_label: u16, cap_label: u16) -> Mesh {
    let segments = 32;
    // Split long pieces into bands of at most 1/8 of the height: the rasterizer uses one point
    // per contour edge, so a single tall band would give one point per side.
    let height = p.rings.last().map(|r| r.0).unwrap_or(0.0) - p.rings[0].0;
    let band = (height / 8.0).max(1e-6);
    let mut rings: Vec<(f32, f32)> = vec![(p.rings[0].1, p.rings[0].0)];
    for w in p.rings.windows(2) {
        let ((h0, r0), (h1, r1)) = (w[0], w[1]);
        let n = (((h1 - h0) / band).ceil() as usize).clamp(1, 64);
        for k in 1..=n {
            let t = k as f32 / n as f32;
            rings.push((r0 + t * (r1 - r0), h0 + t * (h1 - h0)));
        }
    }
    let mut m = Mesh::lathe(&rings, segments);
    let e1 = p.up.any_orthonormal_vector();
    let e2 = p.up.cross(e1);
    for v in m.vertices.iter_mut() {
        *v = p.origin + e1 * v.x + e2 * v.y + p.up * v.z;
    }
    let side = (rings.len() - 1) * 2 * segments;
    m.labels = (0..m.faces.len())
        .map(|i| if i < side { side_label } else { cap_label })
        .collect();
    m
}

/// A cell vertex list's length in the blob: padded to a multiple of [`BLOCK`].
fn padded(n: usize) -> usize {
    n.next_multiple_of(BLOCK)
}

/// The blob bytes for two parts sharing a table and labels.
pub fn write_blob(
    up: Vec3,
    table: &ViewTable,
    labels: &[String],
    parts: [&PartData; 2],
) -> Result<Vec<u8>, String> {
    let names: Vec<String> = labels
        .iter()
        .map(|n| {
            if n.is_empty() {
                "unnamed".to_string()
            } else {
                n.replace('\n', " ")
            }
        })
        .collect();
    let label_text = names.join("\n");
    let cells = table.cell_count();
    let mut headers = [PartHeader::default(); 2];
    let mut end = HEADER_LEN + label_text.len();
    for (h, p) in headers.iter_mut().zip(parts) {
        if p.cells.len() != cells {
            return Err("internal: cell lists do not match the table".into());
        }
        if p.vertices.len() > MAX_VERTICES
            || p.faces.len() > MAX_VERTICES
            || p.edges.len() > 3 * MAX_VERTICES
        {
            return Err(format!(
                "too many vertices/faces/edges for a model ({} / {} / {}; at most {MAX_VERTICES} vertices and faces)",
                p.vertices.len(),
                p.faces.len(),
                p.edges.len()
            ));
        }
        let hdr = PartHeader {
            vertex_count: p.vertices.len() as u32,
            face_count: p.faces.len() as u32,
            edge_count: p.edges.len() as u32,
            cell_vertex_total: p
                .cells
                .iter()
                .map(|c| padded(c.vertices.len()) as u32)
                .sum(),
            cell_edge_total: p.cells.iter().map(|c| c.edges.len() as u32).sum(),
            max_cell_vertices: p
                .cells
                .iter()
                .map(|c| padded(c.vertices.len()) as u32)
                .max()
                .unwrap_or(0),
            max_cell_edges: p
                .cells
                .iter()
                .map(|c| c.edges.len() as u32)
                .max()
                .unwrap_or(0),
            non_manifold_edges: p.non_manifold as u32,
            ..PartHeader::default()
        };
        let (laid, e) = hdr.lay_out(end, cells);
        *h = laid;
        end = e;
    }
    let mut b = vec![0u8; end];
    let put = |b: &mut Vec<u8>, o: usize, v: u32| b[o..o + 4].copy_from_slice(&v.to_le_bytes());
    let putf = |b: &mut Vec<u8>, o: usize, v: f32| b[o..o + 4].copy_from_slice(&v.to_le_bytes());
    b[..8].copy_from_slice(&MAGIC);
    put(&mut b, 8, VERSION);
    put(&mut b, 16, end as u32);
    put(&mut b, 20, names.len() as u32);
    for i in 0..3 {
        putf(&mut b, 24 + 4 * i, up.normalize()[i]);
        putf(&mut b, 36 + 4 * i, table.centre()[i]);
    }
    put(&mut b, 48, table.bins());
    put(&mut b, 52, table.shells());
    for (i, &l) in table.limits().iter().enumerate() {
        putf(&mut b, 56 + 4 * i, l);
    }
    for (i, &d) in table.distances().iter().enumerate() {
        putf(&mut b, 88 + 4 * i, d);
    }
    put(&mut b, 120, HEADER_LEN as u32);
    put(&mut b, 124, label_text.len() as u32);
    b[HEADER_LEN..HEADER_LEN + label_text.len()].copy_from_slice(label_text.as_bytes());
    for (pi, (h, p)) in headers.iter().zip(parts).enumerate() {
        for (i, f) in h.to_fields().iter().enumerate() {
            put(&mut b, PARTS_OFFSET + 4 * (PART_FIELDS * pi + i), *f);
        }
        let u16at =
            |b: &mut Vec<u8>, o: usize, v: u16| b[o..o + 2].copy_from_slice(&v.to_le_bytes());
        for (i, v) in p.vertices.iter().enumerate() {
            for k in 0..3 {
                putf(&mut b, h.vertices_off as usize + 12 * i + 4 * k, v[k]);
            }
        }
        for (i, f) in p.faces.iter().enumerate() {
            let o = h.faces_off as usize + 8 * i;
            for k in 0..3 {
                u16at(&mut b, o + 2 * k, f[k] as u16);
            }
            u16at(&mut b, o + 6, p.labels[i]);
        }
        let face16 = |f: u32| if f == u32::MAX { NO_FACE } else { f as u16 };
        for (i, e) in p.edges.iter().enumerate() {
            let o = h.edges_off as usize + 8 * i;
            u16at(&mut b, o, e.vertices[0] as u16);
            u16at(&mut b, o + 2, e.vertices[1] as u16);
            u16at(&mut b, o + 4, face16(e.faces[0]));
            u16at(&mut b, o + 6, face16(e.faces[1]));
        }
        let (mut pv, mut pe) = (0usize, 0usize);
        for (c, cl) in p.cells.iter().enumerate() {
            // The list padded with copies of its last vertex, and its coordinates in blocks of
            // BLOCK vertices (xs, ys, zs).
            let n = padded(cl.vertices.len());
            let list = (0..n).map(|i| cl.vertices[i.min(cl.vertices.len() - 1)]);
            for (i, v) in list.enumerate() {
                u16at(&mut b, h.cell_vertices_off as usize + 2 * (pv + i), v);
                let (blk, lane) = ((pv + i) / BLOCK, (pv + i) % BLOCK);
                let at = h.cell_blocks_off as usize + 48 * blk + 4 * lane;
                for k in 0..3 {
                    putf(&mut b, at + 16 * k, p.vertices[v as usize][k]);
                }
            }
            for (i, &(x, y)) in cl.edges.iter().enumerate() {
                let o = h.cell_edges_off as usize + 4 * (pe + i);
                u16at(&mut b, o, x);
                u16at(&mut b, o + 2, y);
            }
            pv += n;
            pe += cl.edges.len();
            put(&mut b, h.cells_off as usize + 8 * (c + 1), pv as u32);
            put(&mut b, h.cells_off as usize + 8 * (c + 1) + 4, pe as u32);
        }
    }
    let crc = crc32(&b[16..]);
    put(&mut b, 12, crc);
    Ok(b)
}

/// A built model: the blob and a JSON account of the build.
pub struct Built {
    /// The blob.
    pub blob: Vec<u8>,
    /// The full part.
    pub full: PartData,
    /// The proxy part.
    pub proxy: PartData,
    /// The proxy's profile.
    pub profile: Profile,
    /// The table.
    pub table: ViewTable,
    /// Build summary.
    pub report: Value,
}

/// Build a model blob from a mesh.
pub fn build_model(mesh: &Mesh, opts: &BuildOptions) -> Result<Built, String> {
    let t0 = Instant::now();
    if !(opts.up.is_finite() && opts.up.length() > 0.5) {
        return Err("up axis must be a unit vector".into());
    }
    let (mut full, stats) = weld(mesh)?;
    let mut labels: Vec<String> = mesh.label_names.clone();
    let max_label = full.labels.iter().copied().max().unwrap_or(0) as usize;
    while labels.len() <= max_label {
        labels.push(if labels.is_empty() {
            "default".into()
        } else {
            format!("label{}", labels.len())
        });
    }
    let proxy_label = match &opts.proxy_label {
        Some(name) => Some((
            labels
                .iter()
                .position(|l| l == name)
                .ok_or_else(|| format!("no label {name:?} in the mesh (labels: {labels:?})"))?
                as u16,
            name.clone(),
        )),
        None => labels
            .iter()
            .position(|l| l.eq_ignore_ascii_case("body"))
            .filter(|_| labels.len() > 1)
            .map(|i| (i as u16, labels[i].clone())),
    };
    let profile = symmetric_profile(&full, opts.up, proxy_label)?;
    if labels.len() + 2 > u16::MAX as usize {
        return Err("too many labels".into());
    }
    let side = labels.len() as u16;
    labels.push("proxy side".into());
    labels.push("proxy cap".into());
    let (mut proxy, _) = weld(&proxy_mesh(&profile, side, side + 1))?;
    let (lo, hi) = full
        .vertices
        .iter()
        .fold((Vec3::MAX, Vec3::MIN), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
    let table = view_table(opts, 0.5 * (lo + hi))?;
    let t_weld = t0.elapsed();
    build_cells(&mut full, &table, opts.occlusion);
    let t_full = t0.elapsed();
    build_cells(&mut proxy, &table, opts.occlusion);
    let blob = write_blob(opts.up, &table, &labels, [&full, &proxy])?;
    let total = t0.elapsed();
    let boundary = full.edges.iter().filter(|e| e.faces[1] == u32::MAX).count();
    let cell_stats = |p: &PartData| {
        let n: Vec<usize> = p.cells.iter().map(|c| c.edges.len()).collect();
        let v: usize = p.cells.iter().map(|c| c.vertices.len()).sum();
        let e: usize = n.iter().sum();
        json!({
            "mean_edges": e as f64 / n.len().max(1) as f64,
            "max_edges": n.iter().max(),
            "max_vertices": p.cells.iter().map(|c| c.vertices.len()).max(),
            "projected_vertices_per_edge": v as f64 / e.max(1) as f64,
        })
    };
    let report = json!({
        "input": {"vertices": stats.input_vertices, "faces": stats.input_faces},
        "vertices": full.vertices.len(),
        "faces": full.faces.len(),
        "edges": full.edges.len(),
        "welded_away": stats.input_vertices - full.vertices.len() - stats.unused_vertices,
        "unused_vertices": stats.unused_vertices,
        "degenerate_faces": stats.degenerate_faces,
        "boundary_edges": boundary,
        "non_manifold_edges": full.non_manifold,
        "labels": labels,
        "table": {"cells": table.cell_count(), "bins": table.bins(), "shells": table.shells(),
                  "shell_limits_m": table.limits(), "shell_distances_m": table.distances(),
                  "occlusion": opts.occlusion},
        "full_cells": cell_stats(&full),
        "proxy": {"source": profile.source, "rings": profile.rings.len(),
                  "vertices": proxy.vertices.len(), "faces": proxy.faces.len(),
                  "radius_m": profile.rings.iter().map(|r| r.1).fold(0f32, f32::max),
                  "height_m": profile.rings.last().map(|r| r.0),
                  "cells": cell_stats(&proxy)},
        "bytes": blob.len(),
        "build_ms": {"weld_and_proxy": t_weld.as_secs_f64() * 1e3,
                     "full_table": (t_full - t_weld).as_secs_f64() * 1e3,
                     "total": total.as_secs_f64() * 1e3},
    });
    Ok(Built {
        blob,
        full,
        proxy,
        profile,
        table,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welding_joins_duplicated_corners_and_drops_degenerate_faces() {
        // Two triangles of a square with duplicated corners, plus a degenerate sliver.
        let mesh = Mesh {
            vertices: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 1e-9),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.5, 0.5, 0.0),
            ],
            faces: vec![[0, 1, 2], [3, 4, 5], [0, 2, 6], [0, 0, 1]],
            labels: vec![],
            label_names: vec![],
        };
        let (p, s) = weld(&mesh).unwrap();
        assert_eq!(p.vertices.len(), 4);
        assert_eq!(s.degenerate_faces, 2);
        assert_eq!(p.faces.len(), 2);
        assert_eq!(p.edges.len(), 5);
        let shared = p.edges.iter().filter(|e| e.faces[1] != u32::MAX).count();
        assert_eq!(shared, 1, "the diagonal is shared after welding");
        assert_eq!(p.non_manifold, 0);
    }

    #[test]
    fn non_manifold_edges_are_counted() {
        let mesh = Mesh {
            vertices: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, -Vec3::Y],
            faces: vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
            ..Mesh::default()
        };
        let (p, _) = weld(&mesh).unwrap();
        assert_eq!(p.non_manifold, 1);
    }

    #[test]
    fn chains_reuse_vertices() {
        // A closed square loop and an open path, shuffled.
        let edges = [[1, 2], [10, 11], [0, 1], [3, 0], [2, 3], [11, 12]];
        let c = chain_edges(&edges);
        assert_eq!(c.edges.len(), 6);
        assert_eq!(c.vertices.len(), 7, "each vertex listed once");
        for w in c.edges.windows(2) {
            let shares = w[0].1 == w[1].0;
            let new_chain = !shares;
            assert!(shares || new_chain);
        }
        let mut back: Vec<[u32; 2]> = c
            .edges
            .iter()
            .map(|&(a, b)| {
                let (a, b) = (c.vertices[a as usize] as u32, c.vertices[b as usize] as u32);
                [a.min(b), a.max(b)]
            })
            .collect();
        back.sort();
        let mut want: Vec<[u32; 2]> = edges
            .iter()
            .map(|e| [e[0].min(e[1]), e[0].max(e[1])])
            .collect();
        want.sort();
        assert_eq!(back, want);
        // Two chains: 6 edges need only 7 projected vertices instead of 12.
        let breaks = c.edges.windows(2).filter(|w| w[0].1 != w[1].0).count();
        assert_eq!(breaks, 1);
    }

    #[test]
    fn the_mug_proxy_drops_the_handle() {
        let mug = grab_hal_mock::mug::mug();
        let (p, _) = weld(&mug).unwrap();
        for label in [None, Some((0u16, "body".to_string()))] {
            let prof = symmetric_profile(&p, Vec3::Z, label).unwrap();
            let rmax = prof.rings.iter().map(|r| r.1).fold(0f32, f32::max);
            // The polygon's circumradius is 37.5 mm; its sectors' outermost samples lie between
            // the apothem and the circumradius.
            assert!(rmax > 0.0365 && rmax < 0.0376, "radius {rmax}: {prof:?}");
            assert!(
                prof.origin.truncate().length() < 1e-3,
                "axis {:?}",
                prof.origin
            );
            let h = prof.rings.last().unwrap().0;
            assert!((h - 0.095).abs() < 1e-4);
            assert!(prof.rings.len() <= 6, "{:?}", prof.rings);
        }
    }

    #[test]
    fn up_axis_names() {
        assert_eq!(parse_up_axis("-y").unwrap(), -Vec3::Y);
        assert!(parse_up_axis("w").is_err());
    }
}
