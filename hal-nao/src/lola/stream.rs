//! Framing of the LoLA byte stream: bytes as the socket delivers them in, the newest complete
//! message out.
//!
//! The robot writes one state message at once, but a read may return part of one, several, or
//! the end of one and the start of the next. [`StreamFramer`] keeps the bytes of an incomplete
//! message between reads (bounded by `max_message_bytes`), finds every complete MessagePack value
//! in what it holds ([`value_len`]) and hands out the newest; after a malformed or oversized
//! message it drops what it holds and resynchronises at the next read that starts with a map
//! marker. It does no I/O and reads no clock: the bus's I/O thread feeds it, and decides itself
//! when a partial message has waited too long ([`StreamFramer::cut_partial`]).
//!
//! ```
//! use grab_hal_nao::lola::stream::StreamFramer;
//! let mut f = StreamFramer::new(1024);
//! // {"a": 1} split across two reads, then two whole messages in one read.
//! assert_eq!(f.push(&[0x81, 0xa1]).newest, None);
//! assert_eq!(f.push(&[b'a', 0x01]).newest, Some(&[0x81, 0xa1, b'a', 0x01][..]));
//! let both = f.push(&[0x81, 0xa1, b'b', 0x02, 0x81, 0xa1, b'c', 0x03]);
//! assert_eq!((both.complete, both.newest), (2, Some(&[0x81, 0xa1, b'c', 0x03][..])));
//! ```

use super::msgpack::{value_len, ReadError};
use super::DecodeError;

/// Whether `b` starts a MessagePack map (fixmap, map16, map32): where a state message can start.
pub fn is_map_marker(b: u8) -> bool {
    (0x80..=0x8f).contains(&b) || b == 0xde || b == 0xdf
}

/// What one [`StreamFramer::push`] found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Framed<'a> {
    /// Complete values found in this push (all but the newest are skipped by the bus).
    pub complete: u64,
    /// The newest complete value (exactly one MessagePack value).
    pub newest: Option<&'a [u8]>,
    /// The stream broke: not MessagePack, or a message longer than the limit. The bytes held
    /// (this many) were dropped and the framer resynchronises.
    pub failure: Option<(DecodeError, usize)>,
    /// Bytes of an incomplete message are held for the next push.
    pub partial: bool,
}

/// Frames a byte stream into MessagePack values (see the module documentation).
#[derive(Clone, Debug)]
pub struct StreamFramer {
    buf: Vec<u8>,
    consumed: usize,
    resync: bool,
    max_message_bytes: usize,
}

impl StreamFramer {
    /// A framer that holds at most `max_message_bytes` of an incomplete message (more is a
    /// truncated message: dropped, and the stream resynchronised).
    pub fn new(max_message_bytes: usize) -> Self {
        StreamFramer {
            // Room for a message and a read; a huge limit is only a limit, not an allocation.
            buf: Vec::with_capacity(max_message_bytes.min(1 << 16) + 4096),
            consumed: 0,
            resync: false,
            max_message_bytes,
        }
    }

    /// Forget everything held (a new connection starts at a message boundary).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.consumed = 0;
        self.resync = false;
    }

    /// Bytes of an incomplete message held now.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.consumed
    }

    /// Whether bytes are being skipped until a read starts with a map marker.
    pub fn resynchronising(&self) -> bool {
        self.resync
    }

    /// Drop an incomplete message that stayed incomplete too long (the sender cut it short):
    /// returns its length, or `None` if nothing was held.
    pub fn cut_partial(&mut self) -> Option<usize> {
        let n = self.pending();
        self.buf.clear();
        self.consumed = 0;
        if n == 0 {
            return None;
        }
        self.resync = true;
        Some(n)
    }

    /// Add the bytes of one read and frame what is held.
    pub fn push(&mut self, data: &[u8]) -> Framed<'_> {
        self.buf.drain(..self.consumed);
        self.consumed = 0;
        let Some(&first) = data.first() else {
            return Framed {
                partial: !self.buf.is_empty(),
                ..Framed::default()
            };
        };
        if self.resync && self.buf.is_empty() {
            if !is_map_marker(first) {
                return Framed::default(); // the tail of a broken message
            }
            self.resync = false;
        }
        self.buf.extend_from_slice(data);
        let mut start = 0;
        let mut newest = None;
        let mut complete = 0u64;
        let mut failure = None;
        loop {
            match value_len(&self.buf[start..]) {
                Ok(n) => {
                    newest = Some((start, start + n));
                    complete += 1;
                    start += n;
                }
                Err(ReadError::Incomplete) => {
                    if self.buf.len() - start > self.max_message_bytes {
                        failure = Some(DecodeError::Truncated);
                    }
                    break;
                }
                Err(ReadError::Invalid) => {
                    failure = Some(DecodeError::Malformed);
                    break;
                }
            }
        }
        // The bytes handed out stay in `buf` until the next call drains them.
        let (failure, partial) = match failure {
            Some(e) => {
                let dropped = self.buf.len() - start;
                self.consumed = self.buf.len();
                self.resync = true;
                (Some((e, dropped)), false)
            }
            None => {
                self.consumed = start;
                (None, self.buf.len() > start)
            }
        };
        Framed {
            complete,
            newest: newest.map(|(a, b)| &self.buf[a..b]),
            failure,
            partial,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_resynchronises_at_the_next_map_marker() {
        let mut f = StreamFramer::new(64);
        let r = f.push(&[0xc1, 0x81, 0xa1, b'a', 0x01]);
        assert_eq!(r.failure, Some((DecodeError::Malformed, 5)));
        assert_eq!(r.newest, None);
        assert!(f.resynchronising());
        // A read that starts inside a message is skipped whole.
        assert_eq!(f.push(&[0x01, 0x81, 0xa1, b'a', 0x01]), Framed::default());
        let r = f.push(&[0x81, 0xa1, b'a', 0x01]);
        assert_eq!((r.complete, r.failure), (1, None));
        assert!(!f.resynchronising());
    }

    #[test]
    fn an_oversized_message_is_truncated_and_a_partial_one_can_be_cut() {
        let mut f = StreamFramer::new(8);
        // An array of 20 nils, 9 of them here: more than 8 bytes held without an end.
        let r = f.push(&[0xdc, 0x00, 0x14, 0xc0, 0xc0, 0xc0, 0xc0, 0xc0, 0xc0]);
        assert_eq!(r.failure, Some((DecodeError::Truncated, 9)));
        assert_eq!(f.pending(), 0);
        let mut f = StreamFramer::new(8);
        assert!(f.push(&[0x92, 0x01]).partial);
        assert_eq!(f.pending(), 2);
        assert_eq!(f.cut_partial(), Some(2));
        assert_eq!(f.cut_partial(), None);
        assert!(f.resynchronising());
    }
}
