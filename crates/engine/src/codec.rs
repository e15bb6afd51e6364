//! A compact little-endian binary encoding for port values, so that a persistent cache can
//! store them and read them back quickly (a 1M-vertex feature space is a few hundred MB of
//! floats: a text format would dominate a warm run). Every read is bounds-checked and
//! returns an error on truncated or malformed input, never panics.

use crate::error::CodecError;

/// Appends values to a byte buffer.
#[derive(Default)]
pub struct ByteWriter {
    bytes: Vec<u8>,
}

impl ByteWriter {
    /// An empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// The bytes written.
    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }

    /// One byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes.push(v);
        self
    }

    /// A 32-bit integer.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A 64-bit integer.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A 128-bit integer.
    pub fn u128(&mut self, v: u128) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A float.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.u32(v.to_bits())
    }

    /// A string, length first.
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.u64(s.len() as u64);
        self.bytes.extend_from_slice(s.as_bytes());
        self
    }

    /// A sequence of floats, length first.
    pub fn f32s(&mut self, values: &[f32]) -> &mut Self {
        self.u64(values.len() as u64);
        self.bytes.reserve(values.len() * 4);
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        self
    }

    /// A sequence of 32-bit integers, length first.
    pub fn u32s(&mut self, values: &[u32]) -> &mut Self {
        self.u64(values.len() as u64);
        self.bytes.reserve(values.len() * 4);
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        self
    }

    /// A sequence of bytes, length first.
    pub fn bytes(&mut self, values: &[u8]) -> &mut Self {
        self.u64(values.len() as u64);
        self.bytes.extend_from_slice(values);
        self
    }
}

/// Reads values back from bytes written by a [`ByteWriter`].
pub struct ByteReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> ByteReader<'a> {
    /// Reads from the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, at: 0 }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CodecError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or(CodecError::Truncated {
                at: self.at,
                wanted: n,
                len: self.bytes.len(),
            })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CodecError> {
        Ok(self.take(N)?.try_into().expect("took N bytes"))
    }

    /// A length that must fit in what is left, `size` bytes per item.
    fn len(&mut self, size: usize) -> Result<usize, CodecError> {
        let n = self.u64()?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.checked_mul(size as u64).is_none_or(|b| b > left) {
            return Err(CodecError::Length {
                count: n,
                at: self.at - 8,
                left,
            });
        }
        Ok(n as usize)
    }

    /// Fails unless every byte was read.
    pub fn finish(self) -> Result<(), CodecError> {
        if self.at == self.bytes.len() {
            Ok(())
        } else {
            Err(CodecError::Trailing(self.bytes.len() - self.at))
        }
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8, CodecError> {
        Ok(self.take(1)?[0])
    }

    /// A 32-bit integer.
    pub fn u32(&mut self) -> Result<u32, CodecError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// A 64-bit integer.
    pub fn u64(&mut self) -> Result<u64, CodecError> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    /// A 128-bit integer.
    pub fn u128(&mut self) -> Result<u128, CodecError> {
        Ok(u128::from_le_bytes(self.array()?))
    }

    /// A float.
    pub fn f32(&mut self) -> Result<f32, CodecError> {
        Ok(f32::from_bits(self.u32()?))
    }

    /// A string.
    pub fn str(&mut self) -> Result<String, CodecError> {
        let n = self.len(1)?;
        String::from_utf8(self.take(n)?.to_vec()).map_err(|_| CodecError::Utf8(self.at))
    }

    /// A sequence of floats.
    pub fn f32s(&mut self) -> Result<Vec<f32>, CodecError> {
        let n = self.len(4)?;
        Ok(self
            .take(n * 4)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }

    /// A sequence of 32-bit integers.
    pub fn u32s(&mut self) -> Result<Vec<u32>, CodecError> {
        let n = self.len(4)?;
        Ok(self
            .take(n * 4)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }

    /// A sequence of bytes.
    pub fn bytes(&mut self) -> Result<&'a [u8], CodecError> {
        let n = self.len(1)?;
        self.take(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_truncation_without_panicking() {
        let mut w = ByteWriter::new();
        w.u8(7).u32(9).u64(1 << 40).u128(3).f32(-1.5).str("héllo");
        w.f32s(&[1.0, f32::NAN, -0.0]).u32s(&[1, 2]).bytes(b"xyz");
        let bytes = w.finish();
        let mut r = ByteReader::new(&bytes);
        assert_eq!(r.u8(), Ok(7));
        assert_eq!(r.u32(), Ok(9));
        assert_eq!(r.u64(), Ok(1 << 40));
        assert_eq!(r.u128(), Ok(3));
        assert_eq!(r.f32(), Ok(-1.5));
        assert_eq!(r.str().as_deref(), Ok("héllo"));
        let f = r.f32s().unwrap();
        assert_eq!(
            f.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            [1.0f32, f32::NAN, -0.0].map(f32::to_bits)
        );
        assert_eq!(r.u32s(), Ok(vec![1, 2]));
        assert_eq!(r.bytes(), Ok(&b"xyz"[..]));
        assert_eq!(r.finish(), Ok(()));
        for cut in 0..bytes.len() {
            let mut r = ByteReader::new(&bytes[..cut]);
            let all = (|| -> Result<(), CodecError> {
                r.u8()?;
                r.u32()?;
                r.u64()?;
                r.u128()?;
                r.f32()?;
                r.str()?;
                r.f32s()?;
                r.u32s()?;
                r.bytes()?;
                Ok(())
            })();
            assert!(all.is_err(), "cut at {cut} read as complete");
        }
        // A huge length is refused before allocating.
        let mut w = ByteWriter::new();
        w.u64(u64::MAX);
        assert!(ByteReader::new(&w.finish()).f32s().is_err());
    }
}
