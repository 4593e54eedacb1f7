//! Waypoints to a smooth path: centripetal Catmull-Rom tangents turned into cubic Bezier segments
//! (the construction of DeRose & Barsky), velocity-continuous (C1) at every waypoint and at rest at
//! both ends.
//!
//! A waypoint is a palm point and a lower-arm direction; both are splined over the same knots.
//! The knot spacing is centripetal, `√(|Δpalm| + w·|Δdir|)` with `w` = [`DIRECTION_WEIGHT`], so
//! a waypoint that only turns the forearm still gets time to do so.

use glam::Vec3;
use heapless::Vec;

/// Metres of palm travel one radian of lower-arm turn counts as, for knot spacing.
pub const DIRECTION_WEIGHT: f32 = 0.05;

/// A palm point and a lower-arm direction (unit), torso frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// Palm point, m.
    pub reference: Vec3,
    /// Lower-arm direction (unit).
    pub dir: Vec3,
}

/// Why a path could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplineError {
    /// Fewer than two waypoints.
    TooFewWaypoints,
    /// More segments than the path's capacity.
    TooManyWaypoints,
    /// A waypoint holds NaN or infinity, or a zero direction.
    NotFinite,
}

/// One cubic Bezier segment of palm and direction over a knot interval of length `span`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BezierSegment {
    /// Control points of the palm.
    pub reference: [Vec3; 4],
    /// Control points of the (unnormalised) direction.
    pub dir: [Vec3; 4],
    /// Length of the knot interval.
    pub span: f32,
}

fn bezier(c: &[Vec3; 4], s: f32) -> Vec3 {
    let r = 1.0 - s;
    c[0] * (r * r * r) + c[1] * (3.0 * r * r * s) + c[2] * (3.0 * r * s * s) + c[3] * (s * s * s)
}

fn bezier_d(c: &[Vec3; 4], s: f32) -> Vec3 {
    let r = 1.0 - s;
    ((c[1] - c[0]) * (r * r) + (c[2] - c[1]) * (2.0 * r * s) + (c[3] - c[2]) * (s * s)) * 3.0
}

/// A path of up to `N` Bezier segments, parametrised by the knot parameter `u ∈ [0, total]`.
///
/// ```
/// use grab_core::plan::spline::{BezierPath, Waypoint};
/// use glam::Vec3;
/// let wp = |x: f32, y: f32| Waypoint { reference: Vec3::new(x, y, 0.0), dir: Vec3::X };
/// let path: BezierPath<8> = BezierPath::from_waypoints(&[wp(0.0, 0.0), wp(0.1, 0.0), wp(0.1, 0.1)]).unwrap();
/// assert_eq!(path.segments().len(), 2);
/// let (start, v0) = path.eval(0.0);
/// assert!((start.reference - Vec3::ZERO).length() < 1e-6 && v0.length() < 1e-6); // at rest
/// let (mid, _) = path.eval(path.knot(1));
/// assert!((mid.reference - Vec3::new(0.1, 0.0, 0.0)).length() < 1e-6); // through the waypoint
/// ```
#[derive(Clone, Debug)]
pub struct BezierPath<const N: usize> {
    segments: Vec<BezierSegment, N>,
    knots: Vec<f32, N>,
    total: f32,
}

impl<const N: usize> BezierPath<N> {
    /// Build the path through `waypoints` (2 ..= N+1 of them).
    pub fn from_waypoints(waypoints: &[Waypoint]) -> Result<Self, SplineError> {
        let n = waypoints.len();
        if n < 2 {
            return Err(SplineError::TooFewWaypoints);
        }
        if n - 1 > N {
            return Err(SplineError::TooManyWaypoints);
        }
        for w in waypoints {
            if !w.reference.is_finite() || !w.dir.is_finite() || w.dir.length_squared() < 1e-12 {
                return Err(SplineError::NotFinite);
            }
        }
        let dir = |i: usize| waypoints[i].dir.normalize();
        let span = |i: usize| {
            let dp = (waypoints[i + 1].reference - waypoints[i].reference).length();
            let dd = (dir(i + 1) - dir(i)).length();
            libm::sqrtf(dp + DIRECTION_WEIGHT * dd).max(1e-4)
        };
        // Tangents (derivatives w.r.t. u) of the non-uniform Catmull-Rom spline; zero at the ends.
        let tangent = |i: usize| -> (Vec3, Vec3) {
            if i == 0 || i == n - 1 {
                return (Vec3::ZERO, Vec3::ZERO);
            }
            let (d0, d1) = (span(i - 1), span(i));
            let t = |p0: Vec3, p1: Vec3, p2: Vec3| {
                (p1 - p0) / d0 - (p2 - p0) / (d0 + d1) + (p2 - p1) / d1
            };
            (
                t(
                    waypoints[i - 1].reference,
                    waypoints[i].reference,
                    waypoints[i + 1].reference,
                ),
                t(dir(i - 1), dir(i), dir(i + 1)),
            )
        };
        let mut segments = Vec::new();
        let mut knots = Vec::new();
        let mut total = 0.0;
        for i in 0..n - 1 {
            let h = span(i);
            let (mp0, md0) = tangent(i);
            let (mp1, md1) = tangent(i + 1);
            let (p0, p1) = (waypoints[i].reference, waypoints[i + 1].reference);
            let (q0, q1) = (dir(i), dir(i + 1));
            let seg = BezierSegment {
                reference: [p0, p0 + mp0 * (h / 3.0), p1 - mp1 * (h / 3.0), p1],
                dir: [q0, q0 + md0 * (h / 3.0), q1 - md1 * (h / 3.0), q1],
                span: h,
            };
            // Capacity was checked above.
            let _ = segments.push(seg);
            let _ = knots.push(total);
            total += h;
        }
        Ok(BezierPath {
            segments,
            knots,
            total,
        })
    }

    /// The segments.
    pub fn segments(&self) -> &[BezierSegment] {
        &self.segments
    }

    /// Knot parameter of waypoint `i` (clamped to the last).
    pub fn knot(&self, i: usize) -> f32 {
        if i >= self.knots.len() {
            self.total
        } else {
            self.knots[i]
        }
    }

    /// The end of the parameter range.
    pub fn total(&self) -> f32 {
        self.total
    }

    /// The point at parameter `u` (clamped to `[0, total]`) with the palm's derivative `d palm / du`.
    /// The direction is normalised.
    pub fn eval(&self, u: f32) -> (Waypoint, Vec3) {
        let u = if u.is_finite() {
            u.clamp(0.0, self.total)
        } else {
            0.0
        };
        // Segment search: paths are short (tens of segments), a linear scan is fastest.
        let mut k = 0;
        while k + 1 < self.segments.len() && u >= self.knots[k + 1] {
            k += 1;
        }
        let seg = &self.segments[k];
        let s = if u >= self.total {
            1.0
        } else {
            ((u - self.knots[k]) / seg.span).clamp(0.0, 1.0)
        };
        let reference = bezier(&seg.reference, s);
        let d = bezier(&seg.dir, s);
        let dir = if d.length_squared() > 1e-12 {
            d.normalize()
        } else {
            seg.dir[0].normalize()
        };
        (
            Waypoint { reference, dir },
            bezier_d(&seg.reference, s) / seg.span,
        )
    }

    /// The largest palm speed `|d palm / du|` over `samples` evenly spaced parameters.
    pub fn max_palm_rate(&self, samples: usize) -> f32 {
        let n = samples.max(2);
        (0..=n)
            .map(|k| self.eval(self.total * k as f32 / n as f32).1.length())
            .fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wp(p: (f32, f32, f32), d: (f32, f32, f32)) -> Waypoint {
        Waypoint {
            reference: Vec3::new(p.0, p.1, p.2),
            dir: Vec3::new(d.0, d.1, d.2 + 2.0),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Through every waypoint, continuous in position and velocity at every waypoint.
        #[test]
        fn interpolates_with_continuous_velocity(
            pts in proptest::collection::vec(((-0.2f32..0.2, -0.2f32..0.2, -0.2f32..0.2), (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)), 2..10)
        ) {
            let wps: std::vec::Vec<Waypoint> = pts.iter().map(|(p, d)| wp(*p, *d)).collect();
            let path: BezierPath<16> = BezierPath::from_waypoints(&wps).unwrap();
            for (i, w) in wps.iter().enumerate() {
                let (e, _) = path.eval(path.knot(i));
                prop_assert!((e.reference - w.reference).length() < 1e-4);
                prop_assert!((e.dir - w.dir.normalize()).length() < 1e-3);
            }
            for i in 1..wps.len() - 1 {
                // Exact one-sided derivatives at the joint of segments i-1 and i.
                let (a, b) = (&path.segments()[i - 1], &path.segments()[i]);
                let end = (a.reference[3] - a.reference[2]) * (3.0 / a.span);
                let start = (b.reference[1] - b.reference[0]) * (3.0 / b.span);
                prop_assert!((end - start).length() <= 1e-4 * end.length().max(1.0), "reference velocity jumps at waypoint {}", i);
                let end = (a.dir[3] - a.dir[2]) * (3.0 / a.span);
                let start = (b.dir[1] - b.dir[0]) * (3.0 / b.span);
                prop_assert!((end - start).length() <= 1e-4 * end.length().max(1.0), "direction rate jumps at waypoint {}", i);
                // And eval agrees near the knot.
                let u = path.knot(i);
                let (p0, _) = path.eval(u - 1e-5);
                let (p1, _) = path.eval(u + 1e-5);
                prop_assert!((p0.reference - p1.reference).length() < 1e-3);
            }
            prop_assert!(path.eval(0.0).1.length() < 1e-6);
            prop_assert!(path.eval(path.total()).1.length() < 1e-6);
        }
    }

    #[test]
    fn errors() {
        let w = wp((0.0, 0.0, 0.0), (1.0, 0.0, 0.0));
        assert_eq!(
            BezierPath::<4>::from_waypoints(&[w]).err(),
            Some(SplineError::TooFewWaypoints)
        );
        assert_eq!(
            BezierPath::<1>::from_waypoints(&[w, w, w]).err(),
            Some(SplineError::TooManyWaypoints)
        );
        let bad = Waypoint {
            reference: Vec3::NAN,
            dir: Vec3::X,
        };
        assert_eq!(
            BezierPath::<4>::from_waypoints(&[w, bad]).err(),
            Some(SplineError::NotFinite)
        );
        let zero = Waypoint {
            reference: Vec3::ZERO,
            dir: Vec3::ZERO,
        };
        assert_eq!(
            BezierPath::<4>::from_waypoints(&[w, zero]).err(),
            Some(SplineError::NotFinite)
        );
        // Coincident waypoints are fine.
        let p: BezierPath<4> = BezierPath::from_waypoints(&[w, w]).unwrap();
        assert!(p.eval(0.5).0.reference.is_finite());
    }
}
