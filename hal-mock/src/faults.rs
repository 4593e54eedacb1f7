//! Fault injection switches of the simulated NAO.

/// Faults to inject. All off by default; probabilities are per event (per frame, per bus read).
///
/// ```
/// use grab_hal_mock::faults::Faults;
/// let f = Faults { drop_frame: 0.1, ..Faults::none() };
/// assert!(f.any());
/// assert!(!Faults::none().any());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Faults {
    /// Probability that a camera frame is lost.
    pub drop_frame: f64,
    /// Probability that a pair arrives with skewed time stamps.
    pub skew: f64,
    /// The skew added to the right image when it happens, µs.
    pub skew_us: u64,
    /// Probability that a bus read times out (no state within the period).
    pub bus_timeout: f64,
    /// Probability that a bus read returns the previous state again (a stale state).
    pub stale_state: f64,
}

impl Faults {
    /// No faults.
    pub const fn none() -> Self {
        Faults {
            drop_frame: 0.0,
            skew: 0.0,
            skew_us: 0,
            bus_timeout: 0.0,
            stale_state: 0.0,
        }
    }

    /// A rough day: 5 % dropped frames, 5 % skewed pairs (20 ms), 2 % bus timeouts, 2 % stale states.
    pub const fn rough() -> Self {
        Faults {
            drop_frame: 0.05,
            skew: 0.05,
            skew_us: 20_000,
            bus_timeout: 0.02,
            stale_state: 0.02,
        }
    }

    /// Whether any fault is switched on.
    pub fn any(&self) -> bool {
        self.drop_frame > 0.0
            || (self.skew > 0.0 && self.skew_us > 0)
            || self.bus_timeout > 0.0
            || self.stale_state > 0.0
    }
}

impl Default for Faults {
    fn default() -> Self {
        Faults::none()
    }
}
