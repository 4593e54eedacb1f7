//! The LoLA wire format: MessagePack state messages in, command messages out.
//!
//! LoLA (NAO V6, and the interface teams emulate for older bodies) sends one state message every
//! 12 ms over the Unix socket `/tmp/robocup`: one top-level map with old-spec raw strings as keys
//! and float32 values (some robots send `Status` as integers, so every number type is accepted).
//! The client answers with one command map: `Position` and `Stiffness` in the 25-joint order of
//! [`grab_core::joints`], plus the LED arrays.
//!
//! * [`decode_state`] reads a state from the receive buffer without allocating. `Position`,
//!   `Stiffness`, `Current`, `Temperature` and `Status` are required; the sensor arrays are
//!   optional (missing ones read as zeros and are absent from [`LolaState::present`]); unknown keys
//!   are skipped; wrong types, wrong lengths and duplicate keys are errors that name the key.
//! * [`encode_command`] writes a command into a caller's `Vec` (cleared, capacity kept), with the
//!   exact keys, in a fixed order, as fixstr keys and float32 values.
//! * [`msgpack::value_len`] frames the byte stream: where the first complete message ends.
//! * [`stream::StreamFramer`] keeps the bytes between reads and hands out the newest complete
//!   message (the bus's I/O thread feeds it).
//!
//! ```
//! use grab_hal_nao::lola::{decode_state, encode_command, LolaCommand};
//! use grab_core::robot::JointCommand;
//! let mut buf = Vec::new();
//! let cmd = LolaCommand::from_joint_command(&JointCommand::zeroed());
//! encode_command(&cmd, &mut buf).unwrap();
//! assert_eq!(buf[0], 0x8a); // a map of 10 entries: Position, Stiffness and 8 LED arrays
//! // A command is not a state: the joint keys a state needs are missing.
//! assert!(decode_state(&buf).is_err());
//! ```

pub mod msgpack;
pub mod stream;

use core::fmt;

use grab_core::joints::JOINT_COUNT;
use grab_core::robot::{JointCommand, JointState};
use grab_core::time::Instant;
use msgpack::{Item, ReadError, Reader};

/// Size of a state message sent by a real NAO V6.
pub const STATE_MESSAGE_BYTES: usize = 896;

/// Keys of a state message, in the order a NAO sends them.
pub const STATE_KEYS: [&str; 13] = [
    "Stiffness",
    "Position",
    "Temperature",
    "Current",
    "Battery",
    "Accelerometer",
    "Gyroscope",
    "Angles",
    "Sonar",
    "FSR",
    "Touch",
    "Status",
    "RobotConfig",
];

/// Keys of a state message a client cannot work without.
pub const REQUIRED_STATE_KEYS: [&str; 5] =
    ["Position", "Stiffness", "Current", "Temperature", "Status"];

/// Longest `RobotConfig` string kept (longer ones are cut at a character boundary).
pub const CONFIG_STRING_CAPACITY: usize = 48;

/// A decoded LoLA state message.
#[derive(Clone, Debug, PartialEq)]
pub struct LolaState {
    /// Measured joint positions, rad (hands 0 = closed, 1 = open), LoLA order.
    pub position: [f32; JOINT_COUNT],
    /// Joint stiffness 0..1.
    pub stiffness: [f32; JOINT_COUNT],
    /// Motor currents, A.
    pub current: [f32; JOINT_COUNT],
    /// Motor temperatures, °C.
    pub temperature: [f32; JOINT_COUNT],
    /// Joint status codes (integers on most robots, floats on some).
    pub status: [f32; JOINT_COUNT],
    /// Charge, status, current, temperature.
    pub battery: [f32; 4],
    /// m/s².
    pub accelerometer: [f32; 3],
    /// rad/s.
    pub gyroscope: [f32; 3],
    /// Torso angle x, y, rad.
    pub angles: [f32; 2],
    /// Foot pressure sensors, kg.
    pub fsr: [f32; 8],
    /// Touch sensors and buttons.
    pub touch: [f32; 14],
    /// Sonar left, right, m.
    pub sonar: [f32; 2],
    /// Body id, body version, head id, head version.
    pub robot_config: [heapless::String<CONFIG_STRING_CAPACITY>; 4],
    /// Which of [`STATE_KEYS`] the message held (bit `i` = `STATE_KEYS[i]`).
    pub present: u16,
}

impl LolaState {
    /// All zeros, no key present.
    pub fn zeroed() -> Self {
        LolaState {
            position: [0.0; JOINT_COUNT],
            stiffness: [0.0; JOINT_COUNT],
            current: [0.0; JOINT_COUNT],
            temperature: [0.0; JOINT_COUNT],
            status: [0.0; JOINT_COUNT],
            battery: [0.0; 4],
            accelerometer: [0.0; 3],
            gyroscope: [0.0; 3],
            angles: [0.0; 2],
            fsr: [0.0; 8],
            touch: [0.0; 14],
            sonar: [0.0; 2],
            robot_config: Default::default(),
            present: 0,
        }
    }

    /// Whether the message held `key` (one of [`STATE_KEYS`]).
    pub fn has(&self, key: &str) -> bool {
        STATE_KEYS
            .iter()
            .position(|k| *k == key)
            .is_some_and(|i| self.present & (1 << i) != 0)
    }

    /// The joint part, stamped with the time it was received.
    pub fn joint_state(&self, time: Instant) -> JointState {
        JointState {
            time,
            position: self.position,
            stiffness: self.stiffness,
            temperature: self.temperature,
            current: self.current,
            touch: self.touch,
        }
    }
}

/// Why a state message was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// The bytes end inside the message.
    Truncated,
    /// Not MessagePack (a reserved marker, or nesting too deep).
    Malformed,
    /// The top-level value is not a map.
    NotAMap,
    /// A key is not a string.
    KeyNotAString,
    /// A known key holds something other than an array of numbers (or strings for `RobotConfig`).
    WrongType {
        /// The key.
        key: &'static str,
    },
    /// A known key's array has the wrong number of entries.
    WrongLength {
        /// The key.
        key: &'static str,
        /// Entries the protocol defines.
        expected: usize,
        /// Entries received.
        got: usize,
    },
    /// A key appears twice.
    DuplicateKey {
        /// The key.
        key: &'static str,
    },
    /// A required key is missing.
    MissingKey {
        /// The key.
        key: &'static str,
    },
    /// A number is NaN or infinite.
    NotFinite {
        /// The key.
        key: &'static str,
    },
    /// Bytes follow the message inside the same frame.
    TrailingBytes,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Truncated => write!(f, "state message is truncated"),
            DecodeError::Malformed => write!(f, "state message is not valid MessagePack"),
            DecodeError::NotAMap => write!(f, "state message is not a map"),
            DecodeError::KeyNotAString => write!(f, "state message has a key that is not a string"),
            DecodeError::WrongType { key } => {
                write!(f, "state key `{key}` does not hold an array of numbers")
            }
            DecodeError::WrongLength { key, expected, got } => {
                write!(
                    f,
                    "state key `{key}` holds {got} entries, {expected} expected"
                )
            }
            DecodeError::DuplicateKey { key } => write!(f, "state key `{key}` appears twice"),
            DecodeError::MissingKey { key } => write!(f, "state message has no `{key}`"),
            DecodeError::NotFinite { key } => write!(f, "state key `{key}` holds NaN or infinity"),
            DecodeError::TrailingBytes => write!(f, "bytes follow the state message"),
        }
    }
}

impl std::error::Error for DecodeError {}

impl From<ReadError> for DecodeError {
    fn from(e: ReadError) -> Self {
        match e {
            ReadError::Incomplete => DecodeError::Truncated,
            ReadError::Invalid => DecodeError::Malformed,
        }
    }
}

fn read_numbers(r: &mut Reader<'_>, key: &'static str, out: &mut [f32]) -> Result<(), DecodeError> {
    let n = match r.item()? {
        Item::Array(n) => n,
        _ => return Err(DecodeError::WrongType { key }),
    };
    if n != out.len() {
        return Err(DecodeError::WrongLength {
            key,
            expected: out.len(),
            got: n,
        });
    }
    for slot in out.iter_mut() {
        let v = match r.item()? {
            Item::Int(i) => i as f32,
            Item::Float(x) => x as f32,
            Item::Bool(b) => f32::from(u8::from(b)),
            _ => return Err(DecodeError::WrongType { key }),
        };
        if !v.is_finite() {
            return Err(DecodeError::NotFinite { key });
        }
        *slot = v;
    }
    Ok(())
}

fn read_strings(
    r: &mut Reader<'_>,
    key: &'static str,
    out: &mut [heapless::String<CONFIG_STRING_CAPACITY>; 4],
) -> Result<(), DecodeError> {
    let n = match r.item()? {
        Item::Array(n) => n,
        _ => return Err(DecodeError::WrongType { key }),
    };
    if n != out.len() {
        return Err(DecodeError::WrongLength {
            key,
            expected: out.len(),
            got: n,
        });
    }
    for slot in out.iter_mut() {
        let bytes = match r.item()? {
            Item::Bytes(b) => b,
            _ => return Err(DecodeError::WrongType { key }),
        };
        slot.clear();
        // Keep what fits; config strings are informative, a long one is not an error.
        let text = core::str::from_utf8(bytes).unwrap_or("?");
        for c in text.chars() {
            if slot.push(c).is_err() {
                break;
            }
        }
    }
    Ok(())
}

/// Decode one complete state message (exactly one MessagePack value, nothing after it).
///
/// ```
/// use grab_hal_nao::lola::{decode_state, DecodeError};
/// assert_eq!(decode_state(&[0x80]), Err(DecodeError::MissingKey { key: "Position" }));
/// assert_eq!(decode_state(&[0x92, 0x01, 0x02]), Err(DecodeError::NotAMap));
/// assert_eq!(decode_state(&[0x81]), Err(DecodeError::Truncated));
/// ```
pub fn decode_state(bytes: &[u8]) -> Result<LolaState, DecodeError> {
    let mut s = LolaState::zeroed();
    decode_state_into(bytes, &mut s)?;
    Ok(s)
}

/// [`decode_state`] into an existing state (on error `out` holds a partial message: discard it).
pub fn decode_state_into(bytes: &[u8], out: &mut LolaState) -> Result<(), DecodeError> {
    let mut r = Reader::new(bytes);
    let pairs = match r.item()? {
        Item::Map(n) => n,
        _ => return Err(DecodeError::NotAMap),
    };
    out.present = 0;
    for _ in 0..pairs {
        let key = match r.item()? {
            Item::Bytes(b) => b,
            _ => return Err(DecodeError::KeyNotAString),
        };
        let Some(index) = STATE_KEYS.iter().position(|k| k.as_bytes() == key) else {
            r.skip()?; // an extra key: newer firmware may add some
            continue;
        };
        let name = STATE_KEYS[index];
        if out.present & (1 << index) != 0 {
            return Err(DecodeError::DuplicateKey { key: name });
        }
        out.present |= 1 << index;
        match name {
            "Stiffness" => read_numbers(&mut r, name, &mut out.stiffness)?,
            "Position" => read_numbers(&mut r, name, &mut out.position)?,
            "Temperature" => read_numbers(&mut r, name, &mut out.temperature)?,
            "Current" => read_numbers(&mut r, name, &mut out.current)?,
            "Battery" => read_numbers(&mut r, name, &mut out.battery)?,
            "Accelerometer" => read_numbers(&mut r, name, &mut out.accelerometer)?,
            "Gyroscope" => read_numbers(&mut r, name, &mut out.gyroscope)?,
            "Angles" => read_numbers(&mut r, name, &mut out.angles)?,
            "Sonar" => read_numbers(&mut r, name, &mut out.sonar)?,
            "FSR" => read_numbers(&mut r, name, &mut out.fsr)?,
            "Touch" => read_numbers(&mut r, name, &mut out.touch)?,
            "Status" => read_numbers(&mut r, name, &mut out.status)?,
            _ => read_strings(&mut r, name, &mut out.robot_config)?,
        }
    }
    if r.position() != bytes.len() {
        return Err(DecodeError::TrailingBytes);
    }
    for key in REQUIRED_STATE_KEYS {
        if !out.has(key) {
            return Err(DecodeError::MissingKey { key });
        }
    }
    // Optional sensors that were absent read as zeros, not as the previous message's values.
    for (i, key) in STATE_KEYS.iter().enumerate() {
        if out.present & (1 << i) == 0 {
            match *key {
                "Battery" => out.battery = [0.0; 4],
                "Accelerometer" => out.accelerometer = [0.0; 3],
                "Gyroscope" => out.gyroscope = [0.0; 3],
                "Angles" => out.angles = [0.0; 2],
                "Sonar" => out.sonar = [0.0; 2],
                "FSR" => out.fsr = [0.0; 8],
                "Touch" => out.touch = [0.0; 14],
                "RobotConfig" => out.robot_config.iter_mut().for_each(|s| s.clear()),
                _ => {}
            }
        }
    }
    Ok(())
}

/// A LoLA command: joint targets and the LEDs (colour channels 0..1).
#[derive(Clone, Debug, PartialEq)]
pub struct LolaCommand {
    /// Target positions, LoLA order.
    pub position: [f32; JOINT_COUNT],
    /// Stiffness 0..1 (clamped when encoded; NaN is sent as 0, limp).
    pub stiffness: [f32; JOINT_COUNT],
    /// Chest button RGB.
    pub chest: [f32; 3],
    /// Left ear (10 blue LEDs).
    pub l_ear: [f32; 10],
    /// Right ear.
    pub r_ear: [f32; 10],
    /// Left eye (8 LEDs × RGB, channel-major as LoLA expects).
    pub l_eye: [f32; 24],
    /// Right eye.
    pub r_eye: [f32; 24],
    /// Left foot RGB.
    pub l_foot: [f32; 3],
    /// Right foot RGB.
    pub r_foot: [f32; 3],
    /// Skull (12 LEDs).
    pub skull: [f32; 12],
    /// Sonar emitters on/off (optional key).
    pub sonar: Option<[bool; 2]>,
}

/// Keys of a command message, in the order [`encode_command`] writes them (`Sonar` last, optional).
pub const COMMAND_KEYS: [&str; 11] = [
    "Position",
    "Stiffness",
    "Chest",
    "LEar",
    "REar",
    "LEye",
    "REye",
    "LFoot",
    "RFoot",
    "Skull",
    "Sonar",
];

impl LolaCommand {
    /// The joint command with all LEDs off and the sonar key left out.
    pub fn from_joint_command(cmd: &JointCommand) -> Self {
        LolaCommand {
            position: cmd.position,
            stiffness: cmd.stiffness,
            chest: [0.0; 3],
            l_ear: [0.0; 10],
            r_ear: [0.0; 10],
            l_eye: [0.0; 24],
            r_eye: [0.0; 24],
            l_foot: [0.0; 3],
            r_foot: [0.0; 3],
            skull: [0.0; 12],
            sonar: None,
        }
    }

    /// Set the joint part, keep the LEDs.
    pub fn set_joints(&mut self, cmd: &JointCommand) {
        self.position = cmd.position;
        self.stiffness = cmd.stiffness;
    }
}

/// Why a command could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// A target position is NaN or infinite (the robot must never receive one).
    NonFinitePosition {
        /// LoLA index of the joint.
        joint: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::NonFinitePosition { joint } => write!(
                f,
                "command position of joint {} is not finite",
                grab_core::joints::JOINT_NAMES[*joint]
            ),
        }
    }
}

impl std::error::Error for EncodeError {}

fn put_array(out: &mut Vec<u8>, key: &str, values: &[f32]) {
    // Writing into a Vec cannot fail.
    let _ = rmp::encode::write_str(out, key);
    let _ = rmp::encode::write_array_len(out, values.len() as u32);
    for v in values {
        let _ = rmp::encode::write_f32(out, *v);
    }
}

/// Encode a command into `out` (cleared first; no allocation once `out` has grown to a message).
///
/// ```
/// use grab_hal_nao::lola::{encode_command, LolaCommand};
/// use grab_core::robot::JointCommand;
/// let mut cmd = LolaCommand::from_joint_command(&JointCommand::zeroed());
/// cmd.position[0] = f32::NAN;
/// assert!(encode_command(&cmd, &mut Vec::new()).is_err());
/// ```
pub fn encode_command(cmd: &LolaCommand, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    if let Some(joint) = cmd.position.iter().position(|p| !p.is_finite()) {
        return Err(EncodeError::NonFinitePosition { joint });
    }
    out.clear();
    let entries = 10 + u32::from(cmd.sonar.is_some());
    let _ = rmp::encode::write_map_len(out, entries);
    put_array(out, "Position", &cmd.position);
    let mut stiffness = cmd.stiffness;
    for s in stiffness.iter_mut() {
        *s = if s.is_nan() { 0.0 } else { s.clamp(0.0, 1.0) };
    }
    put_array(out, "Stiffness", &stiffness);
    put_array(out, "Chest", &cmd.chest);
    put_array(out, "LEar", &cmd.l_ear);
    put_array(out, "REar", &cmd.r_ear);
    put_array(out, "LEye", &cmd.l_eye);
    put_array(out, "REye", &cmd.r_eye);
    put_array(out, "LFoot", &cmd.l_foot);
    put_array(out, "RFoot", &cmd.r_foot);
    put_array(out, "Skull", &cmd.skull);
    if let Some(sonar) = cmd.sonar {
        let _ = rmp::encode::write_str(out, "Sonar");
        let _ = rmp::encode::write_array_len(out, 2);
        for b in sonar {
            let _ = rmp::encode::write_bool(out, b);
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A state message as a NAO V6 sends it (Status as integers), written with rmp directly.
    pub(crate) fn nao_state_bytes(s: &LolaState) -> Vec<u8> {
        let mut out = Vec::new();
        rmp::encode::write_map_len(&mut out, 13).unwrap();
        let arrays: [(&str, &[f32]); 11] = [
            ("Stiffness", &s.stiffness),
            ("Position", &s.position),
            ("Temperature", &s.temperature),
            ("Current", &s.current),
            ("Battery", &s.battery),
            ("Accelerometer", &s.accelerometer),
            ("Gyroscope", &s.gyroscope),
            ("Angles", &s.angles),
            ("Sonar", &s.sonar),
            ("FSR", &s.fsr),
            ("Touch", &s.touch),
        ];
        for (k, v) in arrays {
            put_array(&mut out, k, v);
        }
        rmp::encode::write_str(&mut out, "Status").unwrap();
        rmp::encode::write_array_len(&mut out, 25).unwrap();
        for v in s.status {
            rmp::encode::write_uint(&mut out, v as u64).unwrap();
        }
        rmp::encode::write_str(&mut out, "RobotConfig").unwrap();
        rmp::encode::write_array_len(&mut out, 4).unwrap();
        for c in &s.robot_config {
            rmp::encode::write_str(&mut out, c).unwrap();
        }
        out
    }

    pub(crate) fn sample_state() -> LolaState {
        let mut s = LolaState::zeroed();
        for i in 0..JOINT_COUNT {
            s.position[i] = 0.01 * i as f32 - 0.1;
            s.stiffness[i] = 0.5;
            s.current[i] = 0.02 * i as f32;
            s.temperature[i] = 30.0 + i as f32;
            s.status[i] = (i % 3) as f32;
        }
        s.battery = [0.9, 1.0, -0.5, 40.0];
        s.accelerometer = [0.1, -0.2, -9.81];
        s.touch[3] = 1.0;
        let cfg = [
            "P0000073A07S94700017",
            "6.0.0",
            "P0000074A05S93M00061",
            "6.0.0",
        ];
        for (slot, c) in s.robot_config.iter_mut().zip(cfg) {
            slot.push_str(c).unwrap();
        }
        s.present = (1 << STATE_KEYS.len()) - 1;
        s
    }

    #[test]
    fn a_nao_message_is_896_bytes_and_round_trips() {
        let s = sample_state();
        let bytes = nao_state_bytes(&s);
        assert_eq!(bytes.len(), STATE_MESSAGE_BYTES);
        assert_eq!(msgpack::value_len(&bytes), Ok(bytes.len()));
        assert_eq!(decode_state(&bytes), Ok(s));
    }

    #[test]
    fn every_truncation_is_an_error_never_a_panic() {
        let bytes = nao_state_bytes(&sample_state());
        for n in 0..bytes.len() {
            assert_eq!(
                decode_state(&bytes[..n]),
                Err(DecodeError::Truncated),
                "{n}"
            );
        }
    }

    #[test]
    fn trailing_bytes_are_rejected() {
        let mut bytes = nao_state_bytes(&sample_state());
        bytes.push(0xc0);
        assert_eq!(decode_state(&bytes), Err(DecodeError::TrailingBytes));
    }

    fn with_position(write: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
        let s = sample_state();
        let mut out = Vec::new();
        rmp::encode::write_map_len(&mut out, 5).unwrap();
        rmp::encode::write_str(&mut out, "Position").unwrap();
        write(&mut out);
        for (k, v) in [
            ("Stiffness", &s.stiffness),
            ("Current", &s.current),
            ("Temperature", &s.temperature),
            ("Status", &s.status),
        ] {
            put_array(&mut out, k, v);
        }
        out
    }

    #[test]
    fn wrong_types_and_lengths_name_the_key() {
        let as_text = with_position(|o| rmp::encode::write_str(o, "upright").unwrap());
        assert_eq!(
            decode_state(&as_text),
            Err(DecodeError::WrongType { key: "Position" })
        );
        let strings = with_position(|o| {
            rmp::encode::write_array_len(o, 25).unwrap();
            for _ in 0..25 {
                rmp::encode::write_str(o, "x").unwrap();
            }
        });
        assert_eq!(
            decode_state(&strings),
            Err(DecodeError::WrongType { key: "Position" })
        );
        let short = with_position(|o| {
            rmp::encode::write_array_len(o, 24).unwrap();
            for _ in 0..24 {
                rmp::encode::write_f32(o, 0.0).unwrap();
            }
        });
        assert_eq!(
            decode_state(&short),
            Err(DecodeError::WrongLength {
                key: "Position",
                expected: 25,
                got: 24
            })
        );
        let nan = with_position(|o| {
            rmp::encode::write_array_len(o, 25).unwrap();
            for _ in 0..25 {
                rmp::encode::write_f32(o, f32::NAN).unwrap();
            }
        });
        assert_eq!(
            decode_state(&nan),
            Err(DecodeError::NotFinite { key: "Position" })
        );
    }

    #[test]
    fn mixed_number_types_decode_and_sensors_are_optional() {
        let doubles = with_position(|o| {
            rmp::encode::write_array_len(o, 25).unwrap();
            for i in 0..25 {
                if i % 2 == 0 {
                    rmp::encode::write_f64(o, 0.25).unwrap();
                } else {
                    rmp::encode::write_sint(o, -1).unwrap();
                }
            }
        });
        let s = decode_state(&doubles).unwrap();
        assert_eq!(s.position[0], 0.25);
        assert_eq!(s.position[1], -1.0);
        assert!(!s.has("Battery"));
        assert!(s.has("Status"));
    }

    #[test]
    fn missing_duplicate_and_extra_keys() {
        let s = sample_state();
        let mut out = Vec::new();
        rmp::encode::write_map_len(&mut out, 4).unwrap();
        for (k, v) in [
            ("Stiffness", &s.stiffness),
            ("Current", &s.current),
            ("Temperature", &s.temperature),
            ("Status", &s.status),
        ] {
            put_array(&mut out, k, v);
        }
        assert_eq!(
            decode_state(&out),
            Err(DecodeError::MissingKey { key: "Position" })
        );

        let mut dup = nao_state_bytes(&s);
        dup[0] += 1;
        put_array(&mut dup, "Position", &s.position);
        assert_eq!(
            decode_state(&dup),
            Err(DecodeError::DuplicateKey { key: "Position" })
        );

        let mut extra = nao_state_bytes(&s);
        extra[0] += 2;
        rmp::encode::write_str(&mut extra, "InertialSensor").unwrap();
        rmp::encode::write_map_len(&mut extra, 1).unwrap();
        rmp::encode::write_str(&mut extra, "a").unwrap();
        rmp::encode::write_nil(&mut extra).unwrap();
        rmp::encode::write_bin(&mut extra, b"raw").unwrap();
        rmp::encode::write_u32(&mut extra, 7).unwrap();
        assert_eq!(decode_state(&extra), Ok(s));

        let mut int_key = vec![0x81, 0x01, 0x02];
        assert_eq!(decode_state(&int_key), Err(DecodeError::KeyNotAString));
        int_key.clear();
    }

    #[test]
    fn command_has_exact_keys_order_and_float32_values() {
        let mut state = JointState::zeroed();
        for i in 0..JOINT_COUNT {
            state.position[i] = i as f32 * 0.1;
            state.stiffness[i] = if i == 3 { 7.0 } else { 0.6 };
        }
        let mut cmd = LolaCommand::from_joint_command(&JointCommand::hold_measured(&state));
        cmd.sonar = Some([true, false]);
        let mut out = Vec::new();
        encode_command(&cmd, &mut out).unwrap();
        let mut r = Reader::new(&out);
        assert_eq!(r.item(), Ok(Item::Map(11)));
        let lens = [25, 25, 3, 10, 10, 24, 24, 3, 3, 12, 2];
        for (k, key) in COMMAND_KEYS.iter().enumerate() {
            assert_eq!(out[r.position()], 0xa0 | key.len() as u8, "fixstr key");
            assert_eq!(r.item(), Ok(Item::Bytes(key.as_bytes())));
            assert_eq!(r.item(), Ok(Item::Array(lens[k])));
            for i in 0..lens[k] {
                let marker = out[r.position()];
                let v = r.item().unwrap();
                if *key == "Sonar" {
                    assert_eq!(v, Item::Bool(i == 0));
                    continue;
                }
                assert_eq!(marker, 0xca, "float32");
                let want = match *key {
                    "Position" => i as f32 * 0.1,
                    "Stiffness" if i == 3 => 1.0,
                    "Stiffness" => 0.6,
                    _ => 0.0,
                };
                assert_eq!(v, Item::Float(f64::from(want)));
            }
        }
        assert_eq!(r.position(), out.len());
        let cap = out.capacity();
        encode_command(&cmd, &mut out).unwrap();
        assert_eq!(out.capacity(), cap);
    }
}
