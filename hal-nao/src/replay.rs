//! Record what the robot saw (stereo pairs, joint states, the commands sent) to a file, and play
//! it back through the same traits, so a run on the robot can be debugged on a desktop.
//!
//! # File format (`.grablog`, version 1)
//!
//! All integers little-endian, floats IEEE-754 binary32 little-endian.
//!
//! ```text
//! header : b"GRABLOG1"                                  8 bytes
//! record : tag u8 · time_us u64 · length u32 · payload   13 + length bytes, repeated to the end
//!   tag 1  joint state   payload 400 B: position[25] stiffness[25] temperature[25] current[25] (f32)
//!   tag 2  stereo pair   payload 28 + 2·w·h B: width u32 · height u32 · left_time_us u64 ·
//!                        right_time_us u64 · exposure_us u32 · left Y plane (w·h, rows packed) ·
//!                        right Y plane
//!   tag 3  command       payload 200 B: position[25] stiffness[25] (f32)
//!   tag 4  joint state     payload 456 B: as tag 1, then touch[14] (f32, LoLA's `Touch`); written
//!          with touch     instead of tag 1 when a touch sensor or button reads non-zero
//!   tag 5  clock reading  payload 0 B: `time_us` is what the cycle's clock said
//!   tag 6  bus error      payload 1 B: the kind (1 timeout, 2 stale, 3 disconnected, 4 protocol,
//!                         5 other) of a failed `read_state`
//!   tag 7  event          payload 1 B: something from outside the traits that the controller
//!                         was told before the next cycle (1 = stop requested, e.g. a signal;
//!                         2 = the program's time limit passed)
//!   tag 8  setup          payload: UTF-8 JSON written by the program (what `grab replay` needs to
//!                         build the same controller); at most 16 MiB
//!   tag 9  model          payload: the object model blob the detector used; at most 64 MiB
//!   tag 10 substitute     payload 200 B: as tag 3, a command the bus sent on its own instead of
//!                         a late answer (`JointBus::take_substitute`), taken in this cycle
//! ```
//!
//! `time_us` is the record's time stamp (the state's, the left image's, the cycle's). Unknown tags
//! are skipped by their length (a newer writer may add some). A record cut short at the end of the
//! file (the robot lost power while writing) ends the replay and is reported by
//! [`Log::truncated_tail`]; anything else malformed is an error of [`Log::parse`].
//!
//! [`RecordingBus`] and [`RecordingCamera`] wrap a real bus and camera and write every state, pair
//! and command through a shared [`Recorder`]; [`Log::player`] gives a [`ReplayBus`],
//! [`ReplayCamera`] and [`ReplayClock`] that serve the file in order: each `read_state` takes the
//! next state, and the camera hands out the newest pair recorded in that state's cycle (after the
//! state, before the next one: the frame loop reads the bus first, then the camera).
//!
//! ```
//! use grab_hal_nao::replay::{Log, Recorder};
//! use grab_hal::bus::JointBus;
//! use grab_core::robot::{JointCommand, JointState, TOUCH_COUNT};
//! let mut rec = Recorder::new(Vec::new()).unwrap();
//! let mut s = JointState::zeroed();
//! s.time = grab_core::time::Instant::from_micros(12_000);
//! s.position[2] = 1.5;
//! rec.state(&s).unwrap();
//! rec.command(s.time, &JointCommand::hold_measured(&s)).unwrap();
//! let bytes = rec.into_inner().unwrap();
//! let log = Log::parse(&bytes).unwrap();
//! assert_eq!(log.states(), 1);
//! let (mut bus, _camera, _clock) = log.player();
//! assert_eq!(bus.read_state().unwrap(), s);
//! assert!(bus.read_state().is_err()); // the end of the log
//! ```

use std::cell::RefCell;
use std::io::{self, Write};
use std::rc::Rc;

use grab_core::image::{CameraImage, GrayImage, StereoPair};
use grab_core::joints::JOINT_COUNT;
use grab_core::robot::{JointCommand, JointState, TOUCH_COUNT};
use grab_core::time::Instant;
use grab_hal::bus::{self, JointBus};
use grab_hal::camera::{self, StereoCamera};
use grab_hal::clock::Clock;

/// The file's first 8 bytes.
pub const MAGIC: &[u8; 8] = b"GRABLOG1";
/// Record tag of a joint state.
pub const TAG_STATE: u8 = 1;
/// Record tag of a stereo pair.
pub const TAG_PAIR: u8 = 2;
/// Record tag of a command.
pub const TAG_COMMAND: u8 = 3;
/// Record tag of a joint state with touch sensors.
pub const TAG_STATE_TOUCH: u8 = 4;
/// Record tag of a clock reading.
pub const TAG_CLOCK: u8 = 5;
/// Record tag of a failed state read.
pub const TAG_BUS_ERROR: u8 = 6;
/// Record tag of an outside event.
pub const TAG_EVENT: u8 = 7;
/// Record tag of the setup (JSON).
pub const TAG_SETUP: u8 = 8;
/// Record tag of the object model blob.
pub const TAG_MODEL: u8 = 9;
/// Record tag of a command the bus sent on its own.
pub const TAG_SUBSTITUTE: u8 = 10;
/// Event code: a stop was requested (SIGINT, SIGTERM).
pub const EVENT_STOP_REQUESTED: u8 = 1;
/// Event code: the program's time limit passed.
pub const EVENT_TIME_LIMIT: u8 = 2;
/// Largest setup record accepted, bytes.
pub const MAX_SETUP_BYTES: usize = 16 << 20;
/// Largest model record accepted, bytes.
pub const MAX_MODEL_BYTES: usize = 64 << 20;
const HEADER: usize = 13;
const STATE_BYTES: usize = 4 * JOINT_COUNT * 4;
const TOUCH_BYTES: usize = TOUCH_COUNT * 4;

/// The log's code of a bus error kind.
pub fn bus_error_code(kind: bus::ErrorKind) -> u8 {
    match kind {
        bus::ErrorKind::Timeout => 1,
        bus::ErrorKind::Stale => 2,
        bus::ErrorKind::Disconnected => 3,
        bus::ErrorKind::Protocol => 4,
        _ => 5,
    }
}

fn bus_error_kind(code: u8) -> Option<bus::ErrorKind> {
    Some(match code {
        1 => bus::ErrorKind::Timeout,
        2 => bus::ErrorKind::Stale,
        3 => bus::ErrorKind::Disconnected,
        4 => bus::ErrorKind::Protocol,
        5 => bus::ErrorKind::Other,
        _ => return None,
    })
}
const COMMAND_BYTES: usize = 2 * JOINT_COUNT * 4;

/// Writes records to any `Write` (a `BufWriter<File>` on the robot).
pub struct Recorder<W: Write> {
    out: W,
    scratch: Vec<u8>,
    records: u64,
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

impl<W: Write> Recorder<W> {
    /// Write the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(MAGIC)?;
        Ok(Recorder {
            out,
            scratch: Vec::with_capacity(STATE_BYTES),
            records: 0,
        })
    }

    fn record(&mut self, tag: u8, time: Instant, payload_len: usize) -> io::Result<()> {
        let len = u32::try_from(payload_len)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "record too large"))?;
        let mut h = [0u8; HEADER];
        h[0] = tag;
        h[1..9].copy_from_slice(&time.as_micros().to_le_bytes());
        h[9..13].copy_from_slice(&len.to_le_bytes());
        self.out.write_all(&h)?;
        self.records += 1;
        Ok(())
    }

    /// Record a joint state.
    pub fn state(&mut self, s: &JointState) -> io::Result<()> {
        self.scratch.clear();
        for a in [&s.position, &s.stiffness, &s.temperature, &s.current] {
            put_f32s(&mut self.scratch, a);
        }
        // Bits, not values: -0.0 is a reading too.
        if s.touch.iter().all(|t| t.to_bits() == 0) {
            self.record(TAG_STATE, s.time, STATE_BYTES)?;
        } else {
            put_f32s(&mut self.scratch, &s.touch);
            self.record(TAG_STATE_TOUCH, s.time, STATE_BYTES + TOUCH_BYTES)?;
        }
        self.out.write_all(&self.scratch)
    }

    /// Record what the cycle's clock said.
    pub fn clock(&mut self, now: Instant) -> io::Result<()> {
        self.record(TAG_CLOCK, now, 0)
    }

    /// Record a command the bus sent on its own (taken at `time`, the last state's time).
    pub fn substitute(&mut self, time: Instant, c: &JointCommand) -> io::Result<()> {
        self.scratch.clear();
        put_f32s(&mut self.scratch, &c.position);
        put_f32s(&mut self.scratch, &c.stiffness);
        self.record(TAG_SUBSTITUTE, time, COMMAND_BYTES)?;
        self.out.write_all(&self.scratch)
    }

    /// Record a failed state read at `time` (the last state's time).
    pub fn bus_error(&mut self, time: Instant, kind: bus::ErrorKind) -> io::Result<()> {
        self.record(TAG_BUS_ERROR, time, 1)?;
        self.out.write_all(&[bus_error_code(kind)])
    }

    /// Record an outside event (see [`EVENT_STOP_REQUESTED`]) before the next cycle.
    pub fn event(&mut self, time: Instant, code: u8) -> io::Result<()> {
        self.record(TAG_EVENT, time, 1)?;
        self.out.write_all(&[code])
    }

    /// Record the object model blob.
    pub fn model(&mut self, blob: &[u8]) -> io::Result<()> {
        if blob.len() > MAX_MODEL_BYTES {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "model record too large",
            ));
        }
        self.record(TAG_MODEL, Instant::ZERO, blob.len())?;
        self.out.write_all(blob)
    }

    /// Record the setup (JSON text).
    pub fn setup(&mut self, json: &str) -> io::Result<()> {
        if json.len() > MAX_SETUP_BYTES {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "setup record too large",
            ));
        }
        self.record(TAG_SETUP, Instant::ZERO, json.len())?;
        self.out.write_all(json.as_bytes())
    }

    /// Record the command sent at `time`.
    pub fn command(&mut self, time: Instant, c: &JointCommand) -> io::Result<()> {
        self.scratch.clear();
        put_f32s(&mut self.scratch, &c.position);
        put_f32s(&mut self.scratch, &c.stiffness);
        self.record(TAG_COMMAND, time, COMMAND_BYTES)?;
        self.out.write_all(&self.scratch)
    }

    /// Record a stereo pair (both images must have the same size).
    pub fn pair(&mut self, p: &StereoPair<'_>) -> io::Result<()> {
        let (w, h) = (p.left.image.width(), p.left.image.height());
        if p.right.image.width() != w || p.right.image.height() != h {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "stereo images differ in size",
            ));
        }
        self.record(TAG_PAIR, p.left.time, 28 + 2 * w * h)?;
        let mut meta = [0u8; 28];
        meta[0..4].copy_from_slice(&(w as u32).to_le_bytes());
        meta[4..8].copy_from_slice(&(h as u32).to_le_bytes());
        meta[8..16].copy_from_slice(&p.left.time.as_micros().to_le_bytes());
        meta[16..24].copy_from_slice(&p.right.time.as_micros().to_le_bytes());
        meta[24..28].copy_from_slice(&p.left.exposure_us.to_le_bytes());
        self.out.write_all(&meta)?;
        for img in [&p.left.image, &p.right.image] {
            for y in 0..h {
                self.out.write_all(img.row(y))?;
            }
        }
        Ok(())
    }

    /// Records written.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Flush.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flush and give the writer back.
    pub fn into_inner(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Why a log could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LogError {
    /// The file does not start with `GRABLOG1`.
    BadMagic,
    /// A record's payload has the wrong length for its tag.
    BadRecord {
        /// Byte offset of the record.
        offset: usize,
        /// Its tag.
        tag: u8,
        /// What is wrong.
        why: &'static str,
    },
}

impl core::fmt::Display for LogError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LogError::BadMagic => write!(f, "not a grab log (no GRABLOG1 header)"),
            LogError::BadRecord { offset, tag, why } => {
                write!(f, "bad record (tag {tag}) at byte {offset}: {why}")
            }
        }
    }
}

impl std::error::Error for LogError {}

/// A recorded stereo pair.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Left capture time.
    pub left_time: Instant,
    /// Right capture time.
    pub right_time: Instant,
    /// Exposure, µs.
    pub exposure_us: u32,
    /// Left Y plane.
    pub left: Vec<u8>,
    /// Right Y plane.
    pub right: Vec<u8>,
}

/// One record.
// States are most of a log: boxing them would be an allocation per record for no gain.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    /// A joint state.
    State(JointState),
    /// A stereo pair.
    Pair(PairRecord),
    /// A command and when it was sent.
    Command(Instant, JointCommand),
    /// What the cycle's clock said.
    Clock(Instant),
    /// A failed state read and when (the last state's time).
    BusError(Instant, bus::ErrorKind),
    /// An outside event before the next cycle: its time and code.
    Event(Instant, u8),
    /// The program's setup (JSON text).
    Setup(String),
    /// The object model blob.
    Model(Vec<u8>),
    /// A command the bus sent on its own, and when it was taken.
    Substitute(Instant, JointCommand),
}

/// A parsed log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Log {
    /// The records in file order.
    pub records: Vec<Record>,
    /// Bytes of a record cut short at the end (0 if the file ended cleanly).
    pub truncated_tail: usize,
    /// Records with tags this reader does not know (skipped).
    pub unknown: usize,
}

fn f32s<const N: usize>(b: &[u8]) -> [f32; N] {
    let mut out = [0.0; N];
    for (o, c) in out.iter_mut().zip(b.chunks_exact(4)) {
        *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
    out
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}

impl Log {
    /// Parse a whole file.
    pub fn parse(bytes: &[u8]) -> Result<Log, LogError> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(LogError::BadMagic);
        }
        let mut log = Log::default();
        let mut at = MAGIC.len();
        while at < bytes.len() {
            if bytes.len() - at < HEADER {
                log.truncated_tail = bytes.len() - at;
                break;
            }
            let tag = bytes[at];
            let time = Instant::from_micros(u64_at(bytes, at + 1));
            let len = u32_at(bytes, at + 9) as usize;
            let start = at + HEADER;
            if bytes.len() - start < len {
                log.truncated_tail = bytes.len() - at;
                break;
            }
            let p = &bytes[start..start + len];
            let bad = |why| LogError::BadRecord {
                offset: at,
                tag,
                why,
            };
            match tag {
                TAG_STATE | TAG_STATE_TOUCH => {
                    let want = if tag == TAG_STATE {
                        STATE_BYTES
                    } else {
                        STATE_BYTES + TOUCH_BYTES
                    };
                    if len != want {
                        return Err(bad(if tag == TAG_STATE {
                            "a joint state is 400 bytes"
                        } else {
                            "a joint state with touch is 456 bytes"
                        }));
                    }
                    let n = JOINT_COUNT * 4;
                    log.records.push(Record::State(JointState {
                        time,
                        position: f32s(&p[..n]),
                        stiffness: f32s(&p[n..2 * n]),
                        temperature: f32s(&p[2 * n..3 * n]),
                        current: f32s(&p[3 * n..4 * n]),
                        touch: f32s(&p[4 * n..]),
                    }));
                }
                TAG_CLOCK => {
                    if len != 0 {
                        return Err(bad("a clock reading has no payload"));
                    }
                    log.records.push(Record::Clock(time));
                }
                TAG_BUS_ERROR => {
                    let kind = (len == 1).then(|| bus_error_kind(p[0])).flatten();
                    match kind {
                        Some(k) => log.records.push(Record::BusError(time, k)),
                        None => return Err(bad("a bus error is one byte, a kind from 1 to 5")),
                    }
                }
                TAG_EVENT => {
                    if len != 1 || !matches!(p[0], EVENT_STOP_REQUESTED | EVENT_TIME_LIMIT) {
                        return Err(bad(
                            "an event is one byte, 1 (stop requested) or 2 (time limit)",
                        ));
                    }
                    log.records.push(Record::Event(time, p[0]));
                }
                TAG_SETUP => {
                    if len > MAX_SETUP_BYTES {
                        return Err(bad("a setup record is at most 16 MiB"));
                    }
                    match std::str::from_utf8(p) {
                        Ok(text) => log.records.push(Record::Setup(text.to_string())),
                        Err(_) => return Err(bad("a setup record is UTF-8 text")),
                    }
                }
                TAG_MODEL => {
                    if len > MAX_MODEL_BYTES {
                        return Err(bad("a model record is at most 64 MiB"));
                    }
                    log.records.push(Record::Model(p.to_vec()));
                }
                TAG_COMMAND | TAG_SUBSTITUTE => {
                    if len != COMMAND_BYTES {
                        return Err(bad("a command is 200 bytes"));
                    }
                    let n = JOINT_COUNT * 4;
                    let c = JointCommand {
                        position: f32s(&p[..n]),
                        stiffness: f32s(&p[n..]),
                    };
                    log.records.push(if tag == TAG_COMMAND {
                        Record::Command(time, c)
                    } else {
                        Record::Substitute(time, c)
                    });
                }
                TAG_PAIR => {
                    if len < 28 {
                        return Err(bad("a stereo pair record is at least 28 bytes"));
                    }
                    let (w, h) = (u32_at(p, 0) as usize, u32_at(p, 4) as usize);
                    let plane = w.checked_mul(h).filter(|n| *n > 0);
                    match plane {
                        Some(n)
                            if n.checked_mul(2).and_then(|m| m.checked_add(28)) == Some(len) =>
                        {
                            log.records.push(Record::Pair(PairRecord {
                                width: w,
                                height: h,
                                left_time: Instant::from_micros(u64_at(p, 8)),
                                right_time: Instant::from_micros(u64_at(p, 16)),
                                exposure_us: u32_at(p, 24),
                                left: p[28..28 + n].to_vec(),
                                right: p[28 + n..].to_vec(),
                            }))
                        }
                        _ => return Err(bad("image size does not match the record length")),
                    }
                }
                _ => log.unknown += 1,
            }
            at = start + len;
        }
        Ok(log)
    }

    /// Read and parse a file.
    pub fn read(path: &std::path::Path) -> io::Result<Log> {
        let bytes = std::fs::read(path)?;
        Log::parse(&bytes).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
    }

    /// Number of joint states.
    pub fn states(&self) -> usize {
        self.records
            .iter()
            .filter(|r| matches!(r, Record::State(_)))
            .count()
    }

    /// The setup the program recorded first, if any.
    pub fn setup(&self) -> Option<&str> {
        self.records.iter().find_map(|r| match r {
            Record::Setup(s) => Some(s.as_str()),
            _ => None,
        })
    }

    /// The model blob the program recorded, if any.
    pub fn model(&self) -> Option<&[u8]> {
        self.records.iter().find_map(|r| match r {
            Record::Model(m) => Some(m.as_slice()),
            _ => None,
        })
    }

    /// The recorded commands in order.
    pub fn commands(&self) -> Vec<JointCommand> {
        self.records
            .iter()
            .filter_map(|r| match r {
                Record::Command(_, c) => Some(*c),
                _ => None,
            })
            .collect()
    }

    /// Number of stereo pairs.
    pub fn pairs(&self) -> usize {
        self.records
            .iter()
            .filter(|r| matches!(r, Record::Pair(_)))
            .count()
    }

    /// A bus, a camera and a clock that play this log back.
    pub fn player(&self) -> (ReplayBus, ReplayCamera, ReplayClock) {
        let shared = Rc::new(RefCell::new(Cursor {
            log: self.clone(),
            next: 0,
            now: Instant::ZERO,
            pair: None,
            pair_fresh: false,
            commands: Vec::new(),
            substitute: None,
        }));
        (
            ReplayBus {
                shared: shared.clone(),
            },
            ReplayCamera {
                shared: shared.clone(),
                current: None,
            },
            ReplayClock { shared },
        )
    }
}

struct Cursor {
    log: Log,
    next: usize,
    now: Instant,
    pair: Option<usize>,
    pair_fresh: bool,
    commands: Vec<JointCommand>,
    substitute: Option<JointCommand>,
}

/// The replayed joint bus: the log's states in order; commands are collected, not sent.
pub struct ReplayBus {
    shared: Rc<RefCell<Cursor>>,
}

impl ReplayBus {
    /// Commands written so far (to compare with the recorded ones).
    pub fn commands(&self) -> Vec<JointCommand> {
        self.shared.borrow().commands.clone()
    }

    /// Number of commands written so far.
    pub fn command_count(&self) -> usize {
        self.shared.borrow().commands.len()
    }

    /// Whether every record has been played.
    pub fn at_end(&self) -> bool {
        let c = self.shared.borrow();
        c.next >= c.log.records.len()
    }

    /// The outside events recorded before the next cycle (codes, in order), taken once.
    pub fn take_events(&mut self) -> Vec<u8> {
        let mut c = self.shared.borrow_mut();
        let mut out = Vec::new();
        while let Some(Record::Event(_, code)) = c.log.records.get(c.next) {
            out.push(*code);
            c.next += 1;
        }
        out
    }
}

impl JointBus for ReplayBus {
    type Error = bus::ErrorKind;

    /// The next state (or the next recorded failed read, as that error); the newest pair
    /// recorded in its cycle becomes the camera's and its clock reading the clock's. The end of
    /// the log is [`bus::ErrorKind::Disconnected`].
    fn read_state(&mut self) -> Result<JointState, bus::ErrorKind> {
        let mut guard = self.shared.borrow_mut();
        let c = &mut *guard;
        let n = c.log.records.len();
        while c.next < n {
            let i = c.next;
            c.next += 1;
            let result = match &c.log.records[i] {
                Record::State(s) => Ok(*s),
                Record::BusError(_, kind) => Err(*kind),
                Record::Pair(_) => {
                    c.pair = Some(i);
                    c.pair_fresh = true;
                    continue;
                }
                _ => continue,
            };
            if let Ok(s) = &result {
                c.now = s.time;
            }
            // This cycle's records, up to the next read or outside event.
            while c.next < n {
                match &c.log.records[c.next] {
                    Record::State(_) | Record::BusError(..) | Record::Event(..) => break,
                    Record::Pair(_) => {
                        c.pair = Some(c.next);
                        c.pair_fresh = true;
                    }
                    Record::Clock(t) => c.now = *t,
                    Record::Substitute(_, cmd) => c.substitute = Some(*cmd),
                    Record::Command(..) | Record::Setup(_) | Record::Model(_) => {}
                }
                c.next += 1;
            }
            return result;
        }
        Err(bus::ErrorKind::Disconnected)
    }

    fn write_command(&mut self, command: &JointCommand) -> Result<(), bus::ErrorKind> {
        self.shared.borrow_mut().commands.push(*command);
        Ok(())
    }

    fn take_substitute(&mut self) -> Option<JointCommand> {
        self.shared.borrow_mut().substitute.take()
    }
}

/// The replayed camera: the newest recorded pair up to the current state, once.
pub struct ReplayCamera {
    shared: Rc<RefCell<Cursor>>,
    current: Option<PairRecord>,
}

impl ReplayCamera {
    /// The pair handed out last, if any.
    pub fn current(&self) -> Option<&PairRecord> {
        self.current.as_ref()
    }
}

impl StereoCamera for ReplayCamera {
    type Error = camera::ErrorKind;

    fn read_pair(&mut self) -> Result<StereoPair<'_>, camera::ErrorKind> {
        {
            let mut c = self.shared.borrow_mut();
            if !c.pair_fresh {
                return Err(camera::ErrorKind::NoNewFrame);
            }
            c.pair_fresh = false;
            let Some(i) = c.pair else {
                return Err(camera::ErrorKind::NoNewFrame);
            };
            if let Record::Pair(p) = &c.log.records[i] {
                self.current = Some(p.clone());
            }
        }
        let p = self.current.as_ref().ok_or(camera::ErrorKind::NoNewFrame)?;
        let l = GrayImage::new_checked(&p.left, p.width, p.height, p.width)
            .map_err(|_| camera::ErrorKind::Device)?;
        let r = GrayImage::new_checked(&p.right, p.width, p.height, p.width)
            .map_err(|_| camera::ErrorKind::Device)?;
        Ok(StereoPair {
            left: CameraImage {
                image: l,
                time: p.left_time,
                exposure_us: p.exposure_us,
            },
            right: CameraImage {
                image: r,
                time: p.right_time,
                exposure_us: p.exposure_us,
            },
        })
    }
}

/// The replayed clock: the time of the current state.
pub struct ReplayClock {
    shared: Rc<RefCell<Cursor>>,
}

impl Clock for ReplayClock {
    type Error = core::convert::Infallible;

    fn now(&mut self) -> Result<Instant, Self::Error> {
        Ok(self.shared.borrow().now)
    }
}

/// A bus that records every state it reads and every command it writes.
pub struct RecordingBus<B, W: Write> {
    inner: B,
    recorder: Rc<RefCell<Recorder<W>>>,
    last_time: Instant,
    /// Record write failures (the robot keeps running; the log says what it lost).
    pub write_errors: u64,
}

impl<B: JointBus, W: Write> RecordingBus<B, W> {
    /// Wrap `inner`, writing to `recorder` (share it with a [`RecordingCamera`]).
    pub fn new(inner: B, recorder: Rc<RefCell<Recorder<W>>>) -> Self {
        RecordingBus {
            inner,
            recorder,
            last_time: Instant::ZERO,
            write_errors: 0,
        }
    }

    /// The wrapped bus.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
}

impl<B: JointBus, W: Write> JointBus for RecordingBus<B, W> {
    type Error = B::Error;

    fn read_state(&mut self) -> Result<JointState, B::Error> {
        match self.inner.read_state() {
            Ok(s) => {
                self.last_time = s.time;
                if self.recorder.borrow_mut().state(&s).is_err() {
                    self.write_errors += 1;
                }
                Ok(s)
            }
            Err(e) => {
                use grab_hal::bus::Error as _;
                if self
                    .recorder
                    .borrow_mut()
                    .bus_error(self.last_time, e.kind())
                    .is_err()
                {
                    self.write_errors += 1;
                }
                Err(e)
            }
        }
    }

    fn take_substitute(&mut self) -> Option<JointCommand> {
        let c = self.inner.take_substitute()?;
        if self
            .recorder
            .borrow_mut()
            .substitute(self.last_time, &c)
            .is_err()
        {
            self.write_errors += 1;
        }
        Some(c)
    }

    fn write_command(&mut self, command: &JointCommand) -> Result<(), B::Error> {
        self.inner.write_command(command)?;
        if self
            .recorder
            .borrow_mut()
            .command(self.last_time, command)
            .is_err()
        {
            self.write_errors += 1;
        }
        Ok(())
    }
}

/// A clock that records every reading (the frame loop reads it once per cycle), so a replay
/// hands the controller the same times.
pub struct RecordingClock<K, W: Write> {
    inner: K,
    recorder: Rc<RefCell<Recorder<W>>>,
    /// Record write failures.
    pub write_errors: u64,
}

impl<K: Clock, W: Write> RecordingClock<K, W> {
    /// Wrap `inner`, writing to `recorder`.
    pub fn new(inner: K, recorder: Rc<RefCell<Recorder<W>>>) -> Self {
        RecordingClock {
            inner,
            recorder,
            write_errors: 0,
        }
    }
}

impl<K: Clock, W: Write> Clock for RecordingClock<K, W> {
    type Error = K::Error;

    fn now(&mut self) -> Result<Instant, K::Error> {
        let t = self.inner.now()?;
        if self.recorder.borrow_mut().clock(t).is_err() {
            self.write_errors += 1;
        }
        Ok(t)
    }
}

/// A camera that records every pair it hands out.
pub struct RecordingCamera<C, W: Write> {
    inner: C,
    recorder: Rc<RefCell<Recorder<W>>>,
    /// Record write failures.
    pub write_errors: u64,
}

impl<C: StereoCamera, W: Write> RecordingCamera<C, W> {
    /// Wrap `inner`, writing to `recorder`.
    pub fn new(inner: C, recorder: Rc<RefCell<Recorder<W>>>) -> Self {
        RecordingCamera {
            inner,
            recorder,
            write_errors: 0,
        }
    }
}

impl<C: StereoCamera, W: Write> StereoCamera for RecordingCamera<C, W> {
    type Error = C::Error;

    fn read_pair(&mut self) -> Result<StereoPair<'_>, C::Error> {
        let p = self.inner.read_pair()?;
        if self.recorder.borrow_mut().pair(&p).is_err() {
            self.write_errors += 1;
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut rec = Recorder::new(Vec::new()).unwrap();
        let px: Vec<u8> = (0..12).collect();
        let img = GrayImage::new_checked(&px, 4, 3, 4).unwrap();
        let pair = StereoPair {
            left: CameraImage {
                image: img,
                time: Instant::from_micros(5_000),
                exposure_us: 7,
            },
            right: CameraImage {
                image: img,
                time: Instant::from_micros(5_100),
                exposure_us: 7,
            },
        };
        rec.pair(&pair).unwrap();
        for k in 1..=3u64 {
            let mut s = JointState::zeroed();
            s.time = Instant::from_micros(k * 12_000);
            s.position[0] = k as f32;
            s.current[24] = -(k as f32);
            rec.state(&s).unwrap();
            rec.command(s.time, &JointCommand::hold_measured(&s))
                .unwrap();
        }
        rec.into_inner().unwrap()
    }

    #[test]
    fn record_and_replay_through_the_traits() {
        let log = Log::parse(&sample()).unwrap();
        assert_eq!((log.states(), log.pairs(), log.truncated_tail), (3, 1, 0));
        let (mut bus, mut cam, mut clock) = log.player();
        assert_eq!(cam.read_pair().err(), Some(camera::ErrorKind::NoNewFrame));
        let s = bus.read_state().unwrap();
        assert_eq!(s.position[0], 1.0);
        assert_eq!(clock.now().unwrap(), Instant::from_micros(12_000));
        let p = cam.read_pair().unwrap();
        assert_eq!(p.left.image.get(3, 2), Some(11));
        assert_eq!(p.skew_us(), 100);
        assert_eq!(cam.read_pair().err(), Some(camera::ErrorKind::NoNewFrame));
        let s3 = {
            bus.read_state().unwrap();
            bus.read_state().unwrap()
        };
        assert_eq!(s3.current[24], -3.0);
        assert_eq!(bus.read_state(), Err(bus::ErrorKind::Disconnected));
    }

    #[test]
    fn a_cut_tail_ends_the_log_and_is_reported() {
        let bytes = sample();
        // The last command record is 213 bytes, the state before it 413.
        for (cut, states) in [(1usize, 3), (5, 3), (13, 3), (212, 3), (214, 2), (500, 2)] {
            let log = Log::parse(&bytes[..bytes.len() - cut]).unwrap();
            assert!(log.truncated_tail > 0, "{cut}");
            assert_eq!(log.states(), states, "{cut}");
        }
    }

    #[test]
    fn bad_files_are_errors() {
        assert_eq!(Log::parse(b"GRABLOG"), Err(LogError::BadMagic));
        assert_eq!(Log::parse(b"NOTALOG1"), Err(LogError::BadMagic));
        let mut bad = MAGIC.to_vec();
        bad.extend_from_slice(&[TAG_STATE, 0, 0, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0, 1, 2, 3, 4]);
        assert!(matches!(
            Log::parse(&bad),
            Err(LogError::BadRecord { tag: 1, .. })
        ));
        let mut pair = MAGIC.to_vec();
        pair.extend_from_slice(&[TAG_PAIR, 0, 0, 0, 0, 0, 0, 0, 0, 28, 0, 0, 0]);
        pair.extend_from_slice(&[0xff; 28]); // 4G×4G image in 28 bytes
        assert!(matches!(
            Log::parse(&pair),
            Err(LogError::BadRecord { tag: 2, .. })
        ));
        let mut unknown = MAGIC.to_vec();
        unknown.extend_from_slice(&[99, 0, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 7, 7]);
        assert_eq!(Log::parse(&unknown).unwrap().unknown, 1);
        // The newer records with payloads of the wrong size or value.
        for (tag, payload, why) in [
            (TAG_STATE_TOUCH, vec![0u8; 400], "456 bytes"),
            (TAG_CLOCK, vec![1], "no payload"),
            (TAG_BUS_ERROR, vec![9], "kind from 1 to 5"),
            (TAG_BUS_ERROR, vec![], "kind from 1 to 5"),
            (TAG_EVENT, vec![3], "stop requested"),
            (TAG_SETUP, vec![0xff, 0xfe], "UTF-8"),
            (TAG_SUBSTITUTE, vec![0; 100], "200 bytes"),
        ] {
            let mut b = MAGIC.to_vec();
            b.push(tag);
            b.extend_from_slice(&[0; 8]);
            b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
            b.extend_from_slice(&payload);
            match Log::parse(&b) {
                Err(LogError::BadRecord { tag: t, why: w, .. }) => {
                    assert_eq!(t, tag);
                    assert!(w.contains(why), "{tag}: {w}");
                }
                other => panic!("tag {tag}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_whole_cycle_replays_in_order_with_touch_errors_substitutes_and_events() {
        let mut rec = Recorder::new(Vec::new()).unwrap();
        rec.setup("{\"format\":1}").unwrap();
        rec.model(&[1, 2, 3]).unwrap();
        let mut s = JointState::zeroed();
        s.time = Instant::from_micros(12_000);
        s.touch[0] = 1.0;
        rec.state(&s).unwrap();
        let safe = JointCommand::hold_measured(&s);
        rec.substitute(s.time, &safe).unwrap();
        rec.clock(Instant::from_micros(12_345)).unwrap();
        rec.command(s.time, &safe).unwrap();
        rec.event(s.time, EVENT_STOP_REQUESTED).unwrap();
        rec.bus_error(s.time, bus::ErrorKind::Timeout).unwrap();
        rec.clock(Instant::from_micros(30_000)).unwrap();
        let mut s2 = s;
        s2.time = Instant::from_micros(24_000);
        s2.touch[0] = 0.0;
        rec.state(&s2).unwrap();
        let bytes = rec.into_inner().unwrap();
        let log = Log::parse(&bytes).unwrap();
        assert_eq!(log.setup(), Some("{\"format\":1}"));
        assert_eq!(log.model(), Some(&[1u8, 2, 3][..]));
        assert_eq!(log.states(), 2);
        let (mut bus, _cam, mut clock) = log.player();
        let got = bus.read_state().unwrap();
        assert!(got.chest_button(), "touch survives the log");
        assert_eq!(bus.take_substitute(), Some(safe));
        assert_eq!(bus.take_substitute(), None, "taken once");
        assert_eq!(
            clock.now().unwrap(),
            Instant::from_micros(12_345),
            "the cycle's clock"
        );
        assert_eq!(bus.take_events(), vec![EVENT_STOP_REQUESTED]);
        assert_eq!(bus.read_state(), Err(bus::ErrorKind::Timeout));
        assert_eq!(clock.now().unwrap(), Instant::from_micros(30_000));
        let last = bus.read_state().unwrap();
        assert!(!last.chest_button());
        assert!(bus.at_end());
        // A state without touch is written as the 400-byte record older readers know.
        let tags: Vec<u8> = {
            let mut at = MAGIC.len();
            let mut t = Vec::new();
            while at < bytes.len() {
                t.push(bytes[at]);
                at += HEADER + u32_at(&bytes, at + 9) as usize;
            }
            t
        };
        assert_eq!(tags, vec![8, 9, 4, 10, 5, 3, 7, 6, 5, 1]);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(128))]
        #[test]
        fn arbitrary_bytes_after_the_header_never_panic(tail in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..200)) {
            let mut b = MAGIC.to_vec();
            b.extend_from_slice(&tail);
            let _ = Log::parse(&b);
        }
    }
}
