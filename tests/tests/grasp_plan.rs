//! Grasp selection against the committed reachability map.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{select_grasp, MapSpace, MUG_RULES};
use grab_core::plan::astar::CellSpace;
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
                    assert!(map.is_reachable(g.palm, g.direction, 1e-3, g.shoulder));
                    let space = MapSpace::new(&map, g.shoulder);
                    let cell = space.cell_of(g.palm).unwrap();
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
    // More shoulder positions never lose a grasp.
    let object = Pose::new(
        Mat3::from_rotation_z(std::f32::consts::PI),
        Vec3::new(0.255, 0.11, -0.05),
    );
    assert!(select_grasp(&map, &MUG_RULES, &object, &[ShoulderPosition::Stand]).is_some());
    let far = Pose::new(Mat3::IDENTITY, Vec3::new(1.0, 0.0, 0.0));
    assert!(select_grasp(&map, &MUG_RULES, &far, &ShoulderPosition::ALL).is_none());
}
