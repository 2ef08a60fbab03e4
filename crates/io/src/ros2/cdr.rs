//! The CDR encoding of ROS 2 messages (OMG CDR as ROS 2's middlewares write it, "XCDR1"): a
//! 4-byte encapsulation header (`00 01` little-endian, `00 00` big-endian, two option bytes),
//! then the fields in order, each primitive aligned to its own size counted from the end of
//! the header; a string is a `u32` length that counts its terminating NUL, then the bytes; a
//! sequence is a `u32` count, then its elements; a fixed array is its elements alone.
//!
//! [`CdrReader`] reads one message and refuses anything malformed with the byte offset, the
//! field and why: a buffer cut short, a count larger than the bytes left (so a 10-byte message
//! cannot ask for a 10 GB sequence: counts are checked against the bytes left before anything
//! is allocated), a string without its NUL or not UTF-8, an unknown encapsulation.

use std::fmt;

/// Why a CDR message could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    /// Byte offset in the message (the encapsulation header included) where reading failed.
    pub offset: usize,
    /// The field being read (`header.frame_id`, `ranges`, ...).
    pub field: String,
    /// What was wrong.
    pub why: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CDR byte {}: field `{}`: {}", self.offset, self.field, self.why)
    }
}

impl std::error::Error for CdrError {}

/// The byte order of a CDR message, from its encapsulation header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endianness {
    /// `CDR_LE` (`00 01`), what every ROS 2 middleware on x86 and ARM writes.
    Little,
    /// `CDR_BE` (`00 00`).
    Big,
}

/// Reads the fields of one CDR message in order.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    /// Position in `data` (the header included).
    pos: usize,
    endianness: Endianness,
}

/// The encapsulation header's size: alignment counts from its end.
const HEADER: usize = 4;

impl<'a> CdrReader<'a> {
    /// Starts reading a message: checks its encapsulation header.
    ///
    /// # Errors
    /// A message shorter than its header, or an encapsulation other than plain CDR
    /// (`00 00`, `00 01`): XCDR2 or parameter lists are not ROS 2's default and are refused.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let bad = |why: String| CdrError { offset: 0, field: "encapsulation".into(), why };
        let Some(head) = data.get(..HEADER) else {
            return Err(bad(format!("{} bytes, shorter than the 4-byte header", data.len())));
        };
        let endianness = match [head[0], head[1]] {
            [0x00, 0x01] => Endianness::Little,
            [0x00, 0x00] => Endianness::Big,
            other => {
                return Err(bad(format!(
                    "{:02x} {:02x}: expected 00 01 (CDR little-endian) or 00 00 (big-endian)",
                    other[0], other[1]
                )));
            }
        };
        Ok(Self { data, pos: HEADER, endianness })
    }

    /// The byte order from the header.
    #[must_use]
    pub fn endianness(&self) -> Endianness {
        self.endianness
    }

    /// Bytes not read yet.
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// The current offset (the header included).
    #[must_use]
    pub fn offset(&self) -> usize {
        self.pos
    }

    fn error(&self, field: &str, why: impl Into<String>) -> CdrError {
        CdrError { offset: self.pos, field: field.into(), why: why.into() }
    }

    /// Takes `n` bytes after aligning to `align`.
    fn take(&mut self, n: usize, align: usize, field: &str) -> Result<&'a [u8], CdrError> {
        let body = self.pos - HEADER;
        let pad = (align - body % align) % align;
        let start = self.pos + pad;
        let Some(bytes) = start.checked_add(n).and_then(|end| self.data.get(start..end)) else {
            return Err(self.error(
                field,
                format!(
                    "the message ends: {n} bytes needed after {pad} of padding, {} left",
                    self.remaining()
                ),
            ));
        };
        self.pos = start + n;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], CdrError> {
        let b = self.take(N, N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if self.endianness == Endianness::Big {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint8` (also `byte`, `char`, `bool`'s storage).
    ///
    /// # Errors
    /// The message ends.
    pub fn u8(&mut self, field: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, 1, field)?[0])
    }

    /// A `bool`: 0 or 1.
    ///
    /// # Errors
    /// The message ends, or the byte is neither 0 nor 1.
    pub fn bool(&mut self, field: &str) -> Result<bool, CdrError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(self.error(field, format!("a bool is 0 or 1, found {b}"))),
        }
    }

    /// An `int32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn i32(&mut self, field: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array::<4>(field)?))
    }

    /// A `uint32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn u32(&mut self, field: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array::<4>(field)?))
    }

    /// A `float32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f32(&mut self, field: &str) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.array::<4>(field)?))
    }

    /// A `float64`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f64(&mut self, field: &str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array::<8>(field)?))
    }

    /// A count of a sequence whose elements take at least `min_element_bytes` each: checked
    /// against the bytes left, so that no allocation is sized by an unchecked count.
    fn count(&mut self, field: &str, min_element_bytes: usize) -> Result<usize, CdrError> {
        let n = self.u32(field)? as usize;
        let need = n.saturating_mul(min_element_bytes.max(1));
        if need > self.remaining() {
            return Err(self.error(
                field,
                format!(
                    "a count of {n} needs at least {need} bytes, the message has {} left",
                    self.remaining()
                ),
            ));
        }
        Ok(n)
    }

    /// A `string`: UTF-8, its length counting the terminating NUL.
    ///
    /// # Errors
    /// The message ends, a zero length (no NUL), a missing NUL, or bytes that are not UTF-8.
    pub fn string(&mut self, field: &str) -> Result<String, CdrError> {
        let n = self.count(field, 1)?;
        if n == 0 {
            return Err(self.error(field, "a string length of 0 (it counts the NUL)"));
        }
        let bytes = self.take(n, 1, field)?;
        let (text, nul) = bytes.split_at(n - 1);
        if nul != [0] {
            return Err(self.error(field, "a string without its terminating NUL"));
        }
        std::str::from_utf8(text)
            .map(str::to_string)
            .map_err(|e| self.error(field, format!("not UTF-8: {e}")))
    }

    /// A `sequence<uint8>`.
    ///
    /// # Errors
    /// The message ends, or the count asks for more than is left.
    pub fn u8_sequence(&mut self, field: &str) -> Result<Vec<u8>, CdrError> {
        let n = self.count(field, 1)?;
        Ok(self.take(n, 1, field)?.to_vec())
    }

    /// A `sequence<float32>`.
    ///
    /// # Errors
    /// The message ends, or the count asks for more than is left.
    pub fn f32_sequence(&mut self, field: &str) -> Result<Vec<f32>, CdrError> {
        let n = self.count(field, 4)?;
        (0..n).map(|_| self.f32(field)).collect()
    }

    /// A `float64[N]`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64(field)?;
        }
        Ok(a)
    }

    /// A sequence of `T`, each at least `min_element_bytes` long, read by `each`.
    ///
    /// # Errors
    /// The message ends, the count asks for more than is left, or `each` fails.
    pub fn sequence<T>(
        &mut self,
        field: &str,
        min_element_bytes: usize,
        mut each: impl FnMut(&mut Self) -> Result<T, CdrError>,
    ) -> Result<Vec<T>, CdrError> {
        let n = self.count(field, min_element_bytes)?;
        (0..n).map(|_| each(self)).collect()
    }
}

/// Writes a CDR message (little- or big-endian): what [`CdrReader`] reads, for the project's
/// own ROS 2 output and for tests.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    data: Vec<u8>,
    endianness: Endianness,
}

impl CdrWriter {
    /// An empty message with its encapsulation header.
    #[must_use]
    pub fn new(endianness: Endianness) -> Self {
        let kind = match endianness {
            Endianness::Little => 0x01,
            Endianness::Big => 0x00,
        };
        Self { data: vec![0x00, kind, 0x00, 0x00], endianness }
    }

    fn align(&mut self, n: usize) {
        let body = self.data.len() - HEADER;
        let pad = (n - body % n) % n;
        self.data.extend(std::iter::repeat_n(0u8, pad));
    }

    fn put<const N: usize>(&mut self, mut bytes: [u8; N]) {
        self.align(N);
        if self.endianness == Endianness::Big {
            bytes.reverse();
        }
        self.data.extend_from_slice(&bytes);
    }

    /// A `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.data.push(v);
    }

    /// A `bool`.
    pub fn bool(&mut self, v: bool) {
        self.data.push(u8::from(v));
    }

    /// A `sequence<uint8>`.
    pub fn u8_sequence(&mut self, v: &[u8]) {
        self.u32(u32::try_from(v.len()).unwrap_or(u32::MAX));
        self.data.extend_from_slice(v);
    }

    /// A count of a sequence whose elements the caller writes next.
    pub fn count(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.put(v.to_le_bytes());
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.put(v.to_le_bytes());
    }

    /// A `float32`.
    pub fn f32(&mut self, v: f32) {
        self.put(v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.put(v.to_le_bytes());
    }

    /// A `string` (its length counting the NUL).
    ///
    /// # Panics
    /// Never for strings shorter than 4 GiB (the count is a `u32`); longer ones are refused by
    /// the callers' checks.
    pub fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len() + 1).unwrap_or(u32::MAX));
        self.data.extend_from_slice(s.as_bytes());
        self.data.push(0);
    }

    /// A `sequence<float32>`.
    pub fn f32_sequence(&mut self, v: &[f32]) {
        self.u32(u32::try_from(v.len()).unwrap_or(u32::MAX));
        for x in v {
            self.f32(*x);
        }
    }

    /// The message's bytes.
    #[must_use]
    pub fn finish(self) -> Vec<u8> {
        self.data
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::float_cmp, reason = "exact values are what is read back")]
    use super::*;

    #[test]
    fn both_byte_orders_read_what_was_written() {
        for e in [Endianness::Little, Endianness::Big] {
            let mut w = CdrWriter::new(e);
            w.u8(7);
            w.f64(-2.5);
            w.string("laser");
            w.f32_sequence(&[1.0, f32::NAN, f32::INFINITY]);
            w.i32(-3);
            let bytes = w.finish();
            // The double is aligned to 8 from the end of the header: 1 byte, 7 of padding.
            assert_eq!(bytes.len(), 4 + 8 + 8 + 4 + 6 + 2 + 4 + 12 + 4);
            let mut r = CdrReader::new(&bytes).unwrap();
            assert_eq!(r.endianness(), e);
            assert_eq!(r.u8("a").unwrap(), 7);
            assert_eq!(r.f64("b").unwrap(), -2.5);
            assert_eq!(r.string("c").unwrap(), "laser");
            let s = r.f32_sequence("d").unwrap();
            assert!(s[0] == 1.0 && s[1].is_nan() && s[2] == f32::INFINITY);
            assert_eq!(r.i32("e").unwrap(), -3);
            assert_eq!(r.remaining(), 0);
        }
    }

    #[test]
    fn malformed_messages_say_where_and_why() {
        let e = CdrReader::new(&[0, 1]).unwrap_err();
        assert!(e.why.contains("shorter than the 4-byte header"), "{e}");
        let e = CdrReader::new(&[0, 0x07, 0, 0]).unwrap_err();
        assert!(e.why.contains("expected 00 01"), "{e}");
        // A 10-byte message asking for a sequence of 2^32 - 1 floats: refused before allocating.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 0, 0]).unwrap();
        let e = r.f32_sequence("ranges").unwrap_err();
        assert_eq!((e.offset, e.field.as_str()), (8, "ranges"));
        assert!(e.why.contains("a count of 4294967295"), "{e}");
        // A string without its NUL, a zero length, not UTF-8, cut short.
        let bad = [
            (vec![3, 0, 0, 0, b'a', b'b', b'c'], "without its terminating NUL"),
            (vec![0, 0, 0, 0], "length of 0"),
            (vec![3, 0, 0, 0, 0xff, 0xfe, 0], "not UTF-8"),
            (vec![9, 0, 0, 0, b'a'], "needs at least 9 bytes"),
        ];
        for (body, why) in bad {
            let mut bytes = vec![0, 1, 0, 0];
            bytes.extend(body);
            let e = CdrReader::new(&bytes).unwrap().string("frame_id").unwrap_err();
            assert!(e.why.contains(why), "{e}");
        }
        let mut r = CdrReader::new(&[0, 1, 0, 0, 1, 2, 3]).unwrap();
        let e = r.f64("x").unwrap_err();
        assert!(e.why.contains("the message ends"), "{e}");
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2]).unwrap();
        assert!(r.bool("flag").unwrap_err().why.contains("0 or 1"));
    }
}
