//! The mock renderer mounts its cameras with its own copy of the head chain; it must agree with
//! the core's head kinematics, or detections on simulated images would be placed wrongly.

use grab_core::kinematics::head::{head_cameras, EyeMount};
use grab_hal_mock::render::left_from_torso;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn mock_and_core_head_chains_agree(yaw in -2.08f32..2.08, pitch in -0.67f32..0.51) {
        let core = head_cameras(yaw, pitch, &EyeMount::DEFAULT).unwrap().left_cam_in_torso;
        let mock = left_from_torso(yaw, pitch).inverse();
        prop_assert!((core.translation - mock.translation).length() < 1e-5);
        let d = (core.rotation - mock.rotation).to_cols_array();
        prop_assert!(d.iter().all(|x| x.abs() < 1e-5), "{:?} vs {:?}", core.rotation, mock.rotation);
    }
}
