//! The model blob: a versioned little-endian binary read zero-copy from `&[u8]`.
//!
//! On the robot the blob is `include_bytes!`-ed, so nothing may assume alignment: every field is
//! read by byte copies (`from_le_bytes`), which compile to plain unaligned loads. A blob is
//! validated once by [`Model::from_bytes`] — magic, version, length, CRC-32 and every index — so
//! the per-frame readers afterwards never see out-of-range data.
//!
//! Layout (all integers `u32` unless noted, offsets from the start of the blob, sections 4-aligned):
//!
//! | offset | field |
//! |---|---|
//! | 0 | magic `b"GRABMODL"` |
//! | 8 | version ([`VERSION`]) |
//! | 12 | CRC-32 of bytes `16..total_len` |
//! | 16 | `total_len` (must equal the slice length) |
//! | 20 | label count |
//! | 24 | up axis, 3 × f32 (unit, model frame) |
//! | 36 | table centre, 3 × f32 |
//! | 48 | direction bins per cube-face side |
//! | 52 | distance shells |
//! | 56 | shell limits, 8 × f32 (`shells − 1` used) |
//! | 88 | shell distances, 8 × f32 (`shells` used) |
//! | 120 | label names: offset, length (UTF-8, one name per `'\n'`-separated line) |
//! | 128 | part 0 (the full object), [`PART_FIELDS`] × u32 |
//! | 188 | part 1 (the symmetric proxy) |
//! | 248 | sections |
//!
//! A part's fields: vertex, face and edge counts; total cell vertices and cell edges; the largest
//! cell's vertex and edge counts; the offsets of its vertices (3 × f32), faces (3 × u16 vertex,
//! u16 label), edges (u16 v0, v1, face0, face1 with `0xFFFF` = none), cells (`cells + 1` pairs of
//! u32 prefix sums: first cell vertex, first cell edge), cell vertices (u16 vertex index) and cell
//! edges (2 × u16 index into the cell's vertex list); its count of non-manifold edges; and the
//! offset of the cell vertex blocks.
//!
//! **Cell vertex blocks** (version 2): every cell's vertex list is padded to a multiple of 4 with
//! copies of its last vertex, and its coordinates are stored again next to the indices, as blocks
//! of 4 vertices `x0 x1 x2 x3 y0 y1 y2 y3 z0 z1 z2 z3` (f32): the rasterizer projects a cell with
//! three 16-byte loads per 4 vertices, no index decoding. The reader checks that every block
//! holds exactly the indexed vertices.

use glam::Vec3;

use super::table::{TableError, ViewTable, MAX_SHELLS};
use crate::crc32::crc32;

/// The magic bytes.
pub const MAGIC: [u8; 8] = *b"GRABMODL";
/// The blob version this reader understands.
pub const VERSION: u32 = 2;
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 248;
/// Offset of the first part's fields.
pub const PARTS_OFFSET: usize = 128;
/// Number of u32 fields per part.
pub const PART_FIELDS: usize = 15;
/// Most vertices (and faces) a part may have: indices are u16 and `0xFFFF` means "none".
pub const MAX_VERTICES: usize = 0xFFFF;
/// "No face" in an edge record.
pub const NO_FACE: u16 = 0xFFFF;

/// Which part of a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The object as modelled.
    Full = 0,
    /// The rotationally symmetric proxy without the handle (global search).
    Proxy = 1,
}

/// Why a blob was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Fewer bytes than the header or `total_len` needs.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// Not a model blob.
    BadMagic,
    /// A version this reader does not know.
    UnsupportedVersion(u32),
    /// `total_len` differs from the slice length.
    LengthMismatch {
        /// Length in the header.
        header: usize,
        /// Length of the slice.
        got: usize,
    },
    /// The CRC-32 does not match: the blob is corrupted.
    Checksum {
        /// Stored checksum.
        stored: u32,
        /// Checksum of the bytes.
        computed: u32,
    },
    /// The view table description is invalid.
    Table(TableError),
    /// The up axis is not a unit vector.
    BadUp,
    /// A section lies outside the blob or is misaligned.
    BadSection {
        /// Which part.
        part: u8,
    },
    /// A count exceeds what the format can index.
    TooMany {
        /// Which part.
        part: u8,
    },
    /// An index (vertex, face, label, cell range) is out of range.
    BadIndex {
        /// Which part.
        part: u8,
    },
    /// A vertex coordinate is not finite.
    BadVertex {
        /// Which part.
        part: u8,
    },
    /// Label names are not UTF-8 or their count differs from the header.
    BadLabels,
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            BlobError::Truncated { needed, got } => {
                write!(f, "model blob truncated: {got} bytes, {needed} needed")
            }
            BlobError::BadMagic => f.write_str("not a grab model blob (bad magic)"),
            BlobError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "model blob version {v} is not supported (expected {VERSION})"
                )
            }
            BlobError::LengthMismatch { header, got } => {
                write!(f, "model blob says {header} bytes but has {got}")
            }
            BlobError::Checksum { stored, computed } => write!(
                f,
                "model blob corrupted: CRC-32 {computed:#010x}, stored {stored:#010x}"
            ),
            BlobError::Table(e) => write!(f, "model blob view table: {e}"),
            BlobError::BadUp => f.write_str("model blob up axis is not a unit vector"),
            BlobError::BadSection { part } => write!(f, "model blob part {part}: bad section"),
            BlobError::TooMany { part } => write!(f, "model blob part {part}: count too large"),
            BlobError::BadIndex { part } => write!(f, "model blob part {part}: index out of range"),
            BlobError::BadVertex { part } => {
                write!(f, "model blob part {part}: vertex is not finite")
            }
            BlobError::BadLabels => f.write_str("model blob label names are invalid"),
        }
    }
}

#[inline]
fn rd_u32(b: &[u8], o: usize) -> u32 {
    match b.get(o..o + 4) {
        Some(s) => u32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}

#[inline]
fn rd_u16(b: &[u8], o: usize) -> u16 {
    match b.get(o..o + 2) {
        Some(s) => u16::from_le_bytes([s[0], s[1]]),
        None => 0,
    }
}

#[inline]
fn rd_f32(b: &[u8], o: usize) -> f32 {
    f32::from_bits(rd_u32(b, o))
}

#[inline]
fn rd_vec3(b: &[u8], o: usize) -> Vec3 {
    match b.get(o..o + 12) {
        Some(s) => {
            let f = |i: usize| f32::from_le_bytes([s[i], s[i + 1], s[i + 2], s[i + 3]]);
            Vec3::new(f(0), f(4), f(8))
        }
        None => Vec3::ZERO,
    }
}

/// A face: three vertex indices and a label.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Face {
    /// Vertex indices, counter-clockwise seen from the front (outside).
    pub vertices: [u16; 3],
    /// Label index.
    pub label: u16,
}

/// A mesh edge with up to two adjacent faces (`NO_FACE` when absent).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edge {
    /// End points.
    pub vertices: [u16; 2],
    /// Adjacent faces; `faces[1] == NO_FACE` on an open boundary.
    pub faces: [u16; 2],
}

/// The counts and section offsets of one part, as stored in the header.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PartHeader {
    /// Vertices.
    pub vertex_count: u32,
    /// Faces.
    pub face_count: u32,
    /// Edges.
    pub edge_count: u32,
    /// Sum of all cells' vertex-list lengths.
    pub cell_vertex_total: u32,
    /// Sum of all cells' edge-list lengths.
    pub cell_edge_total: u32,
    /// The longest cell vertex list.
    pub max_cell_vertices: u32,
    /// The longest cell edge list.
    pub max_cell_edges: u32,
    /// Offset of the vertices.
    pub vertices_off: u32,
    /// Offset of the faces.
    pub faces_off: u32,
    /// Offset of the edges.
    pub edges_off: u32,
    /// Offset of the cell prefix sums.
    pub cells_off: u32,
    /// Offset of the cell vertex lists.
    pub cell_vertices_off: u32,
    /// Offset of the cell edge lists.
    pub cell_edges_off: u32,
    /// Edges with more than two faces (kept as the first two faces' edge).
    pub non_manifold_edges: u32,
    /// Offset of the cell vertex blocks (4 vertices as 12 × f32 each, `cell_vertex_total / 4`).
    pub cell_blocks_off: u32,
}

impl PartHeader {
    /// The fields in stored order.
    pub fn to_fields(&self) -> [u32; PART_FIELDS] {
        [
            self.vertex_count,
            self.face_count,
            self.edge_count,
            self.cell_vertex_total,
            self.cell_edge_total,
            self.max_cell_vertices,
            self.max_cell_edges,
            self.vertices_off,
            self.faces_off,
            self.edges_off,
            self.cells_off,
            self.cell_vertices_off,
            self.cell_edges_off,
            self.non_manifold_edges,
            self.cell_blocks_off,
        ]
    }

    fn from_fields(f: [u32; PART_FIELDS]) -> Self {
        PartHeader {
            vertex_count: f[0],
            face_count: f[1],
            edge_count: f[2],
            cell_vertex_total: f[3],
            cell_edge_total: f[4],
            max_cell_vertices: f[5],
            max_cell_edges: f[6],
            vertices_off: f[7],
            faces_off: f[8],
            edges_off: f[9],
            cells_off: f[10],
            cell_vertices_off: f[11],
            cell_edges_off: f[12],
            non_manifold_edges: f[13],
            cell_blocks_off: f[14],
        }
    }

    /// Lay the sections out one after another from `start` (4-aligned) for the given counts and
    /// cell count; returns the header with offsets filled in and the end offset. Used by the
    /// offline writer so reader and writer agree on one layout.
    pub fn lay_out(mut self, start: usize, cells: usize) -> (PartHeader, usize) {
        let align = |x: usize| (x + 3) & !3;
        let mut o = align(start);
        let mut place = |len: usize| {
            let at = o;
            o = align(o + len);
            at as u32
        };
        self.vertices_off = place(12 * self.vertex_count as usize);
        self.faces_off = place(8 * self.face_count as usize);
        self.edges_off = place(8 * self.edge_count as usize);
        self.cells_off = place(8 * (cells + 1));
        self.cell_vertices_off = place(2 * self.cell_vertex_total as usize);
        self.cell_edges_off = place(4 * self.cell_edge_total as usize);
        self.cell_blocks_off = place(12 * self.cell_vertex_total as usize);
        (self, o)
    }
}

/// Vertices per cell vertex block (the lists are padded to a multiple of it).
pub const BLOCK: usize = 4;
/// Bytes of a cell vertex block: `BLOCK` × (x, y, z) f32.
pub const BLOCK_BYTES: usize = 12 * BLOCK;

/// One cell's contour edges: a vertex list (padded to a multiple of [`BLOCK`] with copies of its
/// last vertex), the same vertices' coordinates in blocks, and edges as pairs of positions in the
/// list.
#[derive(Clone, Copy, Debug)]
pub struct Cell<'a> {
    vertices: &'a [u8],
    blocks: &'a [u8],
    edges: &'a [u8],
}

impl<'a> Cell<'a> {
    /// Length of the vertex list (a multiple of [`BLOCK`]).
    #[inline]
    pub fn vertex_count(&self) -> usize {
        self.vertices.len() / 2
    }

    /// The vertex list's coordinates, [`BLOCK`] vertices at a time: `[xs, ys, zs]`.
    #[inline]
    pub fn vertex_blocks(&self) -> impl Iterator<Item = [[f32; BLOCK]; 3]> + 'a {
        self.blocks.chunks_exact(BLOCK_BYTES).map(|b| {
            let f =
                |i: usize| f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]);
            [
                [f(0), f(1), f(2), f(3)],
                [f(4), f(5), f(6), f(7)],
                [f(8), f(9), f(10), f(11)],
            ]
        })
    }

    /// The coordinates of position `i` of the vertex list (from its block).
    pub fn position(&self, i: usize) -> Vec3 {
        let (b, l) = (BLOCK_BYTES * (i / BLOCK), 4 * (i % BLOCK));
        let f = |o: usize| rd_f32(self.blocks, b + o + l);
        Vec3::new(f(0), f(4 * BLOCK), f(8 * BLOCK))
    }

    /// The edge records, 4 bytes each (two u16 positions), for the rasterizer's block loop.
    #[inline]
    pub(crate) fn edge_bytes(&self) -> &'a [u8] {
        self.edges
    }

    /// The mesh vertex index at position `i` of the list.
    #[inline]
    pub fn vertex(&self, i: usize) -> u16 {
        rd_u16(self.vertices, 2 * i)
    }

    /// Number of contour edges.
    #[inline]
    pub fn edge_count(&self) -> usize {
        self.edges.len() / 4
    }

    /// Edge `i` as two positions in the vertex list.
    #[inline]
    pub fn edge(&self, i: usize) -> (u16, u16) {
        (rd_u16(self.edges, 4 * i), rd_u16(self.edges, 4 * i + 2))
    }

    /// Edge `i` as two mesh vertex indices.
    pub fn edge_vertices(&self, i: usize) -> (u16, u16) {
        let (a, b) = self.edge(i);
        (self.vertex(a as usize), self.vertex(b as usize))
    }
}

/// One validated part of a model (borrowed from the blob).
#[derive(Clone, Copy, Debug)]
pub struct MeshPart<'a> {
    header: PartHeader,
    vertices: &'a [u8],
    faces: &'a [u8],
    edges: &'a [u8],
    cells: &'a [u8],
    cell_vertices: &'a [u8],
    cell_edges: &'a [u8],
    cell_blocks: &'a [u8],
}

impl<'a> MeshPart<'a> {
    /// Counts and offsets.
    pub fn header(&self) -> &PartHeader {
        &self.header
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.header.vertex_count as usize
    }

    /// Vertex `i` (model frame, metres).
    #[inline]
    pub fn vertex(&self, i: usize) -> Vec3 {
        rd_vec3(self.vertices, 12 * i)
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.header.face_count as usize
    }

    /// Face `i`.
    pub fn face(&self, i: usize) -> Face {
        let o = 8 * i;
        Face {
            vertices: [
                rd_u16(self.faces, o),
                rd_u16(self.faces, o + 2),
                rd_u16(self.faces, o + 4),
            ],
            label: rd_u16(self.faces, o + 6),
        }
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.header.edge_count as usize
    }

    /// Edge `i`.
    pub fn edge(&self, i: usize) -> Edge {
        let o = 8 * i;
        Edge {
            vertices: [rd_u16(self.edges, o), rd_u16(self.edges, o + 2)],
            faces: [rd_u16(self.edges, o + 4), rd_u16(self.edges, o + 6)],
        }
    }

    /// Number of view-table cells.
    pub fn cell_count(&self) -> usize {
        (self.cells.len() / 8).saturating_sub(1)
    }

    /// The contour edges of a table cell (empty for an index past the end).
    #[inline]
    pub fn cell(&self, cell: usize) -> Cell<'a> {
        let (v0, e0) = (
            rd_u32(self.cells, 8 * cell),
            rd_u32(self.cells, 8 * cell + 4),
        );
        let (v1, e1) = (
            rd_u32(self.cells, 8 * cell + 8),
            rd_u32(self.cells, 8 * cell + 12),
        );
        let vs = self.cell_vertices;
        let es = self.cell_edges;
        let bs = self.cell_blocks;
        Cell {
            vertices: vs.get(2 * v0 as usize..2 * v1 as usize).unwrap_or(&[]),
            blocks: bs.get(12 * v0 as usize..12 * v1 as usize).unwrap_or(&[]),
            edges: es.get(4 * e0 as usize..4 * e1 as usize).unwrap_or(&[]),
        }
    }
}

/// A validated model blob.
///
/// ```
/// use grab_core::model::blob::{BlobError, Model};
/// let mut bytes = [0u8; 248];
/// bytes[..8].copy_from_slice(b"GRABMODL");
/// bytes[8] = 9; // version 9
/// assert_eq!(Model::from_bytes(&bytes).err(), Some(BlobError::UnsupportedVersion(9)));
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Model<'a> {
    bytes: &'a [u8],
    table: ViewTable,
    up: Vec3,
    label_count: u32,
    labels: &'a str,
    parts: [MeshPart<'a>; 2],
}

impl<'a> Model<'a> {
    /// Validate a blob and borrow it.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, BlobError> {
        if bytes.len() < HEADER_LEN {
            return Err(BlobError::Truncated {
                needed: HEADER_LEN,
                got: bytes.len(),
            });
        }
        if bytes[..8] != MAGIC {
            return Err(BlobError::BadMagic);
        }
        let version = rd_u32(bytes, 8);
        if version != VERSION {
            return Err(BlobError::UnsupportedVersion(version));
        }
        let total = rd_u32(bytes, 16) as usize;
        if total > bytes.len() {
            return Err(BlobError::Truncated {
                needed: total,
                got: bytes.len(),
            });
        }
        if total != bytes.len() {
            return Err(BlobError::LengthMismatch {
                header: total,
                got: bytes.len(),
            });
        }
        let stored = rd_u32(bytes, 12);
        let computed = crc32(&bytes[16..]);
        if stored != computed {
            return Err(BlobError::Checksum { stored, computed });
        }
        let up = rd_vec3(bytes, 24);
        if !(up.is_finite() && (up.length() - 1.0).abs() < 1e-3) {
            return Err(BlobError::BadUp);
        }
        let centre = rd_vec3(bytes, 36);
        let bins = rd_u32(bytes, 48);
        let shells = rd_u32(bytes, 52) as usize;
        if shells == 0 || shells > MAX_SHELLS {
            return Err(BlobError::Table(TableError::BadShellCount));
        }
        let mut limits = [0f32; MAX_SHELLS];
        let mut distances = [0f32; MAX_SHELLS];
        for i in 0..MAX_SHELLS {
            limits[i] = rd_f32(bytes, 56 + 4 * i);
            distances[i] = rd_f32(bytes, 88 + 4 * i);
        }
        let table = ViewTable::new(centre, bins, &limits[..shells - 1], &distances[..shells])
            .map_err(BlobError::Table)?;
        let label_count = rd_u32(bytes, 20);
        let (lo, ll) = (rd_u32(bytes, 120) as usize, rd_u32(bytes, 124) as usize);
        let label_bytes = lo
            .checked_add(ll)
            .filter(|&end| lo >= HEADER_LEN && end <= total)
            .map(|end| &bytes[lo..end])
            .ok_or(BlobError::BadLabels)?;
        let labels = core::str::from_utf8(label_bytes).map_err(|_| BlobError::BadLabels)?;
        let names = if labels.is_empty() {
            0
        } else {
            labels.split('\n').count()
        };
        if names != label_count as usize || label_count as usize > MAX_VERTICES {
            return Err(BlobError::BadLabels);
        }
        let cells = table.cell_count();
        let p0 = Self::read_part(bytes, 0, cells, label_count)?;
        let p1 = Self::read_part(bytes, 1, cells, label_count)?;
        Ok(Model {
            bytes,
            table,
            up,
            label_count,
            labels,
            parts: [p0, p1],
        })
    }

    fn read_part(
        bytes: &'a [u8],
        part: u8,
        cells: usize,
        labels: u32,
    ) -> Result<MeshPart<'a>, BlobError> {
        let base = PARTS_OFFSET + 4 * PART_FIELDS * part as usize;
        let mut f = [0u32; PART_FIELDS];
        for (i, x) in f.iter_mut().enumerate() {
            *x = rd_u32(bytes, base + 4 * i);
        }
        let h = PartHeader::from_fields(f);
        let too_many = BlobError::TooMany { part };
        let bad_index = BlobError::BadIndex { part };
        if h.vertex_count as usize > MAX_VERTICES
            || h.face_count as usize > MAX_VERTICES
            || h.edge_count > 3 * MAX_VERTICES as u32
            || h.cell_vertex_total > u32::MAX / 16
            || h.cell_edge_total > u32::MAX / 8
        {
            return Err(too_many);
        }
        let section = |off: u32, len: usize| -> Result<&'a [u8], BlobError> {
            let off = off as usize;
            if off % 4 != 0 || off < HEADER_LEN {
                return Err(BlobError::BadSection { part });
            }
            off.checked_add(len)
                .and_then(|end| bytes.get(off..end))
                .ok_or(BlobError::BadSection { part })
        };
        let p = MeshPart {
            header: h,
            vertices: section(h.vertices_off, 12 * h.vertex_count as usize)?,
            faces: section(h.faces_off, 8 * h.face_count as usize)?,
            edges: section(h.edges_off, 8 * h.edge_count as usize)?,
            cells: section(h.cells_off, 8 * (cells + 1))?,
            cell_vertices: section(h.cell_vertices_off, 2 * h.cell_vertex_total as usize)?,
            cell_edges: section(h.cell_edges_off, 4 * h.cell_edge_total as usize)?,
            cell_blocks: section(h.cell_blocks_off, 12 * h.cell_vertex_total as usize)?,
        };
        let nv = h.vertex_count as usize;
        let nf = h.face_count as usize;
        if !(0..nv).all(|i| p.vertex(i).is_finite()) {
            return Err(BlobError::BadVertex { part });
        }
        for i in 0..nf {
            let face = p.face(i);
            if face.vertices.iter().any(|&v| v as usize >= nv) || face.label as u32 >= labels.max(1)
            {
                return Err(bad_index);
            }
        }
        for i in 0..h.edge_count as usize {
            let e = p.edge(i);
            let face_ok = |f: u16| f == NO_FACE || (f as usize) < nf;
            // The first face must exist; the second may be absent (an open boundary).
            if e.vertices.iter().any(|&v| v as usize >= nv)
                || e.faces[0] as usize >= nf
                || !face_ok(e.faces[1])
            {
                return Err(bad_index);
            }
        }
        let (mut pv, mut pe) = (0u32, 0u32);
        let (mut max_v, mut max_e) = (0u32, 0u32);
        if rd_u32(p.cells, 0) != 0 || rd_u32(p.cells, 4) != 0 {
            return Err(bad_index);
        }
        for c in 0..cells {
            let (v1, e1) = (rd_u32(p.cells, 8 * c + 8), rd_u32(p.cells, 8 * c + 12));
            if v1 < pv || e1 < pe || v1 > h.cell_vertex_total || e1 > h.cell_edge_total {
                return Err(bad_index);
            }
            max_v = max_v.max(v1 - pv);
            max_e = max_e.max(e1 - pe);
            let cell = p.cell(c);
            let n = cell.vertex_count();
            if n % BLOCK != 0 || (0..n).any(|i| cell.vertex(i) as usize >= nv) {
                return Err(bad_index);
            }
            // The blocks hold exactly the indexed vertices (bit for bit, so also finite).
            let same =
                |a: Vec3, b: Vec3| a.to_array().map(f32::to_bits) == b.to_array().map(f32::to_bits);
            if (0..n).any(|i| !same(cell.position(i), p.vertex(cell.vertex(i) as usize))) {
                return Err(BlobError::BadVertex { part });
            }
            for i in 0..cell.edge_count() {
                let (a, b) = cell.edge(i);
                if a as usize >= n || b as usize >= n {
                    return Err(bad_index);
                }
            }
            pv = v1;
            pe = e1;
        }
        if pv != h.cell_vertex_total
            || pe != h.cell_edge_total
            || max_v != h.max_cell_vertices
            || max_e != h.max_cell_edges
        {
            return Err(bad_index);
        }
        Ok(p)
    }

    /// The bytes this model borrows.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The view table shared by both parts.
    pub fn table(&self) -> &ViewTable {
        &self.table
    }

    /// The mesh axis that points up when the object stands (unit, model frame).
    pub fn up(&self) -> Vec3 {
        self.up
    }

    /// Number of face labels.
    pub fn label_count(&self) -> usize {
        self.label_count as usize
    }

    /// Label names, in index order.
    pub fn label_names(&self) -> impl Iterator<Item = &'a str> {
        let s = self.labels;
        s.split('\n').filter(move |_| !s.is_empty())
    }

    /// One part.
    pub fn part(&self, which: Part) -> &MeshPart<'a> {
        &self.parts[which as usize]
    }

    /// The full object.
    pub fn full(&self) -> &MeshPart<'a> {
        &self.parts[0]
    }

    /// The symmetric proxy.
    pub fn proxy(&self) -> &MeshPart<'a> {
        &self.parts[1]
    }
}
