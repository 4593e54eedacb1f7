//! LoLA state decoding (`decode_state_into`, what the bus's I/O thread runs on every message) and
//! command encoding. A state that decodes holds the required keys and finite numbers, decodes the
//! same into a used state as into a fresh one, is exactly one MessagePack value, and decodes
//! again to the same state after re-encoding by an independent encoder (`rmp-serde`, the
//! simulator's). A command built from the input's numbers encodes to a message whose values
//! read back as sent (stiffness clamped to 0..1, NaN as 0), or is refused for a non-finite
//! position.
#![no_main]

use grab_core::joints::JOINT_COUNT;
use grab_fuzz::{all_keys, as_sim_state, encode_sim_state};
use grab_hal_nao::lola::msgpack::{value_len, Item, Reader};
use grab_hal_nao::lola::{
    decode_state, decode_state_into, encode_command, LolaCommand, LolaState, COMMAND_KEYS,
    REQUIRED_STATE_KEYS,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    state(data);
    command(data);
});

fn state(data: &[u8]) {
    let fresh = decode_state(data);
    // The bus reuses one state for every message: whatever it held before must not matter.
    let mut used = LolaState::zeroed();
    used.position = [f32::NAN; JOINT_COUNT];
    used.battery = [7.0; 4];
    used.touch = [1.0; 14];
    used.robot_config[0].push_str("old").unwrap();
    used.present = u16::MAX;
    let into = decode_state_into(data, &mut used);
    assert_eq!(into, fresh.as_ref().map(|_| ()).map_err(|e| *e));
    let Ok(s) = fresh else { return };
    assert_eq!(used, s);
    assert_eq!(value_len(data), Ok(data.len()));
    for key in REQUIRED_STATE_KEYS {
        assert!(s.has(key), "{key}");
    }
    let arrays: [&[f32]; 12] = [
        &s.position,
        &s.stiffness,
        &s.current,
        &s.temperature,
        &s.status,
        &s.battery,
        &s.accelerometer,
        &s.gyroscope,
        &s.angles,
        &s.fsr,
        &s.touch,
        &s.sonar,
    ];
    assert!(arrays.iter().all(|a| a.iter().all(|v| v.is_finite())));
    let again = decode_state(&encode_sim_state(&as_sim_state(&s)))
        .unwrap_or_else(|e| panic!("re-encoded state does not decode: {e}"));
    assert_eq!(again.present, all_keys());
    assert_eq!(
        LolaState {
            present: s.present,
            ..again
        },
        s
    );
}

fn command(data: &[u8]) {
    let mut v = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    let mut cmd = LolaCommand::from_joint_command(&grab_core::robot::JointCommand::zeroed());
    for slot in cmd
        .position
        .iter_mut()
        .chain(cmd.stiffness.iter_mut())
        .chain(cmd.skull.iter_mut())
    {
        match v.next() {
            Some(x) => *slot = x,
            None => break,
        }
    }
    cmd.sonar = data.first().map(|b| [b & 1 == 1, b & 2 == 2]);
    let mut out = Vec::new();
    match encode_command(&cmd, &mut out) {
        Err(_) => {
            assert!(cmd.position.iter().any(|p| !p.is_finite()));
            return;
        }
        Ok(()) => assert!(cmd.position.iter().all(|p| p.is_finite())),
    }
    assert_eq!(value_len(&out), Ok(out.len()));
    let mut r = Reader::new(&out);
    let keys = COMMAND_KEYS.len() - usize::from(cmd.sonar.is_none());
    assert_eq!(r.item(), Ok(Item::Map(keys)));
    for key in &COMMAND_KEYS[..keys] {
        assert_eq!(r.item(), Ok(Item::Bytes(key.as_bytes())));
        let want: Vec<f32> = match *key {
            "Position" => cmd.position.to_vec(),
            "Stiffness" => cmd
                .stiffness
                .iter()
                .map(|s| if s.is_nan() { 0.0 } else { s.clamp(0.0, 1.0) })
                .collect(),
            "Skull" => cmd.skull.to_vec(),
            "Sonar" => {
                assert_eq!(r.item(), Ok(Item::Array(2)));
                for b in cmd.sonar.unwrap() {
                    assert_eq!(r.item(), Ok(Item::Bool(b)));
                }
                continue;
            }
            _ => {
                let Ok(Item::Array(n)) = r.item() else {
                    panic!("{key}")
                };
                for _ in 0..n {
                    assert_eq!(r.item(), Ok(Item::Float(0.0)));
                }
                continue;
            }
        };
        assert_eq!(r.item(), Ok(Item::Array(want.len())));
        for w in want {
            match r.item() {
                // NaN travels as NaN (reading widens to f64, which quiets a signalling one).
                Ok(Item::Float(x)) if w.is_nan() => assert!(x.is_nan(), "{key}"),
                Ok(Item::Float(x)) => assert_eq!((x as f32).to_bits(), w.to_bits(), "{key}"),
                other => panic!("{key}: {other:?}"),
            }
        }
    }
    assert_eq!(r.position(), out.len());
}
