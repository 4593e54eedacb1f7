//! Zero allocation on the NAO adapter's per-cycle paths: the LoLA codec, the bus's
//! read-state/write-command cycle (the caller's thread; the I/O thread reuses its buffers too),
//! and YUYV → Y with stereo pairing over the fake V4L2 device.

use std::time::Duration;

use grab_core::robot::JointCommand;
use grab_hal::bus::JointBus;
use grab_hal::camera::{StereoCamera, StereoConfig};
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig};
use grab_hal_nao::bus::{LolaBus, LolaConfig};
use grab_hal_nao::lola::{decode_state_into, encode_command, LolaCommand, LolaState};
use grab_hal_nao::v4l2::fake::FakeDevice;
use grab_hal_nao::v4l2::{Camera, CameraConfig, V4l2Stereo};
use grab_tests::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn the_counter_sees_a_vec() {
    let (_v, n) = count_allocations(|| vec![1u8; 10]);
    assert!(n >= 1);
}

#[test]
fn lola_cycle_does_not_allocate() {
    let dir = std::env::temp_dir().join(format!("grab-noalloc-lola-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("robocup");
    let sim = LolaSim::spawn(LolaSimConfig::new(&path, 6.0)).unwrap();
    let mut bus = LolaBus::connect(LolaConfig {
        read_timeout: Duration::from_secs(1),
        ..LolaConfig::time_scaled(&path, 6.0)
    })
    .unwrap();
    // Warm up: the first command grows the encode buffer once.
    let s = bus.read_state().unwrap();
    bus.write_command(&JointCommand::hold_measured(&s)).unwrap();
    let (ok, n) = count_allocations(|| {
        let mut ok = 0;
        for _ in 0..300 {
            if let Ok(s) = bus.read_state() {
                if bus.write_command(&JointCommand::hold_measured(&s)).is_ok() {
                    ok += 1;
                }
            }
        }
        ok
    });
    drop(bus);
    sim.stop();
    assert!(ok >= 290, "{ok} cycles");
    assert_eq!(n, 0, "the LoLA cycle allocated {n} times");

    // The codec on its own, on a message taken from the simulator's encoder.
    let mut msg = Vec::new();
    let mut cmd = LolaCommand::from_joint_command(&JointCommand::zeroed());
    let mut out = Vec::new();
    encode_command(&cmd, &mut out).unwrap();
    msg.extend_from_slice(&out);
    let mut state = LolaState::zeroed();
    let ((), n) = count_allocations(|| {
        for _ in 0..100 {
            let _ = decode_state_into(&msg, &mut state); // a command is not a state: an error
            cmd.position[0] += 0.001;
            encode_command(&cmd, &mut out).unwrap();
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn stereo_capture_does_not_allocate() {
    let config = CameraConfig {
        width: 64,
        height: 48,
        ..CameraConfig::default()
    };
    let l = Camera::open(FakeDevice::new(), config).unwrap();
    let r = Camera::open(FakeDevice::new(), config).unwrap();
    let mut s = V4l2Stereo::new(l, r, StereoConfig::default(), 0);
    // Warm up the fake driver's queues.
    s.cameras_mut().0.device_mut().capture(1, |_, _| 0);
    s.cameras_mut().1.device_mut().capture(1, |_, _| 0);
    s.read_pair().unwrap();
    let (pairs, n) = count_allocations(|| {
        let mut pairs = 0;
        for k in 1..200u64 {
            let t = k * 33_333;
            s.cameras_mut().0.device_mut().capture(t, |x, _| x as u8);
            s.cameras_mut()
                .1
                .device_mut()
                .capture(t + 200, |_, y| y as u8);
            if let Ok(p) = s.read_pair() {
                pairs += usize::from(p.left.image.get(5, 0) == Some(5));
            }
        }
        pairs
    });
    assert_eq!(pairs, 199);
    assert_eq!(n, 0, "stereo capture allocated {n} times");
}
