//! Zero allocation, proven, for per-frame grasp planning: grasp selection, A*, waypoint
//! realisation, the Bezier path and the trajectory follower of `PlanSession`, re-planned while the
//! object moves. The session's storage is boxed before counting starts.

use glam::{Mat3, Vec3};
use grab_core::geometry::Pose;
use grab_core::grasp::{leg_obstacles, object_obstacle, MUG_BODY, MUG_RULES};
use grab_core::joints::Arm;
use grab_core::plan::session::{GraspScene, MapPlanSession, SessionConfig};
use grab_core::reach::{ReachMap, ShoulderPosition};
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

static LEFT_MAP: &[u8] = include_bytes!("../../cli/assets/reach/left_20mm.reach");

#[test]
fn the_counter_sees_a_box() {
    let (b, n) = count_allocations(|| Box::new([0u8; 64]));
    assert_eq!(b.len(), 64);
    assert!(n >= 1);
}

#[test]
fn replanning_and_following_do_not_allocate() {
    let mut session = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let ((plans, steps), n) = count_allocations(|| {
        let map = ReachMap::<13824>::parse(LEFT_MAP).unwrap();
        let mut joints = [1.5, 0.15, -1.2, -0.5, 0.0];
        let (mut plans, mut steps) = (0, 0);
        for frame in 0..12 {
            let object = Pose::new(
                Mat3::from_rotation_z(1.0),
                Vec3::new(0.12, 0.08 + 0.001 * frame as f32, -0.06),
            );
            let [l, r] = leg_obstacles();
            let obstacles = [
                object_obstacle(&object, Vec3::Z, MUG_BODY.0, MUG_BODY.1),
                l,
                r,
            ];
            let scene = GraspScene {
                object_in_torso: object,
                rules: &MUG_RULES,
                shoulder: ShoulderPosition::Stand,
                joints,
                obstacles: &obstacles,
            };
            if session.replan(&map, &scene).is_ok() {
                plans += 1;
            }
            for _ in 0..3 {
                if let Ok(s) = session.step() {
                    joints = s.joints;
                    steps += 1;
                }
            }
        }
        (plans, steps)
    });
    assert_eq!(n, 0, "{n} allocations");
    assert_eq!(plans, 12);
    assert_eq!(steps, 36);
}
