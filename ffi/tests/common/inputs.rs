//! Inputs for the examples, from the simulated NAO, and what the Rust API makes of them.
#![allow(dead_code)]

use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use glam::Vec3;
use grab_cli::cmd::detect::{check_sizes, detect_pair};
use grab_cli::formats::calib::{calibration_json, pose_json, read_calibration};
use grab_cli::formats::image::{read_gray, write_pgm};
use grab_cli::grasp_trial::{sim_config, Shared};
use grab_core::controller::{Controller, FrameInput};
use grab_core::detect::tracker::DetectorParams;
use grab_core::grasp::MUG_RULES;
use grab_core::grasp_controller::stereo_cns::CnsLayout;
use grab_core::grasp_controller::{GraspController, GraspResources, Phase};
use grab_core::joints::Arm;
use grab_core::model::blob::Model;
use grab_core::plan::session::{MapPlanSession, SessionConfig};
use grab_core::robot::JointCommand;
use grab_hal::frame_loop::FrameLoop;
use grab_hal_mock::render::RandomScene;
use grab_hal_mock::rng::Rng;
use grab_hal_mock::sim::{SimConfig, SimNao};
use serde_json::json;

use super::work_dir;

/// One stereo pair for `detect`, with `grab detect`'s JSON for it.
#[derive(Clone, Debug)]
pub struct DetectCase {
    /// The scene's seed.
    pub seed: u64,
    /// Left image (PGM).
    pub left: PathBuf,
    /// Right image (PGM).
    pub right: PathBuf,
    /// Calibration (the contract's JSON).
    pub calib: PathBuf,
    /// What `grab detect` prints for it, timings zeroed (see [`mask_timings`]).
    pub expected: String,
}

/// The detect inputs: the mug's model blob and a few rendered scenes (with and without the mug).
pub struct DetectInputs {
    /// `mug.model`.
    pub model: PathBuf,
    /// The pairs.
    pub cases: Vec<DetectCase>,
}

/// Replace the values inside `"timings_us":{…}` by `…` (they are wall-clock times).
pub fn mask_timings(json: &str) -> String {
    let key = "\"timings_us\":{";
    match json.find(key) {
        Some(i) => {
            let start = i + key.len();
            let end = json[start..].find('}').map_or(json.len(), |e| start + e);
            format!("{}…{}", &json[..start], &json[end..])
        }
        None => json.to_string(),
    }
}

/// `grab detect --model M --calib C --left L --right R` as the command computes it (the same
/// functions, the same JSON, timings 0).
pub fn grab_detect_json(model: &Path, calib: &Path, left: &Path, right: &Path) -> String {
    let bytes = grab_cli::cmd::model::model_bytes(model, Vec3::Z).expect("model");
    let model = Model::from_bytes(&bytes).expect("model blob");
    let rig = read_calibration(calib).expect("calibration");
    let (l, r) = (
        read_gray(left).expect("left"),
        read_gray(right).expect("right"),
    );
    check_sizes(&rig, [(&l, left), (&r, right)]).expect("sizes");
    let params = DetectorParams::default();
    let d = detect_pair(&model, rig, &l, &r, &params).expect("detect");
    let found = d.response >= params.accept && d.contrast >= params.decision.min_contrast;
    json!({
        "found": found,
        "response": d.response,
        "contrast": d.contrast,
        "turn_known": d.turn_known,
        "model_in_left": pose_json(&d.pose),
        "timings_us": {"model": 0.0, "cns_both": 0.0, "search_and_refine": 0.0},
        "blocks": d.blocks,
    })
    .to_string()
}

/// The detect inputs, made once per test binary.
pub fn detect_inputs() -> &'static DetectInputs {
    static INPUTS: OnceLock<DetectInputs> = OnceLock::new();
    INPUTS.get_or_init(|| {
        // A fresh directory: only this run's scenes (.ci/ffi-check runs valgrind on each).
        let dir = work_dir("detect").join("inputs");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let model = dir.join("mug.model");
        std::fs::write(&model, grab_cli::cmd::model::builtin_mug_model().unwrap()).unwrap();
        let mesh = grab_hal_mock::mug::mug();
        // Two scenes with the whole mug in both views, one whatever it shows, one without it.
        let visible = (1u64..)
            .filter(|&seed| {
                let scene = RandomScene::generate(seed, &mesh, Vec3::Z, true);
                let v = scene.object_visibility().unwrap();
                v.in_view && v.left >= 0.95 && v.right >= 0.95
            })
            .take(2);
        let mut cases = Vec::new();
        let mut seeds: Vec<(u64, bool)> = visible.map(|s| (s, true)).collect();
        let other = (1u64..)
            .find(|s| seeds.iter().all(|(v, _)| v != s))
            .unwrap();
        seeds.extend([(other, true), (other, false)]);
        for (seed, with_object) in seeds {
            let scene = RandomScene::generate(seed, &mesh, Vec3::Z, with_object);
            let (w, h) = (
                scene.rig.left.width as usize,
                scene.rig.left.height as usize,
            );
            let (mut l, mut r) = (vec![0u8; w * h], vec![0u8; w * h]);
            scene.render(0, &mut l, &mut r);
            let name = format!("scene{seed}{}", if with_object { "" } else { "_empty" });
            let left = dir.join(format!("{name}_left.pgm"));
            let right = dir.join(format!("{name}_right.pgm"));
            let calib = dir.join(format!("{name}_calib.json"));
            write_pgm(&left, &l, w, h).unwrap();
            write_pgm(&right, &r, w, h).unwrap();
            std::fs::write(&calib, calibration_json(&scene.rig).to_string()).unwrap();
            let expected = grab_detect_json(&model, &calib, &left, &right);
            cases.push(DetectCase {
                seed,
                left,
                right,
                calib,
                expected,
            });
        }
        DetectInputs { model, cases }
    })
}

/// Bus cycles of the controller recording: gaze, the search spread over frames, tracking, the
/// first plans and the approach of the simulated NAO.
pub const RECORDED_CYCLES: usize = 420;

/// A closed-loop run of the Rust controller on the simulated NAO, recorded for `controller`.
pub struct Recording {
    /// The recording (format in ffi/examples/controller.cpp).
    pub path: PathBuf,
    /// The model blob the controller used.
    pub model: PathBuf,
    /// The committed reachability maps it used, `[left, right]`.
    pub maps: [PathBuf; 2],
    /// The Rust controller's output, one line per cycle, as `controller` prints it.
    pub expected: Vec<String>,
    /// The phases it went through, as `controller` prints them on stderr.
    pub phases: String,
    /// Stereo pairs in the recording.
    pub pairs: usize,
}

/// One line of the controller's output.
pub fn command_line(cycle: usize, phase: Phase, arm: Option<Arm>, cmd: &JointCommand) -> String {
    let arm = match arm {
        Some(Arm::Left) => 0,
        Some(Arm::Right) => 1,
        None => -1,
    };
    let mut s = format!("{cycle} {} {arm}", phase.name());
    for x in cmd.position.iter().chain(&cmd.stiffness) {
        s.push_str(&format!(" {:08x}", x.to_bits()));
    }
    s
}

struct Recorder<'c, 'a, W: Write> {
    inner: &'c mut GraspController<'a>,
    out: W,
    lines: Vec<String>,
    phases: String,
    last: Option<&'static str>,
    pairs: usize,
}

impl<W: Write> Controller for Recorder<'_, '_, W> {
    fn step(&mut self, input: &FrameInput<'_>) -> JointCommand {
        let w = &mut self.out;
        let mut put = |b: &[u8]| w.write_all(b).expect("write the recording");
        put(&input.now.as_micros().to_le_bytes());
        let s = input.joints;
        put(&s.time.as_micros().to_le_bytes());
        for a in [&s.position, &s.stiffness, &s.temperature, &s.current] {
            for x in a {
                put(&x.to_le_bytes());
            }
        }
        for a in [&input.previous.position, &input.previous.stiffness] {
            for x in a {
                put(&x.to_le_bytes());
            }
        }
        match &input.stereo {
            None => put(&0u32.to_le_bytes()),
            Some(p) => {
                self.pairs += 1;
                put(&1u32.to_le_bytes());
                put(&p.left.time.as_micros().to_le_bytes());
                put(&p.right.time.as_micros().to_le_bytes());
                put(&p.left.exposure_us.to_le_bytes());
                put(&p.right.exposure_us.to_le_bytes());
                for img in [&p.left.image, &p.right.image] {
                    for y in 0..img.height() {
                        put(img.row(y));
                    }
                }
            }
        }
        let cmd = self.inner.step(input);
        let cycle = self.lines.len();
        let phase = self.inner.phase();
        self.lines
            .push(command_line(cycle, phase, self.inner.arm(), &cmd));
        if self.last != Some(phase.name()) {
            if !self.phases.is_empty() {
                self.phases.push_str(" -> ");
            }
            self.phases.push_str(&format!("{}@{cycle}", phase.name()));
            self.last = Some(phase.name());
        }
        cmd
    }
}

/// The recording, made once per test binary: the cup placed as in the zero-allocation test
/// (seed 11), VGA pairs at 30 Hz, the LoLA bus at 83 Hz, no faults.
pub fn recording() -> &'static Recording {
    static REC: OnceLock<Recording> = OnceLock::new();
    REC.get_or_init(|| {
        const SEED: u64 = 11;
        let size = (640usize, 480usize);
        let dir = work_dir("controller");
        let shared = Shared::new().unwrap();
        let placement = shared
            .sampler
            .sample(&mut Rng::new(SEED), 1_000_000)
            .unwrap();
        let sim = SimNao::new(SimConfig {
            seed: SEED,
            width: size.0,
            height: size.1,
            ..SimConfig::default()
        });
        let _world = grab_cli::cup_world::install(&sim, placement.cup_in_torso, SEED).unwrap();
        let model_path = dir.join("mug.model");
        std::fs::write(&model_path, &shared.model_blob).unwrap();
        let model = Model::from_bytes(&shared.model_blob).unwrap();
        let maps = [
            *shared.sampler.map(Arm::Left),
            *shared.sampler.map(Arm::Right),
        ];
        let mut left = Box::new(MapPlanSession::new(Arm::Left, SessionConfig::default()));
        let mut right = Box::new(MapPlanSession::new(Arm::Right, SessionConfig::default()));
        let config = sim_config(size);
        let k = config.cameras.left;
        let mut cns = vec![0u8; CnsLayout::new(size.0, size.1).unwrap().buffer_len()];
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
        let path = dir.join("inputs.rec");
        let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        file.write_all(b"GRABREC1").unwrap();
        file.write_all(&0u32.to_le_bytes()).unwrap(); // the cycle count, written at the end
        for v in [k.width, k.height] {
            file.write_all(&v.to_le_bytes()).unwrap();
        }
        for v in [k.fx, k.fy, k.cx, k.cy] {
            file.write_all(&v.to_le_bytes()).unwrap();
        }
        let mut rec = Recorder {
            inner: &mut controller,
            out: file,
            lines: Vec::new(),
            phases: String::new(),
            last: None,
            pairs: 0,
        };
        let mut lp = FrameLoop::new(sim.camera(), sim.bus(), sim.clock());
        while rec.lines.len() < RECORDED_CYCLES {
            lp.cycle(&mut rec).expect("a cycle of the simulated NAO");
        }
        let (lines, phases, pairs) = (rec.lines, rec.phases, rec.pairs);
        let mut file = rec.out.into_inner().unwrap();
        file.seek(SeekFrom::Start(8)).unwrap();
        file.write_all(&(lines.len() as u32).to_le_bytes()).unwrap();
        drop(file);
        let assets = super::workspace().join("cli/assets/reach");
        Recording {
            path,
            model: model_path,
            maps: [
                assets.join("left_20mm.reach"),
                assets.join("right_20mm.reach"),
            ],
            expected: lines,
            phases,
            pairs,
        }
    })
}
