//! A LoLA server on a Unix socket, driven by the simulated body: the robot for `grab-hal-nao`.
//!
//! Every period (12 ms of simulated time; `time_scale` times faster in wall time) it steps the
//! [`Body`], sends one MessagePack state message exactly as a NAO V6 does (13 keys, float32
//! values, `Status` as integers, 896 bytes), and applies the commands it receives. It counts, per
//! state, whether a command came back before the next state went out (`answered` / `missed`).
//!
//! The messages are written with `rmp-serde` from a `serde` struct — an encoder independent of the
//! hand-written decoder in `grab-hal-nao`, so the two check each other.
//!
//! Faults are scheduled by state number ([`SimFault`]): truncated messages, wrong types, missing
//! and extra keys, garbage, a stall, a restart of the server.
//!
//! ```
//! use grab_hal_mock::lola_sim::{LolaSim, LolaSimConfig};
//! let dir = std::env::temp_dir().join(format!("lola-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let sock = dir.join("robocup");
//! let sim = LolaSim::spawn(LolaSimConfig { max_states: Some(3), ..LolaSimConfig::new(&sock, 10.0) }).unwrap();
//! let mut client = std::os::unix::net::UnixStream::connect(&sock).unwrap();
//! let mut first = [0u8; 896];
//! std::io::Read::read_exact(&mut client, &mut first).unwrap();
//! assert_eq!(first[0], 0x8d); // a map of 13 keys
//! drop(client);
//! sim.stop();
//! ```

use std::collections::{BTreeMap, VecDeque};
use std::io::{self, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use grab_core::joints::JOINT_COUNT;
use grab_core::robot::{JointCommand, JointState, TOUCH_COUNT};
use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::world::Body;

/// A fault replacing (or following) one state message.
#[derive(Clone, Debug, PartialEq)]
pub enum SimFault {
    /// Send only the first `n` bytes of the message.
    Truncate(usize),
    /// `Position` holds strings.
    WrongType,
    /// `Position` is left out.
    MissingKey,
    /// An extra key the client must ignore (a valid message).
    ExtraKey,
    /// `Status` as float32 instead of integers (a valid message).
    FloatStatus,
    /// Bytes that are not MessagePack.
    Garbage,
    /// Send nothing for this long (wall time), then go on.
    Stall(Duration),
    /// Close the connection and the socket, stay away this long, listen again.
    Restart(Duration),
    /// Touch sensor `index` (0 = the chest button) reads 1 in this and the next `states - 1`
    /// states (a valid message).
    Press {
        /// LoLA `Touch` index.
        index: usize,
        /// For how many states.
        states: u64,
    },
    /// From this state on, joint `joint` reports `celsius` (a valid message).
    Heat {
        /// Joint index (LoLA order).
        joint: usize,
        /// Temperature reported, °C.
        celsius: f32,
    },
    /// From this state on, joint `joint` reports `amps` (the arm pushing against something; a
    /// valid message).
    Load {
        /// Joint index (LoLA order).
        joint: usize,
        /// Current reported, A.
        amps: f32,
    },
}

/// The body behind a [`LolaSim`], created in the server's thread (so it need not be `Send`):
/// stepped once per period, told every command.
pub trait LolaRobot {
    /// One period of `period_us` simulated µs passed: step, then say what the sensors read
    /// (encoder noise may come from `rng`, the server's seeded stream).
    fn tick(&mut self, period_us: u64, rng: &mut Rng) -> JointState;
    /// A well-formed command arrived.
    fn command(&mut self, command: &JointCommand);
    /// The state of the last tick has gone out: time for slow work (rendering a camera frame)
    /// that must not delay the state, as a real robot's cameras do not delay its joint bus.
    fn after_state(&mut self) {}
    /// The true body now (for [`LolaSim::body`]).
    fn body(&self) -> Body;
}

/// The plain simulated [`Body`] (joints that follow commands), the default robot.
#[derive(Clone, Debug, Default)]
pub struct BodyRobot(pub Body);

impl LolaRobot for BodyRobot {
    fn tick(&mut self, period_us: u64, rng: &mut Rng) -> JointState {
        self.0.step(period_us as f32 * 1e-6);
        self.0.measure(grab_core::time::Instant::ZERO, rng)
    }
    fn command(&mut self, command: &JointCommand) {
        self.0.command(command);
    }
    fn body(&self) -> Body {
        self.0.clone()
    }
}

/// Settings of a [`LolaSim`].
#[derive(Clone, Debug, PartialEq)]
pub struct LolaSimConfig {
    /// Socket path (an old socket file there is replaced).
    pub socket: PathBuf,
    /// Simulated period between states, µs (LoLA: 12 000).
    pub period_us: u64,
    /// Wall-clock speed-up: 1 = real time, 10 = a state every 1.2 ms.
    pub time_scale: f64,
    /// Seed of the encoder noise.
    pub seed: u64,
    /// Stop after sending this many states.
    pub max_states: Option<u64>,
    /// Faults by state number (1 = the first state sent).
    pub faults: BTreeMap<u64, SimFault>,
    /// How many sent states to keep for [`LolaSim::sent_states`].
    pub keep_states: usize,
}

impl LolaSimConfig {
    /// Real LoLA timing divided by `time_scale`, no faults, no limit.
    pub fn new(socket: impl AsRef<Path>, time_scale: f64) -> Self {
        LolaSimConfig {
            socket: socket.as_ref().to_path_buf(),
            period_us: 12_000,
            time_scale,
            seed: 1,
            max_states: None,
            faults: BTreeMap::new(),
            keep_states: 0,
        }
    }

    /// The wall-clock period.
    pub fn wall_period(&self) -> Duration {
        let s = if self.time_scale.is_finite() && self.time_scale > 0.0 {
            self.time_scale
        } else {
            1.0
        };
        Duration::from_micros(self.period_us).div_f64(s)
    }
}

/// A number array as LoLA sends it: float32, integers, or (to inject a fault) strings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Numbers {
    /// Integers.
    Ints(Vec<i32>),
    /// float32.
    Floats(Vec<f32>),
    /// Strings (a wrong type).
    Texts(Vec<String>),
}

/// One state message, field for field as the NAO sends it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Stiffness.
    #[serde(rename = "Stiffness")]
    pub stiffness: Vec<f32>,
    /// Position (absent or of a wrong type when a fault says so).
    #[serde(rename = "Position", skip_serializing_if = "Option::is_none")]
    pub position: Option<Numbers>,
    /// Temperature.
    #[serde(rename = "Temperature")]
    pub temperature: Vec<f32>,
    /// Current.
    #[serde(rename = "Current")]
    pub current: Vec<f32>,
    /// Battery.
    #[serde(rename = "Battery")]
    pub battery: Vec<f32>,
    /// Accelerometer.
    #[serde(rename = "Accelerometer")]
    pub accelerometer: Vec<f32>,
    /// Gyroscope.
    #[serde(rename = "Gyroscope")]
    pub gyroscope: Vec<f32>,
    /// Angles.
    #[serde(rename = "Angles")]
    pub angles: Vec<f32>,
    /// Sonar.
    #[serde(rename = "Sonar")]
    pub sonar: Vec<f32>,
    /// FSR.
    #[serde(rename = "FSR")]
    pub fsr: Vec<f32>,
    /// Touch.
    #[serde(rename = "Touch")]
    pub touch: Vec<f32>,
    /// Status.
    #[serde(rename = "Status")]
    pub status: Numbers,
    /// RobotConfig.
    #[serde(rename = "RobotConfig")]
    pub robot_config: Vec<String>,
    /// A key no NAO sends (fault injection).
    #[serde(rename = "Extra", skip_serializing_if = "Option::is_none", default)]
    pub extra: Option<Vec<f32>>,
}

impl SimState {
    /// The measured positions, if they are numbers.
    pub fn positions(&self) -> Option<Vec<f32>> {
        match &self.position {
            Some(Numbers::Floats(v)) => Some(v.clone()),
            Some(Numbers::Ints(v)) => Some(v.iter().map(|x| *x as f32).collect()),
            _ => None,
        }
    }
}

#[derive(Deserialize)]
struct SimCommand {
    #[serde(rename = "Position")]
    position: Vec<f32>,
    #[serde(rename = "Stiffness")]
    stiffness: Vec<f32>,
}

/// What the simulator saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LolaSimStats {
    /// Messages sent (including faulty ones).
    pub states_sent: u64,
    /// Well-formed commands received.
    pub commands: u64,
    /// States followed by at least one command before the next state (or the end).
    pub answered: u64,
    /// States that got no command before the next state went out.
    pub missed: u64,
    /// Commands beyond the first for one state.
    pub extra_commands: u64,
    /// Command bytes that could not be decoded.
    pub bad_commands: u64,
    /// Clients accepted.
    pub connections: u64,
    /// Faults injected.
    pub faults: u64,
}

struct Shared {
    stats: LolaSimStats,
    sent: VecDeque<(u64, SimState)>,
    body: Body,
    last_command: Option<JointCommand>,
}

/// A running LoLA simulator. [`stop`](LolaSim::stop) (or drop) ends it and removes the socket.
pub struct LolaSim {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
    socket: PathBuf,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl LolaSim {
    /// Bind the socket (now, so a client can connect as soon as this returns) and start serving
    /// the plain simulated [`Body`].
    pub fn spawn(config: LolaSimConfig) -> io::Result<Self> {
        Self::spawn_with(config, || Box::new(BodyRobot::default()))
    }

    /// Like [`spawn`](Self::spawn), serving the robot `make` builds in the server's thread.
    pub fn spawn_with<F>(config: LolaSimConfig, make: F) -> io::Result<Self>
    where
        F: FnOnce() -> Box<dyn LolaRobot> + Send + 'static,
    {
        let listener = bind(&config.socket)?;
        let shared = Arc::new(Mutex::new(Shared {
            stats: LolaSimStats::default(),
            sent: VecDeque::new(),
            body: Body::new(),
            last_command: None,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let socket = config.socket.clone();
        let thread = {
            let shared = shared.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("lola-sim".into())
                .spawn(move || {
                    let mut robot = make();
                    lock(&shared).body = robot.body();
                    run(config, listener, &shared, &stop, &mut *robot)
                })?
        };
        Ok(LolaSim {
            shared,
            stop,
            thread: Some(thread),
            socket,
        })
    }

    /// Counters so far.
    pub fn stats(&self) -> LolaSimStats {
        lock(&self.shared).stats
    }

    /// The most recent sent states with their numbers (as many as `keep_states`).
    pub fn sent_states(&self) -> Vec<(u64, SimState)> {
        lock(&self.shared).sent.iter().cloned().collect()
    }

    /// A copy of the simulated body.
    pub fn body(&self) -> Body {
        lock(&self.shared).body.clone()
    }

    /// The last command received.
    pub fn last_command(&self) -> Option<JointCommand> {
        lock(&self.shared).last_command
    }

    /// Whether the server has ended (`max_states` reached, or an error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Wait until `max_states` have been sent (or `timeout` passes); `true` if finished.
    pub fn wait(&self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while !self.is_finished() {
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        true
    }

    /// Stop serving, close the socket and return the final counters.
    pub fn stop(mut self) -> LolaSimStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.socket);
    }
}

impl Drop for LolaSim {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn bind(path: &Path) -> io::Result<UnixListener> {
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    let l = UnixListener::bind(path)?;
    l.set_nonblocking(true)?;
    Ok(l)
}

struct Link {
    stream: UnixStream,
    buf: Vec<u8>,
    /// Commands received since the last state went out (`None` before the first state).
    since_state: Option<u64>,
}

fn run(
    config: LolaSimConfig,
    mut listener: UnixListener,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
    robot: &mut dyn LolaRobot,
) -> io::Result<()> {
    let period = config.wall_period();
    let mut rng = Rng::new(config.seed);
    // Sensor overrides of the Press/Heat/Load faults: (pressed until state, temperature, current).
    let mut pressed_until = [0u64; TOUCH_COUNT];
    let mut heat: [Option<f32>; JOINT_COUNT] = [None; JOINT_COUNT];
    let mut load: [Option<f32>; JOINT_COUNT] = [None; JOINT_COUNT];
    let mut link: Option<Link> = None;
    let mut next = Instant::now();
    let mut sent = 0u64;
    let mut encoded = Vec::with_capacity(1024);
    loop {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        if config.max_states.is_some_and(|m| sent >= m) {
            // Give the client the rest of this period to answer the last state.
            let end = Instant::now() + period;
            while let Some(l) = link.as_mut() {
                let now = Instant::now();
                if now >= end {
                    break;
                }
                if receive(l, shared, robot, end - now) == Received::Closed {
                    close_books(l, shared);
                    link = None;
                }
            }
            break;
        }
        if link.is_none() {
            match listener.accept() {
                Ok((stream, _)) => {
                    stream.set_nonblocking(false)?;
                    lock(shared).stats.connections += 1;
                    link = Some(Link {
                        stream,
                        buf: Vec::with_capacity(8192),
                        since_state: None,
                    });
                    next = Instant::now();
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    // The robot's clock runs whether anybody listens or not.
                    std::thread::sleep(period.min(Duration::from_millis(2)));
                    continue;
                }
                Err(e) => return Err(e),
            }
        }
        let Some(l) = link.as_mut() else { continue };
        // Read commands until the next tick.
        let now = Instant::now();
        if now < next {
            if receive(l, shared, robot, next - now) == Received::Closed {
                close_books(l, shared);
                link = None;
            }
            continue;
        }
        // Commands already in the socket count for the state they answer.
        let mut closed = false;
        loop {
            match receive(l, shared, robot, Duration::ZERO) {
                Received::Data => {}
                Received::Idle => break,
                Received::Closed => {
                    closed = true;
                    break;
                }
            }
        }
        if closed {
            close_books(l, shared);
            link = None;
            continue;
        }
        next += period;
        if next < now {
            next = now + period; // we fell behind (a stall): do not burst
        }
        // One tick: close the books on the previous state, step the body, send the next state.
        close_books(l, shared);
        let mut js = robot.tick(config.period_us, &mut rng);
        lock(shared).body = robot.body();
        sent += 1;
        let fault = config.faults.get(&sent).cloned();
        match fault {
            Some(SimFault::Press { index, states }) if index < TOUCH_COUNT => {
                pressed_until[index] = sent + states.max(1) - 1;
            }
            Some(SimFault::Heat { joint, celsius }) if joint < JOINT_COUNT => {
                heat[joint] = Some(celsius)
            }
            Some(SimFault::Load { joint, amps }) if joint < JOINT_COUNT => load[joint] = Some(amps),
            _ => {}
        }
        for (t, until) in js.touch.iter_mut().zip(pressed_until) {
            if sent <= until {
                *t = 1.0;
            }
        }
        for i in 0..JOINT_COUNT {
            if let Some(c) = heat[i] {
                js.temperature[i] = c;
            }
            if let Some(a) = load[i] {
                js.current[i] = a;
            }
        }
        let state = measure(&js, &mut rng, fault.as_ref());
        encoded.clear();
        rmp_serde::encode::write_named(&mut encoded, &state)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.to_string()))?;
        let mut bytes: &[u8] = &encoded;
        match &fault {
            Some(SimFault::Truncate(n)) => bytes = &encoded[..(*n).min(encoded.len())],
            Some(SimFault::Garbage) => bytes = &[0xc1; 16],
            _ => {}
        }
        {
            let mut g = lock(shared);
            g.stats.states_sent += 1;
            if fault.is_some() {
                g.stats.faults += 1;
            }
            if config.keep_states > 0 {
                if g.sent.len() == config.keep_states {
                    g.sent.pop_front();
                }
                g.sent.push_back((sent, state));
            }
        }
        let ok = l.stream.write_all(bytes).is_ok();
        l.since_state = Some(0);
        robot.after_state();
        if !ok {
            link = None;
            continue;
        }
        match fault {
            Some(SimFault::Stall(d)) => {
                sleep_unless(stop, d);
                next = Instant::now();
            }
            Some(SimFault::Restart(d)) => {
                link = None;
                drop(listener);
                let _ = std::fs::remove_file(&config.socket);
                sleep_unless(stop, d);
                listener = bind(&config.socket)?;
            }
            _ => {}
        }
    }
    // The last state's answer: take what is already in the socket first.
    if let Some(mut l) = link {
        while receive(&mut l, shared, robot, Duration::ZERO) == Received::Data {}
        close_books(&l, shared);
    }
    Ok(())
}

/// Count whether the last state sent on `l` was answered.
fn close_books(l: &Link, shared: &Mutex<Shared>) {
    let mut g = lock(shared);
    match l.since_state {
        Some(0) => g.stats.missed += 1,
        Some(n) => {
            g.stats.answered += 1;
            g.stats.extra_commands += n - 1;
        }
        None => {}
    }
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end && !stop.load(Ordering::SeqCst) {
        std::thread::sleep((end - Instant::now()).min(Duration::from_millis(5)));
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Received {
    Data,
    Idle,
    Closed,
}

/// Read and apply commands, waiting up to `wait` for the first bytes.
fn receive(
    l: &mut Link,
    shared: &Mutex<Shared>,
    robot: &mut dyn LolaRobot,
    wait: Duration,
) -> Received {
    match wait_readable(&l.stream, wait) {
        Ok(true) => {}
        Ok(false) => return Received::Idle,
        Err(_) => return Received::Closed,
    }
    let mut chunk = [0u8; 4096];
    match l.stream.read(&mut chunk) {
        Ok(0) => return Received::Closed,
        Ok(n) => l.buf.extend_from_slice(&chunk[..n]),
        Err(e) if e.kind() == io::ErrorKind::Interrupted => return Received::Data,
        Err(_) => return Received::Closed,
    }
    loop {
        if l.buf.is_empty() {
            return Received::Data;
        }
        let mut de = rmp_serde::Deserializer::new(&l.buf[..]);
        let result = SimCommand::deserialize(&mut de);
        let rest = de.get_ref().len();
        let used = l.buf.len() - rest;
        match result {
            Ok(cmd) => {
                l.buf.drain(..used);
                let mut g = lock(shared);
                if cmd.position.len() == JOINT_COUNT && cmd.stiffness.len() == JOINT_COUNT {
                    let mut c = JointCommand::zeroed();
                    c.position.copy_from_slice(&cmd.position);
                    c.stiffness.copy_from_slice(&cmd.stiffness);
                    robot.command(&c);
                    g.body = robot.body();
                    g.last_command = Some(c);
                    g.stats.commands += 1;
                    if let Some(n) = l.since_state.as_mut() {
                        *n += 1;
                    }
                } else {
                    g.stats.bad_commands += 1;
                }
            }
            Err(e) if is_eof(&e) => return Received::Data, // the rest is on its way
            Err(_) => {
                lock(shared).stats.bad_commands += 1;
                l.buf.clear();
                return Received::Data;
            }
        }
    }
}

/// Wait until `stream` has bytes to read (or the peer closed it), with microsecond precision
/// (`ppoll`; socket read timeouts are rounded up to kernel ticks of 4–10 ms).
fn wait_readable(stream: &UnixStream, timeout: Duration) -> io::Result<bool> {
    use nix::poll::{ppoll, PollFd, PollFlags};
    use std::os::fd::AsFd;
    let mut fds = [PollFd::new(stream.as_fd(), PollFlags::POLLIN)];
    let t = nix::sys::time::TimeSpec::from_duration(timeout);
    match ppoll(&mut fds, Some(t), None) {
        Ok(n) => Ok(n > 0),
        Err(nix::errno::Errno::EINTR) => Ok(false),
        Err(e) => Err(io::Error::from_raw_os_error(e as i32)),
    }
}

fn is_eof(e: &rmp_serde::decode::Error) -> bool {
    use rmp_serde::decode::Error as E;
    match e {
        E::InvalidMarkerRead(io) | E::InvalidDataRead(io) => {
            io.kind() == io::ErrorKind::UnexpectedEof
        }
        _ => false,
    }
}

/// The sensor readings `js` as a NAO V6 would send them.
fn measure(js: &JointState, rng: &mut Rng, fault: Option<&SimFault>) -> SimState {
    let position = match fault {
        Some(SimFault::MissingKey) => None,
        Some(SimFault::WrongType) => Some(Numbers::Texts(
            js.position.iter().map(|p| format!("{p}")).collect(),
        )),
        _ => Some(Numbers::Floats(js.position.to_vec())),
    };
    let status = if fault == Some(&SimFault::FloatStatus) {
        Numbers::Floats(vec![0.0; JOINT_COUNT])
    } else {
        Numbers::Ints(vec![0; JOINT_COUNT])
    };
    SimState {
        stiffness: js.stiffness.to_vec(),
        position,
        temperature: js.temperature.to_vec(),
        current: js.current.to_vec(),
        battery: vec![0.93, 2.0, -1.1, 38.0],
        accelerometer: vec![
            (rng.normal() * 0.02) as f32,
            (rng.normal() * 0.02) as f32,
            -9.81,
        ],
        gyroscope: vec![0.0, 0.0, 0.0],
        angles: vec![0.0, 0.0],
        sonar: vec![1.2, 1.3],
        fsr: vec![0.3; 8],
        touch: js.touch.to_vec(),
        status,
        robot_config: vec![
            "P0000073A07S94700017".into(),
            "6.0.0".into(),
            "P0000074A05S93M00061".into(),
            "6.0.0".into(),
        ],
        extra: (fault == Some(&SimFault::ExtraKey)).then(|| vec![1.0, 2.0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_896_bytes_like_the_robot() {
        let mut rng = Rng::new(3);
        let s = measure(
            &Body::new().measure(grab_core::time::Instant::ZERO, &mut rng),
            &mut rng,
            None,
        );
        let bytes = rmp_serde::to_vec_named(&s).unwrap();
        assert_eq!(bytes.len(), 896);
        assert_eq!(bytes[0], 0x8d);
        let back: SimState = rmp_serde::from_slice(&bytes).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn faults_change_the_message() {
        let mut rng = Rng::new(3);
        let js = Body::new().measure(grab_core::time::Instant::ZERO, &mut rng);
        let missing =
            rmp_serde::to_vec_named(&measure(&js, &mut rng, Some(&SimFault::MissingKey))).unwrap();
        assert_eq!(missing[0], 0x8c);
        let extra =
            rmp_serde::to_vec_named(&measure(&js, &mut rng, Some(&SimFault::ExtraKey))).unwrap();
        assert_eq!(extra[0], 0x8e);
    }
}
