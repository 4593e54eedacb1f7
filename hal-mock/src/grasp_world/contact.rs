//! Finger–cylinder contact geometry of the mock, written independently of the planner's
//! collision code (`grab_core::plan::collision`), so that the simulation checks the planner
//! instead of repeating it.
//!
//! A finger is a capsule (a segment with a radius); an obstacle is a *solid* finite cylinder with
//! flat caps. The signed distance from a point to a convex solid is a convex function, so along a
//! segment it has a single minimum (possibly a flat one), which a golden-section search finds to
//! well below a micrometre.

use glam::{Vec2, Vec3};

/// A solid upright-or-tilted finite cylinder: from `base` along the unit `up` for `height`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidCylinder {
    /// Centre of the bottom cap.
    pub base: Vec3,
    /// Unit axis direction.
    pub up: Vec3,
    /// Length along `up`, m.
    pub height: f32,
    /// Radius, m.
    pub radius: f32,
}

/// Golden-section iterations: shrink the unit interval to 0.618^40 ≈ 4e-9 of a finger length.
const ITERATIONS: usize = 40;

impl SolidCylinder {
    /// A cylinder whose axis runs from `a` to `b` (any direction; `a == b` gives a flat disc
    /// along z).
    pub fn between(a: Vec3, b: Vec3, radius: f32) -> Self {
        let d = b - a;
        let height = d.length();
        SolidCylinder {
            base: a,
            up: if height > 1e-9 { d / height } else { Vec3::Z },
            height,
            radius,
        }
    }

    /// Signed distance of `p` to the solid: positive outside, negative inside (minus the
    /// distance to the nearest surface point).
    ///
    /// ```
    /// use grab_hal_mock::grasp_world::contact::SolidCylinder;
    /// use glam::Vec3;
    /// let c = SolidCylinder::between(Vec3::ZERO, Vec3::new(0.0, 0.0, 0.1), 0.02);
    /// assert!((c.signed_distance(Vec3::new(0.05, 0.0, 0.05)) - 0.03).abs() < 1e-6);
    /// assert!((c.signed_distance(Vec3::new(0.0, 0.0, 0.09)) + 0.01).abs() < 1e-6);
    /// // Beyond the rim: the distance to the rim circle.
    /// let d = c.signed_distance(Vec3::new(0.05, 0.0, 0.14));
    /// assert!((d - 0.05).abs() < 1e-6);
    /// ```
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let d = p - self.base;
        let along = d.dot(self.up);
        let radial = (d - self.up * along).length();
        let half = 0.5 * self.height;
        let dr = radial - self.radius;
        let dh = (along - half).abs() - half;
        Vec2::new(dr.max(0.0), dh.max(0.0)).length() + dr.max(dh).min(0.0)
    }

    /// The smallest signed distance from the segment `a`–`b` to the solid, and where along the
    /// segment (0 at `a`, 1 at `b`) it is reached.
    pub fn segment_distance(&self, a: Vec3, b: Vec3) -> (f32, f32) {
        let f = |t: f32| self.signed_distance(a + (b - a) * t);
        let g = 0.618_034_f32;
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        let mut x1 = hi - g * (hi - lo);
        let mut x2 = lo + g * (hi - lo);
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..ITERATIONS {
            if f1 <= f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - g * (hi - lo);
                f1 = f(x1);
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + g * (hi - lo);
                f2 = f(x2);
            }
        }
        // The search never evaluates the ends themselves: a minimum there is taken directly.
        let mid = 0.5 * (lo + hi);
        [(f(mid), mid), (f(0.0), 0.0), (f(1.0), 1.0)]
            .into_iter()
            .fold(
                (f32::INFINITY, 0.0),
                |best, c| if c.0 < best.0 { c } else { best },
            )
    }

    /// A sphere around the cylinder: (centre, radius).
    pub fn bounding_sphere(&self) -> (Vec3, f32) {
        let half = 0.5 * self.height;
        (
            self.base + self.up * half,
            (half * half + self.radius * self.radius).sqrt(),
        )
    }
}

/// How deep a capsule (segment `a`–`b`, radius `r`) reaches into a solid cylinder: `r` minus
/// the segment's signed distance, so positive means touching. `None` when the bounding spheres
/// are apart (no contact possible).
pub fn capsule_depth(cyl: &SolidCylinder, a: Vec3, b: Vec3, r: f32) -> Option<f32> {
    let (c, rc) = cyl.bounding_sphere();
    let mid = 0.5 * (a + b);
    let half = 0.5 * (b - a).length();
    if (mid - c).length() > rc + half + r {
        return None;
    }
    Some(r - cyl.segment_distance(a, b).0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(cyl: &SolidCylinder, a: Vec3, b: Vec3) -> f32 {
        (0..=4000)
            .map(|i| cyl.signed_distance(a + (b - a) * (i as f32 / 4000.0)))
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn segment_through_the_wall_is_inside() {
        let cup = SolidCylinder::between(Vec3::ZERO, Vec3::new(0.0, 0.0, 0.095), 0.0375);
        // Crossing the whole cup at mid height: deepest at the axis, 37.5 mm inside.
        let (d, t) = cup.segment_distance(Vec3::new(-0.1, 0.0, 0.05), Vec3::new(0.1, 0.0, 0.05));
        assert!((d + 0.0375).abs() < 1e-5, "{d}");
        assert!((t - 0.5).abs() < 1e-3);
        // Passing 10 mm beside the wall.
        let (d, _) =
            cup.segment_distance(Vec3::new(-0.1, 0.0475, 0.05), Vec3::new(0.1, 0.0475, 0.05));
        assert!((d - 0.01).abs() < 1e-5, "{d}");
        // Above the rim, ending over the middle: 5 mm above the top cap.
        let (d, t) = cup.segment_distance(Vec3::new(0.1, 0.0, 0.1), Vec3::new(0.0, 0.0, 0.1));
        assert!((d - 0.005).abs() < 1e-5 && t > 0.6, "{d} {t}");
    }

    #[test]
    fn far_capsules_are_rejected_early_and_near_ones_measured() {
        let leg = SolidCylinder::between(
            Vec3::new(0.0, 0.05, -0.085),
            Vec3::new(0.0, 0.05, -0.29),
            0.035,
        );
        assert_eq!(
            capsule_depth(
                &leg,
                Vec3::new(0.5, 0.0, 0.0),
                Vec3::new(0.6, 0.0, 0.0),
                0.007
            ),
            None
        );
        let depth = capsule_depth(
            &leg,
            Vec3::new(0.03, 0.0, -0.1),
            Vec3::new(0.03, 0.1, -0.1),
            0.007,
        )
        .unwrap();
        assert!((depth - 0.012).abs() < 1e-5, "{depth}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn golden_section_matches_brute_force(
            ax in -0.1f32..0.1, ay in -0.1f32..0.1, az in -0.05f32..0.15,
            bx in -0.1f32..0.1, by in -0.1f32..0.1, bz in -0.05f32..0.15,
            tilt in -0.5f32..0.5,
        ) {
            let up = Vec3::new(tilt.sin(), 0.0, tilt.cos());
            let cyl = SolidCylinder { base: Vec3::new(0.01, -0.02, 0.0), up, height: 0.095, radius: 0.0375 };
            let (a, b) = (Vec3::new(ax, ay, az), Vec3::new(bx, by, bz));
            let (d, _) = cyl.segment_distance(a, b);
            let e = brute(&cyl, a, b);
            // The brute force samples every 0.05 mm at most: it can only be above the true minimum.
            prop_assert!(d <= e + 1e-6, "{d} vs {e}");
            prop_assert!(d >= e - 1e-4, "{d} vs {e}");
        }
    }
}
