//! Framing of the LoLA byte stream (`StreamFramer`, fed by the bus's I/O thread with each read).
//!
//! 1. Arbitrary bytes, cut into reads of input-chosen lengths (as the socket may deliver them),
//!    with the bus's limit and a small one: whatever is handed out is exactly one complete
//!    MessagePack value, what is held stays within the limit, and a failure drops everything.
//! 2. A well-formed stream — states encoded as the simulator sends them, from the input's
//!    numbers — cut at input-chosen points (split and concatenated messages, every length): each
//!    read yields exactly the messages that end in it, the newest of them decodes to the state
//!    that was encoded, and nothing fails.
#![no_main]

use grab_fuzz::{encode_sim_state, sample_sim_state};
use grab_hal_mock::lola_sim::Numbers;
use grab_hal_nao::bus::LolaConfig;
use grab_hal_nao::lola::decode_state;
use grab_hal_nao::lola::msgpack::value_len;
use grab_hal_nao::lola::stream::StreamFramer;
use libfuzzer_sys::arbitrary::Unstructured;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limit = LolaConfig::default().max_message_bytes;
    for max in [limit, 300] {
        raw(data, max);
    }
    well_formed(data);
});

fn cuts(u: &mut Unstructured<'_>, total: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut left = total;
    while left > 0 {
        let n = match u.int_in_range(0u16..=4096) {
            Ok(n) => (n as usize).clamp(1, left),
            Err(_) => left,
        };
        let n = if u.is_empty() { left } else { n };
        out.push(n);
        left -= n;
    }
    out
}

fn raw(data: &[u8], max: usize) {
    let (head, stream) = data.split_at(data.len().min(16));
    let mut u = Unstructured::new(head);
    let mut f = StreamFramer::new(max);
    let mut at = 0;
    for n in cuts(&mut u, stream.len()) {
        let r = f.push(&stream[at..at + n]);
        at += n;
        if let Some(m) = r.newest {
            assert!(r.complete >= 1);
            assert_eq!(value_len(m), Ok(m.len()));
        } else {
            assert_eq!(r.complete, 0);
        }
        let (failure, partial) = (r.failure, r.partial);
        if failure.is_some() {
            assert!(!partial);
            assert_eq!(f.pending(), 0);
            assert!(f.resynchronising());
        }
        assert_eq!(partial, f.pending() > 0);
        assert!(f.pending() <= max, "holds {} > {max}", f.pending());
    }
    if f.pending() > 0 {
        assert_eq!(f.cut_partial().map(|_| ()), Some(()));
        assert_eq!(f.pending(), 0);
    }
}

fn well_formed(data: &[u8]) {
    let mut u = Unstructured::new(data);
    let count = u.int_in_range(1u8..=12).unwrap_or(1) as usize;
    let mut stream = Vec::new();
    let mut ends = Vec::new();
    let mut states = Vec::new();
    for k in 0..count {
        let mut s = sample_sim_state(k as u32);
        if let Some(Numbers::Floats(p)) = s.position.as_mut() {
            for x in p.iter_mut() {
                let v = u.arbitrary::<f32>().unwrap_or(0.0);
                *x = if v.is_finite() { v } else { 0.0 };
            }
        }
        if u.arbitrary::<bool>().unwrap_or(false) {
            s.status = Numbers::Floats(vec![1.0; s.stiffness.len()]);
        }
        if u.arbitrary::<bool>().unwrap_or(false) {
            s.extra = Some(vec![0.5; 3]); // an unknown key, skipped
        }
        stream.extend_from_slice(&encode_sim_state(&s));
        ends.push(stream.len());
        states.push(s);
    }
    let mut f = StreamFramer::new(LolaConfig::default().max_message_bytes);
    let (mut at, mut done) = (0usize, 0usize);
    for n in cuts(&mut u, stream.len()) {
        let r = f.push(&stream[at..at + n]);
        at += n;
        assert_eq!(r.failure, None);
        let ended = ends.iter().filter(|&&e| e <= at).count();
        assert_eq!(
            r.complete as usize,
            ended - done,
            "messages ending in this read"
        );
        if ended > done {
            let newest = ended - 1;
            let start = if newest == 0 { 0 } else { ends[newest - 1] };
            let m = r.newest.expect("a message ended");
            assert_eq!(m, &stream[start..ends[newest]]);
            let decoded = decode_state(m).unwrap_or_else(|e| panic!("{e}"));
            let want = match &states[newest].position {
                Some(Numbers::Floats(p)) => p.clone(),
                _ => unreachable!(),
            };
            assert_eq!(decoded.position.to_vec(), want);
        } else {
            assert_eq!(r.newest, None);
        }
        assert_eq!(r.partial, !ends.contains(&at));
        done = ended;
    }
    assert_eq!(done, count);
    assert_eq!(f.pending(), 0);
}
