//! The view table: cells over the camera's position relative to the object.
//!
//! Which edges form the contour depends only on where the camera is relative to the object, not
//! on its orientation (paper III.A), so contour edges are precomputed per cell of this table:
//!
//! * **direction bins**: a cube map over the direction from the table centre to the camera —
//!   6 cube faces × `bins × bins` squares (the face is the dominant axis of the direction, the
//!   square comes from the two other components divided by the dominant one; no trigonometry);
//! * **distance shells**: `shells` ranges of camera distance, separated by `limits` (metres).
//!
//! Every cell has a representative camera position ([`ViewTable::cell_camera`]): the centre of
//! its cube-map square at the shell's representative distance. The offline builder computes each
//! cell's edge list from exactly this position, so the table can be checked against a brute-force
//! contour computation.
//!
//! ```
//! use grab_core::model::table::ViewTable;
//! use glam::Vec3;
//! let t = ViewTable::new(Vec3::ZERO, 8, &[0.22, 0.31], &[0.18, 0.26, 0.38]).unwrap();
//! assert_eq!(t.cell_count(), 6 * 8 * 8 * 3);
//! let cell = t.cell_of(Vec3::new(0.0, -0.25, 0.1)).unwrap();
//! // The representative camera of a cell lies in that same cell.
//! assert_eq!(t.cell_of(t.cell_camera(cell)).unwrap(), cell);
//! ```

use glam::Vec3;

/// Most distance shells a table may have.
pub const MAX_SHELLS: usize = 8;
/// Most direction bins per cube-face side.
pub const MAX_BINS: u32 = 64;

/// Why a table description was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableError {
    /// `bins` is 0 or above [`MAX_BINS`].
    BadBins,
    /// No shell, more than [`MAX_SHELLS`], or `limits.len() != distances.len() - 1`.
    BadShellCount,
    /// Limits or distances are not finite, positive and increasing, or a distance lies outside its shell.
    BadShells,
    /// The centre is not finite.
    BadCentre,
    /// The camera position is not finite.
    BadCamera,
}

impl core::fmt::Display for TableError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            TableError::BadBins => "direction bins must be 1..=64 per cube-face side",
            TableError::BadShellCount => "1..=8 distance shells with one limit between neighbours",
            TableError::BadShells => {
                "shell limits and distances must be finite, positive, increasing and nested"
            }
            TableError::BadCentre => "table centre is not finite",
            TableError::BadCamera => "camera position is not finite",
        })
    }
}

/// Cube-map direction bins × distance shells around a centre point of the model frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewTable {
    centre: Vec3,
    bins: u32,
    shells: u32,
    limits: [f32; MAX_SHELLS],
    distances: [f32; MAX_SHELLS],
}

impl ViewTable {
    /// A table; `limits` separate the shells (`distances.len() - 1` of them, increasing) and
    /// `distances` are the shells' representative distances (each inside its shell).
    pub fn new(
        centre: Vec3,
        bins: u32,
        limits: &[f32],
        distances: &[f32],
    ) -> Result<Self, TableError> {
        if bins == 0 || bins > MAX_BINS {
            return Err(TableError::BadBins);
        }
        if distances.is_empty()
            || distances.len() > MAX_SHELLS
            || limits.len() + 1 != distances.len()
        {
            return Err(TableError::BadShellCount);
        }
        if !centre.is_finite() {
            return Err(TableError::BadCentre);
        }
        let ok = |x: f32| x.is_finite() && x > 0.0;
        if !limits.iter().chain(distances).all(|&x| ok(x)) {
            return Err(TableError::BadShells);
        }
        for i in 0..distances.len() {
            let lo = if i == 0 { 0.0 } else { limits[i - 1] };
            let hi = limits.get(i).copied().unwrap_or(f32::INFINITY);
            if !(lo < hi && distances[i] >= lo && distances[i] < hi) {
                return Err(TableError::BadShells);
            }
        }
        let mut t = ViewTable {
            centre,
            bins,
            shells: distances.len() as u32,
            limits: [0.0; MAX_SHELLS],
            distances: [0.0; MAX_SHELLS],
        };
        t.limits[..limits.len()].copy_from_slice(limits);
        t.distances[..distances.len()].copy_from_slice(distances);
        Ok(t)
    }

    /// The centre the directions and distances are measured from (model frame).
    pub fn centre(&self) -> Vec3 {
        self.centre
    }

    /// Direction bins per cube-face side.
    pub fn bins(&self) -> u32 {
        self.bins
    }

    /// Number of distance shells.
    pub fn shells(&self) -> u32 {
        self.shells
    }

    /// The limits between shells (metres).
    pub fn limits(&self) -> &[f32] {
        &self.limits[..self.shells as usize - 1]
    }

    /// The shells' representative distances (metres).
    pub fn distances(&self) -> &[f32] {
        &self.distances[..self.shells as usize]
    }

    /// Number of cells: `6 · bins² · shells`.
    pub fn cell_count(&self) -> usize {
        6 * (self.bins * self.bins * self.shells) as usize
    }

    /// The cell of a camera position given in the model frame.
    #[inline]
    pub fn cell_of(&self, camera_in_model: Vec3) -> Result<usize, TableError> {
        if !camera_in_model.is_finite() {
            return Err(TableError::BadCamera);
        }
        let d = camera_in_model - self.centre;
        let a = d.abs();
        // Dominant axis and the two others in cyclic order.
        let (axis, major, u, v) = if a.x >= a.y && a.x >= a.z {
            (0u32, d.x, d.y, d.z)
        } else if a.y >= a.z {
            (1, d.y, d.z, d.x)
        } else {
            (2, d.z, d.x, d.y)
        };
        let face = 2 * axis + (major < 0.0) as u32;
        let m = major.abs();
        let n = self.bins as f32;
        let bin = |c: f32| -> u32 {
            if m <= 0.0 {
                return 0;
            }
            let b = (c / m + 1.0) * 0.5 * n;
            // `as` saturates; NaN cannot occur (finite input, m > 0).
            (b as u32).min(self.bins - 1)
        };
        let (iu, iv) = (bin(u), bin(v));
        let dist = d.length();
        let mut shell = 0u32;
        while shell + 1 < self.shells && dist >= self.limits[shell as usize] {
            shell += 1;
        }
        Ok((((face * self.bins + iu) * self.bins + iv) * self.shells + shell) as usize)
    }

    /// The representative camera position of a cell (model frame); `cell` is taken modulo the
    /// cell count.
    pub fn cell_camera(&self, cell: usize) -> Vec3 {
        let cell = (cell % self.cell_count()) as u32;
        let shell = cell % self.shells;
        let rest = cell / self.shells;
        let iv = rest % self.bins;
        let rest = rest / self.bins;
        let iu = rest % self.bins;
        let face = rest / self.bins;
        let n = self.bins as f32;
        let c = |i: u32| (i as f32 + 0.5) / n * 2.0 - 1.0;
        let major = if face % 2 == 0 { 1.0 } else { -1.0 };
        let (u, v) = (c(iu), c(iv));
        let d = match face / 2 {
            0 => Vec3::new(major, u, v),
            1 => Vec3::new(v, major, u),
            _ => Vec3::new(u, v, major),
        };
        self.centre + d.normalize() * self.distances[shell as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn table() -> ViewTable {
        ViewTable::new(
            Vec3::new(0.0, 0.0, 0.05),
            7,
            &[0.2, 0.3],
            &[0.15, 0.25, 0.4],
        )
        .unwrap()
    }

    #[test]
    fn bad_descriptions_are_rejected() {
        let c = Vec3::ZERO;
        assert_eq!(ViewTable::new(c, 0, &[], &[1.0]), Err(TableError::BadBins));
        assert_eq!(ViewTable::new(c, 65, &[], &[1.0]), Err(TableError::BadBins));
        assert_eq!(
            ViewTable::new(c, 4, &[], &[]),
            Err(TableError::BadShellCount)
        );
        assert_eq!(
            ViewTable::new(c, 4, &[0.5], &[1.0]),
            Err(TableError::BadShellCount)
        );
        assert_eq!(
            ViewTable::new(c, 4, &[0.5], &[0.6, 1.0]),
            Err(TableError::BadShells)
        );
        assert_eq!(
            ViewTable::new(c, 4, &[0.5, 0.4], &[0.3, 0.45, 0.6]),
            Err(TableError::BadShells)
        );
        assert_eq!(
            ViewTable::new(c, 4, &[f32::NAN], &[0.3, 0.6]),
            Err(TableError::BadShells)
        );
        assert_eq!(
            ViewTable::new(Vec3::NAN, 4, &[], &[1.0]),
            Err(TableError::BadCentre)
        );
        assert_eq!(
            table().cell_of(Vec3::new(f32::INFINITY, 0.0, 0.0)),
            Err(TableError::BadCamera)
        );
        // The centre itself is a valid (degenerate) position.
        assert!(table().cell_of(table().centre()).is_ok());
    }

    #[test]
    fn every_cell_round_trips() {
        let t = table();
        for cell in 0..t.cell_count() {
            assert_eq!(t.cell_of(t.cell_camera(cell)).unwrap(), cell, "cell {cell}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn cell_camera_is_near_the_camera(x in -1.0f32..1.0, y in -1.0f32..1.0, z in -1.0f32..1.0, r in 0.1f32..0.5) {
            let t = table();
            let d = Vec3::new(x, y, z);
            prop_assume!(d.length() > 0.05);
            let cam = t.centre() + d.normalize() * r;
            let cell = t.cell_of(cam).unwrap();
            prop_assert!(cell < t.cell_count());
            let rep = t.cell_camera(cell) - t.centre();
            // Same cube-map square: the angle is at most the square's diagonal (< 2/bins rad here).
            let cos = rep.normalize().dot(d.normalize());
            prop_assert!(cos > libm::cosf(2.0 / 7.0 * 1.5), "cos {}", cos);
        }
    }
}
