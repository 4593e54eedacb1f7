//! Helpers shared by the fuzz targets (`fuzz_targets/*.rs`): checksum fix-ups so the fuzzer gets
//! past the CRC of the blobs, an independent LoLA state encoder, and the seed corpus generator's
//! building blocks.

use grab_core::crc32::crc32;
use grab_core::joints::JOINT_COUNT;
use grab_hal_mock::lola_sim::{Numbers, SimState};
use grab_hal_nao::lola::{LolaState, STATE_KEYS};

/// A copy of a model blob with `total_len` and the CRC-32 set to match its bytes, so that the
/// fuzzer's mutations reach the section and index checks behind the checksum.
pub fn fix_model_blob(bytes: &[u8]) -> Option<Vec<u8>> {
    use grab_core::model::blob::HEADER_LEN;
    if bytes.len() < HEADER_LEN || bytes.len() > u32::MAX as usize {
        return None;
    }
    let mut b = bytes.to_vec();
    let len = b.len() as u32;
    b[16..20].copy_from_slice(&len.to_le_bytes());
    let crc = crc32(&b[16..]);
    b[12..16].copy_from_slice(&crc.to_le_bytes());
    Some(b)
}

/// A copy of a reachability map blob with its trailing CRC-32 set to match.
pub fn fix_reach_blob(bytes: &[u8]) -> Option<Vec<u8>> {
    use grab_core::reach::map::{CRC_LEN, HEADER_LEN};
    if bytes.len() < HEADER_LEN + CRC_LEN {
        return None;
    }
    let mut b = bytes.to_vec();
    let end = b.len() - CRC_LEN;
    let crc = crc32(&b[..end]);
    b[end..].copy_from_slice(&crc.to_le_bytes());
    Some(b)
}

/// A decoded state as the simulator's message type (all present keys, number arrays as float32),
/// to re-encode it with `rmp-serde` — an encoder independent of the decoder under test.
///
/// Keys the state does not hold are sent with their zero values except the optional ones, which
/// the decoder reads as zeros anyway; so decoding the re-encoded message gives the same state
/// with every key present.
pub fn as_sim_state(s: &LolaState) -> SimState {
    SimState {
        stiffness: s.stiffness.to_vec(),
        position: Some(Numbers::Floats(s.position.to_vec())),
        temperature: s.temperature.to_vec(),
        current: s.current.to_vec(),
        battery: s.battery.to_vec(),
        accelerometer: s.accelerometer.to_vec(),
        gyroscope: s.gyroscope.to_vec(),
        angles: s.angles.to_vec(),
        sonar: s.sonar.to_vec(),
        fsr: s.fsr.to_vec(),
        touch: s.touch.to_vec(),
        status: Numbers::Floats(s.status.to_vec()),
        robot_config: s.robot_config.iter().map(|c| c.to_string()).collect(),
        extra: None,
    }
}

/// The bits of [`LolaState::present`] when every key is there.
pub fn all_keys() -> u16 {
    (1u16 << STATE_KEYS.len()) - 1
}

/// A state message as the simulator sends it (`rmp-serde`, named fields), for seeds and for the
/// framing target's well-formed streams.
pub fn encode_sim_state(s: &SimState) -> Vec<u8> {
    rmp_serde::to_vec_named(s).expect("a SimState always encodes")
}

/// A plausible state (what a standing NAO reports), varied by `k`.
pub fn sample_sim_state(k: u32) -> SimState {
    let f = |i: usize, scale: f32| ((i as f32 + k as f32) * 0.37).sin() * scale;
    SimState {
        stiffness: (0..JOINT_COUNT).map(|i| 0.5 + f(i, 0.5)).collect(),
        position: Some(Numbers::Floats(
            (0..JOINT_COUNT).map(|i| f(i, 1.2)).collect(),
        )),
        temperature: (0..JOINT_COUNT).map(|i| 35.0 + f(i, 5.0)).collect(),
        current: (0..JOINT_COUNT).map(|i| f(i, 0.2).abs()).collect(),
        battery: vec![0.93, 2.0, -1.1, 38.0],
        accelerometer: vec![f(0, 0.02), f(1, 0.02), -9.81],
        gyroscope: vec![0.0, 0.0, 0.0],
        angles: vec![0.0, 0.0],
        sonar: vec![1.2, 1.3],
        fsr: vec![0.3; 8],
        touch: vec![0.0; 14],
        status: Numbers::Ints(vec![0; JOINT_COUNT]),
        robot_config: vec![
            "P0000073A07S94700017".into(),
            "6.0.0".into(),
            "P0000074A05S93M00061".into(),
            "6.0.0".into(),
        ],
        extra: None,
    }
}

/// A copy of PNG bytes with every complete chunk's CRC-32 recomputed (the zlib stream's own
/// Adler-32 is left alone), so mutations of the header and chunk layout reach the decoder.
pub fn fix_png_crcs(bytes: &[u8]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|e| e + 4 <= b.len()) else {
            break;
        };
        let crc = crc32(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
    b
}
