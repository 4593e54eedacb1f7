//! Zero allocation, proven, for the closed-loop grasp controller: every cycle of the search spread
//! over frames, tracking, grasp selection, A*, the trajectory and the follower. The storage (maps,
//! sessions, the CNS buffer, the model) and the rendered images exist before counting starts.

use grab_cli::grasp_trial::{render_pairs, sim_config, Shared};
use grab_core::controller::{Controller, FrameInput};
use grab_core::grasp::MUG_RULES;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{GraspController, GraspResources, Phase};
use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::Arm;
use grab_core::model::blob::Model;
use grab_core::plan::session::{MapPlanSession, SessionConfig};
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_hal_mock::rng::Rng;
use grab_hal_mock::world::initial_posture;
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn the_grasp_loop_does_not_allocate() {
    let size = (640, 480);
    let shared = Shared::new().unwrap();
    let placement = shared.sampler.sample(&mut Rng::new(11), 1_000_000).unwrap();
    let config = sim_config(size);
    let pairs = render_pairs(placement.cup_in_torso, 11, size, config.gaze, 8).unwrap();
    let model = Model::from_bytes(&shared.model_blob).unwrap();
    let maps = [
        *shared.sampler.map(Arm::Left),
        *shared.sampler.map(Arm::Right),
    ];
    let mut left = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
    let mut right = Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()));
    let mut cns = vec![0u8; CnsLayout::new(size.0, size.1).unwrap().buffer_len()];
    let gaze = config.gaze;
    let mut controller = GraspController::new(
        GraspResources {
            model: &model,
            rules: &MUG_RULES,
            maps: [Some(&maps[0]), Some(&maps[1])],
            sessions: [&mut *left, &mut *right],
            cns_buffer: &mut cns,
            extra_obstacles: &[],
        },
        config,
    )
    .unwrap();
    let mut state = JointState::zeroed();
    state.position = initial_posture();
    state.position[0] = gaze[0];
    state.position[1] = gaze[1];
    let mut previous = JointCommand::hold(&state, 0.8);
    let ((phases, frames), n) = count_allocations(|| {
        let mut phases = [false; 2];
        let mut frames = 0;
        for cycle in 0..900u64 {
            let now = Instant::from_micros(12_000 * (cycle + 1));
            state.time = now;
            let stereo = (cycle % 3 == 0).then(|| {
                frames += 1;
                let (l, r) = &pairs[(cycle / 3) as usize % pairs.len()];
                fn image(d: &[u8], size: (usize, usize), now: Instant) -> CameraImage<'_> {
                    CameraImage {
                        image: GrayImage::new_checked(d, size.0, size.1, size.0).unwrap(),
                        time: now,
                        exposure_us: 8000,
                    }
                }
                StereoPair {
                    left: image(l, size, now),
                    right: image(r, size, now),
                }
            });
            let cmd = controller.step(&FrameInput {
                now,
                joints: &state,
                stereo,
                previous: &previous,
            });
            // A perfect body: the joints are where they were commanded.
            state.position = cmd.position;
            previous = cmd;
            match controller.phase() {
                Phase::Approach { .. } => phases[0] = true,
                Phase::Close { .. } | Phase::Lift { .. } | Phase::Holding { .. } => {
                    phases[1] = true
                }
                _ => {}
            }
        }
        (phases, frames)
    });
    assert_eq!(n, 0, "{n} allocations in {frames} frames");
    let seen = controller.object().map(|o| o.in_torso);
    assert!(
        phases[0],
        "the controller never approached: {:?}, {:?}; cup {:?} seen at {seen:?}",
        controller.stats(),
        controller.last_plan(),
        placement.cup_in_torso
    );
    assert!(
        phases[1],
        "the controller never reached the grasp: {:?}",
        controller.phase()
    );
}
