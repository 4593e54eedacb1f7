//! Time as an input: monotonic microsecond time stamps.
//!
//! The core never reads a clock. Callers (the frame loop in `grab-hal`) read one and pass the
//! value in, which keeps every computation here deterministic and testable.

/// A monotonic time stamp in microseconds since an arbitrary, fixed origin.
///
/// ```
/// use grab_core::time::Instant;
/// let a = Instant::from_micros(1_000);
/// let b = Instant::from_micros(13_000);
/// assert_eq!(b.saturating_micros_since(a), 12_000);
/// assert_eq!(a.saturating_micros_since(b), 0);
/// assert!((b.seconds_since(a) - 0.012).abs() < 1e-9);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Instant(pub u64);

impl Instant {
    /// The origin.
    pub const ZERO: Instant = Instant(0);

    /// A time stamp from microseconds.
    pub const fn from_micros(us: u64) -> Self {
        Instant(us)
    }

    /// Microseconds since the origin.
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// `self + us`, saturating at `u64::MAX`.
    pub const fn add_micros(self, us: u64) -> Self {
        Instant(self.0.saturating_add(us))
    }

    /// Microseconds from `earlier` to `self`, 0 if `earlier` is later.
    pub const fn saturating_micros_since(self, earlier: Instant) -> u64 {
        self.0.saturating_sub(earlier.0)
    }

    /// Absolute difference of two time stamps in microseconds.
    pub const fn abs_diff_micros(self, other: Instant) -> u64 {
        self.0.abs_diff(other.0)
    }

    /// Seconds from `earlier` to `self` (may be negative), as `f64`.
    pub fn seconds_since(self, earlier: Instant) -> f64 {
        (self.0 as f64 - earlier.0 as f64) * 1e-6
    }
}
