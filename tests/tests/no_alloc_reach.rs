//! Zero allocation, proven, for kinematics and the reachability map: FK, IK, the head chain, the
//! direction lookup, parsing the committed map (zero-copy) and its queries.

use glam::Vec3;
use grab_core::joints::Arm;
use grab_core::kinematics::{
    forward, head_cameras, inverse_reference, EyeMount, ReferenceIkRequest,
};
use grab_core::reach::map::DEFAULT_CAPACITY;
use grab_core::reach::spiral::nearest;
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
fn kinematics_and_map_queries_do_not_allocate() {
    let (reached, n) = count_allocations(|| {
        let mut reached = 0usize;
        let map = ReachMap::<DEFAULT_CAPACITY>::parse(LEFT_MAP).unwrap();
        for k in 0..200 {
            let t = k as f32 / 200.0;
            let q = [
                -1.0 + 2.0 * t,
                0.1 + t,
                -1.5 + 3.0 * t,
                -1.4 + 1.3 * t,
                0.5 - t,
            ];
            let pose = forward(Arm::Left, &q).unwrap();
            let sols = inverse_reference(
                Arm::Left,
                &ReferenceIkRequest::new(pose.reference, pose.lower_arm_dir),
            )
            .unwrap();
            reached += sols.len();
            let cams = head_cameras(t - 0.5, 0.3 * t, &EyeMount::DEFAULT).unwrap();
            let _ = cams.up_in_left(Vec3::Z);
            let _ = nearest(pose.lower_arm_dir);
            for s in ShoulderPosition::ALL {
                if map.is_reachable(pose.reference, pose.lower_arm_dir, 0.2, s) {
                    reached += 1;
                }
                let _ = map.nearest_reachable(pose.reference, Vec3::X, s);
            }
        }
        reached
    });
    assert!(reached > 200, "the loop did real work ({reached})");
    assert_eq!(n, 0, "kinematics and map queries allocated {n} times");
}
