//! Grasp selection against the committed reachability map.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{
    closing_hand_collides, hand_collides, object_obstacle, select_grasp, select_reachable_grasp,
    GraspCheck, MapSpace, NoGrasp, MAX_HAND_ROLL, MUG_BODY, MUG_RULES,
};
use grab_core::joints::Arm;
use grab_core::kinematics::arm::{forward, hand_axes, reference_from_palm};
use grab_core::plan::astar::CellSpace;
use grab_core::plan::astar::HandModel;
use grab_core::plan::collision::Cylinder;
use grab_core::plan::realise::RealiseParams;
use grab_core::reach::{ReachMap, ShoulderPosition};

static LEFT: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");

#[test]
fn selected_grasps_match_a_rule_and_the_map() {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let (mut found, mut total) = (0, 0);
    for xi in 0..8 {
        for yi in 0..8 {
            for zi in 0..5 {
                for yaw_i in 0..8 {
                    let p = Vec3::new(
                        0.08 + 0.025 * xi as f32,
                        -0.05 + 0.04 * yi as f32,
                        -0.15 + 0.05 * zi as f32,
                    );
                    let object = Pose::new(
                        Mat3::from_rotation_z(yaw_i as f32 * std::f32::consts::TAU / 8.0),
                        p,
                    );
                    total += 1;
                    let Some(g) = select_grasp(&map, &MUG_RULES, &object, &ShoulderPosition::ALL)
                    else {
                        continue;
                    };
                    found += 1;
                    let rule = &MUG_RULES[g.rule];
                    // The palm goes to the rule's point, the direction lies in the rule's cone ...
                    assert!((g.palm - object.transform_point(rule.point)).length() < 1e-5);
                    let wanted = object.transform_vector(rule.direction).normalize();
                    assert!(g.direction.dot(wanted) >= rule.max_angle.cos() - 1e-5);
                    assert!(
                        (g.angle - g.direction.dot(wanted).clamp(-1.0, 1.0).acos()).abs() < 1e-3
                    );
                    // ... and the map says the arm can do it at that shoulder position.
                    assert!(map.is_reachable(g.reference, g.direction, 1e-3, g.shoulder));
                    let space = MapSpace::new(&map, g.shoulder);
                    let cell = space.cell_of(g.reference).unwrap();
                    let d = space.nearest_direction(cell, g.direction, 1e-3).unwrap();
                    assert!(d.dot(g.direction) > 0.9999);
                    // Nothing scores better among the stand-only choices when stand was chosen.
                    if g.shoulder == ShoulderPosition::Stand {
                        let s = select_grasp(&map, &MUG_RULES, &object, &[ShoulderPosition::Stand])
                            .unwrap();
                        assert_eq!(s.score, g.score);
                    }
                }
            }
        }
    }
    // The handle must face the hand: a minority of poses, but many.
    assert!(found > total / 20 && found < total, "{found} of {total}");
    // A mug in front of the left hand with its handle to the left has a grasp.
    let object = Pose::new(Mat3::from_rotation_z(1.0), Vec3::new(0.12, 0.08, -0.06));
    assert!(select_grasp(&map, &MUG_RULES, &object, &[ShoulderPosition::Stand]).is_some());
    let far = Pose::new(Mat3::IDENTITY, Vec3::new(1.0, 0.0, 0.0));
    assert!(select_grasp(&map, &MUG_RULES, &far, &ShoulderPosition::ALL).is_none());
}

/// The open hand at each mug rule's grasp (its preferred direction, its hand "up") is clear of the
/// mug's body: the hand can get there.
#[test]
fn the_mug_rules_keep_the_open_fingers_out_of_the_body() {
    let hand = HandModel::nao_open();
    let mug = Pose::IDENTITY;
    let body = [object_obstacle(&mug, Vec3::Z, MUG_BODY.0, MUG_BODY.1)];
    for (i, r) in MUG_RULES.iter().enumerate() {
        // The hand model is placed by its reference point (the rule's point is the palm's).
        let reference = reference_from_palm(r.point, hand_axes(r.direction, r.hand_up).2);
        assert!(
            !hand.collides(reference, r.direction, r.hand_up, &body),
            "rule {i} puts the fingers into the body"
        );
        assert!(
            r.direction.dot(r.hand_up).abs() < 1e-5,
            "rule {i}: hand up not across the forearm"
        );
        // The body is close: the fingers reach past the handle's plane but not into the mug.
        let inflated = [Cylinder {
            radius: MUG_BODY.1 + 0.012,
            ..body[0]
        }];
        assert!(
            hand.collides(reference, r.direction, r.hand_up, &inflated),
            "rule {i} is not at the mug"
        );
    }
}

/// The checked selection: inverse kinematics puts the palm exactly on the rule's point, the lower
/// arm inside the cone, the open hand clear, with a clear straight approach; and each failure has
/// its reason.
#[test]
fn reachable_grasps_are_checked_by_inverse_kinematics() {
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    let hand = HandModel::nao_open();
    let (mut found, mut map_only) = (0, 0);
    for xi in 0..6 {
        for yi in 0..6 {
            for yaw_i in 0..6 {
                let object = Pose::new(
                    Mat3::from_rotation_z(0.5 + 0.5 * yaw_i as f32),
                    Vec3::new(0.10 + 0.025 * xi as f32, -0.02 + 0.04 * yi as f32, -0.07),
                );
                let body = [object_obstacle(&object, Vec3::Z, MUG_BODY.0, MUG_BODY.1)];
                let check = GraspCheck {
                    hand_model: &hand,
                    obstacles: &body,
                    approach: 0.03,
                    realise: RealiseParams::default(),
                    wrist_yaw: 0.0,
                };
                let by_map = select_grasp(&map, &MUG_RULES, &object, &[ShoulderPosition::Stand]);
                match select_reachable_grasp(
                    &map,
                    &MUG_RULES,
                    &object,
                    ShoulderPosition::Stand,
                    &check,
                ) {
                    Ok(g) => {
                        found += 1;
                        assert!(by_map.is_some(), "the map is the first filter");
                        let rule = &MUG_RULES[g.choice.rule];
                        let fk = forward(Arm::Left, &g.joints).unwrap();
                        assert!((fk.palm - object.transform_point(rule.point)).length() < 1e-4);
                        assert!((fk.lower_arm_dir - g.choice.direction).length() < 1e-4);
                        let wanted = object.transform_vector(rule.direction).normalize();
                        assert!(fk.lower_arm_dir.dot(wanted) >= rule.max_angle.cos() - 1e-4);
                        assert!(!hand_collides(
                            Arm::Left,
                            &g.joints,
                            ShoulderPosition::Stand,
                            &hand,
                            &body
                        ));
                        assert!(!closing_hand_collides(
                            Arm::Left,
                            &g.joints,
                            ShoulderPosition::Stand,
                            hand.finger_radius,
                            &body
                        ));
                        // The hand turned as the rule wants, within MAX_HAND_ROLL.
                        let up = g.choice.hand_up;
                        let square = (up - fk.lower_arm_dir * up.dot(fk.lower_arm_dir)).normalize();
                        assert!(
                            fk.hand.rotation.z_axis.dot(square) >= MAX_HAND_ROLL.cos() - 1e-4,
                            "rolled {} rad",
                            fk.hand.rotation.z_axis.dot(square).acos()
                        );
                        // The approach: straight back along the lower arm, clear.
                        for (k, a) in g.approach.iter().enumerate() {
                            let back = g.choice.reference - a.waypoint.reference;
                            let want = 0.03 * [1.0, 0.5][k];
                            assert!(
                                (back.length() - want).abs() < 1e-3,
                                "approach {k} at {}",
                                back.length()
                            );
                            assert!(back.normalize().dot(g.choice.direction) > 0.999);
                            assert!(!hand_collides(
                                Arm::Left,
                                &a.joints,
                                ShoulderPosition::Stand,
                                &hand,
                                &body
                            ));
                        }
                    }
                    Err(NoGrasp::NotInMap) => assert!(by_map.is_none()),
                    Err(_) => {
                        assert!(by_map.is_some());
                        map_only += 1;
                    }
                }
            }
        }
    }
    // 216 scenes; 12 have a grasp of the true hand turned as the rules want (the old four-joint
    // palm, which ignored the roll, had over 20).
    assert!(found >= 10, "{found} reachable grasps");
    // The map marks a cell when any point in it is reachable: some map matches are not reachable.
    assert!(map_only > 0);
}

/// The map space's direction lookup (a walk over the spiral's heights) agrees with a scan of the
/// cell's whole set.
#[test]
fn nearest_direction_matches_a_scan_of_the_set() {
    use grab_core::reach::spiral::DIRECTIONS;
    use grab_core::reach::CellIndex;
    let map = ReachMap::<13824>::parse(LEFT).unwrap();
    for shoulder in [ShoulderPosition::Stand, ShoulderPosition::LeanLeft] {
        let space = MapSpace::new(&map, shoulder);
        let rot = shoulder.standing_from_torso().rotation;
        let mut compared = 0;
        for k in 0..3000u32 {
            let cell = [k * 7 % 24, k * 11 % 24, k * 13 % 24];
            let t = k as f32 * 0.618;
            let wanted = Vec3::new(t.cos(), (1.7 * t).sin(), (0.9 * t).cos()).normalize();
            let max_angle = 0.2 + (k % 7) as f32 * 0.3;
            let set = map.cell(CellIndex {
                i: cell[0],
                j: cell[1],
                k: cell[2],
            });
            let w = rot.transpose() * wanted;
            let scan = set
                .iter()
                .map(|i| (i, DIRECTIONS[i].dot(w)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, c)| *c >= max_angle.cos())
                .map(|(i, _)| rot * DIRECTIONS[i]);
            let got = space.nearest_direction(cell, wanted, max_angle);
            match (got, scan) {
                (Some(a), Some(b)) => {
                    assert!(a.dot(wanted) >= b.dot(wanted) - 1e-6, "cell {cell:?}");
                    compared += 1;
                }
                (None, None) => {}
                (a, b) => panic!("cell {cell:?}: walk {a:?}, scan {b:?}"),
            }
        }
        assert!(compared > 300, "{compared}");
    }
}
