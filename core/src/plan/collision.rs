//! Finger-versus-cylinder collision checks by segment-to-segment distance (paper IV.D.2).
//!
//! Fingers are line segments with a radius; obstacles are cylinders given by their axis segment
//! and radius. A finger collides when the shortest distance between its segment and a cylinder's
//! axis is below the sum of both radii (the cylinder is treated as a capsule, which is slightly
//! conservative at its flat ends).

use glam::Vec3;

pub use crate::geometry::Segment;

/// A cylinder obstacle: axis from `a` to `b`, radius `radius`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Axis segment.
    pub axis: Segment,
    /// Radius, m.
    pub radius: f32,
}

impl Cylinder {
    /// A vertical cylinder standing on `base` (torso frame, z up).
    pub fn upright(base: Vec3, height: f32, radius: f32) -> Self {
        Cylinder {
            axis: Segment {
                a: base,
                b: base + Vec3::new(0.0, 0.0, height),
            },
            radius,
        }
    }
}

/// The closest points of two segments and their squared distance
/// (Ericson, *Real-Time Collision Detection*, 5.1.9), robust for degenerate segments.
///
/// ```
/// use grab_core::plan::collision::{segment_distance_sq, Segment};
/// use glam::Vec3;
/// let s1 = Segment { a: Vec3::new(0.0, 0.0, 0.0), b: Vec3::new(1.0, 0.0, 0.0) };
/// let s2 = Segment { a: Vec3::new(0.5, 1.0, -1.0), b: Vec3::new(0.5, 1.0, 1.0) };
/// let (d2, p, q) = segment_distance_sq(&s1, &s2);
/// assert!((d2 - 1.0).abs() < 1e-6);
/// assert!((p - Vec3::new(0.5, 0.0, 0.0)).length() < 1e-6);
/// assert!((q - Vec3::new(0.5, 1.0, 0.0)).length() < 1e-6);
/// ```
pub fn segment_distance_sq(s1: &Segment, s2: &Segment) -> (f32, Vec3, Vec3) {
    const EPS: f32 = 1e-12;
    let d1 = s1.b - s1.a;
    let d2 = s2.b - s2.a;
    let r = s1.a - s2.a;
    let a = d1.dot(d1);
    let e = d2.dot(d2);
    let f = d2.dot(r);
    let (s, t);
    if a <= EPS && e <= EPS {
        s = 0.0;
        t = 0.0;
    } else if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > EPS {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    let p = s1.a + d1 * s;
    let q = s2.a + d2 * t;
    ((p - q).length_squared(), p, q)
}

/// Whether a finger segment of radius `finger_radius` touches the cylinder.
pub fn finger_hits(finger: &Segment, finger_radius: f32, cylinder: &Cylinder) -> bool {
    let (d2, _, _) = segment_distance_sq(finger, &cylinder.axis);
    let r = finger_radius + cylinder.radius;
    // NaN input compares false here: treat it as a collision, the safe answer.
    d2.is_nan() || d2 < r * r
}

/// A conservative test of whether a point lies within `reach` of a cylinder's axis, prepared
/// once (the axis and `1/|axis|²`) for many points: the planner's per-cell prune (a hand placed
/// at a cell touches nothing when every obstacle's axis is farther from the cell than the hand's
/// reach plus the obstacle's radius).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearAxis {
    a: Vec3,
    d: Vec3,
    inv_dd: f32,
    reach_sq: f32,
}

impl NearAxis {
    /// The test for points within `reach` of `cylinder`'s axis (`reach` should include the
    /// cylinder's radius).
    pub fn new(cylinder: &Cylinder, reach: f32) -> Self {
        let d = cylinder.axis.b - cylinder.axis.a;
        let dd = d.dot(d);
        NearAxis {
            a: cylinder.axis.a,
            d,
            inv_dd: if dd > 1e-12 { 1.0 / dd } else { 0.0 },
            reach_sq: reach * reach,
        }
    }

    /// Whether `p` may be within the reach (NaN anywhere counts as near: the safe answer).
    ///
    /// ```
    /// use grab_core::plan::collision::{Cylinder, NearAxis};
    /// use glam::Vec3;
    /// let near = NearAxis::new(&Cylinder::upright(Vec3::ZERO, 0.1, 0.02), 0.05);
    /// assert!(near.is_near(Vec3::new(0.04, 0.0, 0.05)));
    /// assert!(!near.is_near(Vec3::new(0.06, 0.0, 0.05)));
    /// assert!(near.is_near(Vec3::NAN));
    /// ```
    #[inline]
    pub fn is_near(&self, p: Vec3) -> bool {
        let r = p - self.a;
        let t = (r.dot(self.d) * self.inv_dd).clamp(0.0, 1.0);
        let e = r - self.d * t;
        let d2 = e.dot(e);
        d2.is_nan() || d2 <= self.reach_sq
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(s1: &Segment, s2: &Segment) -> f32 {
        let n = 400;
        let mut best = f32::MAX;
        for i in 0..=n {
            let p = s1.a + (s1.b - s1.a) * (i as f32 / n as f32);
            // Exact distance of a point to a segment.
            let d = s2.b - s2.a;
            let t = if d.length_squared() > 0.0 {
                ((p - s2.a).dot(d) / d.length_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            best = best.min((p - (s2.a + d * t)).length_squared());
        }
        best
    }

    fn v() -> impl Strategy<Value = Vec3> {
        (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn matches_brute_force(a in v(), b in v(), c in v(), d in v()) {
            let s1 = Segment { a, b };
            let s2 = Segment { a: c, b: d };
            let (d2, p, q) = segment_distance_sq(&s1, &s2);
            let bf = brute(&s1, &s2);
            // The sampled brute force can only be larger (it misses the exact minimum between samples).
            prop_assert!(d2 <= bf + 1e-5, "{d2} > {bf}");
            prop_assert!(bf - d2 < 2e-2, "{d2} << {bf}");
            prop_assert!(((p - q).length_squared() - d2).abs() < 1e-5);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// `is_near` is the exact point-to-axis distance test.
        #[test]
        fn near_axis_matches_the_distance(a in v(), b in v(), p in v(), reach in 0.0f32..1.0) {
            let cyl = Cylinder { axis: Segment { a, b }, radius: 0.0 };
            let near = NearAxis::new(&cyl, reach);
            let d = segment_distance_sq(&Segment { a: p, b: p }, &cyl.axis).0.sqrt();
            if d < reach - 1e-4 {
                prop_assert!(near.is_near(p));
            } else if d > reach + 1e-4 {
                prop_assert!(!near.is_near(p));
            }
        }
    }

    #[test]
    fn degenerate_and_parallel() {
        let p = Segment {
            a: Vec3::ZERO,
            b: Vec3::ZERO,
        };
        let s = Segment {
            a: Vec3::new(1.0, 1.0, 0.0),
            b: Vec3::new(1.0, -1.0, 0.0),
        };
        assert!((segment_distance_sq(&p, &s).0 - 1.0).abs() < 1e-6);
        assert!((segment_distance_sq(&s, &p).0 - 1.0).abs() < 1e-6);
        let s2 = Segment {
            a: Vec3::new(2.0, 1.0, 0.0),
            b: Vec3::new(2.0, -1.0, 0.0),
        };
        assert!((segment_distance_sq(&s, &s2).0 - 1.0).abs() < 1e-6);
    }

    #[test]
    fn finger_vs_cylinder() {
        let cyl = Cylinder::upright(Vec3::new(0.2, 0.0, -0.1), 0.1, 0.04);
        let through = Segment {
            a: Vec3::new(0.1, 0.0, -0.05),
            b: Vec3::new(0.3, 0.0, -0.05),
        };
        let beside = Segment {
            a: Vec3::new(0.1, 0.1, -0.05),
            b: Vec3::new(0.3, 0.1, -0.05),
        };
        assert!(finger_hits(&through, 0.005, &cyl));
        assert!(!finger_hits(&beside, 0.005, &cyl));
        let nan = Segment {
            a: Vec3::NAN,
            b: Vec3::ZERO,
        };
        assert!(finger_hits(&nan, 0.005, &cyl));
    }
}
