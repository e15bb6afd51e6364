//! A compact little-endian binary encoding for port values, so that a persistent cache can
//! store them and read them back quickly (a 1M-vertex feature space is a few hundred MB of
//! floats: a text format would dominate a warm run). Every read is bounds-checked and
//! returns an error on truncated or malformed input, never panics.

use std::io::{self, Read, Write};

use crate::error::CodecError;

/// Appends values to a byte buffer, or streams them to a sink ([`ByteWriter::to`]) through a
/// buffer of bounded size, so that a cache entry of gigabytes is written without a copy of
/// it in memory.
#[derive(Default)]
pub struct ByteWriter<'s> {
    bytes: Vec<u8>,
    sink: Option<&'s mut dyn Write>,
    /// The sink's first error; later writes are dropped and [`ByteWriter::flush`] returns it.
    failed: Option<io::Error>,
}

/// A streaming writer hands its buffer to the sink once it holds this many bytes.
const SPILL: usize = 1 << 20;

impl ByteWriter<'static> {
    /// An empty buffer.
    pub fn new() -> Self {
        Self::default()
    }
}

impl<'s> ByteWriter<'s> {
    /// A writer that streams to `sink` (call [`ByteWriter::flush`] at the end).
    pub fn to(sink: &'s mut dyn Write) -> Self {
        Self {
            bytes: Vec::with_capacity(SPILL + SPILL / 2),
            sink: Some(sink),
            failed: None,
        }
    }

    /// The bytes written (all of them for [`ByteWriter::new`]; for a streaming writer, those
    /// not yet handed to its sink).
    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }

    /// Hands everything still buffered to the sink; the sink's first error, if any.
    pub fn flush(mut self) -> io::Result<()> {
        self.hand_over();
        match self.failed {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// A streaming writer's buffer goes to its sink once it is full.
    fn spill(&mut self) {
        if self.sink.is_some() && self.bytes.len() >= SPILL {
            self.hand_over();
        }
    }

    fn hand_over(&mut self) {
        if let Some(sink) = &mut self.sink {
            if self.failed.is_none()
                && let Err(e) = sink.write_all(&self.bytes)
            {
                self.failed = Some(e);
            }
            self.bytes.clear();
        }
    }

    /// One byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes.push(v);
        self.spill();
        self
    }

    /// A little-endian u32.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self.spill();
        self
    }

    /// A little-endian u64.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self.spill();
        self
    }

    /// A little-endian u128.
    pub fn u128(&mut self, v: u128) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self.spill();
        self
    }

    /// A little-endian f32.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self.spill();
        self
    }

    /// A string, length first.
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.u64(s.len() as u64);
        self.put(s.as_bytes())
    }

    /// A sequence of floats, length first.
    pub fn f32s(&mut self, values: &[f32]) -> &mut Self {
        self.words(values, |v| v.to_le_bytes())
    }

    /// A sequence of 32-bit integers, length first.
    pub fn u32s(&mut self, values: &[u32]) -> &mut Self {
        self.words(values, |v| v.to_le_bytes())
    }

    /// Four-byte values, length first, a buffer's worth at a time.
    fn words<T: Copy>(&mut self, values: &[T], le: impl Fn(T) -> [u8; 4]) -> &mut Self {
        self.u64(values.len() as u64);
        for chunk in values.chunks(SPILL / 4) {
            self.bytes.reserve(chunk.len() * 4);
            for &v in chunk {
                self.bytes.extend_from_slice(&le(v));
            }
            self.spill();
        }
        self
    }

    /// `len` floats from an iterator, as [`ByteWriter::f32s`] writes them: for values not
    /// laid out as one slice, without collecting them first.
    pub fn f32s_of(&mut self, len: usize, values: impl IntoIterator<Item = f32>) -> &mut Self {
        self.words_of(len, values.into_iter().map(f32::to_bits))
    }

    /// `len` 32-bit integers from an iterator, as [`ByteWriter::u32s`] writes them.
    pub fn u32s_of(&mut self, len: usize, values: impl IntoIterator<Item = u32>) -> &mut Self {
        self.words_of(len, values)
    }

    fn words_of(&mut self, len: usize, values: impl IntoIterator<Item = u32>) -> &mut Self {
        self.u64(len as u64);
        let mut n = 0;
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
            n += 1;
            if n % (SPILL / 4) == 0 {
                self.spill();
            }
        }
        assert_eq!(n, len, "a sequence's length must be the count of its values");
        self.spill();
        self
    }

    /// A sequence of bytes, length first.
    pub fn bytes(&mut self, values: &[u8]) -> &mut Self {
        self.u64(values.len() as u64);
        self.put(values)
    }

    fn put(&mut self, values: &[u8]) -> &mut Self {
        for chunk in values.chunks(SPILL) {
            self.bytes.extend_from_slice(chunk);
            self.spill();
        }
        self
    }
}

/// Reads values back from bytes written by a [`ByteWriter`]: from a slice, or streamed from a
/// reader ([`ByteReader::stream`]) a bounded piece at a time, so that a cache entry of
/// gigabytes decodes without a copy of its bytes in memory.
pub struct ByteReader<'a> {
    source: Source<'a>,
    /// Bytes read so far.
    at: usize,
    /// Bytes in all.
    len: usize,
}

enum Source<'a> {
    Slice(&'a [u8]),
    /// A reader and the buffer the last piece read from it is in.
    Stream(&'a mut dyn Read, Vec<u8>),
}

impl<'a> ByteReader<'a> {
    /// Reads from the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            source: Source::Slice(bytes),
            at: 0,
            len: bytes.len(),
        }
    }

    /// Reads the `len` bytes `read` gives (an error of `read`'s is [`CodecError::Read`]).
    pub fn stream(read: &'a mut dyn Read, len: usize) -> Self {
        Self {
            source: Source::Stream(read, Vec::new()),
            at: 0,
            len,
        }
    }

    /// Moves past the next `n` bytes and returns where they lie, or fails when fewer are left.
    fn advance(&mut self, n: usize) -> Result<std::ops::Range<usize>, CodecError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.len)
            .ok_or(CodecError::Truncated {
                at: self.at,
                wanted: n,
                len: self.len,
            })?;
        Ok(std::mem::replace(&mut self.at, end)..end)
    }

    /// The next `n` bytes (for a stream, at most about [`SPILL`] at once).
    fn take(&mut self, n: usize) -> Result<&[u8], CodecError> {
        let std::ops::Range { start: at, end } = self.advance(n)?;
        match &mut self.source {
            Source::Slice(bytes) => Ok(&bytes[at..end]),
            Source::Stream(read, buf) => {
                buf.resize(n, 0);
                read.read_exact(buf).map_err(|e| CodecError::Read(e.to_string()))?;
                Ok(buf)
            }
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CodecError> {
        Ok(self.take(N)?.try_into().expect("took N bytes"))
    }

    /// A length that must fit in what is left, `size` bytes per item.
    fn len(&mut self, size: usize) -> Result<usize, CodecError> {
        let n = self.u64()?;
        let left = (self.len - self.at) as u64;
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
    pub fn finish(&self) -> Result<(), CodecError> {
        if self.at == self.len {
            Ok(())
        } else {
            Err(CodecError::Trailing(self.len - self.at))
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
        let bytes = self.take(n)?.to_vec();
        String::from_utf8(bytes).map_err(|_| CodecError::Utf8(self.at))
    }

    /// A sequence of floats.
    pub fn f32s(&mut self) -> Result<Vec<f32>, CodecError> {
        let n = self.len(4)?;
        self.words_as(n)
    }

    /// A sequence of floats read as arrays of `N` ([`ByteWriter::f32s`] of their flattening):
    /// `None` when the count is not a multiple of `N`.
    pub fn f32_arrays<const N: usize>(&mut self) -> Result<Option<Vec<[f32; N]>>, CodecError> {
        self.words_in::<[f32; N]>()
    }

    /// A sequence of four-byte words ([`ByteWriter::f32s`] or [`ByteWriter::u32s`]) read as
    /// items of `T`, each `size_of::<T>() / 4` of them (floats or integers: `T` is made of
    /// four-byte fields, as `[f32; 3]`, `glam::Vec3` or `[u32; 3]` are): `None` when the count
    /// is not a multiple of that.
    pub fn words_in<T: bytemuck::Pod>(&mut self) -> Result<Option<Vec<T>>, CodecError> {
        let n = self.len(4)?;
        let per = size_of::<T>() / 4;
        if per == 0 || !size_of::<T>().is_multiple_of(4) || align_of::<T>() < 4 || !n.is_multiple_of(per) {
            self.words(n, |_| ())?;
            return Ok(None);
        }
        self.words_as(n / per).map(Some)
    }

    /// A sequence of 32-bit integers.
    pub fn u32s(&mut self) -> Result<Vec<u32>, CodecError> {
        let n = self.len(4)?;
        self.words_as(n)
    }

    /// `n` items of `T` (four-byte fields, checked by the callers), their little-endian bytes
    /// read straight into the vector: no copy, and no pass per word. The vector starts as
    /// fresh zeroed pages (nothing written to them before the read does).
    fn words_as<T: bytemuck::Pod>(&mut self, n: usize) -> Result<Vec<T>, CodecError> {
        let mut out: Vec<T> = bytemuck::zeroed_vec(n);
        advise_huge_pages(bytemuck::cast_slice_mut(&mut out));
        self.fill(bytemuck::cast_slice_mut(&mut out))?;
        if cfg!(target_endian = "big") {
            for w in bytemuck::cast_slice_mut::<T, u32>(&mut out) {
                *w = u32::from_le(*w);
            }
        }
        Ok(out)
    }

    /// Fills `dst` with the next `dst.len()` bytes: from a stream, read into it directly, a
    /// bounded piece at a time (so a reader that hashes what passes hashes it while it is in
    /// the processor's cache).
    fn fill(&mut self, dst: &mut [u8]) -> Result<(), CodecError> {
        let range = self.advance(dst.len())?;
        match &mut self.source {
            Source::Slice(bytes) => dst.copy_from_slice(&bytes[range]),
            Source::Stream(read, _) => {
                for piece in dst.chunks_mut(SPILL) {
                    read.read_exact(piece).map_err(|e| CodecError::Read(e.to_string()))?;
                }
            }
        }
        Ok(())
    }

    /// `n` four-byte words, a bounded piece at a time.
    fn words(&mut self, n: usize, mut each: impl FnMut(u32)) -> Result<(), CodecError> {
        let mut left = n;
        while left > 0 {
            let k = left.min(SPILL / 4);
            for c in self.take(4 * k)?.chunks_exact(4) {
                each(u32::from_le_bytes(c.try_into().expect("4 bytes")));
            }
            left -= k;
        }
        Ok(())
    }

    /// A sequence of bytes.
    pub fn bytes(&mut self) -> Result<Vec<u8>, CodecError> {
        let n = self.len(1)?;
        let mut out = Vec::with_capacity(n);
        let mut left = n;
        while left > 0 {
            let k = left.min(SPILL);
            out.extend_from_slice(self.take(k)?);
            left -= k;
        }
        Ok(out)
    }
}

/// Arrays at least this large are asked to be backed by huge pages ([`advise_huge_pages`]).
const HUGE_PAGE_ARRAY: usize = 32 << 20;

/// Asks the kernel (Linux: `madvise(MADV_HUGEPAGE)`) to back the fresh, untouched pages of a
/// large array with 2 MiB pages when they are first written: one page fault per 2 MiB
/// instead of per 4 KiB. Reading a gigabyte array from a cache entry otherwise spends a
/// quarter of its time faulting pages in (docs/large-meshes.md). Only advice: a kernel that
/// does not honour it leaves the pages as they were, and the contents never change.
#[allow(unsafe_code)]
fn advise_huge_pages(bytes: &mut [u8]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        if bytes.len() < HUGE_PAGE_ARRAY {
            return;
        }
        let first = bytes.as_mut_ptr() as usize;
        let start = first.next_multiple_of(HUGE);
        let end = (first + bytes.len()) / HUGE * HUGE;
        if end > start {
            // SAFETY: [start, end) lies inside `bytes`, memory this process owns and holds
            // mutably; MADV_HUGEPAGE changes how the range's pages are backed, not what they
            // hold, and its failure (an old kernel, huge pages turned off) changes nothing.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (bytes, HUGE_PAGE_ARRAY);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Streamed through its bounded buffer, a writer hands its sink the bytes an in-memory
    /// one finishes with (values longer than the buffer included), and a failing sink's error
    /// comes back from `flush`.
    #[test]
    fn a_streaming_writer_writes_what_an_in_memory_one_does() {
        let floats: Vec<f32> = (0..700_000).map(|i| i as f32 * 0.5).collect();
        let words: Vec<u32> = (0..300_001).collect();
        let raw: Vec<u8> = (0..3_000_000u32).map(|i| (i % 251) as u8).collect();
        let write = |w: &mut ByteWriter<'_>| {
            w.u8(1)
                .str("levels")
                .f32s(&floats)
                .u32(5)
                .u32s(&words)
                .bytes(&raw)
                .f32(2.0);
            w.f32s_of(floats.len(), floats.iter().map(|x| x + 1.0));
            w.u32s_of(words.len(), words.iter().map(|x| x ^ 7));
        };
        let mut memory = ByteWriter::new();
        write(&mut memory);
        let memory = memory.finish();
        let mut sink = Vec::new();
        let mut streamed = ByteWriter::to(&mut sink);
        write(&mut streamed);
        streamed.flush().unwrap();
        assert_eq!(sink.len(), memory.len());
        assert!(sink == memory);

        struct Full;
        impl Write for Full {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::other("disk full"))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let mut full = Full;
        let mut w = ByteWriter::to(&mut full);
        write(&mut w);
        assert_eq!(w.flush().unwrap_err().to_string(), "disk full");
    }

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
        assert_eq!(r.bytes(), Ok(b"xyz".to_vec()));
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

    /// Arrays read as typed items, from a slice and streamed (a reader that hands out a few
    /// bytes at a time, and values longer than the stream's pieces), are the words written, in
    /// order; a count that is not whole items reads as `None` and still consumes its words; a
    /// stream cut short is an error.
    #[test]
    fn words_read_as_items_are_the_words_written_from_a_slice_or_a_stream() {
        // 36 MB of floats: the first array is large enough to be advised huge pages.
        let floats: Vec<f32> = (0..3 * 3_000_001).map(|i| (i as f32).sin() * 1e3).collect();
        assert!(4 * floats.len() > HUGE_PAGE_ARRAY);
        let ints: Vec<u32> = (0..3 * 100_003).map(|i| i * 2_654_435_761).collect();
        let mut w = ByteWriter::new();
        w.f32s(&floats).u32s(&ints).f32s(&floats[..7]).u32(9);
        let bytes = w.finish();
        struct Dribble<'a>(&'a [u8]);
        impl Read for Dribble<'_> {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                let n = buf.len().min(self.0.len()).min(4093);
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let check = |r: &mut ByteReader<'_>| {
            let triples = r.words_in::<[f32; 3]>().unwrap().unwrap();
            assert_eq!(triples.as_flattened().len(), floats.len());
            assert!(
                triples
                    .as_flattened()
                    .iter()
                    .zip(&floats)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
            let faces = r.words_in::<[u32; 3]>().unwrap().unwrap();
            assert_eq!(faces.as_flattened(), &ints[..]);
            assert_eq!(r.words_in::<[f32; 3]>(), Ok(None), "7 floats are not triples");
            assert_eq!(r.u32(), Ok(9));
            assert_eq!(r.finish(), Ok(()));
        };
        check(&mut ByteReader::new(&bytes));
        let mut stream = Dribble(&bytes);
        check(&mut ByteReader::stream(&mut stream, bytes.len()));
        let mut short = Dribble(&bytes[..bytes.len() - 200]);
        let mut r = ByteReader::stream(&mut short, bytes.len());
        assert!(r.words_in::<[f32; 3]>().is_ok());
        assert!(matches!(r.words_in::<[u32; 3]>(), Err(CodecError::Read(_))));
    }
}
