//! The robot's monotonic clock.

use grab_core::time::Instant;
use grab_hal::clock::Clock;

/// Monotonic microseconds since this clock was created (std's `Instant`, CLOCK_MONOTONIC on Linux).
///
/// ```
/// use grab_hal::clock::Clock;
/// let mut c = grab_hal_nao::clock::MonotonicClock::new();
/// let a = c.now().unwrap();
/// let b = c.now().unwrap();
/// assert!(b >= a);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: std::time::Instant,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        MonotonicClock {
            origin: std::time::Instant::now(),
        }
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
        Ok(Instant::from_micros(
            self.origin.elapsed().as_micros() as u64
        ))
    }
}
