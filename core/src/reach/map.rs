//! The reachability map: its geometry, the versioned blob, and the queries.
//!
//! # Blob layout (version 1, little-endian)
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `GRABREAC` |
//! | 8 | 2 | version (1) |
//! | 10 | 2 | header length (64) |
//! | 12 | 1 | arm (0 = left, 1 = right) |
//! | 13 | 1 | reserved (0) |
//! | 14 | 2 | directions per cell (512) |
//! | 16 | 12 | cells along x, y, z (u32 each) |
//! | 28 | 4 | cell size, metres (f32) |
//! | 32 | 12 | origin: the corner of cell (0, 0, 0) in the shoulder frame (3 × f32) |
//! | 44 | 4 | joint step the map was generated with, rad (f32) |
//! | 48 | 4 | bytes per cell (64) |
//! | 52 | 4 | payload length = cells × 64 |
//! | 56 | 8 | reserved (0) |
//! | 64 | payload | per cell (x fastest, then y, then z) 512 bits as eight u64, bit `i` = direction `i` |
//! | end − 4 | 4 | CRC-32 of everything before it |
//!
//! The shoulder frame has the torso's axes and its origin at the arm's shoulder joint.

use glam::Vec3;

use super::shoulder::ShoulderPosition;
use super::spiral::{DIRECTIONS, DIRECTION_COUNT};
use crate::crc32;
use crate::joints::Arm;
use crate::kinematics::arm::{shoulder_in_torso, MAX_PALM_DISTANCE};

/// First bytes of every map blob.
pub const MAGIC: [u8; 8] = *b"GRABREAC";
/// The blob version this code reads and writes.
pub const VERSION: u16 = 1;
/// Header bytes before the cells.
pub const HEADER_LEN: usize = 64;
/// Bytes per cell: 512 bits.
pub const CELL_BYTES: usize = DIRECTION_COUNT / 8;
/// Trailing CRC bytes.
pub const CRC_LEN: usize = 4;
/// The default cell edge, metres.
pub const DEFAULT_CELL_SIZE: f32 = 0.02;
/// Cells of the default map: a cube of 24³ cells of 20 mm (±240 mm around the shoulder).
pub const DEFAULT_CAPACITY: usize = 24 * 24 * 24;

/// Why a blob was rejected (or could not be written).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Fewer bytes than a header and a CRC.
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The first eight bytes are not [`MAGIC`].
    BadMagic,
    /// A version this code does not read.
    UnsupportedVersion {
        /// The version in the blob.
        found: u16,
    },
    /// A header field has an impossible value (named).
    BadHeader {
        /// Which field.
        field: &'static str,
    },
    /// The blob's length does not match its header.
    BadLength {
        /// What the header implies.
        expected: usize,
        /// What was given.
        found: usize,
    },
    /// The CRC does not match: the bytes are corrupt.
    BadCrc {
        /// Stored in the blob.
        stored: u32,
        /// Computed over the blob.
        computed: u32,
    },
    /// More cells than the reader's capacity.
    TooManyCells {
        /// Cells in the blob.
        cells: usize,
        /// The `CAP` of the reader.
        capacity: usize,
    },
    /// The output buffer (writing) or the cell slice does not fit the geometry.
    SizeMismatch,
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::TooShort { len } => write!(f, "reach map blob too short ({len} bytes)"),
            BlobError::BadMagic => f.write_str("not a reach map (bad magic)"),
            BlobError::UnsupportedVersion { found } => {
                write!(f, "unsupported reach map version {found}")
            }
            BlobError::BadHeader { field } => write!(f, "bad reach map header field `{field}`"),
            BlobError::BadLength { expected, found } => {
                write!(f, "reach map length {found}, header says {expected}")
            }
            BlobError::BadCrc { stored, computed } => write!(
                f,
                "reach map CRC mismatch (stored {stored:08x}, computed {computed:08x})"
            ),
            BlobError::TooManyCells { cells, capacity } => {
                write!(f, "reach map has {cells} cells, capacity is {capacity}")
            }
            BlobError::SizeMismatch => f.write_str("buffer size does not match the map geometry"),
        }
    }
}

/// A cell of the map's cube.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CellIndex {
    /// Along x.
    pub i: u32,
    /// Along y.
    pub j: u32,
    /// Along z.
    pub k: u32,
}

/// A set of the 512 directions (bit `i` = direction `i`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct DirectionSet(pub [u64; 8]);

impl DirectionSet {
    /// No direction.
    pub const EMPTY: DirectionSet = DirectionSet([0; 8]);

    /// Whether direction `i` is in the set (`false` past 511).
    #[inline]
    pub fn contains(&self, i: usize) -> bool {
        i < DIRECTION_COUNT && self.0[i >> 6] >> (i & 63) & 1 == 1
    }

    /// Add direction `i` (ignored past 511).
    pub fn insert(&mut self, i: usize) {
        if i < DIRECTION_COUNT {
            self.0[i >> 6] |= 1 << (i & 63);
        }
    }

    /// The smallest index `≥ i` in the set, if any (a word-wise scan, no per-bit loop).
    #[inline]
    pub fn next_at_or_above(&self, i: usize) -> Option<usize> {
        let mut w = i >> 6;
        if w >= 8 {
            return None;
        }
        let mut bits = self.0[w] & (u64::MAX << (i & 63));
        loop {
            if bits != 0 {
                return Some(w * 64 + bits.trailing_zeros() as usize);
            }
            w += 1;
            if w == 8 {
                return None;
            }
            bits = self.0[w];
        }
    }

    /// The largest index `≤ i` in the set, if any (`i` past 511 counts as 511).
    #[inline]
    pub fn prev_at_or_below(&self, i: usize) -> Option<usize> {
        let i = i.min(DIRECTION_COUNT - 1);
        let mut w = i >> 6;
        let mut bits = self.0[w] & (u64::MAX >> (63 - (i & 63)));
        loop {
            if bits != 0 {
                return Some(w * 64 + 63 - bits.leading_zeros() as usize);
            }
            if w == 0 {
                return None;
            }
            w -= 1;
            bits = self.0[w];
        }
    }

    /// Number of directions.
    pub fn len(&self) -> usize {
        self.0.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Whether there is none.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|&w| w == 0)
    }

    /// Union.
    pub fn union(&self, other: &DirectionSet) -> DirectionSet {
        DirectionSet(core::array::from_fn(|w| self.0[w] | other.0[w]))
    }

    /// The indices in the set, increasing.
    pub fn iter(&self) -> DirectionIter {
        DirectionIter {
            words: self.0,
            word: 0,
        }
    }

    #[inline]
    fn from_le_bytes(b: &[u8]) -> DirectionSet {
        // A fixed-size view: eight word loads without a bounds check each.
        let Ok(a) = <&[u8; CELL_BYTES]>::try_from(b) else {
            return DirectionSet::EMPTY;
        };
        DirectionSet(core::array::from_fn(|w| {
            let x: [u8; 8] = core::array::from_fn(|k| a[w * 8 + k]);
            u64::from_le_bytes(x)
        }))
    }
}

/// Iterator over the indices of a [`DirectionSet`].
#[derive(Clone, Debug)]
pub struct DirectionIter {
    words: [u64; 8],
    word: usize,
}

impl Iterator for DirectionIter {
    type Item = usize;
    fn next(&mut self) -> Option<usize> {
        while self.word < 8 {
            let w = self.words[self.word];
            if w != 0 {
                self.words[self.word] = w & (w - 1);
                return Some(self.word * 64 + w.trailing_zeros() as usize);
            }
            self.word += 1;
        }
        None
    }
}

/// The cube of a map, in the shoulder frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapGeometry {
    /// Which arm.
    pub arm: Arm,
    /// Cells along x, y, z.
    pub cells: [u32; 3],
    /// Cell edge, metres.
    pub cell_size: f32,
    /// Corner of cell (0, 0, 0) in the shoulder frame.
    pub origin: Vec3,
    /// Joint-angle step of the generation, rad (informational).
    pub step: f32,
}

impl MapGeometry {
    /// The smallest cube of `cell_size` cells, centred on the shoulder, that holds every palm point
    /// ([`MAX_PALM_DISTANCE`]), and so every reference point (which lies nearer the shoulder); `None` for a cell size that is not positive and finite or that would
    /// need more than 2²⁴ cells.
    ///
    /// ```
    /// use grab_core::joints::Arm;
    /// use grab_core::reach::MapGeometry;
    /// let g = MapGeometry::around_shoulder(Arm::Left, 0.02, 0.5f32.to_radians()).unwrap();
    /// assert_eq!(g.cells, [24, 24, 24]);
    /// assert!(g.blob_len() <= 1 << 20); // ≤ 1 MiB per arm at 20 mm
    /// ```
    pub fn around_shoulder(arm: Arm, cell_size: f32, step: f32) -> Option<MapGeometry> {
        if !(cell_size.is_finite() && cell_size >= 1e-3) {
            return None;
        }
        let half = libm::ceilf(MAX_PALM_DISTANCE / cell_size) as u32;
        let n = 2 * half;
        if (n as u64).pow(3) > 1 << 24 {
            return None;
        }
        let o = -(half as f32) * cell_size;
        Some(MapGeometry {
            arm,
            cells: [n, n, n],
            cell_size,
            origin: Vec3::splat(o),
            step,
        })
    }

    /// Number of cells.
    pub fn cell_count(&self) -> usize {
        self.cells.iter().map(|&c| c as usize).product()
    }

    /// Bytes of the blob of this geometry.
    pub fn blob_len(&self) -> usize {
        HEADER_LEN + self.cell_count() * CELL_BYTES + CRC_LEN
    }

    /// The cell holding a point of the shoulder frame; `None` outside the cube or for non-finite
    /// points.
    pub fn cell_of(&self, p: Vec3) -> Option<CellIndex> {
        let f = (p - self.origin) / self.cell_size;
        let mut idx = [0u32; 3];
        for a in 0..3 {
            let x = f[a];
            // Also rejects NaN.
            if !(x >= 0.0 && x < self.cells[a] as f32) {
                return None;
            }
            idx[a] = (x as u32).min(self.cells[a] - 1);
        }
        Some(CellIndex {
            i: idx[0],
            j: idx[1],
            k: idx[2],
        })
    }

    /// Index of a cell in the payload (x fastest), `None` outside.
    #[inline]
    pub fn linear(&self, c: CellIndex) -> Option<usize> {
        let [nx, ny, nz] = self.cells;
        (c.i < nx && c.j < ny && c.k < nz)
            .then(|| c.i as usize + nx as usize * (c.j as usize + ny as usize * c.k as usize))
    }

    /// The cell at a payload index, `None` past the end.
    pub fn cell_at(&self, linear: usize) -> Option<CellIndex> {
        if linear >= self.cell_count() {
            return None;
        }
        let [nx, ny, _] = self.cells.map(|c| c as usize);
        Some(CellIndex {
            i: (linear % nx) as u32,
            j: (linear / nx % ny) as u32,
            k: (linear / (nx * ny)) as u32,
        })
    }

    /// Centre of a cell in the shoulder frame.
    #[inline]
    pub fn cell_centre(&self, c: CellIndex) -> Vec3 {
        self.origin + (Vec3::new(c.i as f32, c.j as f32, c.k as f32) + 0.5) * self.cell_size
    }

    /// Write a blob of this geometry with `cells` (one set per cell, payload order) into `out`,
    /// which must be exactly [`Self::blob_len`] bytes.
    pub fn write_blob(&self, cells: &[DirectionSet], out: &mut [u8]) -> Result<(), BlobError> {
        if cells.len() != self.cell_count() || out.len() != self.blob_len() {
            return Err(BlobError::SizeMismatch);
        }
        out[..HEADER_LEN].fill(0);
        out[0..8].copy_from_slice(&MAGIC);
        out[8..10].copy_from_slice(&VERSION.to_le_bytes());
        out[10..12].copy_from_slice(&(HEADER_LEN as u16).to_le_bytes());
        out[12] = match self.arm {
            Arm::Left => 0,
            Arm::Right => 1,
        };
        out[14..16].copy_from_slice(&(DIRECTION_COUNT as u16).to_le_bytes());
        for a in 0..3 {
            out[16 + 4 * a..20 + 4 * a].copy_from_slice(&self.cells[a].to_le_bytes());
            out[32 + 4 * a..36 + 4 * a].copy_from_slice(&self.origin[a].to_le_bytes());
        }
        out[28..32].copy_from_slice(&self.cell_size.to_le_bytes());
        out[44..48].copy_from_slice(&self.step.to_le_bytes());
        out[48..52].copy_from_slice(&(CELL_BYTES as u32).to_le_bytes());
        let payload = self.cell_count() * CELL_BYTES;
        out[52..56].copy_from_slice(&(payload as u32).to_le_bytes());
        for (c, set) in cells.iter().enumerate() {
            let at = HEADER_LEN + c * CELL_BYTES;
            for w in 0..8 {
                out[at + 8 * w..at + 8 * w + 8].copy_from_slice(&set.0[w].to_le_bytes());
            }
        }
        let end = HEADER_LEN + payload;
        let crc = crc32::crc32(&out[..end]);
        out[end..].copy_from_slice(&crc.to_le_bytes());
        Ok(())
    }
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_bits(u32_at(b, at))
}

/// A reachable direction found by a query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachableDirection {
    /// Spiral index.
    pub index: usize,
    /// The direction in the standing torso frame.
    pub direction: Vec3,
    /// Angle to the wanted direction, rad.
    pub angle: f32,
}

/// A validated reachability map borrowed zero-copy from its blob. `CAP` bounds the number of cells
/// a reader accepts (so that per-cell storage elsewhere can be sized at compile time).
///
/// ```
/// use grab_core::joints::Arm;
/// use grab_core::reach::{DirectionSet, MapGeometry, ReachMap, ShoulderPosition};
/// use glam::Vec3;
/// // A tiny 4-cell-wide map with one direction in one cell.
/// let g = MapGeometry { arm: Arm::Left, cells: [4, 4, 4], cell_size: 0.1, origin: Vec3::splat(-0.2), step: 0.01 };
/// let mut cells = vec![DirectionSet::EMPTY; g.cell_count()];
/// let here = g.cell_of(Vec3::new(0.15, 0.0, 0.0)).unwrap();
/// cells[g.linear(here).unwrap()].insert(257);
/// let mut blob = vec![0u8; g.blob_len()];
/// g.write_blob(&cells, &mut blob).unwrap();
///
/// let map = ReachMap::<64>::parse(&blob).unwrap();
/// // The left shoulder is at (0, 0.098, 0.1) in the torso frame.
/// let reference = Vec3::new(0.15, 0.098, 0.1);
/// let (cell, set) = map.directions_at(reference, ShoulderPosition::Stand).unwrap();
/// assert_eq!((cell, set.len()), (here, 1));
/// let d = grab_core::reach::spiral::DIRECTIONS[257];
/// assert!(map.is_reachable(reference, d, 0.01, ShoulderPosition::Stand));
/// blob[100] ^= 1;
/// assert!(ReachMap::<64>::parse(&blob).is_err());
/// ```
#[derive(Clone, Copy, Debug)]
pub struct ReachMap<'a, const CAP: usize = DEFAULT_CAPACITY> {
    geometry: MapGeometry,
    cells: &'a [u8],
}

impl<'a, const CAP: usize> ReachMap<'a, CAP> {
    /// Validate a blob and borrow its cells. Every malformed, truncated or corrupted blob is an
    /// error; nothing is copied.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, BlobError> {
        if bytes.len() < HEADER_LEN + CRC_LEN {
            return Err(BlobError::TooShort { len: bytes.len() });
        }
        if bytes[0..8] != MAGIC {
            return Err(BlobError::BadMagic);
        }
        let version = u16_at(bytes, 8);
        if version != VERSION {
            return Err(BlobError::UnsupportedVersion { found: version });
        }
        if u16_at(bytes, 10) as usize != HEADER_LEN {
            return Err(BlobError::BadHeader {
                field: "header length",
            });
        }
        let cells = [u32_at(bytes, 16), u32_at(bytes, 20), u32_at(bytes, 24)];
        let count = cells
            .iter()
            .try_fold(1u64, |acc, &c| acc.checked_mul(c as u64));
        let count = match count {
            Some(c) if c > 0 => c,
            _ => return Err(BlobError::BadHeader { field: "cells" }),
        };
        if count > CAP as u64 {
            return Err(BlobError::TooManyCells {
                cells: usize::try_from(count).unwrap_or(usize::MAX),
                capacity: CAP,
            });
        }
        // Checked: with a large `CAP` the cell count times 64 can overflow (it would wrap to a
        // small payload in release builds and describe cells the blob does not hold).
        let payload = match count.checked_mul(CELL_BYTES as u64) {
            Some(p) if p == u32_at(bytes, 52) as u64 => p as usize,
            _ => {
                return Err(BlobError::BadHeader {
                    field: "payload length",
                })
            }
        };
        let Some(expected) = payload.checked_add(HEADER_LEN + CRC_LEN) else {
            return Err(BlobError::BadLength {
                expected: usize::MAX,
                found: bytes.len(),
            });
        };
        if bytes.len() != expected {
            return Err(BlobError::BadLength {
                expected,
                found: bytes.len(),
            });
        }
        let end = HEADER_LEN + payload;
        let stored = u32_at(bytes, end);
        let computed = crc32::crc32(&bytes[..end]);
        if stored != computed {
            return Err(BlobError::BadCrc { stored, computed });
        }
        let arm = match bytes[12] {
            0 => Arm::Left,
            1 => Arm::Right,
            _ => return Err(BlobError::BadHeader { field: "arm" }),
        };
        if bytes[13] != 0 || bytes[56..64].iter().any(|&b| b != 0) {
            return Err(BlobError::BadHeader { field: "reserved" });
        }
        if u16_at(bytes, 14) as usize != DIRECTION_COUNT {
            return Err(BlobError::BadHeader {
                field: "directions per cell",
            });
        }
        if u32_at(bytes, 48) as usize != CELL_BYTES {
            return Err(BlobError::BadHeader {
                field: "bytes per cell",
            });
        }
        let cell_size = f32_at(bytes, 28);
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(BlobError::BadHeader { field: "cell size" });
        }
        let origin = Vec3::new(f32_at(bytes, 32), f32_at(bytes, 36), f32_at(bytes, 40));
        if !origin.is_finite() {
            return Err(BlobError::BadHeader { field: "origin" });
        }
        let step = f32_at(bytes, 44);
        if !(step.is_finite() && step > 0.0) {
            return Err(BlobError::BadHeader { field: "step" });
        }
        Ok(ReachMap {
            geometry: MapGeometry {
                arm,
                cells,
                cell_size,
                origin,
                step,
            },
            cells: &bytes[HEADER_LEN..end],
        })
    }

    /// The cube.
    #[inline]
    pub fn geometry(&self) -> &MapGeometry {
        &self.geometry
    }

    /// The arm the map is for.
    pub fn arm(&self) -> Arm {
        self.geometry.arm
    }

    /// The directions of a cell (empty outside the cube).
    #[inline]
    pub fn cell(&self, c: CellIndex) -> DirectionSet {
        match self.geometry.linear(c) {
            Some(l) => self.cell_linear(l),
            None => DirectionSet::EMPTY,
        }
    }

    /// The directions of the cell at a payload index (empty past the end).
    #[inline]
    pub fn cell_linear(&self, linear: usize) -> DirectionSet {
        let at = linear.saturating_mul(CELL_BYTES);
        match self.cells.get(at..at.saturating_add(CELL_BYTES)) {
            Some(b) => DirectionSet::from_le_bytes(b),
            None => DirectionSet::EMPTY,
        }
    }

    /// A point of the standing torso frame in the shoulder frame of the map at a posture.
    pub fn to_shoulder(&self, p_standing: Vec3, shoulder: ShoulderPosition) -> Vec3 {
        let torso_from_standing = shoulder.standing_from_torso().inverse();
        torso_from_standing.transform_point(p_standing) - shoulder_in_torso(self.geometry.arm)
    }

    /// A direction of the standing torso frame in the map's frame at a posture.
    pub fn dir_to_shoulder(&self, d_standing: Vec3, shoulder: ShoulderPosition) -> Vec3 {
        shoulder.standing_from_torso().rotation.transpose() * d_standing
    }

    /// Spiral direction `index` in the standing torso frame at a posture.
    pub fn direction_in_standing(&self, index: usize, shoulder: ShoulderPosition) -> Vec3 {
        let d = DIRECTIONS.get(index).copied().unwrap_or(Vec3::ZERO);
        shoulder.standing_from_torso().rotation * d
    }

    /// The cell of a reference point given in the standing torso frame, at a posture.
    pub fn cell_of(
        &self,
        reference_standing: Vec3,
        shoulder: ShoulderPosition,
    ) -> Option<CellIndex> {
        self.geometry
            .cell_of(self.to_shoulder(reference_standing, shoulder))
    }

    /// The cell of a reference point (standing torso frame) and its direction set (map frame indices).
    pub fn directions_at(
        &self,
        reference_standing: Vec3,
        shoulder: ShoulderPosition,
    ) -> Option<(CellIndex, DirectionSet)> {
        let c = self.cell_of(reference_standing, shoulder)?;
        Some((c, self.cell(c)))
    }

    /// The reachable direction of the reference point's cell nearest to `wanted` (standing torso frame);
    /// `None` outside the cube, for an empty cell, or for zero/non-finite input.
    pub fn nearest_reachable(
        &self,
        reference_standing: Vec3,
        wanted: Vec3,
        shoulder: ShoulderPosition,
    ) -> Option<ReachableDirection> {
        let (_, set) = self.directions_at(reference_standing, shoulder)?;
        let n = wanted.length();
        if !(n.is_finite() && n > 1e-12) {
            return None;
        }
        let w = self.dir_to_shoulder(wanted / n, shoulder);
        let mut best: Option<(usize, f32)> = None;
        for i in set.iter() {
            let d = DIRECTIONS[i].dot(w);
            if best.is_none_or(|(_, b)| d > b) {
                best = Some((i, d));
            }
        }
        best.map(|(index, d)| ReachableDirection {
            index,
            direction: self.direction_in_standing(index, shoulder),
            angle: libm::acosf(d.clamp(-1.0, 1.0)),
        })
    }

    /// Whether the reference point can be in its cell with the lower arm within `max_angle` (rad) of `dir`
    /// (both in the standing torso frame), judged by the cell's direction set.
    pub fn is_reachable(
        &self,
        reference_standing: Vec3,
        dir: Vec3,
        max_angle: f32,
        shoulder: ShoulderPosition,
    ) -> bool {
        match self.nearest_reachable(reference_standing, dir, shoulder) {
            Some(r) => r.angle <= max_angle,
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// The word-wise neighbour searches agree with a bit-by-bit scan.
        #[test]
        fn next_and_prev_members_match_a_scan(
            members in proptest::collection::vec(0usize..512, 0..40), i in 0usize..600,
        ) {
            let mut set = DirectionSet::EMPTY;
            for m in &members {
                set.insert(*m);
            }
            let next = (i..512).find(|&j| set.contains(j));
            let prev = (0..=i.min(511)).rev().find(|&j| set.contains(j));
            proptest::prop_assert_eq!(set.next_at_or_above(i), next);
            proptest::prop_assert_eq!(set.prev_at_or_below(i), prev);
        }
    }

    fn small() -> (MapGeometry, [DirectionSet; 27]) {
        let g = MapGeometry {
            arm: Arm::Right,
            cells: [3, 3, 3],
            cell_size: 0.05,
            origin: Vec3::splat(-0.075),
            step: 0.1,
        };
        let mut cells = [DirectionSet::EMPTY; 27];
        for (c, s) in cells.iter_mut().enumerate() {
            s.insert(c * 19 % 512);
            s.insert(c * 7 + 100);
        }
        (g, cells)
    }

    #[test]
    fn blob_round_trips() {
        let (g, cells) = small();
        let mut blob = [0u8; HEADER_LEN + 27 * CELL_BYTES + CRC_LEN];
        g.write_blob(&cells, &mut blob).unwrap();
        let map = ReachMap::<27>::parse(&blob).unwrap();
        assert_eq!(*map.geometry(), g);
        for c in 0..27 {
            assert_eq!(map.cell_linear(c), cells[c]);
            let ci = g.cell_at(c).unwrap();
            assert_eq!(g.linear(ci), Some(c));
            assert_eq!(g.cell_of(g.cell_centre(ci)), Some(ci));
        }
        assert_eq!(
            ReachMap::<26>::parse(&blob).err(),
            Some(BlobError::TooManyCells {
                cells: 27,
                capacity: 26
            })
        );
    }

    #[test]
    fn bad_blobs_are_typed_errors() {
        let (g, cells) = small();
        let mut blob = [0u8; HEADER_LEN + 27 * CELL_BYTES + CRC_LEN];
        g.write_blob(&cells, &mut blob).unwrap();
        let parse = |b: &[u8]| ReachMap::<27>::parse(b).err();
        assert_eq!(parse(&blob[..10]), Some(BlobError::TooShort { len: 10 }));
        assert!(matches!(
            parse(&blob[..blob.len() - 1]),
            Some(BlobError::BadLength { .. })
        ));
        let mut b = blob;
        b[0] = b'X';
        assert_eq!(parse(&b), Some(BlobError::BadMagic));
        let mut b = blob;
        b[8] = 2;
        assert_eq!(parse(&b), Some(BlobError::UnsupportedVersion { found: 2 }));
        let mut b = blob;
        b[HEADER_LEN + 5] ^= 0x10;
        assert!(matches!(parse(&b), Some(BlobError::BadCrc { .. })));
        // A header field changed with a recomputed CRC is caught by the field check.
        let mut b = blob;
        b[12] = 7;
        let end = b.len() - CRC_LEN;
        let crc = crc32::crc32(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(parse(&b), Some(BlobError::BadHeader { field: "arm" }));
        let mut b = blob;
        b[28..32].copy_from_slice(&f32::NAN.to_le_bytes());
        let crc = crc32::crc32(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(parse(&b), Some(BlobError::BadHeader { field: "cell size" }));
        let mut out = [0u8; 10];
        assert_eq!(g.write_blob(&cells, &mut out), Err(BlobError::SizeMismatch));
    }

    /// Fuzz finding (`fuzz/FINDINGS.md`): with a reader capacity of `usize::MAX` (the commands')
    /// a cell count whose payload (count × 64) overflows panicked in debug builds and, in release
    /// builds, wrapped to a small payload: a 68-byte blob then parsed as a map of 2⁵⁸ cells.
    #[test]
    fn a_cell_count_whose_payload_overflows_is_rejected() {
        let (g, cells) = small();
        let mut base = [0u8; HEADER_LEN + 27 * CELL_BYTES + CRC_LEN];
        g.write_blob(&cells, &mut base).unwrap();
        // 2²⁰ × 2²⁰ × 2¹⁸ cells: × 64 = 2⁶⁴, which wraps to 0 = the payload length field.
        let mut b = [0u8; HEADER_LEN + CRC_LEN];
        b[..HEADER_LEN].copy_from_slice(&base[..HEADER_LEN]);
        for (a, n) in [1u32 << 20, 1 << 20, 1 << 18].into_iter().enumerate() {
            b[16 + 4 * a..20 + 4 * a].copy_from_slice(&n.to_le_bytes());
        }
        b[52..56].copy_from_slice(&0u32.to_le_bytes());
        let crc = crc32::crc32(&b[..HEADER_LEN]);
        b[HEADER_LEN..].copy_from_slice(&crc.to_le_bytes());
        // On a 64-bit target the cell count fits and its payload overflows; on a 32-bit one
        // (the NAO V4/V5) the count itself is already beyond the capacity.
        let err = ReachMap::<{ usize::MAX }>::parse(&b).err();
        assert!(
            matches!(
                err,
                Some(BlobError::BadHeader {
                    field: "payload length"
                }) | Some(BlobError::TooManyCells { .. })
            ),
            "{err:?}"
        );
        #[cfg(target_pointer_width = "64")]
        assert_eq!(
            err,
            Some(BlobError::BadHeader {
                field: "payload length"
            })
        );
        // The input the fuzzer found: cells (0xFFFF0003, 0xFF, 0x0060004A), the blob cut short.
        let mut found = base;
        for (a, n) in [0xFFFF_0003u32, 0xFF, 0x0060_004A].into_iter().enumerate() {
            found[16 + 4 * a..20 + 4 * a].copy_from_slice(&n.to_le_bytes());
        }
        assert!(ReachMap::<{ usize::MAX }>::parse(&found).is_err());
        let map = ReachMap::<27>::parse(&base).unwrap();
        assert!(map.cell_linear(usize::MAX).is_empty());
        assert!(map.cell_linear(usize::MAX / CELL_BYTES).is_empty());
    }

    #[test]
    fn direction_set_iterates_in_order() {
        let mut s = DirectionSet::EMPTY;
        for i in [511, 0, 64, 63, 300] {
            s.insert(i);
        }
        s.insert(512);
        let mut it = s.iter();
        for want in [0, 63, 64, 300, 511] {
            assert_eq!(it.next(), Some(want));
        }
        assert_eq!(it.next(), None);
        assert_eq!(s.len(), 5);
        assert!(s.contains(300) && !s.contains(301) && !s.contains(9999));
    }

    #[test]
    fn queries_reject_bad_points() {
        let (g, cells) = small();
        let mut blob = [0u8; HEADER_LEN + 27 * CELL_BYTES + CRC_LEN];
        g.write_blob(&cells, &mut blob).unwrap();
        let map = ReachMap::<27>::parse(&blob).unwrap();
        let st = ShoulderPosition::Stand;
        assert!(map.cell_of(Vec3::splat(f32::NAN), st).is_none());
        assert!(map.cell_of(Vec3::new(5.0, 0.0, 0.0), st).is_none());
        let shoulder = shoulder_in_torso(Arm::Right);
        assert!(map.cell_of(shoulder, st).is_some());
        assert!(map.nearest_reachable(shoulder, Vec3::ZERO, st).is_none());
        assert!(!map.is_reachable(shoulder, Vec3::X, f32::NAN, st));
        assert!(map.is_reachable(shoulder, Vec3::X, 4.0, st));
    }
}
