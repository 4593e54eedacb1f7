//! A tiny bounded MessagePack reader over a byte slice: markers, lengths, any number, skipping.
//!
//! The LoLA state is decoded straight from the receive buffer with no allocation, and the same
//! reader frames the byte stream: [`value_len`] tells where the first complete value ends, or
//! that more bytes are needed. Markers are classified by `rmp`.

use rmp::Marker;

/// Why bytes could not be read as MessagePack.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadError {
    /// The value continues past the end of the bytes (wait for more, or the message was cut).
    Incomplete,
    /// A marker that is reserved or not allowed here (`0xc1`, or nesting deeper than the limit).
    Invalid,
}

/// Deepest nesting [`value_len`] accepts (LoLA messages nest two levels).
pub const MAX_DEPTH: usize = 8;

/// A cursor over a byte slice.
#[derive(Clone, Copy, Debug)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

/// A scalar or header as read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Item<'a> {
    /// nil
    Nil,
    /// true / false
    Bool(bool),
    /// Any integer (unsigned values above `i64::MAX` saturate).
    Int(i64),
    /// float32 or float64.
    Float(f64),
    /// A string (old-spec "raw") or binary, as bytes.
    Bytes(&'a [u8]),
    /// Array header with its element count.
    Array(usize),
    /// Map header with its pair count.
    Map(usize),
    /// An extension value (skipped by LoLA readers).
    Ext,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Reader { bytes, pos: 0 }
    }

    /// Bytes consumed so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], ReadError> {
        let end = self.pos.checked_add(n).ok_or(ReadError::Incomplete)?;
        let s = self.bytes.get(self.pos..end).ok_or(ReadError::Incomplete)?;
        self.pos = end;
        Ok(s)
    }

    fn be(&mut self, n: usize) -> Result<u64, ReadError> {
        Ok(self
            .take(n)?
            .iter()
            .fold(0u64, |a, b| (a << 8) | u64::from(*b)))
    }

    /// Read one item: a scalar whole, or the header of an array or map.
    pub fn item(&mut self) -> Result<Item<'a>, ReadError> {
        let m = Marker::from_u8(self.take(1)?[0]);
        Ok(match m {
            Marker::Null => Item::Nil,
            Marker::True => Item::Bool(true),
            Marker::False => Item::Bool(false),
            Marker::FixPos(v) => Item::Int(i64::from(v)),
            Marker::FixNeg(v) => Item::Int(i64::from(v)),
            Marker::U8 => Item::Int(self.be(1)? as i64),
            Marker::U16 => Item::Int(self.be(2)? as i64),
            Marker::U32 => Item::Int(self.be(4)? as i64),
            Marker::U64 => Item::Int(self.be(8)?.min(i64::MAX as u64) as i64),
            Marker::I8 => Item::Int(i64::from(self.be(1)? as u8 as i8)),
            Marker::I16 => Item::Int(i64::from(self.be(2)? as u16 as i16)),
            Marker::I32 => Item::Int(i64::from(self.be(4)? as u32 as i32)),
            Marker::I64 => Item::Int(self.be(8)? as i64),
            Marker::F32 => Item::Float(f64::from(f32::from_bits(self.be(4)? as u32))),
            Marker::F64 => Item::Float(f64::from_bits(self.be(8)?)),
            Marker::FixStr(n) => Item::Bytes(self.take(usize::from(n))?),
            Marker::Str8 | Marker::Bin8 => {
                let n = self.be(1)? as usize;
                Item::Bytes(self.take(n)?)
            }
            Marker::Str16 | Marker::Bin16 => {
                let n = self.be(2)? as usize;
                Item::Bytes(self.take(n)?)
            }
            Marker::Str32 | Marker::Bin32 => {
                let n = self.be(4)? as usize;
                Item::Bytes(self.take(n)?)
            }
            Marker::FixArray(n) => Item::Array(usize::from(n)),
            Marker::Array16 => Item::Array(self.be(2)? as usize),
            Marker::Array32 => Item::Array(self.be(4)? as usize),
            Marker::FixMap(n) => Item::Map(usize::from(n)),
            Marker::Map16 => Item::Map(self.be(2)? as usize),
            Marker::Map32 => Item::Map(self.be(4)? as usize),
            Marker::FixExt1 => self.ext(1)?,
            Marker::FixExt2 => self.ext(2)?,
            Marker::FixExt4 => self.ext(4)?,
            Marker::FixExt8 => self.ext(8)?,
            Marker::FixExt16 => self.ext(16)?,
            Marker::Ext8 => {
                let n = self.be(1)? as usize;
                self.ext(n)?
            }
            Marker::Ext16 => {
                let n = self.be(2)? as usize;
                self.ext(n)?
            }
            Marker::Ext32 => {
                let n = self.be(4)? as usize;
                self.ext(n)?
            }
            Marker::Reserved => return Err(ReadError::Invalid),
        })
    }

    fn ext(&mut self, n: usize) -> Result<Item<'a>, ReadError> {
        self.take(1 + n)?;
        Ok(Item::Ext)
    }

    /// Skip one whole value (with everything nested in it).
    pub fn skip(&mut self) -> Result<(), ReadError> {
        self.skip_depth(0)
    }

    fn skip_depth(&mut self, depth: usize) -> Result<(), ReadError> {
        if depth > MAX_DEPTH {
            return Err(ReadError::Invalid);
        }
        match self.item()? {
            Item::Array(n) => {
                for _ in 0..n {
                    self.skip_depth(depth + 1)?;
                }
            }
            Item::Map(n) => {
                for _ in 0..n.saturating_mul(2) {
                    self.skip_depth(depth + 1)?;
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// Length in bytes of the first complete value in `bytes`.
///
/// ```
/// use grab_hal_nao::lola::msgpack::{value_len, ReadError};
/// // {"a": [1, 2]} followed by the start of another value
/// let bytes = [0x81, 0xa1, b'a', 0x92, 0x01, 0x02, 0x81];
/// assert_eq!(value_len(&bytes), Ok(6));
/// assert_eq!(value_len(&bytes[..5]), Err(ReadError::Incomplete));
/// ```
pub fn value_len(bytes: &[u8]) -> Result<usize, ReadError> {
    let mut r = Reader::new(bytes);
    r.skip()?;
    Ok(r.position())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_of_every_width() {
        let mut buf = Vec::new();
        rmp::encode::write_uint(&mut buf, 300).unwrap();
        rmp::encode::write_sint(&mut buf, -70_000).unwrap();
        rmp::encode::write_f32(&mut buf, 1.5).unwrap();
        rmp::encode::write_f64(&mut buf, -2.25).unwrap();
        rmp::encode::write_u64(&mut buf, u64::MAX).unwrap();
        rmp::encode::write_i8(&mut buf, -3).unwrap();
        let mut r = Reader::new(&buf);
        assert_eq!(r.item(), Ok(Item::Int(300)));
        assert_eq!(r.item(), Ok(Item::Int(-70_000)));
        assert_eq!(r.item(), Ok(Item::Float(1.5)));
        assert_eq!(r.item(), Ok(Item::Float(-2.25)));
        assert_eq!(r.item(), Ok(Item::Int(i64::MAX)));
        assert_eq!(r.item(), Ok(Item::Int(-3)));
        assert_eq!(r.item(), Err(ReadError::Incomplete));
    }

    #[test]
    fn reserved_marker_and_deep_nesting_are_invalid() {
        assert_eq!(value_len(&[0xc1]), Err(ReadError::Invalid));
        let deep = [0x91u8; 20];
        assert_eq!(value_len(&deep), Err(ReadError::Invalid));
    }

    #[test]
    fn huge_declared_lengths_are_incomplete_not_panics() {
        assert_eq!(
            value_len(&[0xdb, 0xff, 0xff, 0xff, 0xff]),
            Err(ReadError::Incomplete)
        );
        assert_eq!(
            value_len(&[0xdd, 0xff, 0xff, 0xff, 0xff]),
            Err(ReadError::Incomplete)
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64)) {
            let _ = value_len(&bytes);
        }
    }
}
