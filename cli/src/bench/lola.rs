//! The LoLA link: cycle latency (state received → command sent) against the simulator, and the
//! codec alone.
//!
//! * `lola_cycle_latency` — hal-nao's client over 10 000 time-scaled simulated cycles (12× faster
//!   than the robot); median and p90 in the result, p99.9 in `extra`. Peer: the plain client a
//!   team would write first (blocking read, `rmp-serde` decode into a struct, `rmp-serde` encode,
//!   write), timed from the end of the read to the end of the write over 3 000 cycles. Limit: one
//!   `write` of the encoded command on a Unix socket.
//! * `lola_codec` — decode one 896-byte state and encode one command. Peer: `rmp-serde` both
//!   ways. Limit: copying the same bytes.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use grab_core::robot::JointCommand;
use grab_hal::bus::JointBus;
use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig, SimState};
use grab_hal_nao::bus::{LolaBus, LolaConfig};
use grab_hal_nao::lola::{decode_state_into, encode_command, LolaCommand, LolaState};
use serde::Serialize;

use super::{time, Bench};

const SCALE: f64 = 12.0;

#[derive(Serialize)]
struct PlainCommand {
    #[serde(rename = "Position")]
    position: Vec<f32>,
    #[serde(rename = "Stiffness")]
    stiffness: Vec<f32>,
    #[serde(rename = "Chest")]
    chest: Vec<f32>,
    #[serde(rename = "LEar")]
    l_ear: Vec<f32>,
    #[serde(rename = "REar")]
    r_ear: Vec<f32>,
    #[serde(rename = "LEye")]
    l_eye: Vec<f32>,
    #[serde(rename = "REye")]
    r_eye: Vec<f32>,
    #[serde(rename = "LFoot")]
    l_foot: Vec<f32>,
    #[serde(rename = "RFoot")]
    r_foot: Vec<f32>,
    #[serde(rename = "Skull")]
    skull: Vec<f32>,
}

fn plain_command(s: &SimState) -> PlainCommand {
    PlainCommand {
        position: s.positions().unwrap_or_else(|| vec![0.0; 25]),
        stiffness: s.stiffness.clone(),
        chest: vec![0.0; 3],
        l_ear: vec![0.0; 10],
        r_ear: vec![0.0; 10],
        l_eye: vec![0.0; 24],
        r_eye: vec![0.0; 24],
        l_foot: vec![0.0; 3],
        r_foot: vec![0.0; 3],
        skull: vec![0.0; 12],
    }
}

fn socket(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("grab-bench-lola-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    dir.join(name)
}

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// hal-nao's client: `cycles` latencies in µs, and how many answers were late.
fn client_latencies(cycles: usize) -> Option<(Vec<f64>, u64)> {
    let path = socket("client");
    let sim = LolaSim::spawn(LolaSimConfig::new(&path, SCALE)).ok()?;
    let mut bus = LolaBus::connect(LolaConfig::time_scaled(&path, SCALE)).ok()?;
    let mut lat = Vec::with_capacity(cycles);
    let start = Instant::now();
    while lat.len() < cycles && start.elapsed() < Duration::from_secs(60) {
        if let Ok(s) = bus.read_state() {
            if bus.write_command(&JointCommand::hold_measured(&s)).is_ok() {
                lat.push(bus.last_latency_us().unwrap_or(0) as f64);
            }
        }
    }
    let late = bus.stats().late;
    drop(bus);
    sim.stop();
    Some((lat, late))
}

/// The plain blocking rmp-serde client.
fn plain_latencies(cycles: usize) -> Option<Vec<f64>> {
    let path = socket("plain");
    let sim = LolaSim::spawn(LolaSimConfig::new(&path, SCALE)).ok()?;
    let mut s = UnixStream::connect(&path).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(1))).ok()?;
    let mut buf = [0u8; 896];
    let mut lat = Vec::with_capacity(cycles);
    while lat.len() < cycles {
        s.read_exact(&mut buf).ok()?;
        let t = Instant::now();
        let state: SimState = rmp_serde::from_slice(&buf).ok()?;
        let bytes = rmp_serde::to_vec_named(&plain_command(&state)).ok()?;
        s.write_all(&bytes).ok()?;
        lat.push(t.elapsed().as_nanos() as f64 * 1e-3);
    }
    drop(s);
    sim.stop();
    Some(lat)
}

/// Register the LoLA stages.
pub fn register(b: &mut Bench) {
    if b.wants("lola_cycle_latency") {
        if let (Some((mut ours, late)), Some(mut plain)) =
            (client_latencies(10_000), plain_latencies(3_000))
        {
            ours.sort_by(f64::total_cmp);
            plain.sort_by(f64::total_cmp);
            // Limit: one write of a command on a Unix socket (the other end drained by a thread).
            let (mut a, mut c) = match UnixStream::pair() {
                Ok(p) => p,
                Err(_) => return,
            };
            let drain = std::thread::spawn(move || {
                let mut sink = [0u8; 65536];
                while let Ok(n) = c.read(&mut sink) {
                    if n == 0 {
                        break;
                    }
                }
            });
            let mut cmd = Vec::new();
            let _ = encode_command(
                &LolaCommand::from_joint_command(&JointCommand::zeroed()),
                &mut cmd,
            );
            let limit = time(b.budget_ms, || {
                let _ = a.write_all(&cmd);
            });
            drop(a);
            let _ = drain.join();
            let (median, p90) = (quantile(&ours, 0.5), quantile(&ours, 0.9));
            b.push("lola_cycle_latency", "us", median, p90)
                .peer("blocking_rmp_serde_client", quantile(&plain, 0.5))
                .limit("unix_socket_write_command", limit.median_ns * 1e-3)
                .extra("p999", quantile(&ours, 0.999))
                .extra("max", quantile(&ours, 1.0))
                .extra("cycles", ours.len() as u64)
                .extra("late", late)
                .extra("peer_p999", quantile(&plain, 0.999))
                .extra("time_scale", SCALE);
        }
    }
    if b.wants("lola_codec") {
        let mut rng_state = SimStateSource::new();
        let bytes = rng_state.bytes();
        let mut state = LolaState::zeroed();
        let mut out = Vec::with_capacity(2048);
        let mut cmd = LolaCommand::from_joint_command(&JointCommand::zeroed());
        let ours = time(b.budget_ms, || {
            if decode_state_into(&bytes, &mut state).is_ok() {
                cmd.position = state.position;
                cmd.stiffness = state.stiffness;
                let _ = encode_command(&cmd, &mut out);
            }
        });
        let peer = time(b.budget_ms, || {
            if let Ok(s) = rmp_serde::from_slice::<SimState>(&bytes) {
                let _ = rmp_serde::to_vec_named(&plain_command(&s));
            }
        });
        let mut dst = vec![0u8; bytes.len() + out.len()];
        let src: Vec<u8> = bytes.iter().chain(out.iter()).copied().collect();
        let limit = time(b.budget_ms, || {
            dst.copy_from_slice(std::hint::black_box(&src));
        });
        b.push_ns("lola_codec", ours)
            .peer("rmp_serde_decode_encode", peer.median_ns)
            .limit("memcpy_same_bytes", limit.median_ns);
    }
}

/// One state message as the simulator sends it (taken off its socket).
struct SimStateSource;

impl SimStateSource {
    fn new() -> Self {
        SimStateSource
    }

    fn bytes(&mut self) -> Vec<u8> {
        let path = socket("codec");
        let Ok(sim) = LolaSim::spawn(LolaSimConfig::new(&path, SCALE)) else {
            return Vec::new();
        };
        let mut buf = vec![0u8; 896];
        if let Ok(mut s) = UnixStream::connect(&path) {
            let _ = s.set_read_timeout(Some(Duration::from_secs(1)));
            let _ = s.read_exact(&mut buf);
        }
        sim.stop();
        buf
    }
}
