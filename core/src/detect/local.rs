//! Local search (paper III.B): refine a pose one degree of freedom at a time, round-robin.
//!
//! For each DOF the scorer evaluates 8×8 shifted responses around the pose, around the pose one
//! step up and around it one step down in that DOF. The sub-pixel maximum of these 3×8×8 responses
//! (parabola fits in the shift and in the step) gives the new pose; the image shift becomes a
//! rotation of the object about the left camera. The DOFs are depth along the viewing ray, two
//! tilts and the turn about the object's up axis (skipped for the symmetric proxy). Steps start at
//! about 3 pixels of contour motion and adapt: they shrink when the centre wins and grow back when
//! the maximum lies at a step.

use super::pose_ops::{move_along_ray, object_axes, rotate_about_origin, shift_in_image};
use super::{evidence, Shape, StereoScorer, BLOCK};
use crate::geometry::Pose;

/// Settings of the local search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalParams {
    /// Contour motion of one initial step, pixels.
    pub step_px: f32,
    /// Smallest step as a fraction of the initial step.
    pub min_step_fraction: f32,
    /// Largest step as a multiple of the initial step (steps grow while a step keeps winning;
    /// 1 for tracking, where the object moves little between frames).
    pub max_step_factor: f32,
    /// Round-robin passes over all DOFs at full resolution.
    pub passes: u32,
    /// Passes at each coarser level before those, where the scorer has them (a wider basin of
    /// convergence: a pixel at half resolution covers two).
    pub coarse_passes: u32,
    /// Poses that show different numbers of contour points are compared by their
    /// [`evidence`](super::evidence) above this response, not by their mean.
    pub evidence_threshold: f32,
    /// Stop early once a whole pass moves the contour by less than about this many pixels
    /// (see `contour_motion_px`); 0 runs every pass. Tracking stops this way: the response
    /// of pixel-rounded contours is a little rough, so passes after the first few only jitter
    /// by a pixel or two.
    pub converged_px: f32,
    /// Score the refined pose once more at the end for [`Refined::response`] (one block more);
    /// without it the response is the best of the last DOF's blocks, at the pose before its
    /// sub-pixel move (tracking, where a frame's blocks are few), and [`Refined::points`]
    /// counts the (thinned) points of that block.
    pub final_score: bool,
    /// Contour points per camera to score (thinned evenly, see
    /// [`StereoScorer::block_thinned`]); `usize::MAX` for all.
    pub max_points: usize,
    /// Before refining, scan the image shifts within this many 8×8 blocks each way of the start
    /// (a window of `2n × 2n` blocks) at the coarsest level, at the start's distance and at
    /// [`LocalParams::start_scan_depth`] nearer and farther, and start from the best; 0 scans
    /// nothing. It widens the basin of convergence from a few pixels to `8n` coarse pixels: a
    /// start off by half the object's diameter is beyond what the 8×8 blocks of the DOF steps see.
    pub start_scan_blocks: u32,
    /// The start scan's relative distance change (`1/(1+f)` and `1+f` times the start's
    /// distance along its viewing ray, besides the start's own).
    pub start_scan_depth: f32,
    /// Also refine from the start turned upright: its model up axis turned onto the rig's up
    /// direction ([`StereoRig::up_in_left`](crate::geometry::StereoRig::up_in_left)), its origin
    /// and turn about up kept (with the start scan: scanned and unscanned, as the start itself);
    /// the better by evidence wins. The object is assumed roughly upright, as the global search
    /// assumes: from a start tilted by 20° the tilts barely move while depth and image shift fit
    /// the tilted contour to whatever edges are near (a wrong local optimum, response ≈ 0.3), and
    /// the upright start is within the object's real tilt of a few degrees.
    pub upright_restart: bool,
}

impl Default for LocalParams {
    /// 3 px steps (the paper), down to 1/8, 4 passes.
    fn default() -> Self {
        LocalParams {
            step_px: 3.0,
            min_step_fraction: 0.125,
            max_step_factor: 1.0,
            passes: 4,
            coarse_passes: 0,
            evidence_threshold: EVIDENCE_THRESHOLD,
            converged_px: 0.0,
            final_score: true,
            max_points: usize::MAX,
            start_scan_blocks: 0,
            start_scan_depth: 0.1,
            upright_restart: false,
        }
    }
}

/// The default response above which a contour point counts as evidence (between the response
/// of clutter, ≈0.1, and of a matched edge, ≈0.8).
pub const EVIDENCE_THRESHOLD: f32 = 0.3;

/// What a refinement did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// The refined pose.
    pub pose: Pose,
    /// The stereo response at the refined pose (0..1).
    pub response: f32,
    /// Blocks scored.
    pub blocks: u32,
    /// Contour points at the refined pose (both cameras), for [`evidence`](super::evidence).
    pub points: u32,
}

/// The DOFs of a shape, in round-robin order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dof {
    Depth,
    Tilt1,
    Tilt2,
    Spin,
}

// Depth second: every DOF's 8×8 blocks also align the contour in the image, and depth judged
// before that alignment, from a start a few pixels off, barely moves (tracking a mug that
// recedes 1 mm a frame fell behind by a frame's motion each frame with depth first).
const FULL_DOFS: [Dof; 4] = [Dof::Tilt1, Dof::Depth, Dof::Tilt2, Dof::Spin];
const PROXY_DOFS: [Dof; 3] = [Dof::Depth, Dof::Tilt1, Dof::Tilt2];

fn apply(pose: &Pose, dof: Dof, amount: f32, up_in_model: glam::Vec3) -> Pose {
    if amount == 0.0 {
        return *pose;
    }
    let [up, t1, t2] = object_axes(pose, up_in_model);
    match dof {
        Dof::Depth => move_along_ray(pose, amount),
        Dof::Tilt1 => rotate_about_origin(pose, t1, amount),
        Dof::Tilt2 => rotate_about_origin(pose, t2, amount),
        Dof::Spin => rotate_about_origin(pose, up, amount),
    }
}

/// How far the contour moves from pose `a` to pose `b`, pixels, about: the origin's motion across
/// the view, the depth change (as size and disparity change) and the turn at the object's rim.
fn contour_motion_px(a: &Pose, b: &Pose, f: f32, radius: f32, baseline: f32) -> f32 {
    let z = a.translation.length().max(0.05);
    let d = b.translation - a.translation;
    let along = d.dot(a.translation) / z;
    let across = (d - a.translation * (along / z)).length();
    let angle = super::pose_ops::rotation_angle_between(&a.rotation, &b.rotation);
    f / z * (across + libm::fabsf(along) * radius.max(baseline) / z + angle * radius)
}

/// Vertex of the parabola through `(−1, a)`, `(0, b)`, `(1, c)`, clamped to ±0.5 (0 if flat or not a maximum).
fn parabola_peak(a: f32, b: f32, c: f32) -> f32 {
    let d = a - 2.0 * b + c;
    if d < -1e-9 {
        (0.5 * (a - c) / d).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The response at the pose itself (shift 0, 0) and the number of contour points it is a mean over.
pub fn score<S: StereoScorer>(scorer: &mut S, shape: Shape, pose: &Pose) -> (f32, u32) {
    let mut out = [0.0; BLOCK * BLOCK];
    let n = scorer.block(shape, pose, 0, 0, &mut out);
    (out[0], n)
}

/// Refine `pose` for `shape`: `coarse_passes` at each coarser level the scorer has (coarsest
/// first), then `passes` at full resolution. Leaves the scorer at full resolution.
pub fn refine<S: StereoScorer>(
    scorer: &mut S,
    shape: Shape,
    pose: &Pose,
    params: &LocalParams,
) -> Refined {
    if params.start_scan_blocks == 0 && !params.upright_restart {
        return refine_levels(scorer, shape, pose, params);
    }
    // Restarts: from the start and (with `upright_restart`) from it turned upright; each from the
    // best shift of its scan (with a start scan) and from itself. The better by evidence wins (a
    // start turned by 20° often scores best shifted, but refines better unshifted); the first
    // wins ties.
    let tau = params.evidence_threshold;
    let upright = params
        .upright_restart
        .then(|| turned_upright(pose, scorer.up_in_model(), scorer.rig().up_in_left));
    let mut best: Option<Refined> = None;
    let mut blocks = 0;
    for start in core::iter::once(*pose).chain(upright) {
        let mut consider = |r: Refined| {
            blocks += r.blocks;
            if best.is_none_or(|b| {
                evidence(r.response, r.points, tau) > evidence(b.response, b.points, tau)
            }) {
                best = Some(r);
            }
        };
        if params.start_scan_blocks > 0 {
            scorer.set_level(scorer.levels().max(1) - 1);
            let (scanned, n) = start_scan(scorer, shape, &start, params);
            let mut r = refine_levels(scorer, shape, &scanned, params);
            r.blocks += n;
            consider(r);
        }
        consider(refine_levels(scorer, shape, &start, params));
    }
    match best {
        Some(r) => Refined { blocks, ..r },
        // Unreachable: the start itself is always refined.
        None => refine_levels(scorer, shape, pose, params),
    }
}

/// `pose` turned about its origin so that its model up axis `up_in_model` points along
/// `up_in_camera` (by the shortest arc: the turn about up is kept).
fn turned_upright(pose: &Pose, up_in_model: glam::Vec3, up_in_camera: glam::Vec3) -> Pose {
    let now = (pose.rotation * up_in_model).normalize_or(up_in_camera);
    let fix = glam::Mat3::from_quat(glam::Quat::from_rotation_arc(
        now,
        up_in_camera.normalize_or(glam::Vec3::NEG_Y),
    ));
    Pose::new(fix * pose.rotation, pose.translation)
}

/// [`refine`] without the start scan.
fn refine_levels<S: StereoScorer>(
    scorer: &mut S,
    shape: Shape,
    pose: &Pose,
    params: &LocalParams,
) -> Refined {
    let mut pose = *pose;
    let mut blocks = 0;
    if params.coarse_passes > 0 {
        // Coarsest first: each level's basin is twice the one below.
        for level in (1..scorer.levels()).rev() {
            scorer.set_level(level);
            let r = refine_at(scorer, shape, &pose, params, params.coarse_passes);
            pose = r.pose;
            blocks += r.blocks;
        }
    }
    scorer.set_level(0);
    let r = refine_at(scorer, shape, &pose, params, params.passes);
    Refined {
        blocks: blocks + r.blocks,
        ..r
    }
}

/// The best start near `pose` at the scorer's current level: every shift of a `2n × 2n`-block
/// window centred on it ([`LocalParams::start_scan_blocks`]), at three distances along its ray;
/// returns that pose and the blocks scored. Poses are compared by their [`evidence`]: at another
/// distance the contour has other points.
pub(crate) fn start_scan<S: StereoScorer>(
    scorer: &mut S,
    shape: Shape,
    pose: &Pose,
    params: &LocalParams,
) -> (Pose, u32) {
    let k = scorer.rig().left;
    let n = params.start_scan_blocks.min(16);
    let half = (n as i32) * BLOCK as i32;
    let f = params.start_scan_depth.clamp(0.0, 1.0);
    let d0 = pose.translation.length();
    let tau = params.evidence_threshold;
    let scan = super::Scan {
        left_only: false,
        // Not thinned: with 64 points per camera fewer starts converged (`grab eval`).
        max_points: params.max_points,
        orientation_contrast: false,
    };
    let mut best = (*pose, f32::MIN);
    let mut blocks = 0;
    for factor in [1.0, 1.0 / (1.0 + f), 1.0 + f] {
        let at = if factor == 1.0 {
            *pose
        } else {
            move_along_ray(pose, d0 * (factor - 1.0))
        };
        // The window's points are those of the pose itself (the shifts move them all alike).
        let mut grid = [0.0f32; BLOCK * BLOCK];
        let points = scorer.block_thinned(shape, &at, 0, 0, scan.max_points, &mut grid);
        blocks += 1;
        let mut found = (0i32, 0i32, f32::MIN);
        scorer.window_max(
            shape,
            &at,
            (-half, -half),
            (2 * n, 2 * n),
            scan,
            |ox, oy, i, v| {
                // Ties keep the earlier block; the centre is preferred on exact ties only by order.
                if v > found.2 {
                    found = (ox + (i % BLOCK) as i32, oy + (i / BLOCK) as i32, v);
                }
            },
        );
        blocks += 4 * n * n;
        let e = evidence(found.2, points, tau);
        if found.2 > f32::MIN && e > best.1 {
            best = (shift_in_image(&at, &k, found.0 as f32, found.1 as f32), e);
        }
    }
    (best.0, blocks)
}

/// [`refine`] at the scorer's current level with `passes` passes.
fn refine_at<S: StereoScorer>(
    scorer: &mut S,
    shape: Shape,
    pose: &Pose,
    params: &LocalParams,
    passes: u32,
) -> Refined {
    let k = scorer.rig().left;
    let up = scorer.up_in_model();
    let radius = scorer.radius().max(0.005);
    let baseline = scorer.rig().right_from_left.translation.length();
    let dofs: &[Dof] = match shape {
        Shape::Full => &FULL_DOFS,
        Shape::Proxy => &PROXY_DOFS,
    };
    // Initial steps from size and distance: `step_px` of contour motion.
    let z = pose.translation.length().max(0.05);
    let f = k.fx.max(1.0);
    let initial = |dof: Dof| match dof {
        // Both the size change and the disparity change move the contours.
        Dof::Depth => params.step_px * z * z / (f * radius.max(baseline)),
        _ => params.step_px * z / (f * radius),
    };
    let mut steps = [0.0f32; 4];
    for (i, d) in dofs.iter().enumerate() {
        steps[i] = initial(*d);
    }
    let mut pose = *pose;
    let mut best = 0.0;
    let mut best_points = 0;
    let mut blocks = 0;
    let half = (BLOCK / 2) as i32;
    let mut grids = [[0.0f32; BLOCK * BLOCK]; 3];
    for _ in 0..passes.max(1) {
        let pass_start = pose;
        for (di, &dof) in dofs.iter().enumerate() {
            let step = steps[di];
            let mut counts = [0u32; 3];
            for ((g, s), n) in grids
                .iter_mut()
                .zip([-1.0f32, 0.0, 1.0])
                .zip(counts.iter_mut())
            {
                let candidate = apply(&pose, dof, s * step, up);
                *n = scorer.block_thinned(shape, &candidate, -half, -half, params.max_points, g);
                blocks += 1;
            }
            // Compare the three poses by evidence (they may show different numbers of points).
            let tau = params.evidence_threshold;
            for (g, n) in grids.iter_mut().zip(counts) {
                for v in g.iter_mut() {
                    *v = evidence(*v, n, tau);
                }
            }
            // Arg-max over 3×8×8.
            let (mut bk, mut bi) = (1usize, 0usize);
            let mut bv = f32::MIN;
            for (kk, g) in grids.iter().enumerate() {
                for (i, v) in g.iter().enumerate() {
                    // Ties go to the unchanged pose and the centre shift: no drift on flat ground.
                    if *v > bv || (*v == bv && kk == 1 && i == (half as usize) * (BLOCK + 1)) {
                        bv = *v;
                        bk = kk;
                        bi = i;
                    }
                }
            }
            let (ix, iy) = ((bi % BLOCK) as i32, (bi / BLOCK) as i32);
            let g = &grids[bk];
            let at = |x: i32, y: i32| g[(y as usize) * BLOCK + x as usize];
            let sx = if ix > 0 && ix < BLOCK as i32 - 1 {
                parabola_peak(at(ix - 1, iy), bv, at(ix + 1, iy))
            } else {
                0.0
            };
            let sy = if iy > 0 && iy < BLOCK as i32 - 1 {
                parabola_peak(at(ix, iy - 1), bv, at(ix, iy + 1))
            } else {
                0.0
            };
            let vals = [grids[0][bi], grids[1][bi], grids[2][bi]];
            let sk = match bk {
                1 => parabola_peak(vals[0], vals[1], vals[2]),
                0 => -1.0,
                _ => 1.0,
            };
            let moved = apply(&pose, dof, sk * step, up);
            let (tx, ty) = ((ix - half) as f32 + sx, (iy - half) as f32 + sy);
            pose = shift_in_image(&moved, &k, tx, ty);
            best = bv / counts[bk].max(1) as f32 + tau;
            best_points = counts[bk];
            // Adapt: the centre won → finer; a step won → longer, up to `max_step_factor` times
            // the initial size (so a far start can travel).
            let min = initial(dof) * params.min_step_fraction;
            steps[di] = if bk == 1 {
                (step * 0.6).max(min)
            } else {
                (step * 1.5).min(initial(dof) * params.max_step_factor.max(1.0))
            };
        }
        if params.converged_px > 0.0
            && contour_motion_px(&pass_start, &pose, f, radius, baseline) < params.converged_px
        {
            break;
        }
    }
    if !params.final_score {
        return Refined {
            pose,
            response: if best_points > 0 && best.is_finite() {
                best.clamp(0.0, 1.0)
            } else {
                0.0
            },
            blocks,
            points: best_points,
        };
    }
    let (response, points) = score(scorer, shape, &pose);
    blocks += 1;
    Refined {
        pose,
        response: if response.is_finite() { response } else { best },
        blocks,
        points,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::{Intrinsics, StereoRig};
    use glam::Vec3;

    /// A scorer whose response is a smooth bump around a true pose, in image units: the distance of
    /// the projected origin and of a projected "handle" point from their true images.
    pub struct Bump {
        pub rig: StereoRig,
        pub truth: Pose,
        pub handle: Vec3,
    }

    /// The camera's up direction (the head pitched down) that the bump scenes use.
    pub const UP_IN_CAMERA: Vec3 = Vec3::new(0.0, -0.8, 0.6);

    impl Bump {
        /// A bump around an upright object at `position` (left camera), turned `yaw` about up,
        /// with its handle point 6 cm out and 5 cm up.
        pub fn upright(position: Vec3, yaw: f32) -> Bump {
            Bump {
                rig: rig(),
                truth: super::super::pose_ops::upright_pose(Vec3::Z, UP_IN_CAMERA, position, yaw),
                handle: Vec3::new(0.06, 0.0, 0.05),
            }
        }
    }

    impl StereoScorer for Bump {
        fn rig(&self) -> &StereoRig {
            &self.rig
        }
        fn up_in_model(&self) -> Vec3 {
            Vec3::Z
        }
        fn radius(&self) -> f32 {
            0.045
        }
        fn block(
            &mut self,
            shape: Shape,
            pose: &Pose,
            ox: i32,
            oy: i32,
            out: &mut [f32; 64],
        ) -> u32 {
            let k = self.rig.left;
            let kr = self.rig.right;
            let rl = self.rig.right_from_left;
            let pts = [Vec3::ZERO, Vec3::new(0.0, 0.0, 0.09), self.handle];
            let n = if shape == Shape::Full { 3 } else { 2 };
            for j in 0..8 {
                for i in 0..8 {
                    let mut d2 = 0.0;
                    for p in &pts[..n] {
                        let a = pose.transform_point(*p);
                        let b = self.truth.transform_point(*p);
                        let s = glam::Vec2::new((ox + i) as f32, (oy + j) as f32);
                        let (pa, pb) = (k.project(a).unwrap() + s, k.project(b).unwrap());
                        let (qa, qb) = (
                            kr.project(rl.transform_point(a)).unwrap() + s,
                            kr.project(rl.transform_point(b)).unwrap(),
                        );
                        d2 += (pa - pb).length_squared() + (qa - qb).length_squared();
                    }
                    out[(j * 8 + i) as usize] = libm::expf(-d2 / (2.0 * 6.0 * 6.0 * n as f32));
                }
            }
            2 * n as u32
        }
    }

    pub fn rig() -> StereoRig {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 543.6,
            fy: 543.6,
            cx: 319.5,
            cy: 239.5,
        };
        StereoRig::new_checked(
            k,
            k,
            Pose::from_translation(Vec3::new(-0.06, 0.0, 0.0)),
            Vec3::new(0.0, -0.8, 0.6),
        )
        .unwrap()
    }

    #[test]
    fn refinement_converges_on_a_smooth_bump() {
        let mut s = Bump::upright(Vec3::new(0.03, 0.02, 0.28), 0.4);
        let truth = s.truth;
        // Start 15 mm off and 12° turned.
        let start = rotate_about_origin(
            &Pose::new(
                truth.rotation,
                truth.translation + Vec3::new(0.012, -0.006, 0.008),
            ),
            truth.rotation * Vec3::Z,
            0.2,
        );
        let r = refine(
            &mut s,
            Shape::Full,
            &start,
            &LocalParams {
                passes: 12,
                ..LocalParams::default()
            },
        );
        assert!(
            (r.pose.translation - truth.translation).length() < 0.002,
            "{:?}",
            r.pose.translation - truth.translation
        );
        assert!(
            super::super::pose_ops::rotation_angle_between(&r.pose.rotation, &truth.rotation)
                < 0.05
        );
        assert!(r.response > 0.95, "{}", r.response);
    }

    #[test]
    fn a_converged_refinement_stops_early() {
        let mut s = Bump::upright(Vec3::new(0.03, 0.02, 0.28), 0.4);
        let truth = s.truth;
        let start = Pose::new(
            truth.rotation,
            truth.translation + Vec3::new(0.004, 0.0, 0.0),
        );
        let all = LocalParams {
            passes: 6,
            ..LocalParams::default()
        };
        let early = LocalParams {
            converged_px: 1.0,
            final_score: false,
            ..all
        };
        let a = refine(&mut s, Shape::Full, &start, &all);
        let b = refine(&mut s, Shape::Full, &start, &early);
        assert_eq!(a.blocks, 6 * 12 + 1);
        assert!(b.blocks < a.blocks && b.blocks % 12 == 0, "{}", b.blocks);
        assert!((b.pose.translation - truth.translation).length() < 0.002);
        // Without the final score the response is the last block's best, close to the truth's.
        assert!(
            b.response > 0.9 && b.points == 6,
            "{} {}",
            b.response,
            b.points
        );
    }

    #[test]
    fn a_start_scan_reaches_a_far_start() {
        let mut s = Bump::upright(Vec3::new(0.03, 0.02, 0.28), 0.4);
        let truth = s.truth;
        // 30 mm across the view: about 58 px, far outside the bump (σ = 6 px).
        let start = Pose::new(
            truth.rotation,
            truth.translation + Vec3::new(0.03, 0.0, 0.0),
        );
        let plain = LocalParams {
            passes: 8,
            ..LocalParams::default()
        };
        let scanned = LocalParams {
            start_scan_blocks: 8,
            ..plain
        };
        let a = refine(&mut s, Shape::Full, &start, &plain);
        let b = refine(&mut s, Shape::Full, &start, &scanned);
        assert!(
            (b.pose.translation - truth.translation).length() < 0.002,
            "{:?}",
            b.pose.translation - truth.translation
        );
        assert!(
            b.response > 0.95 && b.response >= a.response,
            "{} {}",
            b.response,
            a.response
        );
        // The scan (three distances: a block for the points and 16×16 blocks each) and both
        // refinements.
        assert_eq!(b.blocks, 3 * (1 + 256) + 2 * a.blocks);
    }

    #[test]
    fn an_upright_restart_recovers_a_tilted_start() {
        let mut s = Bump::upright(Vec3::new(0.03, 0.02, 0.28), 0.4);
        let truth = s.truth;
        // Tilted by 40° about an axis across the view, 3 mm off: too far for two passes.
        let [_, t1, _] = object_axes(&truth, Vec3::Z);
        let start = rotate_about_origin(
            &Pose::new(
                truth.rotation,
                truth.translation + Vec3::new(0.003, 0.0, 0.0),
            ),
            t1,
            0.7,
        );
        let plain = LocalParams {
            passes: 2,
            ..LocalParams::default()
        };
        let restarted = LocalParams {
            upright_restart: true,
            ..plain
        };
        let a = refine(&mut s, Shape::Full, &start, &plain);
        let b = refine(&mut s, Shape::Full, &start, &restarted);
        let up_error = |p: &Pose| super::super::pose_ops::pose_errors(&truth, p, Vec3::Z).up;
        assert!(up_error(&a.pose) > 0.1, "{}", up_error(&a.pose));
        assert!(up_error(&b.pose) < 0.02, "{}", up_error(&b.pose));
        assert!((b.pose.translation - truth.translation).length() < 0.002);
        assert!(b.response > a.response, "{} {}", b.response, a.response);
        // Both starts refined alike.
        assert_eq!(b.blocks, 2 * a.blocks);
    }

    #[test]
    fn turning_upright_keeps_the_origin_and_the_turn_about_up() {
        let up_cam = Vec3::new(0.0, -0.8, 0.6);
        let truth =
            super::super::pose_ops::upright_pose(Vec3::Z, up_cam, Vec3::new(0.03, 0.02, 0.28), 0.4);
        let [_, t1, t2] = object_axes(&truth, Vec3::Z);
        let tilted = rotate_about_origin(&rotate_about_origin(&truth, t1, 0.3), t2, -0.2);
        let u = turned_upright(&tilted, Vec3::Z, up_cam);
        let e = super::super::pose_ops::pose_errors(&truth, &u, Vec3::Z);
        assert!(e.up < 1e-3 && e.translation == 0.0, "{e:?}");
        assert!(e.about_up.abs() < 0.05, "{e:?}");
        assert!(u.is_valid(1e-4));
    }

    #[test]
    fn parabola() {
        assert_eq!(parabola_peak(1.0, 2.0, 1.0), 0.0);
        assert!((parabola_peak(1.0, 2.0, 1.5) - 0.1666).abs() < 1e-3);
        assert_eq!(parabola_peak(1.0, 1.0, 1.0), 0.0);
    }
}
