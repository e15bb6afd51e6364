//! Values flowing between nodes: shared (`Arc`, so a cache hit bumps a reference count and
//! never copies a mesh) and fingerprinted, so that cache keys and early cutoff compare
//! contents, not identities.

use std::any::Any;
use std::fmt::Debug;
use std::hash::{Hash, Hasher};
use std::sync::Arc;

use crate::codec::ByteWriter;

/// A 128-bit content fingerprint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Fingerprint(pub u128);

/// Something a port can carry.
pub trait PortValue: Any + Send + Sync + Debug {
    /// A fingerprint of the content: equal contents give equal fingerprints.
    fn fingerprint(&self) -> Fingerprint;
    /// For downcasting to the concrete type.
    fn as_any(&self) -> &dyn Any;
    /// Whether the value is persisted ([`PortValue::encode_to`]); `false`: its node is
    /// recomputed in a new process.
    fn persisted(&self) -> bool {
        false
    }
    /// Writes the value for a persistent cache, which a decoder registered for the port's type
    /// (see [`crate::Registry::register_decoder`]) turns back into an equal value; called only
    /// when [`PortValue::persisted`]. The writer may stream to a file: encoders write their
    /// arrays as they are, without a copy of the whole value.
    fn encode_to(&self, _w: &mut ByteWriter<'_>) {}
    /// The value as bytes ([`PortValue::encode_to`] into memory); `None` when not persisted.
    fn encode(&self) -> Option<Vec<u8>> {
        self.persisted().then(|| {
            let mut w = ByteWriter::new();
            self.encode_to(&mut w);
            w.finish()
        })
    }
    /// For values that stand for something outside the process (a written file): whether it
    /// is still there as it was. A cached result whose value is no longer valid is recomputed.
    fn still_valid(&self) -> bool {
        true
    }
}

/// Turns bytes written by [`PortValue::encode_to`] back into a value, reading every one.
pub type Decoder = fn(&mut crate::codec::ByteReader<'_>) -> Result<Value, crate::CodecError>;

/// A value on a port.
pub type Value = Arc<dyn PortValue>;

/// The concrete value behind a port, if it has that type.
pub fn downcast<T: 'static>(v: &Value) -> Option<&T> {
    v.as_any().downcast_ref::<T>()
}

/// A node's input `index` as the concrete type its port promises, or
/// [`NodeError::WrongInput`](crate::NodeError::WrongInput) naming the port.
pub fn input<'v, T: 'static>(inputs: &'v [Value], index: usize, port: &'static str) -> Result<&'v T, crate::NodeError> {
    inputs
        .get(index)
        .and_then(downcast::<T>)
        .ok_or(crate::NodeError::WrongInput { port })
}

/// Hashes bytes and words into a [`Fingerprint`]: XXH3-128 (the `xxhash-rust` crate),
/// streamed. A published algorithm, stable across runs, builds and platforms (unlike std's
/// `DefaultHasher`, whose algorithm may change), so it can key a cache on disk; measured 2.6x
/// the throughput of the hasher it replaced on long writes (docs/performance.md). Callers
/// hash long runs of floats as byte blocks, not one value at a time.
#[derive(Clone)]
pub struct FingerprintHasher(xxhash_rust::xxh3::Xxh3);

impl Default for FingerprintHasher {
    fn default() -> Self {
        Self(xxhash_rust::xxh3::Xxh3::new())
    }
}

impl std::fmt::Debug for FingerprintHasher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FingerprintHasher(xxh3-128)")
    }
}

impl FingerprintHasher {
    /// The fingerprint of everything written so far.
    pub fn finish128(&self) -> Fingerprint {
        Fingerprint(self.0.digest128())
    }
}

impl Hasher for FingerprintHasher {
    fn write(&mut self, bytes: &[u8]) {
        self.0.update(bytes);
    }

    fn finish(&self) -> u64 {
        self.finish128().0 as u64
    }

    // Integers as little-endian bytes and usize as 64 bits, so fingerprints are the same on
    // every platform (the defaults use native byte order and width).
    fn write_u16(&mut self, i: u16) {
        self.write(&i.to_le_bytes());
    }
    fn write_u32(&mut self, i: u32) {
        self.write(&i.to_le_bytes());
    }
    fn write_u64(&mut self, i: u64) {
        self.write(&i.to_le_bytes());
    }
    fn write_u128(&mut self, i: u128) {
        self.write(&i.to_le_bytes());
    }
    fn write_usize(&mut self, i: usize) {
        self.write(&(i as u64).to_le_bytes());
    }
    fn write_i64(&mut self, i: i64) {
        self.write(&i.to_le_bytes());
    }
    fn write_i32(&mut self, i: i32) {
        self.write(&i.to_le_bytes());
    }
}

/// Fingerprint of anything hashable.
pub fn fingerprint_of<T: Hash + ?Sized>(value: &T) -> Fingerprint {
    let mut h = FingerprintHasher::default();
    value.hash(&mut h);
    h.finish128()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_tell_contents_apart_and_are_stable() {
        assert_eq!(fingerprint_of(&[1u32, 2, 3][..]), fingerprint_of(&[1u32, 2, 3][..]));
        assert_ne!(fingerprint_of(&[1u32, 2, 3][..]), fingerprint_of(&[1u32, 2, 4][..]));
        assert_ne!(fingerprint_of("ab"), fingerprint_of("ba"));
    }

    /// Stability comes from the algorithm being XXH3-128 exactly, checked against its published
    /// value for the empty input and against the crate's one-shot function (a separate code
    /// path from the streaming state used here); integers go in as little-endian bytes, usize
    /// as 64 bits, so keys agree between platforms.
    #[test]
    fn fingerprints_are_xxh3_128_of_the_little_endian_bytes() {
        assert_eq!(
            FingerprintHasher::default().finish128().0,
            0x99aa_06d3_0147_98d8_6001_c324_468d_497f
        );
        let bytes: Vec<u8> = (0..1000u32).map(|i| (i * 7 % 251) as u8).collect();
        let mut h = FingerprintHasher::default();
        h.write(&bytes[..3]);
        h.write(&bytes[3..]);
        assert_eq!(h.finish128().0, xxhash_rust::xxh3::xxh3_128(&bytes));
        let mut words = FingerprintHasher::default();
        words.write_u32(0x0102_0304);
        words.write_usize(5);
        words.write_i64(-2);
        let mut le = Vec::new();
        le.extend_from_slice(&0x0102_0304u32.to_le_bytes());
        le.extend_from_slice(&5u64.to_le_bytes());
        le.extend_from_slice(&(-2i64).to_le_bytes());
        assert_eq!(words.finish128().0, xxhash_rust::xxh3::xxh3_128(&le));
    }
}
