//! The LoLA joint bus: a [`JointBus`] over the Unix socket of the NAO V6 (`/tmp/robocup`).
//!
//! One I/O thread owns the socket's read side. It reads as soon as bytes arrive, frames the stream
//! into MessagePack values, decodes the **newest** complete state (older complete ones in the same
//! read are skipped and counted) and publishes it. [`LolaBus::read_state`] waits for a state newer
//! than the one it handed out last; [`LolaBus::write_command`] encodes and sends the controller's
//! answer at once, on the caller's thread (no hand-off on the latency path).
//!
//! Every state is answered within its cycle:
//! * if the controller has not answered `answer_budget` after the state arrived, the I/O thread
//!   sends a **safe command** — the last command sent again (the body keeps heading where it was
//!   heading, no jump in position or stiffness), or the measured positions at the measured
//!   stiffness before anything was sent on this connection — so the robot's HAL never sees
//!   silence (a silent client makes a NAO go limp); the controller's late command is then dropped
//!   and counted, and [`JointBus::take_substitute`] tells the frame loop what went out instead;
//! * a message that cannot be decoded (truncated, wrong types, missing keys) is answered with the
//!   safe command, reported once through `read_state` as
//!   [`ErrorKind::Protocol`], and the stream is resynchronised at the next message boundary;
//! * a partial message not completed within `partial_timeout` is a truncated message (the robot
//!   writes each message at once);
//! * when the socket goes away the bus reports [`ErrorKind::Disconnected`] and reconnects with
//!   exponential backoff; a server that stalls gives [`ErrorKind::Timeout`].
//!
//! Everything that goes wrong is counted in [`LolaStats`] (exact, never dropped) and logged as a
//! [`LolaEvent`] (bounded log; overflow is counted) for the caller to drain.
//!
//! ```no_run
//! use grab_hal::bus::JointBus;
//! use grab_hal_nao::bus::{LolaBus, LolaConfig};
//! use grab_core::robot::JointCommand;
//! let mut bus = LolaBus::connect(LolaConfig::default()).unwrap(); // /tmp/robocup
//! let s = bus.read_state().unwrap();
//! bus.write_command(&JointCommand::hold_measured(&s)).unwrap();
//! ```

use std::io::{self, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use grab_hal::bus::{self, ErrorKind, JointBus};
use grab_hal::clock::Clock;

use crate::clock::MonotonicClock;
use crate::lola::stream::StreamFramer;
use crate::lola::{decode_state_into, encode_command, DecodeError, LolaCommand, LolaState};

/// The socket a NAO V6 serves LoLA on.
pub const DEFAULT_SOCKET: &str = "/tmp/robocup";

/// Settings of a [`LolaBus`].
#[derive(Clone, Debug, PartialEq)]
pub struct LolaConfig {
    /// The Unix socket.
    pub socket: PathBuf,
    /// The robot's period between states (12 ms); used to notice cycles the client was too late
    /// for ([`LolaStats::overdue`]).
    pub period: Duration,
    /// How long after a state arrives the controller may take to answer before the safe command
    /// goes out instead. Must be below the robot's period (12 ms).
    pub answer_budget: Duration,
    /// How long [`LolaBus::read_state`] waits for a new state before [`ErrorKind::Timeout`].
    pub read_timeout: Duration,
    /// A partial message older than this is a truncated message.
    pub partial_timeout: Duration,
    /// First reconnection delay; doubles on every failure up to `backoff_max`.
    pub backoff_min: Duration,
    /// Longest reconnection delay.
    pub backoff_max: Duration,
    /// Largest message accepted (bytes); a longer undecodable run is a protocol error.
    pub max_message_bytes: usize,
    /// Capacity of the event log (events past it are counted in [`LolaStats::events_dropped`]).
    pub event_capacity: usize,
}

impl Default for LolaConfig {
    /// `/tmp/robocup`, for the robot's 12 ms period.
    fn default() -> Self {
        LolaConfig {
            socket: PathBuf::from(DEFAULT_SOCKET),
            period: Duration::from_millis(12),
            answer_budget: Duration::from_micros(8_000),
            read_timeout: Duration::from_millis(100),
            partial_timeout: Duration::from_micros(2_000),
            backoff_min: Duration::from_millis(10),
            backoff_max: Duration::from_secs(1),
            max_message_bytes: 16 * 1024,
            event_capacity: 4096,
        }
    }
}

impl LolaConfig {
    /// Settings for a server `scale` times faster than the robot (a time-scaled simulator):
    /// every deadline divided by `scale` (the backoff and the read timeout stay).
    pub fn time_scaled(socket: impl Into<PathBuf>, scale: f64) -> Self {
        let d = LolaConfig::default();
        let s = if scale.is_finite() && scale >= 1.0 {
            scale
        } else {
            1.0
        };
        LolaConfig {
            socket: socket.into(),
            period: d.period.div_f64(s),
            answer_budget: d.answer_budget.div_f64(s),
            partial_timeout: d.partial_timeout.div_f64(s),
            ..d
        }
    }
}

/// Why a safe command was sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafeReason {
    /// The controller did not answer within the budget.
    Late,
    /// The state could not be decoded; the last good state was held.
    BadMessage,
}

/// Something the bus noticed, with the time (bus clock) it happened.
#[derive(Clone, Debug, PartialEq)]
pub enum LolaEvent {
    /// Connected to the socket.
    Connected {
        /// When.
        at: Instant,
    },
    /// A connection attempt failed (the bus retries after `retry_in`).
    ConnectFailed {
        /// When.
        at: Instant,
        /// What the OS said.
        error: io::ErrorKind,
        /// Delay before the next attempt.
        retry_in: Duration,
    },
    /// The connection ended.
    Disconnected {
        /// When.
        at: Instant,
        /// `UnexpectedEof` when the server closed the socket.
        error: io::ErrorKind,
    },
    /// A state message was rejected.
    BadMessage {
        /// When.
        at: Instant,
        /// Why.
        error: DecodeError,
        /// How many bytes were discarded.
        bytes: usize,
    },
    /// Complete states that arrived together with a newer one and were skipped.
    Skipped {
        /// When.
        at: Instant,
        /// How many.
        count: u64,
    },
    /// A safe command was sent.
    SafeCommand {
        /// When.
        at: Instant,
        /// Why.
        reason: SafeReason,
    },
    /// The controller's command came after the safe command for its state and was dropped.
    LateCommand {
        /// When.
        at: Instant,
        /// How long after the state arrived.
        after_us: u64,
    },
}

/// Counters of a [`LolaBus`], exact from the start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LolaStats {
    /// Complete, well-formed states received.
    pub states: u64,
    /// States handed to the caller by `read_state`.
    pub handed: u64,
    /// States skipped because a newer one arrived in the same read.
    pub skipped: u64,
    /// Controller commands sent in time.
    pub commands: u64,
    /// Safe commands sent because the controller was late.
    pub late: u64,
    /// Cycles the client itself was too late for: a state read more than 1.5 periods after the
    /// previous one, or an answer written more than a period after its state arrived. On a loaded
    /// machine (or a robot whose client lacks real-time priority) these are the cycles whose
    /// answer may have reached the robot after the next state.
    pub overdue: u64,
    /// Controller commands dropped because the safe command had gone out.
    pub late_commands: u64,
    /// Messages rejected (truncated, malformed, wrong type, missing key, ...).
    pub bad_messages: u64,
    /// Safe commands sent for rejected messages.
    pub bad_message_answers: u64,
    /// Connections made.
    pub connects: u64,
    /// Connections lost.
    pub disconnects: u64,
    /// Failed connection attempts.
    pub connect_failures: u64,
    /// Sends that failed.
    pub write_errors: u64,
    /// `read_state` calls that timed out.
    pub timeouts: u64,
    /// Events not logged because the log was full.
    pub events_dropped: u64,
}

/// An error of the LoLA bus.
#[derive(Debug, Clone, PartialEq)]
pub enum LolaError {
    /// No new state within the read timeout.
    Timeout,
    /// Not connected (the bus is reconnecting).
    Disconnected,
    /// A message since the last read was rejected (the safe command was sent).
    BadMessage(DecodeError),
    /// The command could not be encoded.
    Encode(crate::lola::EncodeError),
    /// The socket failed while sending.
    Io(io::ErrorKind),
}

impl core::fmt::Display for LolaError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LolaError::Timeout => write!(f, "no LoLA state within the read timeout"),
            LolaError::Disconnected => write!(f, "not connected to the LoLA socket"),
            LolaError::BadMessage(e) => write!(f, "rejected LoLA message: {e}"),
            LolaError::Encode(e) => write!(f, "cannot encode command: {e}"),
            LolaError::Io(e) => write!(f, "LoLA socket error: {e}"),
        }
    }
}

impl std::error::Error for LolaError {}

impl bus::Error for LolaError {
    fn kind(&self) -> ErrorKind {
        match self {
            LolaError::Timeout => ErrorKind::Timeout,
            LolaError::Disconnected | LolaError::Io(_) => ErrorKind::Disconnected,
            LolaError::BadMessage(_) | LolaError::Encode(_) => ErrorKind::Protocol,
        }
    }
}

/// The state the answer is owed to.
#[derive(Clone, Copy, Debug)]
struct Pending {
    seq: u64,
    received: std::time::Instant,
    hold: JointCommand,
}

struct Inner {
    writer: Option<UnixStream>,
    connected: bool,
    stop: bool,
    seq: u64,
    latest: LolaState,
    latest_time: Instant,
    latest_received: Option<std::time::Instant>,
    period: Duration,
    last_good: Option<JointCommand>,
    pending: Option<Pending>,
    bad_since_read: Option<DecodeError>,
    command: LolaCommand,
    encode_buf: Vec<u8>,
    stats: LolaStats,
    events: Vec<LolaEvent>,
    event_capacity: usize,
    last_latency_us: Option<u64>,
    /// The last command sent to the robot on this connection (the client's or a safe one).
    last_sent: Option<JointCommand>,
    /// The last command the client wrote (sent or dropped as late), or the substitute it was
    /// last told about: when it differs from `last_sent`, the robot got something else.
    client_last: Option<JointCommand>,
}

impl Inner {
    fn log(&mut self, e: LolaEvent) {
        if self.events.len() < self.event_capacity {
            self.events.push(e);
        } else {
            self.stats.events_dropped += 1;
        }
    }

    /// Encode and send `cmd`; on failure drop the writer (the reader thread reconnects).
    fn send(&mut self, cmd: &JointCommand) -> Result<(), LolaError> {
        self.command.set_joints(cmd);
        encode_command(&self.command, &mut self.encode_buf).map_err(LolaError::Encode)?;
        let Some(w) = self.writer.as_mut() else {
            return Err(LolaError::Disconnected);
        };
        match w.write_all(&self.encode_buf) {
            Ok(()) => {
                self.last_sent = Some(*cmd);
                Ok(())
            }
            Err(e) => {
                self.stats.write_errors += 1;
                self.writer = None;
                Err(LolaError::Io(e.kind()))
            }
        }
    }

    /// Count an answer written more than a period after its state arrived.
    fn note_answer(&mut self, received: Option<std::time::Instant>) {
        if received.is_some_and(|r| r.elapsed() > self.period) {
            self.stats.overdue += 1;
        }
    }

    fn send_safe(
        &mut self,
        hold: &JointCommand,
        reason: SafeReason,
        at: Instant,
        received: Option<std::time::Instant>,
    ) {
        // Repeat what the robot is already heading to (no jump in position or stiffness); hold
        // the measured posture only when nothing was sent on this connection yet.
        let cmd = self.last_sent.unwrap_or(*hold);
        if self.send(&cmd).is_ok() {
            self.note_answer(received);
            match reason {
                SafeReason::Late => self.stats.late += 1,
                SafeReason::BadMessage => self.stats.bad_message_answers += 1,
            }
            self.log(LolaEvent::SafeCommand { at, reason });
        }
    }
}

struct Shared {
    inner: Mutex<Inner>,
    new_state: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock cannot leave the counters inconsistent enough to matter.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The LoLA joint bus. Dropping it stops its I/O thread and closes the socket.
pub struct LolaBus {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    clock: MonotonicClock,
    config: LolaConfig,
    handed_seq: u64,
    handed_received: Option<std::time::Instant>,
}

impl LolaBus {
    /// Start the bus on its own clock. Connecting happens on the I/O thread (with backoff), so
    /// this succeeds even while the robot's socket is not there yet.
    pub fn connect(config: LolaConfig) -> io::Result<Self> {
        Self::with_clock(config, MonotonicClock::new())
    }

    /// Start the bus, stamping states with `clock` (share it with the frame loop).
    pub fn with_clock(config: LolaConfig, clock: MonotonicClock) -> io::Result<Self> {
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                writer: None,
                connected: false,
                stop: false,
                seq: 0,
                latest: LolaState::zeroed(),
                latest_time: Instant::ZERO,
                latest_received: None,
                period: config.period,
                last_good: None,
                pending: None,
                bad_since_read: None,
                command: LolaCommand::from_joint_command(&JointCommand::zeroed()),
                encode_buf: Vec::with_capacity(2048),
                stats: LolaStats::default(),
                events: Vec::with_capacity(config.event_capacity.min(4096)),
                event_capacity: config.event_capacity,
                last_latency_us: None,
                last_sent: None,
                client_last: None,
            }),
            new_state: Condvar::new(),
        });
        let thread = {
            let shared = shared.clone();
            let config = config.clone();
            std::thread::Builder::new()
                .name("lola-io".into())
                .spawn(move || io_thread(&shared, &config, clock))?
        };
        Ok(LolaBus {
            shared,
            thread: Some(thread),
            clock,
            config,
            handed_seq: 0,
            handed_received: None,
        })
    }

    /// Counters so far.
    pub fn stats(&self) -> LolaStats {
        self.shared.lock().stats
    }

    /// Take the events logged so far.
    pub fn drain_events(&mut self) -> Vec<LolaEvent> {
        std::mem::take(&mut self.shared.lock().events)
    }

    /// Whether the socket is connected now.
    pub fn is_connected(&self) -> bool {
        self.shared.lock().connected
    }

    /// The full newest state (sensors, status, robot config) next to the joint part.
    pub fn latest_state(&self) -> LolaState {
        self.shared.lock().latest.clone()
    }

    /// State received → command written, µs, of the last `write_command` (for a late command
    /// dropped after the safe command, the time it came).
    pub fn last_latency_us(&self) -> Option<u64> {
        self.shared.lock().last_latency_us
    }

    /// Set the LEDs sent with every command (the joint part is replaced by each command).
    pub fn set_leds(&mut self, leds: &LolaCommand) {
        let mut g = self.shared.lock();
        g.command = leds.clone();
    }

    /// The clock states are stamped with.
    pub fn clock(&self) -> MonotonicClock {
        self.clock
    }

    /// The settings.
    pub fn config(&self) -> &LolaConfig {
        &self.config
    }
}

impl Drop for LolaBus {
    fn drop(&mut self) {
        {
            let mut g = self.shared.lock();
            g.stop = true;
            if let Some(w) = g.writer.take() {
                let _ = w.shutdown(std::net::Shutdown::Both);
            }
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl JointBus for LolaBus {
    type Error = LolaError;

    fn read_state(&mut self) -> Result<JointState, LolaError> {
        let deadline = std::time::Instant::now() + self.config.read_timeout;
        let mut g = self.shared.lock();
        loop {
            if g.seq > self.handed_seq {
                self.handed_seq = g.seq;
                self.handed_received = g.latest_received;
                g.stats.handed += 1;
                // A rejected message since the last read is reported in the stats and the log;
                // the newer good state wins.
                g.bad_since_read = None;
                return Ok(g.latest.joint_state(g.latest_time));
            }
            if let Some(e) = g.bad_since_read.take() {
                return Err(LolaError::BadMessage(e));
            }
            if !g.connected && g.writer.is_none() && g.stats.connects > 0 {
                // Lost the link: say so at once, the I/O thread is reconnecting.
                return Err(LolaError::Disconnected);
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                g.stats.timeouts += 1;
                return Err(if g.connected {
                    LolaError::Timeout
                } else {
                    LolaError::Disconnected
                });
            }
            g = self
                .shared
                .new_state
                .wait_timeout(g, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn write_command(&mut self, command: &JointCommand) -> Result<(), LolaError> {
        let mut g = self.shared.lock();
        g.client_last = Some(*command);
        let Some(p) = g.pending else {
            // The safe command already answered this state: drop the late one.
            g.stats.late_commands += 1;
            let at = self.clock.now().unwrap_or(Instant::ZERO);
            let after_us = self
                .handed_received
                .map_or(0, |t| t.elapsed().as_micros() as u64);
            g.last_latency_us = Some(after_us);
            g.log(LolaEvent::LateCommand { at, after_us });
            return if g.connected {
                Ok(())
            } else {
                Err(LolaError::Disconnected)
            };
        };
        g.send(command)?;
        g.note_answer(Some(p.received));
        let latency = p.received.elapsed().as_micros() as u64;
        g.pending = None;
        g.last_latency_us = Some(latency);
        g.stats.commands += 1;
        if p.seq != self.handed_seq {
            // A newer state arrived while the controller worked on the older one.
            g.stats.late_commands += 1;
        }
        Ok(())
    }
    /// What the robot got last, when that is not what the client wrote last: a safe command
    /// went out for a late answer (and the answer was dropped), or a late answer went out for a
    /// newer state and the client's next answer found no state to answer.
    fn take_substitute(&mut self) -> Option<JointCommand> {
        let mut g = self.shared.lock();
        let sent = g.last_sent?;
        if g.client_last.map(|c| bits(&c)) == Some(bits(&sent)) {
            return None;
        }
        g.client_last = Some(sent);
        Some(sent)
    }
}

/// A command's bits (NaN-safe equality).
fn bits(c: &JointCommand) -> [[u32; grab_core::joints::JOINT_COUNT]; 2] {
    [c.position.map(f32::to_bits), c.stiffness.map(f32::to_bits)]
}

const READ_CHUNK: usize = 4096;
/// How often the I/O thread wakes without traffic (to notice `stop`).
const IDLE_WAKE: Duration = Duration::from_millis(20);

fn io_thread(shared: &Shared, config: &LolaConfig, mut clock: MonotonicClock) {
    let mut backoff = config.backoff_min;
    let mut framer = StreamFramer::new(config.max_message_bytes);
    let mut decoded = LolaState::zeroed();
    loop {
        if shared.lock().stop {
            return;
        }
        let stream = match UnixStream::connect(&config.socket) {
            Ok(s) => s,
            Err(e) => {
                {
                    let mut g = shared.lock();
                    g.stats.connect_failures += 1;
                    let at = clock.now().unwrap_or(Instant::ZERO);
                    g.log(LolaEvent::ConnectFailed {
                        at,
                        error: e.kind(),
                        retry_in: backoff,
                    });
                }
                if sleep_unless_stopped(shared, backoff) {
                    return;
                }
                backoff = (backoff * 2).min(config.backoff_max);
                continue;
            }
        };
        let writer = match stream.try_clone() {
            Ok(w) => w,
            Err(_) => continue,
        };
        // A send must never block the controller for long: a full socket is a dead robot.
        let _ = writer.set_write_timeout(Some(config.answer_budget.max(Duration::from_millis(1))));
        {
            let mut g = shared.lock();
            g.writer = Some(writer);
            g.connected = true;
            // A new connection may be a restarted robot: nothing to repeat yet.
            g.last_sent = None;
            g.stats.connects += 1;
            let at = clock.now().unwrap_or(Instant::ZERO);
            g.log(LolaEvent::Connected { at });
        }
        backoff = config.backoff_min;
        framer.reset();
        let error = serve(
            shared,
            config,
            &mut clock,
            stream,
            &mut framer,
            &mut decoded,
        );
        let mut g = shared.lock();
        if let Some(w) = g.writer.take() {
            let _ = w.shutdown(std::net::Shutdown::Both);
        }
        g.connected = false;
        g.pending = None;
        if g.stop {
            return;
        }
        g.stats.disconnects += 1;
        let at = clock.now().unwrap_or(Instant::ZERO);
        g.log(LolaEvent::Disconnected { at, error });
        drop(g);
        shared.new_state.notify_all();
        if sleep_unless_stopped(shared, backoff) {
            return;
        }
    }
}

/// Sleep `d` in short steps; `true` if the bus is being dropped.
fn sleep_unless_stopped(shared: &Shared, d: Duration) -> bool {
    let end = std::time::Instant::now() + d;
    loop {
        if shared.lock().stop {
            return true;
        }
        let now = std::time::Instant::now();
        if now >= end {
            return false;
        }
        std::thread::sleep((end - now).min(IDLE_WAKE));
    }
}

/// Read one connection until it fails; returns why it ended.
fn serve(
    shared: &Shared,
    config: &LolaConfig,
    clock: &mut MonotonicClock,
    mut stream: UnixStream,
    framer: &mut StreamFramer,
    decoded: &mut LolaState,
) -> io::ErrorKind {
    let mut partial_since: Option<std::time::Instant> = None;
    let mut chunk = [0u8; READ_CHUNK];
    loop {
        // Wake for the next arrival, the pending answer's deadline or the partial timeout.
        let now = std::time::Instant::now();
        let mut wake = IDLE_WAKE;
        {
            let g = shared.lock();
            if g.stop {
                return io::ErrorKind::Interrupted;
            }
            if g.writer.is_none() {
                return io::ErrorKind::BrokenPipe;
            }
            if let Some(p) = g.pending {
                wake = wake.min((p.received + config.answer_budget).saturating_duration_since(now));
            }
        }
        if let Some(t) = partial_since {
            wake = wake.min((t + config.partial_timeout).saturating_duration_since(now));
        }
        let got = match wait_readable(&stream, wake) {
            Ok(false) => Ok(0),
            Ok(true) => match stream.read(&mut chunk) {
                Ok(0) => return io::ErrorKind::UnexpectedEof,
                r => r,
            },
            Err(e) => Err(e),
        };
        let got = match got {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                0
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => 0,
            Err(e) => return e.kind(),
        };
        let arrived = std::time::Instant::now();
        let mut g = shared.lock();
        // The controller missed its budget: hold the measured posture now.
        if let Some(p) = g.pending {
            if arrived >= p.received + config.answer_budget {
                g.pending = None;
                let at = clock.now().unwrap_or(Instant::ZERO);
                g.send_safe(&p.hold, SafeReason::Late, at, Some(p.received));
            }
        }
        // A partial message that stayed partial was cut short by the sender.
        if let Some(t) = partial_since {
            if arrived >= t + config.partial_timeout {
                if let Some(bytes) = framer.cut_partial() {
                    partial_since = None;
                    reject(&mut g, clock, DecodeError::Truncated, bytes);
                }
            }
        }
        if got == 0 {
            continue;
        }
        let at = clock.now().unwrap_or(Instant::ZERO);
        let framed = framer.push(&chunk[..got]);
        if framed.complete > 1 {
            g.stats.skipped += framed.complete - 1;
            g.log(LolaEvent::Skipped {
                at,
                count: framed.complete - 1,
            });
        }
        if let Some(message) = framed.newest {
            match decode_state_into(message, decoded) {
                Ok(()) => {
                    // The previous state is still unanswered and a newer one is here: answer it.
                    if let Some(p) = g.pending.take() {
                        g.send_safe(&p.hold, SafeReason::Late, at, Some(p.received));
                    }
                    if g.latest_received
                        .is_some_and(|prev| arrived.duration_since(prev) > g.period.mul_f64(1.5))
                    {
                        g.stats.overdue += 1;
                    }
                    std::mem::swap(&mut g.latest, decoded);
                    g.latest_time = at;
                    g.latest_received = Some(arrived);
                    g.seq += 1;
                    g.stats.states += 1;
                    let joints = g.latest.joint_state(at);
                    let hold = JointCommand::hold_measured(&joints);
                    g.last_good = Some(hold);
                    g.pending = Some(Pending {
                        seq: g.seq,
                        received: arrived,
                        hold,
                    });
                    shared.new_state.notify_all();
                }
                Err(e) => {
                    reject(&mut g, clock, e, message.len());
                    shared.new_state.notify_all();
                }
            }
        }
        match framed.failure {
            Some((e, bytes)) => {
                partial_since = None;
                reject(&mut g, clock, e, bytes);
                shared.new_state.notify_all();
            }
            None => {
                partial_since = if framed.partial {
                    partial_since.or(Some(arrived))
                } else {
                    None
                };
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

/// Count and log a rejected message and answer it with the last good state's hold.
fn reject(g: &mut Inner, clock: &mut MonotonicClock, error: DecodeError, bytes: usize) {
    let at = clock.now().unwrap_or(Instant::ZERO);
    g.stats.bad_messages += 1;
    g.bad_since_read = Some(error);
    g.log(LolaEvent::BadMessage { at, error, bytes });
    // The robot sent a state and waits for an answer; an older unanswered one is answered too.
    let pending = g.pending.take();
    let hold = pending.map(|p| p.hold).or(g.last_good);
    if let Some(hold) = hold {
        g.send_safe(
            &hold,
            SafeReason::BadMessage,
            at,
            pending.map(|p| p.received),
        );
    }
}
