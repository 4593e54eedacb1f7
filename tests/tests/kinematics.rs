//! Arm and head kinematics against an independent chain built from NAO.md: 4×4 homogeneous
//! matrices in f64, composed joint by joint (the right arm built directly with its mirrored offsets,
//! not through the core's mirroring), and IK∘FK round trips.

use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::arm::arm_limits;
use grab_core::kinematics::{forward, head_cameras, inverse, EyeMount, IkRequest};
use proptest::prelude::*;

type M4 = [[f64; 4]; 4];

fn mul(a: &M4, b: &M4) -> M4 {
    let mut r = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            r[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

fn trans(x: f64, y: f64, z: f64) -> M4 {
    [
        [1.0, 0.0, 0.0, x],
        [0.0, 1.0, 0.0, y],
        [0.0, 0.0, 1.0, z],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn rot(axis: char, a: f64) -> M4 {
    let (s, c) = a.sin_cos();
    match axis {
        'x' => [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, c, -s, 0.0],
            [0.0, s, c, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        'y' => [
            [c, 0.0, s, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [-s, 0.0, c, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        _ => [
            [c, -s, 0.0, 0.0],
            [s, c, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
    }
}

fn point(m: &M4) -> [f64; 3] {
    [m[0][3], m[1][3], m[2][3]]
}

/// (elbow, palm, lower-arm direction, reference point) of NAO.md's chain; `s` = +1 left, −1 right
/// (mirrored offsets).
fn reference_arm(s: f64, q: &[f64; 5]) -> ([f64; 3], [f64; 3], [f64; 3], [f64; 3]) {
    let shoulder = mul(&trans(0.0, s * 0.098, 0.100), &rot('y', q[0]));
    let upper = mul(&shoulder, &rot('z', q[1]));
    let elbow = mul(&upper, &trans(0.105, s * 0.015, 0.0));
    let forearm = mul(&mul(&elbow, &rot('x', q[2])), &rot('z', q[3]));
    let wrist = mul(&forearm, &trans(0.05595, 0.0, 0.0));
    // The palm (URDF gripper) hangs off the hand frame after WristYaw; the map's reference point
    // lies on the lower-arm axis.
    let hand = mul(&wrist, &rot('x', q[4]));
    let palm = mul(&hand, &trans(0.05775, 0.0, -0.01231));
    let reference = mul(&wrist, &trans(0.05775, 0.0, 0.0));
    let dir = [forearm[0][0], forearm[1][0], forearm[2][0]];
    (point(&elbow), point(&palm), dir, point(&reference))
}

fn close(a: Vec3, b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] as f64 - b[i]).abs() <= tol)
}

#[test]
fn zero_angles_match_the_nao_md_check_value() {
    let (_, palm, _, _) = reference_arm(1.0, &[0.0; 5]);
    for (got, want) in palm.iter().zip([0.2187, 0.113, 0.08769]) {
        assert!((got - want).abs() < 1e-9);
    }
}

fn config(arm: Arm) -> impl Strategy<Value = [f32; 5]> {
    let l = arm_limits(arm);
    (
        l[0].0..l[0].1,
        l[1].0..l[1].1,
        l[2].0..l[2].1,
        l[3].0..l[3].1,
        l[4].0..l[4].1,
    )
        .prop_map(|(a, b, c, d, e)| [a, b, c, d, e])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn fk_matches_the_reference_chain(left in config(Arm::Left), right in config(Arm::Right)) {
        for (arm, q, s) in [(Arm::Left, left, 1.0), (Arm::Right, right, -1.0)] {
            let pose = forward(arm, &q).unwrap();
            let (elbow, palm, dir, reference) = reference_arm(s, &q.map(|x| x as f64));
            prop_assert!(close(pose.elbow, elbow, 2e-6), "{arm:?} elbow {} vs {elbow:?}", pose.elbow);
            prop_assert!(close(pose.palm, palm, 2e-6), "{arm:?} palm {} vs {palm:?}", pose.palm);
            prop_assert!(close(pose.reference, reference, 2e-6));
            prop_assert!(close(pose.lower_arm_dir, dir, 2e-6));
        }
    }

    #[test]
    fn ik_inverts_fk_within_a_tenth_of_a_millimetre(left in config(Arm::Left), right in config(Arm::Right)) {
        for (arm, q) in [(Arm::Left, left), (Arm::Right, right)] {
            let pose = forward(arm, &q).unwrap();
            let mut req = IkRequest::new(pose.palm, pose.lower_arm_dir);
            req.hand_up = Some(pose.hand.rotation.z_axis);
            let sols = inverse(arm, &req).unwrap();
            prop_assert!(!sols.is_empty(), "{arm:?} {q:?}: no solution");
            for s in &sols {
                // Checked again here, independently of the solver's own check.
                let back = forward(arm, &s.joints).unwrap();
                prop_assert!((back.palm - pose.palm).length() <= 1e-4, "{arm:?} {q:?} → {s:?}");
                prop_assert!(s.position_error <= 1e-4);
            }
            let best = forward(arm, &sols[0].joints).unwrap();
            // The direction is a search result (palm exact, ElbowYaw searched for the reference
            // point); near joint limits the search is coarser: within 1.7°.
            prop_assert!(best.lower_arm_dir.dot(pose.lower_arm_dir) > (3e-2f32).cos(), "{arm:?} {q:?}: direction off by {}", best.lower_arm_dir.angle_between(pose.lower_arm_dir));
            // WristYaw from the wanted hand up (exact unless clamped, and q[4] is within limits).
            prop_assert!(best.hand.rotation.z_axis.dot(pose.hand.rotation.z_axis) > 0.999);
        }
    }
}

#[test]
fn unreachable_and_bad_ik_input() {
    // Behind the back, far out, and at the shoulder itself: no solution, no panic.
    for p in [
        Vec3::new(-0.25, 0.1, 0.1),
        Vec3::new(0.5, 0.1, 0.1),
        Vec3::new(0.0, 0.098, 0.1),
    ] {
        assert!(inverse(Arm::Left, &IkRequest::new(p, Vec3::X))
            .unwrap()
            .is_empty());
    }
    assert!(inverse(Arm::Left, &IkRequest::new(Vec3::NAN, Vec3::X)).is_err());
    assert!(inverse(Arm::Right, &IkRequest::new(Vec3::X * 0.2, Vec3::ZERO)).is_err());
}

#[test]
fn head_chain_matches_the_reference() {
    let cv = [
        [0.0, 0.0, 1.0, 0.0],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for (yaw, pitch) in [(0.0, 0.0), (0.7, -0.4), (-1.9, 0.5)] {
        let cams = head_cameras(yaw as f32, pitch as f32, &EyeMount::DEFAULT).unwrap();
        let head = mul(
            &mul(&trans(0.0, 0.0, 0.1265), &rot('z', yaw)),
            &rot('y', pitch),
        );
        for (pose, s) in [
            (cams.left_cam_in_torso, 1.0),
            (cams.right_cam_in_torso, -1.0),
        ] {
            let m = mul(&mul(&head, &trans(0.056, s * 0.030, 0.045)), &cv);
            assert!(close(pose.translation, point(&m), 1e-6));
            for c in 0..3 {
                let col = [m[0][c], m[1][c], m[2][c]];
                assert!(close(pose.rotation.col(c), col, 1e-6));
            }
        }
        let t = cams.right_from_left.translation;
        assert!((t - Vec3::new(-0.06, 0.0, 0.0)).length() < 1e-5);
    }
}
