//! Contour rasterization (paper III.A): pose + camera → contour points for the response kernels.
//!
//! 1. The camera's position in the model frame picks a cell of the view table.
//! 2. The cell's vertices are projected four at a time with glam's `Vec4` — the SIMD path: SSE2
//!    `__m128` on x86/x86_64 (NEON on aarch64); glam falls back to scalar code where the target
//!    has no SIMD (i586), with the same arithmetic order, so results agree. The blob stores each
//!    cell's coordinates in blocks of four (`xs, ys, zs`), so a block is three loads: no index
//!    decoding, no per-vertex gathers.
//! 3. Each contour edge takes its two projected vertices (shared with its neighbours in the
//!    list, so every vertex is projected once) and emits its midpoint with the contour normal
//!    `(−dy, dx)/|d|` — one square root, no trigonometry — again four edges per `Vec4`, one
//!    division per four edges. Midpoints outside the image, and edges behind the camera, are
//!    skipped.
//!
//! ```
//! use grab_core::model::raster::Rasterizer;
//! // Scratch for up to 1024 vertices per cell; reuse it across frames (no allocation).
//! let r = Rasterizer::<1024>::new();
//! assert_eq!(r.projected_count(), 0);
//! ```

use glam::{Vec2, Vec3, Vec4};

use super::blob::{MeshPart, NO_FACE};
use super::table::{TableError, ViewTable};
use crate::geometry::{Intrinsics, Pose, StereoRig};
use crate::vision::contour::{ContourPoint, NORMAL_SCALE};

/// Why a rasterization failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RasterError {
    /// The pose is not finite.
    BadPose(TableError),
    /// The cell's vertex list is longer than the rasterizer's capacity.
    CellTooLarge {
        /// Vertices in the cell.
        vertices: usize,
        /// Capacity (`V`).
        capacity: usize,
    },
    /// The part has no cell list for this table.
    TableMismatch,
}

impl core::fmt::Display for RasterError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            RasterError::BadPose(e) => write!(f, "cannot rasterize: {e}"),
            RasterError::CellTooLarge { vertices, capacity } => write!(
                f,
                "a view cell has {vertices} contour vertices, the rasterizer holds {capacity}"
            ),
            RasterError::TableMismatch => f.write_str("model part and view table disagree"),
        }
    }
}

/// What one rasterization produced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RasterCount {
    /// Points written to the output.
    pub written: usize,
    /// Edges skipped: midpoint outside the image, behind the camera or of zero projected length.
    pub skipped: usize,
    /// Points that did not fit into the output.
    pub dropped: usize,
    /// The view-table cell used.
    pub cell: usize,
}

/// Reusable scratch for the projected vertices of one cell (`V` = capacity).
#[derive(Clone, Debug)]
pub struct Rasterizer<const V: usize> {
    px: [f32; V],
    py: [f32; V],
    projected: usize,
}

impl<const V: usize> Default for Rasterizer<V> {
    fn default() -> Self {
        Self::new()
    }
}

/// `1.5·2²³`: adding it to a float of magnitude below 2²² leaves the rounded integer in the
/// low mantissa bits.
const MAGIC: f32 = 12_582_912.0;

/// Round four lanes to the nearest integer (ties to even) without per-lane conversion checks:
/// Rust's saturating `as i32` costs a NaN and range test per lane, this is one add per `Vec4`
/// and a bit reinterpretation. Valid for |v| < 2²² — image coordinates and normals; lanes
/// outside that range (NaN, far off-image) are masked out by the caller.
#[inline(always)]
fn round_lanes(v: Vec4) -> [i32; 4] {
    (v + Vec4::splat(MAGIC))
        .to_array()
        .map(|f| (f.to_bits() as i32).wrapping_sub(0x4B40_0000))
}

/// The camera's position in the model frame for a `model_in_camera` pose (`camera_from_model`).
#[inline]
pub fn camera_in_model(model_in_camera: &Pose) -> Vec3 {
    -(model_in_camera.rotation.transpose() * model_in_camera.translation)
}

impl<const V: usize> Rasterizer<V> {
    /// Empty scratch.
    pub const fn new() -> Self {
        Rasterizer {
            px: [0.0; V],
            py: [0.0; V],
            projected: 0,
        }
    }

    /// How many vertices the last call projected.
    pub fn projected_count(&self) -> usize {
        self.projected
    }

    /// Projected vertex `i` of the last call's cell (`None` behind the camera or past the end).
    pub fn projected(&self, i: usize) -> Option<Vec2> {
        if i >= self.projected || !self.px[i].is_finite() {
            return None;
        }
        Some(Vec2::new(self.px[i], self.py[i]))
    }

    /// Rasterize `part` seen by a camera with intrinsics `k` at pose `model_in_camera`
    /// (`camera_from_model`) into `out`; returns the counts. Never allocates.
    pub fn rasterize(
        &mut self,
        part: &MeshPart<'_>,
        table: &ViewTable,
        model_in_camera: &Pose,
        k: &Intrinsics,
        out: &mut [ContourPoint],
    ) -> Result<RasterCount, RasterError> {
        if part.cell_count() != table.cell_count() {
            return Err(RasterError::TableMismatch);
        }
        let cell_index = table
            .cell_of(camera_in_model(model_in_camera))
            .map_err(RasterError::BadPose)?;
        let cell = part.cell(cell_index);
        let n = cell.vertex_count();
        if n > V {
            return Err(RasterError::CellTooLarge {
                vertices: n,
                capacity: V,
            });
        }
        self.project(&cell, model_in_camera, k);

        let mut count = RasterCount {
            cell: cell_index,
            ..RasterCount::default()
        };
        let edges = cell.edge_bytes();
        let mut quads = edges.chunks_exact(16);
        for q in &mut quads {
            let q: &[u8; 16] = q.try_into().expect("chunks of 16");
            let pattern = u128::from_le_bytes(*q);
            let a = u16::from_le_bytes([q[0], q[1]]) as usize;
            // A chained quad — edges (a, a+1), (a+1, a+2), (a+2, a+3), (a+3, a+4), what the model
            // builder writes along contour chains — reads its end points with four plain loads.
            // (`a + 4` fits a field, so the pattern arithmetic has no carries.)
            if a + 5 <= V.min(1 << 16) && pattern == RUN + ONES * a as u128 {
                let (px, py) = (&self.px[a..a + 5], &self.py[a..a + 5]);
                let v = |s: &[f32]| Vec4::from_slice(s);
                let ends = [v(&px[..4]), v(&py[..4]), v(&px[1..]), v(&py[1..])];
                emit(ends, 4, k, out, &mut count);
            } else {
                let e = |j: usize| u16::from_le_bytes([q[2 * j], q[2 * j + 1]]) as usize;
                let ends = [(e(0), e(1)), (e(2), e(3)), (e(4), e(5)), (e(6), e(7))];
                emit(self.gather(ends), 4, k, out, &mut count);
            }
        }
        let rest = quads.remainder();
        if !rest.is_empty() {
            // Up to three edges; the unused lanes repeat edge 0 and are not emitted.
            let e = |j: usize| u16::from_le_bytes([rest[2 * j], rest[2 * j + 1]]) as usize;
            let lanes = rest.len() / 4;
            let ends: [(usize, usize); 4] = core::array::from_fn(|l| {
                if l < lanes {
                    (e(2 * l), e(2 * l + 1))
                } else {
                    (e(0), e(1))
                }
            });
            emit(self.gather(ends), lanes, k, out, &mut count);
        }
        Ok(count)
    }

    /// The projected end points `[ax, ay, bx, by]` of four edges given as list positions.
    #[inline(always)]
    fn gather(&self, ends: [(usize, usize); 4]) -> [Vec4; 4] {
        // Positions were validated at load: below the cell's vertex count ≤ V.
        let (px, py) = (&self.px, &self.py);
        [
            Vec4::from_array(ends.map(|(a, _)| px[a])),
            Vec4::from_array(ends.map(|(a, _)| py[a])),
            Vec4::from_array(ends.map(|(_, b)| px[b])),
            Vec4::from_array(ends.map(|(_, b)| py[b])),
        ]
    }

    /// Both cameras of a stereo rig for `model_in_left`; the right pose is
    /// `right_from_left ∘ model_in_left`.
    pub fn rasterize_stereo(
        &mut self,
        part: &MeshPart<'_>,
        table: &ViewTable,
        rig: &StereoRig,
        model_in_left: &Pose,
        left: &mut [ContourPoint],
        right: &mut [ContourPoint],
    ) -> Result<(RasterCount, RasterCount), RasterError> {
        let l = self.rasterize(part, table, model_in_left, &rig.left, left)?;
        let model_in_right = rig.right_from_left.compose(model_in_left);
        let r = self.rasterize(part, table, &model_in_right, &rig.right, right)?;
        Ok((l, r))
    }

    /// Project the cell's vertex blocks into `px`/`py`, four at a time (NaN behind the camera).
    /// The caller checked `vertex_count ≤ V`; the count is a multiple of 4.
    #[inline]
    fn project(&mut self, cell: &super::blob::Cell<'_>, model_in_camera: &Pose, k: &Intrinsics) {
        let r = model_in_camera.rotation;
        let t = model_in_camera.translation;
        let s = Vec4::splat;
        let (c0, c1, c2) = (r.x_axis, r.y_axis, r.z_axis);
        let (fx, fy, cx, cy) = (s(k.fx), s(k.fy), s(k.cx), s(k.cy));
        let near = s(1e-6);
        let nan = s(f32::NAN);
        let one = s(1.0);
        let mut i = 0;
        for [xs, ys, zs] in cell.vertex_blocks() {
            let (Some(pu), Some(pv)) = (self.px.get_mut(i..i + 4), self.py.get_mut(i..i + 4))
            else {
                break;
            };
            let (x, y, z) = (
                Vec4::from_array(xs),
                Vec4::from_array(ys),
                Vec4::from_array(zs),
            );
            // Same operation order as `Pose::transform_point` + `Intrinsics::project`.
            let xc = s(c0.x) * x + s(c1.x) * y + s(c2.x) * z + s(t.x);
            let yc = s(c0.y) * x + s(c1.y) * y + s(c2.y) * z + s(t.y);
            let zc = s(c0.z) * x + s(c1.z) * y + s(c2.z) * z + s(t.z);
            let in_front = zc.cmpgt(near);
            let iz = one / zc;
            pu.copy_from_slice(&Vec4::select(in_front, fx * xc * iz + cx, nan).to_array());
            pv.copy_from_slice(&Vec4::select(in_front, fy * yc * iz + cy, nan).to_array());
            i += 4;
        }
        self.projected = i;
    }
}

/// Four edges `(a, b)` as 16 bytes of a cell's edge list: `(0,1) (1,2) (2,3) (3,4)` …
const RUN: u128 = u128::from_le_bytes([0, 0, 1, 0, 1, 0, 2, 0, 2, 0, 3, 0, 3, 0, 4, 0]);
/// … plus `a` in every 16-bit field gives the chained quad starting at position `a`.
const ONES: u128 = u128::from_le_bytes([1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0]);

/// The contour points of four edges with projected end points `[ax, ay, bx, by]` (the first
/// `lanes` count): midpoints, bounds test, normals and quantization in `Vec4` lanes, then the
/// compaction lane by lane.
#[inline(always)]
fn emit(
    [ax, ay, bx, by]: [Vec4; 4],
    lanes: usize,
    k: &Intrinsics,
    out: &mut [ContourPoint],
    count: &mut RasterCount,
) {
    let s = Vec4::splat;
    let (xmax, ymax) = (s(k.width as f32 - 0.5), s(k.height as f32 - 0.5));
    let mx = s(0.5) * (ax + bx);
    let my = s(0.5) * (ay + by);
    let (dx, dy) = (bx - ax, by - ay);
    let l2 = dx * dx + dy * dy;
    // NaN (behind the camera) fails every comparison: skipped.
    let ok = mx.cmpge(s(-0.5))
        & my.cmpge(s(-0.5))
        & mx.cmplt(xmax)
        & my.cmplt(ymax)
        & l2.cmpgt(s(1e-12));
    let inv = s(NORMAL_SCALE as f32) / crate::lanes::sqrt(l2);
    let xs = round_lanes(mx);
    let ys = round_lanes(my);
    let nxs = round_lanes(-dy * inv);
    let nys = round_lanes(dx * inv);
    let mask = ok.bitmask();
    for l in 0..lanes {
        if mask & (1 << l) == 0 {
            count.skipped += 1;
        } else if let Some(slot) = out.get_mut(count.written) {
            *slot = ContourPoint {
                x: xs[l] as i16,
                y: ys[l] as i16,
                nx: nxs[l] as i8,
                ny: nys[l] as i8,
            };
            count.written += 1;
        } else {
            count.dropped += 1;
        }
    }
}

/// Whether mesh edge `edge` is on the contour seen from `camera` (model frame), ignoring
/// occlusion: one adjacent face front-facing and the other back-facing, both faces front-facing
/// with different labels, or an open boundary. The brute-force rule of the paper, used to build
/// and to check the view table.
pub fn is_contour_edge(part: &MeshPart<'_>, edge: usize, camera: Vec3) -> bool {
    let e = part.edge(edge);
    if e.faces[1] == NO_FACE {
        return true;
    }
    let front = |f: u16| {
        let face = part.face(f as usize);
        let [a, b, c] = face.vertices.map(|v| part.vertex(v as usize));
        (b - a).cross(c - a).dot(camera - a) > 0.0
    };
    let (f0, f1) = (front(e.faces[0]), front(e.faces[1]));
    if f0 != f1 {
        return true;
    }
    f0 && part.face(e.faces[0] as usize).label != part.face(e.faces[1] as usize).label
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_rounding_matches_the_contour_point_constructor() {
        for k in -2000..=2000 {
            let c = k as f32 / 2000.0;
            let sn = libm::sqrtf((1.0 - c * c).max(0.0));
            let p = ContourPoint::new(0, 0, c, sn);
            let q = round_lanes(Vec4::new(c, sn, -c, 0.0) * NORMAL_SCALE as f32);
            // Ties round to even here and away from zero in the constructor: at most 1 apart.
            assert!(
                (q[0] - p.nx as i32).abs() <= 1 && (q[1] - p.ny as i32).abs() <= 1,
                "{c}"
            );
            let exact = |v: f32| v * NORMAL_SCALE as f32 - (v * NORMAL_SCALE as f32).round();
            if exact(c).abs() != 0.5 {
                assert_eq!(q[0], p.nx as i32, "{c}");
                assert_eq!(q[2], -(p.nx as i32), "{c}");
            }
        }
    }

    #[test]
    fn lane_rounding_is_nearest_integer() {
        let v = Vec4::new(-3.4, 2.6, 479.49, -0.51);
        assert_eq!(round_lanes(v), [-3, 3, 479, -1]);
        assert_eq!(round_lanes(Vec4::new(0.5, 1.5, -0.5, 2.5)), [0, 2, 0, 2]);
    }

    use crate::crc32::crc32;
    use crate::model::blob::{
        Model, PartHeader, HEADER_LEN, MAGIC, PARTS_OFFSET, PART_FIELDS, VERSION,
    };

    const TETRA: [[f32; 3]; 4] = [
        [0.05, 0.0, 0.0],
        [-0.025, 0.0433, 0.0],
        [-0.025, -0.0433, 0.0],
        [0.0, 0.0, 0.07],
    ];
    // Counter-clockwise seen from outside.
    const FACES: [[u16; 3]; 4] = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    const EDGES: [[u16; 4]; 6] = [
        [0, 1, 0, 1],
        [0, 2, 0, 3],
        [0, 3, 1, 3],
        [1, 2, 0, 2],
        [1, 3, 1, 2],
        [2, 3, 2, 3],
    ];

    /// A hand-written blob: a tetrahedron whose every cell lists all six edges (not a real
    /// contour table — enough to exercise validation and rasterization on every target).
    fn tetra_blob(buf: &mut [u8; 2560]) -> usize {
        let cells = 6;
        let mut end = HEADER_LEN + 1;
        let mut headers = [PartHeader::default(); 2];
        for h in headers.iter_mut() {
            let (laid, e) = PartHeader {
                vertex_count: 4,
                face_count: 4,
                edge_count: 6,
                cell_vertex_total: 4 * cells,
                cell_edge_total: 6 * cells,
                max_cell_vertices: 4,
                max_cell_edges: 6,
                ..PartHeader::default()
            }
            .lay_out(end, cells as usize);
            *h = laid;
            end = e;
        }
        let b = &mut buf[..end];
        b.fill(0);
        let put = |b: &mut [u8], o: usize, v: &[u8]| b[o..o + v.len()].copy_from_slice(v);
        put(b, 0, &MAGIC);
        put(b, 8, &VERSION.to_le_bytes());
        put(b, 16, &(end as u32).to_le_bytes());
        put(b, 20, &1u32.to_le_bytes());
        put(b, 32, &1f32.to_le_bytes()); // up = z
        put(b, 48, &1u32.to_le_bytes()); // bins
        put(b, 52, &1u32.to_le_bytes()); // shells
        put(b, 88, &0.3f32.to_le_bytes()); // distance
        put(b, 120, &(HEADER_LEN as u32).to_le_bytes());
        put(b, 124, &1u32.to_le_bytes());
        put(b, HEADER_LEN, b"a");
        for (pi, h) in headers.iter().enumerate() {
            for (i, f) in h.to_fields().iter().enumerate() {
                put(
                    b,
                    PARTS_OFFSET + 4 * (PART_FIELDS * pi + i),
                    &f.to_le_bytes(),
                );
            }
            for (i, v) in TETRA.iter().enumerate() {
                for k in 0..3 {
                    put(
                        b,
                        h.vertices_off as usize + 12 * i + 4 * k,
                        &v[k].to_le_bytes(),
                    );
                }
            }
            for (i, f) in FACES.iter().enumerate() {
                for k in 0..3 {
                    put(b, h.faces_off as usize + 8 * i + 2 * k, &f[k].to_le_bytes());
                }
            }
            for (i, e) in EDGES.iter().enumerate() {
                for k in 0..4 {
                    put(b, h.edges_off as usize + 8 * i + 2 * k, &e[k].to_le_bytes());
                }
            }
            for c in 0..cells as usize {
                let o = h.cells_off as usize + 8 * (c + 1);
                put(b, o, &(4 * (c as u32 + 1)).to_le_bytes());
                put(b, o + 4, &(6 * (c as u32 + 1)).to_le_bytes());
                for v in 0..4u16 {
                    put(
                        b,
                        h.cell_vertices_off as usize + 2 * (4 * c + v as usize),
                        &v.to_le_bytes(),
                    );
                    // The cell's one vertex block: xs, ys, zs.
                    for k in 0..3 {
                        put(
                            b,
                            h.cell_blocks_off as usize + 48 * c + 16 * k + 4 * v as usize,
                            &TETRA[v as usize][k].to_le_bytes(),
                        );
                    }
                }
                for (i, e) in EDGES.iter().enumerate() {
                    let o = h.cell_edges_off as usize + 4 * (6 * c + i);
                    put(b, o, &e[0].to_le_bytes());
                    put(b, o + 2, &e[1].to_le_bytes());
                }
            }
        }
        let crc = crc32(&b[16..]);
        put(b, 12, &crc.to_le_bytes());
        end
    }

    const K: Intrinsics = Intrinsics {
        width: 640,
        height: 480,
        fx: 543.6,
        fy: 543.6,
        cx: 319.5,
        cy: 239.5,
    };

    #[test]
    fn a_hand_written_blob_rasterizes_like_the_reference_pinhole() {
        let mut buf = [0u8; 2560];
        let n = tetra_blob(&mut buf);
        let model = Model::from_bytes(&buf[..n]).unwrap();
        assert_eq!(model.label_names().next(), Some("a"));
        let mut r = Rasterizer::<8>::new();
        let mut out = [ContourPoint::default(); 8];
        for k in 0..50 {
            let a = k as f32 * 0.13;
            let rot = glam::Mat3::from_rotation_x(-1.9 + 0.01 * k as f32)
                * glam::Mat3::from_rotation_z(a);
            let pose = Pose::new(rot, Vec3::new(0.01 * (k % 5) as f32 - 0.02, 0.0, 0.3));
            let c = r
                .rasterize(model.full(), model.table(), &pose, &K, &mut out)
                .unwrap();
            assert_eq!((c.written, c.skipped), (6, 0));
            for i in 0..4 {
                let want = K
                    .project(pose.transform_point(Vec3::from_array(TETRA[i])))
                    .unwrap();
                let got = r.projected(i).unwrap();
                assert!((got - want).abs().max_element() <= 1e-4, "{got} vs {want}");
            }
            for (p, e) in out[..c.written].iter().zip(EDGES) {
                let (pa, pb) = (
                    r.projected(e[0] as usize).unwrap(),
                    r.projected(e[1] as usize).unwrap(),
                );
                let m = 0.5 * (pa + pb);
                assert!(
                    (p.x as f32 - m.x).abs() <= 0.5 + 1e-3
                        && (p.y as f32 - m.y).abs() <= 0.5 + 1e-3
                );
                // The normal is perpendicular to the projected edge.
                let d = (pb - pa).normalize();
                let dot = (p.nx as f32 * d.x + p.ny as f32 * d.y) / NORMAL_SCALE as f32;
                assert!(dot.abs() < 0.03, "normal not perpendicular: {dot}");
            }
            // A generic view of a tetrahedron has a silhouette of 3 or 4 edges.
            let cam = camera_in_model(&pose);
            let sil = (0..6)
                .filter(|&e| is_contour_edge(model.full(), e, cam))
                .count();
            assert!(sil == 3 || sil == 4, "{sil} silhouette edges");
        }
    }

    #[test]
    fn every_truncation_and_byte_flip_of_the_hand_written_blob_is_rejected() {
        let mut buf = [0u8; 2560];
        let n = tetra_blob(&mut buf);
        for len in 0..n {
            assert!(Model::from_bytes(&buf[..len]).is_err(), "length {len}");
        }
        for pos in (0..n).step_by(7) {
            let mut b = buf;
            b[pos] ^= 0x5A;
            assert!(Model::from_bytes(&b[..n]).is_err(), "byte {pos}");
        }
    }

    #[test]
    fn camera_position_is_the_inverse_translation() {
        let pose = Pose::new(
            glam::Mat3::from_rotation_x(0.7) * glam::Mat3::from_rotation_z(0.3),
            Vec3::new(0.1, -0.05, 0.3),
        );
        let c = camera_in_model(&pose);
        assert!(pose.transform_point(c).length() < 1e-6);
    }
}
