//! The core's fast kinematics against the simulated world's body: the NAO's URDF computed by the
//! `k` crate (`grab_hal_mock::urdf_body`), an independent description. Over 10 000 random
//! configurations within the joint limits (both arms, both hands' openings, the head), the palm
//! (gripper point), elbow, wrist, the 8 phalanges' ends and the cameras must agree to 0.05 mm,
//! the lower-arm direction, the hand frame's and the cameras' axes to 1e-5.
//!
//! The core computes in `f32` from its own constants; the URDF body in `f64` from the URDF
//! text. A palm that ignores WristYaw (the map's reference point, 12.31 mm off the lower-arm
//! axis) fails this at once; the test checks that it would.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::joints::{Arm, Joint, JOINT_COUNT};
use grab_core::kinematics::arm::{fingers, forward_unchecked};
use grab_core::kinematics::head::{head_cameras, EyeMount};
use grab_hal_mock::urdf_body::UrdfBody;

/// Positions: 0.05 mm.
const POSITION_TOLERANCE: f32 = 5e-5;
/// Unit directions: 1e-5.
const DIRECTION_TOLERANCE: f32 = 1e-5;
/// Random configurations.
const SAMPLES: usize = 10_000;

/// SplitMix64: a small seeded generator, so the configurations are the same on every run.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi]`.
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (lo as f64 + (hi - lo) as f64 * u) as f32
    }
}

/// A joint vector with every joint uniform within its limits (hands: opening 0 … 1).
fn random_joints(rng: &mut SplitMix64) -> [f32; JOINT_COUNT] {
    let mut q = [0.0; JOINT_COUNT];
    for (i, v) in q.iter_mut().enumerate() {
        let (lo, hi) = Joint::from_index(i).unwrap().limits();
        *v = rng.range(lo, hi);
    }
    q
}

/// Largest differences seen, with the sample they were seen at.
#[derive(Default, Debug)]
struct Worst {
    palm: (f32, usize),
    elbow: (f32, usize),
    wrist: (f32, usize),
    phalanges: (f32, usize),
    hand_origin: (f32, usize),
    cameras: (f32, usize),
    lower_arm_dir: (f32, usize),
    hand_axes: (f32, usize),
    camera_axes: (f32, usize),
}

fn note(worst: &mut (f32, usize), value: f32, sample: usize) {
    // NaN counts as the worst.
    if value.is_nan() || value > worst.0 {
        *worst = (value, sample);
    }
}

fn axes_error(a: &Mat3, b: &Mat3) -> f32 {
    [
        (a.x_axis - b.x_axis).length(),
        (a.y_axis - b.y_axis).length(),
        (a.z_axis - b.z_axis).length(),
    ]
    .into_iter()
    .fold(0.0, f32::max)
}

/// Compare the core with the URDF body over the seeded configurations; `palm_of` gives the
/// core's palm for an arm and its joints (the real one, or a broken one to see the test fail).
fn compare(palm_of: impl Fn(Arm, &[f32; 5]) -> Vec3) -> Worst {
    let body = UrdfBody::nao();
    let mut rng = SplitMix64(0x5EED_0F0D_A5A5_u64);
    let mut w = Worst::default();
    for n in 0..SAMPLES {
        let q = random_joints(&mut rng);
        let urdf = body.pose(&q);
        for (slot, arm) in [Arm::Left, Arm::Right].into_iter().enumerate() {
            let joints = arm.joints().map(|j| q[j.index()]);
            let opening = q[arm.hand().index()];
            let core = forward_unchecked(arm, &joints);
            let u = &urdf.arms[slot];
            note(&mut w.palm, (palm_of(arm, &joints) - u.palm).length(), n);
            note(&mut w.elbow, (core.elbow - u.elbow).length(), n);
            note(&mut w.wrist, (core.wrist - u.wrist).length(), n);
            note(
                &mut w.hand_origin,
                (core.hand.translation - u.hand.translation).length(),
                n,
            );
            note(
                &mut w.lower_arm_dir,
                (core.lower_arm_dir - u.lower_arm_dir).length(),
                n,
            );
            note(
                &mut w.hand_axes,
                axes_error(&core.hand.rotation, &u.hand.rotation),
                n,
            );
            for (s, &(a, b)) in fingers(arm, &joints, opening).iter().zip(&u.phalanges) {
                note(
                    &mut w.phalanges,
                    (s.a - a).length().max((s.b - b).length()),
                    n,
                );
            }
        }
        let cams = head_cameras(q[0], q[1], &EyeMount::DEFAULT).unwrap();
        for (core, u) in [
            (&cams.left_cam_in_torso, &urdf.torso_from_left_camera),
            (&cams.right_cam_in_torso, &urdf.torso_from_right_camera),
        ] {
            let (core, u): (&Pose, &Pose) = (core, u);
            note(
                &mut w.cameras,
                (core.translation - u.translation).length(),
                n,
            );
            note(
                &mut w.camera_axes,
                axes_error(&core.rotation, &u.rotation),
                n,
            );
        }
    }
    w
}

#[test]
fn core_kinematics_agree_with_the_urdf_body() {
    let w = compare(|arm, q| forward_unchecked(arm, q).palm);
    println!("largest differences (value, sample): {w:#?}");
    for (name, (value, sample), tolerance) in [
        ("palm", w.palm, POSITION_TOLERANCE),
        ("elbow", w.elbow, POSITION_TOLERANCE),
        ("wrist", w.wrist, POSITION_TOLERANCE),
        ("hand frame origin", w.hand_origin, POSITION_TOLERANCE),
        ("phalanx ends", w.phalanges, POSITION_TOLERANCE),
        ("camera positions", w.cameras, POSITION_TOLERANCE),
        ("lower-arm direction", w.lower_arm_dir, DIRECTION_TOLERANCE),
        ("hand frame axes", w.hand_axes, DIRECTION_TOLERANCE),
        ("camera axes", w.camera_axes, DIRECTION_TOLERANCE),
    ] {
        assert!(
            value <= tolerance,
            "{name}: the core is {value:e} off the URDF body at sample {sample} (tolerance \
             {tolerance:e}); all: {w:?}"
        );
    }
}

/// The comparison has teeth: a palm that ignores WristYaw (turning the hand about the forearm
/// moves the URDF's gripper point on a 12.31 mm circle, a chord of up to 19.4 mm within
/// WristYaw's limits) is found, far beyond the tolerance.
#[test]
fn a_palm_that_ignores_wrist_yaw_would_fail() {
    let w = compare(|arm, q| {
        let mut q = *q;
        q[4] = 0.0;
        forward_unchecked(arm, &q).palm
    });
    assert!(w.palm.0 > 0.019, "{:?}", w.palm);
    assert!(w.palm.0 > 100.0 * POSITION_TOLERANCE);
}

/// `grab ik` round trips through the independent body: for 10 000 random arm configurations
/// within the limits, the URDF's palm and forearm direction are solved by the core's inverse
/// kinematics (no roll wanted), and every solution, put back through the URDF body, lands within
/// 0.5 mm of that palm with the forearm along that direction. None may fail.
#[test]
fn inverse_kinematics_round_trips_through_the_urdf_body() {
    use grab_core::kinematics::arm::{inverse, IkRequest};
    let body = UrdfBody::nao();
    let mut rng = SplitMix64(0x1c0f_fee5);
    let (mut worst_palm, mut worst_dir) = (0.0f32, 0.0f32);
    let mut failures = Vec::new();
    for sample in 0..SAMPLES {
        let arm = [Arm::Left, Arm::Right][sample % 2];
        let q = random_joints(&mut rng);
        let q5 = arm.joints().map(|j| q[j.index()]);
        let want = body.arm(arm, &q5, 1.0);
        let sols = inverse(arm, &IkRequest::new(want.palm, want.lower_arm_dir)).unwrap();
        if sols.is_empty() {
            failures.push((arm, q5));
            continue;
        }
        for s in sols.iter() {
            let got = body.arm(arm, &s.joints, 1.0);
            worst_palm = worst_palm.max((got.palm - want.palm).length());
            worst_dir = worst_dir.max(got.lower_arm_dir.angle_between(want.lower_arm_dir));
        }
    }
    println!("worst palm {worst_palm:e} m, direction {worst_dir:e} rad");
    assert!(
        failures.is_empty(),
        "{} failures: {:?}",
        failures.len(),
        &failures[..failures.len().min(5)]
    );
    assert!(worst_palm <= 5e-4, "palm {worst_palm} m off");
    assert!(worst_dir <= 1e-3, "direction {worst_dir} rad off");
}
