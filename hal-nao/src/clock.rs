//! The robot's monotonic clock.

use grab_core::time::Instant;
use grab_hal::clock::Clock;

/// Microseconds of `CLOCK_MONOTONIC` now (the clock V4L2 stamps buffers with).
pub fn raw_monotonic_us() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(t) => (t.tv_sec() as u64)
            .saturating_mul(1_000_000)
            .saturating_add(t.tv_nsec() as u64 / 1_000),
        Err(_) => 0,
    }
}

/// Monotonic microseconds since this clock was created (`CLOCK_MONOTONIC` on Linux).
///
/// Copies share the origin, so the bus, the cameras and the frame loop agree on time.
///
/// ```
/// use grab_hal::clock::Clock;
/// let mut c = grab_hal_nao::clock::MonotonicClock::new();
/// let a = c.now().unwrap();
/// let b = c.now().unwrap();
/// assert!(b >= a);
/// assert!(c.from_raw_monotonic_us(grab_hal_nao::clock::raw_monotonic_us()) >= b);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin_raw_us: u64,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        MonotonicClock {
            origin_raw_us: raw_monotonic_us(),
        }
    }

    /// The origin as a raw `CLOCK_MONOTONIC` reading, µs.
    pub fn origin_raw_us(&self) -> u64 {
        self.origin_raw_us
    }

    /// A raw `CLOCK_MONOTONIC` reading (a V4L2 buffer time stamp) on this clock (0 before the origin).
    pub fn from_raw_monotonic_us(&self, raw_us: u64) -> Instant {
        Instant::from_micros(raw_us.saturating_sub(self.origin_raw_us))
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    type Error = core::convert::Infallible;

    fn now(&mut self) -> Result<Instant, Self::Error> {
        // The same raw clock as the camera's time stamps, so `now` and `from_raw_monotonic_us`
        // agree to the microsecond (two origins read a moment apart did not).
        Ok(self.from_raw_monotonic_us(raw_monotonic_us()))
    }
}
