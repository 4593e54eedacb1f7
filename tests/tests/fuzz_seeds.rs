//! The seed corpus of the fuzz targets (`fuzz/seeds/<target>/`, README "Reliability: fuzzing").
//!
//! `fuzz_seeds_are_real_inputs` checks that every target has seeds, that the corpus stays small,
//! and that the seeds built to be valid are still read as valid by the program's readers (so a
//! format change cannot leave the fuzzer starting from inputs that fail at the first check).
//! With `GRAB_BLESS=1` it first writes the seeds again: the shipped mug and scenarios, small
//! models built by `grab model build`'s code, cut-outs of the committed reachability maps, a LoLA
//! exchange recorded from the simulator over its socket (the bytes as the client received them,
//! with the simulator's faults), a `.grablog` recorded through `RecordingBus`/`RecordingCamera`,
//! and hand-made images.

use std::cell::RefCell;
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use glam::Vec3;
use grab_cli::figures::Rgb;
use grab_cli::formats::calib::{calibration_json, parse_calibration};
use grab_cli::formats::image::{parse_pgm, parse_png};
use grab_cli::formats::obj::{parse_obj, write_obj};
use grab_cli::model_build::{build_model, BuildOptions};
use grab_cli::plan_scenario::{parse_scenario, LEFT_MAP, RIGHT_MAP};
use grab_core::crc32::crc32;
use grab_core::model::blob::Model;
use grab_core::reach::{DirectionSet, MapGeometry, ReachMap};
use grab_core::robot::JointCommand;
use grab_hal::bus::JointBus;
use grab_hal::camera::{StereoCamera, StereoConfig};
use grab_hal::clock::Clock;
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig, SimFault};
use grab_hal_mock::render::Mesh;
use grab_hal_nao::bus::{LolaBus, LolaConfig};
use grab_hal_nao::clock::MonotonicClock;
use grab_hal_nao::lola::stream::StreamFramer;
use grab_hal_nao::lola::{decode_state, encode_command, LolaCommand};
use grab_hal_nao::replay::{
    Log, Recorder, RecordingBus, RecordingCamera, RecordingClock, EVENT_STOP_REQUESTED,
};
use grab_hal_nao::v4l2::fake::FakeDevice;
use grab_hal_nao::v4l2::{Camera, CameraConfig, V4l2Stereo};

/// Every target of `fuzz/Cargo.toml`.
const TARGETS: [&str; 11] = [
    "obj_model",
    "model_blob",
    "reach_map",
    "calibration",
    "scenario",
    "pgm",
    "png",
    "lola_state",
    "lola_stream",
    "replay_log",
    "yuyv",
];

/// The whole seed corpus stays below this (it is committed).
const MAX_CORPUS_BYTES: u64 = 2 << 20;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn seeds(target: &str) -> PathBuf {
    root().join("fuzz/seeds").join(target)
}

fn files(target: &str) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(seeds(target))
        .unwrap_or_else(|e| panic!("fuzz/seeds/{target}: {e}"))
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    out
}

fn text(b: &[u8]) -> &str {
    std::str::from_utf8(b).expect("a text seed is UTF-8")
}

#[test]
fn fuzz_seeds_are_real_inputs() {
    if std::env::var_os("GRAB_BLESS").is_some() {
        write_all();
    }
    let mut total = 0u64;
    for t in TARGETS {
        let f = files(t);
        assert!(!f.is_empty(), "fuzz/seeds/{t} is empty");
        total += f.iter().map(|(_, b)| b.len() as u64).sum::<u64>();
    }
    assert!(total < MAX_CORPUS_BYTES, "seed corpus is {total} bytes");
    // The seeds made to be valid (named `*.ok.*`, or all of a folder) are read as valid.
    for (name, b) in files("obj_model") {
        assert!(parse_obj(text(&b)).is_ok(), "{name}");
    }
    for (name, b) in files("model_blob") {
        assert!(Model::from_bytes(&b).is_ok(), "{name}");
    }
    for (name, b) in files("reach_map") {
        assert!(ReachMap::<{ usize::MAX }>::parse(&b).is_ok(), "{name}");
    }
    for (name, b) in files("calibration") {
        assert!(parse_calibration(text(&b)).is_ok(), "{name}");
    }
    for (name, b) in files("scenario") {
        assert!(parse_scenario(text(&b)).is_ok(), "{name}");
    }
    for (name, b) in files("pgm") {
        assert!(parse_pgm(&b).is_ok(), "{name}");
    }
    for (name, b) in files("png") {
        assert!(parse_png(&b).is_ok(), "{name}");
    }
    for (name, b) in files("lola_state") {
        assert_eq!(decode_state(&b).is_ok(), name.contains(".ok."), "{name}");
    }
    for (name, b) in files("lola_stream") {
        // A recorded stream (16 bytes of read sizes first) starts with a good message.
        let n = grab_hal_nao::lola::msgpack::value_len(&b[16..]).unwrap();
        assert!(decode_state(&b[16..16 + n]).is_ok(), "{name}");
    }
    for (name, b) in files("replay_log") {
        let log = Log::parse(&b).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(log.states() >= 5, "{name}");
    }
}

fn write(target: &str, name: &str, bytes: &[u8]) {
    let dir = seeds(target);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

fn write_all() {
    for t in TARGETS {
        let _ = std::fs::remove_dir_all(seeds(t));
    }
    meshes_and_models();
    maps();
    texts();
    images();
    lola_exchange();
    replay_log();
    yuyv();
}

/// A tetrahedron with two labels, a small cup (a lathe with a box handle), and the shipped mug.
fn meshes_and_models() {
    let mug = std::fs::read(root().join("cli/assets/mug.obj")).unwrap();
    write("obj_model", "mug.obj", &mug);
    let tetra = "# a tetrahedron, two labels\nv 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\n\
                 o body\nf 1 3 2\nf 1 2 4\nusemtl lid\nf 2/1 3/2 4/3\nf -4//1 -1//1 -2//1\n";
    write("obj_model", "tetra.obj", tetra.as_bytes());
    let forms = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nvn 0 0 1\no thing\nusemtl red\n\
                 f 1/1/1 2/1/1 3/1/1 4/1/1\ns off\ng other\nf -4//1 -2//1 -1//1\n";
    write("obj_model", "index_forms.obj", forms.as_bytes());
    let mut cup = Mesh::lathe(&[(0.0, 0.0), (0.03, 0.0), (0.032, 0.08), (0.0, 0.08)], 8);
    cup.labels = vec![0; cup.faces.len()];
    cup.label_names = vec!["body".into()];
    let handle = Mesh::lathe(&[(0.0, 0.0), (0.006, 0.0), (0.006, 0.03), (0.0, 0.03)], 4);
    let base = cup.vertices.len() as u32;
    cup.vertices.extend(
        handle
            .vertices
            .iter()
            .map(|v| *v + Vec3::new(0.04, 0.0, 0.025)),
    );
    cup.faces
        .extend(handle.faces.iter().map(|f| f.map(|i| i + base)));
    cup.labels
        .extend(std::iter::repeat_n(1, handle.faces.len()));
    cup.label_names.push("handle".into());
    let cup_obj = write_obj(&cup, "a small cup with a handle");
    write("obj_model", "cup.obj", cup_obj.as_bytes());

    for (name, obj, bins, shells) in [
        ("tetra_1x1.model", tetra.to_string(), 1, 1),
        ("cup_1x2.model", cup_obj.clone(), 1, 2),
    ] {
        let (mesh, _) = parse_obj(&obj).unwrap();
        let opts = BuildOptions {
            bins,
            shells,
            ..BuildOptions::default()
        };
        let built = build_model(&mesh, &opts).unwrap();
        assert!(
            built.blob.len() < 32 * 1024,
            "{name}: {} bytes",
            built.blob.len()
        );
        write("model_blob", name, &built.blob);
    }
}

/// Cut-outs of the committed maps: the n³ block of cells with the most directions, as a map of
/// its own (the origin moved to the block's corner).
fn maps() {
    for (arm, map, n) in [("left", LEFT_MAP, 4u32), ("right", RIGHT_MAP, 3)] {
        let m = ReachMap::<{ usize::MAX }>::parse(map).unwrap();
        let g = *m.geometry();
        let mut best = (0usize, [0u32; 3]);
        for k in (0..g.cells[2] - n).step_by(2) {
            for j in (0..g.cells[1] - n).step_by(2) {
                for i in (0..g.cells[0] - n).step_by(2) {
                    let mut sum = 0;
                    for c in block(&g, [i, j, k], n) {
                        sum += m.cell_linear(c).len();
                    }
                    if sum > best.0 {
                        best = (sum, [i, j, k]);
                    }
                }
            }
        }
        let [i, j, k] = best.1;
        let small = MapGeometry {
            cells: [n, n, n],
            origin: g.origin + Vec3::new(i as f32, j as f32, k as f32) * g.cell_size,
            ..g
        };
        let cells: Vec<DirectionSet> = block(&g, best.1, n).map(|c| m.cell_linear(c)).collect();
        let mut out = vec![0u8; small.blob_len()];
        small.write_blob(&cells, &mut out).unwrap();
        write("reach_map", &format!("{arm}_{n}x{n}x{n}_cut.reach"), &out);
    }
}

fn block(g: &MapGeometry, at: [u32; 3], n: u32) -> impl Iterator<Item = usize> + '_ {
    (0..n).flat_map(move |dk| {
        (0..n).flat_map(move |dj| {
            (0..n).map(move |di| {
                g.linear(grab_core::reach::CellIndex {
                    i: at[0] + di,
                    j: at[1] + dj,
                    k: at[2] + dk,
                })
                .unwrap()
            })
        })
    })
}

fn texts() {
    let contract = r#"{"width":640,"height":480,"fx":543.6,"fy":543.6,"cx":319.5,"cy":239.5,
 "right_from_left":{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation":[-0.06,0,0]},
 "up_in_left":[0.0,-0.8,0.6]}"#;
    write("calibration", "contract.json", contract.as_bytes());
    let mut v: serde_json::Value = serde_json::from_str(contract).unwrap();
    v["right"] = serde_json::json!({"fx": 540.0, "fy": 541.0, "cx": 320.0, "cy": 240.0});
    v["comment"] = serde_json::json!("unknown keys are ignored");
    write("calibration", "with_right.json", v.to_string().as_bytes());
    let nao = calibration_json(&grab_hal_mock::render::nao_rig(Vec3::new(0.0, -0.8, 0.6)));
    write("calibration", "nao_rig.json", nao.to_string().as_bytes());

    for f in ["mug_front.json", "mug_obstacle.json"] {
        let b = std::fs::read(root().join("cli/assets/scenarios").join(f)).unwrap();
        write("scenario", f, &b);
    }
    let explicit = r#"{"arm": "right", "shoulder": "sit", "legs": false, "open_list": 64,
 "object": {"pose": {"rotation": [[0,-1,0],[1,0,0],[0,0,1]], "translation": [0.15,-0.08,-0.07]},
            "cylinder": {"height": 0.09, "radius": 0.035, "up": [0,0,1]},
            "rules": [{"point": [0.06,0,0.05], "direction": [0,1,0], "max_angle_deg": 25, "hand_up": [-1,0,0]}]},
 "hand": {"joints": [1.5, -0.15, 1.2, 0.5, 0]},
 "params": {"f_c0": 1, "f_c1": 0.25, "f_h0": 0.5, "f_h1": 0.25, "max_expansions": 500},
 "obstacles": [{"a": [0.12,0,-0.2], "b": [0.12,0,0.1], "radius": 0.02}], "approach": 0.02}"#;
    write("scenario", "explicit.json", explicit.as_bytes());
    let palm = r#"{"object": {"position": [0.17, 0.08, -0.07], "yaw_deg": 86, "rules": "mug"},
 "hand": {"palm": [0.1, 0.15, -0.05], "dir": [1, 0, -1]}, "params": "table-i-3"}"#;
    if parse_scenario(palm).is_ok() {
        write("scenario", "hand_palm.json", palm.as_bytes());
    }
}

/// A PNG with the given IHDR colour type and depth, its image data in stored (uncompressed)
/// deflate blocks.
fn png(width: u32, height: u32, depth: u8, colour: u8, plte: Option<&[u8]>, raw: &[u8]) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let crc = crc32(&out[start..]);
        out.extend_from_slice(&crc.to_be_bytes());
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[depth, colour, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    if let Some(p) = plte {
        chunk(&mut out, b"PLTE", p);
    }
    let mut z = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = raw.chunks(65_535).collect();
    for (i, b) in blocks.iter().enumerate() {
        z.push(u8::from(i + 1 == blocks.len()));
        z.extend_from_slice(&(b.len() as u16).to_le_bytes());
        z.extend_from_slice(&(!(b.len() as u16)).to_le_bytes());
        z.extend_from_slice(b);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &x in raw {
        a = (a + x as u32) % 65_521;
        b = (b + a) % 65_521;
    }
    z.extend_from_slice(&((b << 16) | a).to_be_bytes());
    chunk(&mut out, b"IDAT", &z);
    chunk(&mut out, b"IEND", &[]);
    out
}

fn images() {
    let (w, h) = (24usize, 16usize);
    let px = |x: usize, y: usize| (x * 10 + y * 7) as u8;
    let mut pgm = format!("P5\n# grab\n{w} {h}\n255\n").into_bytes();
    pgm.extend((0..w * h).map(|i| px(i % w, i / w)));
    write("pgm", "gradient.pgm", &pgm);
    let mut low = b"P5 4 3 15 ".to_vec();
    low.extend((0..12).map(|i| i as u8));
    write("pgm", "maxval15.pgm", &low);

    // Each row is a filter byte (0 = none) and the samples.
    let rows = |bytes_per_px: usize, f: &dyn Fn(usize, usize, usize) -> u8| -> Vec<u8> {
        let mut raw = Vec::new();
        for y in 0..h {
            raw.push(0);
            for x in 0..w {
                for c in 0..bytes_per_px {
                    raw.push(f(x, y, c));
                }
            }
        }
        raw
    };
    let gray = rows(1, &|x, y, _| px(x, y));
    write(
        "png",
        "gray8.png",
        &png(w as u32, h as u32, 8, 0, None, &gray),
    );
    let gray16 = rows(2, &|x, y, c| if c == 0 { px(x, y) } else { 0x80 });
    write(
        "png",
        "gray16.png",
        &png(w as u32, h as u32, 16, 0, None, &gray16),
    );
    let ga = rows(2, &|x, y, c| if c == 0 { px(x, y) } else { 255 });
    write(
        "png",
        "gray_alpha.png",
        &png(w as u32, h as u32, 8, 4, None, &ga),
    );
    let palette: Vec<u8> = (0..16u8)
        .flat_map(|i| [i * 16, 255 - i * 16, i * 8])
        .collect();
    let indexed = rows(1, &|x, y, _| ((x + y) % 16) as u8);
    write(
        "png",
        "indexed.png",
        &png(w as u32, h as u32, 8, 3, Some(&palette), &indexed),
    );
    // RGB through the figures' own PNG writer (compressed).
    let mut rgb = Rgb::from_gray(
        &(0..w * h).map(|i| px(i % w, i / w)).collect::<Vec<_>>(),
        w,
        h,
    );
    rgb.data[3 * 5] = 255;
    let tmp = std::env::temp_dir().join(format!("grab-seed-{}.png", std::process::id()));
    rgb.write_png(&tmp).unwrap();
    write("png", "rgb_figure.png", &std::fs::read(&tmp).unwrap());
    let _ = std::fs::remove_file(tmp);
}

fn socket(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("grab-seeds-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("robocup")
}

/// A client of the simulator that records the bytes as they arrive, answering every complete
/// state with the hold of its posture: the exchange with a truncated message, garbage, an extra
/// key, float status values and a missing key among good states.
fn lola_exchange() {
    let path = socket("exchange");
    let faults = [
        (4, SimFault::ExtraKey),
        (6, SimFault::Truncate(300)),
        (8, SimFault::FloatStatus),
        (10, SimFault::Garbage),
        (12, SimFault::MissingKey),
        (14, SimFault::WrongType),
    ];
    let sim = LolaSim::spawn(LolaSimConfig {
        keep_states: 64,
        max_states: Some(18),
        faults: faults.iter().cloned().collect(),
        ..LolaSimConfig::new(&path, 2.0)
    })
    .unwrap();
    let start = Instant::now();
    let mut stream = loop {
        match UnixStream::connect(&path) {
            Ok(s) => break s,
            Err(_) if start.elapsed() < Duration::from_secs(5) => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) => panic!("simulator socket: {e}"),
        }
    };
    stream
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut received = Vec::new();
    let mut reads = Vec::new();
    let mut framer = StreamFramer::new(LolaConfig::default().max_message_bytes);
    let mut chunk = [0u8; 4096];
    let mut cmd_bytes = Vec::new();
    while start.elapsed() < Duration::from_secs(10) {
        let n = match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(_) if sim.is_finished() => break,
            Err(_) => continue,
        };
        received.extend_from_slice(&chunk[..n]);
        reads.push(n);
        // The simulator writes a message at once, a period apart: what is still partial when the
        // next read comes was cut short (the bus's partial timeout).
        let _ = framer.cut_partial();
        if let Some(m) = framer.push(&chunk[..n]).newest {
            if let Ok(s) = decode_state(m) {
                let hold =
                    JointCommand::hold_measured(&s.joint_state(grab_core::time::Instant::ZERO));
                encode_command(&LolaCommand::from_joint_command(&hold), &mut cmd_bytes).unwrap();
                let _ = stream.write_all(&cmd_bytes);
            }
        }
    }
    drop(sim);
    assert!(reads.len() >= 10, "recorded {} reads", reads.len());
    // The read sizes the client saw, as the first 16 bytes the framing target cuts by (u16 LE
    // each, as `Unstructured::int_in_range` reads them), then the bytes.
    let mut seed = Vec::new();
    for r in reads.iter().chain(std::iter::repeat(&4096)).take(8) {
        seed.extend_from_slice(&(*r as u16).to_le_bytes());
    }
    seed.extend_from_slice(&received);
    write("lola_stream", "recorded_exchange.bin", &seed);
    let mut ones = vec![0u8; 16];
    ones.extend_from_slice(&received[..received.len().min(3 * 900)]);
    write("lola_stream", "byte_by_byte.bin", &ones);

    // The messages one by one, framed read by read as the client did: good ones decode, faulty
    // ones do not.
    let mut f = StreamFramer::new(LolaConfig::default().max_message_bytes);
    let mut at = 0;
    let mut k = 0;
    for n in reads {
        let _ = f.cut_partial();
        let r = f.push(&received[at..at + n]);
        at += n;
        if let Some(m) = r.newest {
            let ok = decode_state(m).is_ok();
            k += 1;
            if k <= 7 || !ok {
                let name = format!("{k:02}.{}.msgpack", if ok { "ok" } else { "bad" });
                write("lola_state", &name, m);
            }
            if k == 1 {
                // What the simulator's `Truncate(300)` fault sends.
                write("lola_state", "truncated.bad.msgpack", &m[..300]);
            }
        }
    }
}

/// A log as `grab robot --record` writes it: the LoLA bus and a stereo head (fake V4L2 devices
/// with small frames) behind the recording wrappers.
fn replay_log() {
    let path = socket("record");
    let mut faults = std::collections::BTreeMap::new();
    // The chest button in two states (touch records) and a stall (failed reads).
    faults.insert(
        3,
        SimFault::Press {
            index: 0,
            states: 2,
        },
    );
    faults.insert(6, SimFault::Stall(Duration::from_millis(60)));
    let sim = LolaSim::spawn(LolaSimConfig {
        max_states: Some(40),
        faults,
        ..LolaSimConfig::new(&path, 2.0)
    })
    .unwrap();
    let bus = LolaBus::connect(LolaConfig {
        read_timeout: Duration::from_millis(20),
        ..LolaConfig::time_scaled(&path, 2.0)
    })
    .unwrap();
    let config = CameraConfig {
        width: 8,
        height: 4,
        ..CameraConfig::default()
    };
    // One frame in each camera's queue: the head hands out one pair, after the first state.
    let cam = |seed: u8| {
        let mut c = Camera::open(FakeDevice::new(), config).unwrap();
        c.device_mut()
            .capture(1_000, |x, y| seed.wrapping_add((x * 16 + y * 3) as u8));
        c
    };
    let head = V4l2Stereo::new(cam(1), cam(2), StereoConfig::default(), 0);
    let rec = Rc::new(RefCell::new(Recorder::new(Vec::new()).unwrap()));
    // What `grab robot` writes first: a setup and a (here tiny) model record.
    rec.borrow_mut()
        .setup(r#"{"format":1,"mount":"default"}"#)
        .unwrap();
    rec.borrow_mut().model(b"GRABMDL1").unwrap();
    let mut bus = RecordingBus::new(bus, rec.clone());
    let mut head = RecordingCamera::new(head, rec.clone());
    let mut clock = RecordingClock::new(MonotonicClock::new(), rec.clone());
    let mut states = 0;
    let start = Instant::now();
    while states < 12 && start.elapsed() < Duration::from_secs(10) {
        let read = bus.read_state();
        let _ = bus.take_substitute();
        let Ok(s) = read else { continue };
        states += 1;
        let now = clock.now().unwrap();
        if states == 8 {
            rec.borrow_mut().event(now, EVENT_STOP_REQUESTED).unwrap();
        }
        let _ = head.read_pair();
        bus.write_command(&JointCommand::hold_measured(&s)).unwrap();
    }
    drop(bus);
    drop(head);
    drop(clock);
    drop(sim);
    let bytes = Rc::try_unwrap(rec)
        .ok()
        .expect("one recorder")
        .into_inner()
        .into_inner()
        .unwrap();
    write("replay_log", "recorded_robot.grablog", &bytes);
}

fn yuyv() {
    // [width, height, stride pad, out delta] then a 4×3 YUYV frame (Y = 10·i, chroma 128).
    let mut frame = vec![4, 3, 0, 0];
    frame.extend((0..12).flat_map(|i| [10 * i as u8, 128]));
    write("yuyv", "packed_4x3.bin", &frame);
    let mut padded = vec![4, 3, 6, 0x21];
    padded.extend((0..3).flat_map(|y| (0..14).map(move |i| (y * 14 + i) as u8)));
    write("yuyv", "padded_4x3.bin", &padded);
    let driver: Vec<u8> = (0..200u32).map(|i| (i * 37 % 251) as u8).collect();
    write("yuyv", "driver_script.bin", &driver);
}
