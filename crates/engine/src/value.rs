//! Values flowing between nodes: shared (`Arc`, so a cache hit bumps a reference count and
//! never copies a mesh) and fingerprinted, so that cache keys and early cutoff compare
//! contents, not identities.

use std::any::Any;
use std::fmt::Debug;
use std::hash::{Hash, Hasher};
use std::sync::Arc;

/// A 128-bit content fingerprint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Fingerprint(pub u128);

/// Something a port can carry.
pub trait PortValue: Any + Send + Sync + Debug {
    /// A fingerprint of the content: equal contents give equal fingerprints.
    fn fingerprint(&self) -> Fingerprint;
    /// For downcasting to the concrete type.
    fn as_any(&self) -> &dyn Any;
    /// The value as bytes for a persistent cache, which a decoder registered for the port's
    /// type (see [`crate::Registry::register_decoder`]) turns back into an equal value. `None`:
    /// the value is not persisted (its node is recomputed in a new process).
    fn encode(&self) -> Option<Vec<u8>> {
        None
    }
    /// For values that stand for something outside the process (a written file): whether it
    /// is still there as it was. A cached result whose value is no longer valid is recomputed.
    fn still_valid(&self) -> bool {
        true
    }
}

/// Turns bytes written by [`PortValue::encode`] back into a value.
pub type Decoder = fn(&[u8]) -> Result<Value, String>;

/// A value on a port.
pub type Value = Arc<dyn PortValue>;

/// The concrete value behind a port, if it has that type.
pub fn downcast<T: 'static>(v: &Value) -> Option<&T> {
    v.as_any().downcast_ref::<T>()
}

/// Hashes bytes and words into a [`Fingerprint`]: two multiply-rotate 64-bit lanes over
/// 8-byte words (bytes one at a time for the tail of a write), mixed at the end. Stable across runs and platforms (unlike std's
/// `DefaultHasher`, whose algorithm may change), so it can key a cache on disk.
#[derive(Clone, Debug)]
pub struct FingerprintHasher {
    a: u64,
    b: u64,
}

impl Default for FingerprintHasher {
    fn default() -> Self {
        Self {
            a: 0xcbf2_9ce4_8422_2325,
            b: 0x8422_2325_cbf2_9ce4,
        }
    }
}

impl FingerprintHasher {
    /// The fingerprint of everything written so far.
    pub fn finish128(&self) -> Fingerprint {
        let mix = |mut x: u64| {
            x ^= x >> 33;
            x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
            x ^= x >> 33;
            x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
            x ^ (x >> 33)
        };
        Fingerprint((u128::from(mix(self.a)) << 64) | u128::from(mix(self.b ^ self.a.rotate_left(17))))
    }
}

impl Hasher for FingerprintHasher {
    fn write(&mut self, bytes: &[u8]) {
        let mut words = bytes.chunks_exact(8);
        for w in &mut words {
            let w = u64::from_le_bytes(w.try_into().expect("8 bytes"));
            self.a = (self.a ^ w).wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(29);
            self.b = (self.b ^ w.rotate_left(32))
                .wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
                .rotate_left(31);
        }
        for &byte in words.remainder() {
            self.a = (self.a ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
            self.b = (self.b ^ u64::from(byte))
                .wrapping_mul(0x0000_0100_0000_01b3)
                .rotate_left(5);
        }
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

    /// `fingerprint_of(&42u64)`, as first computed.
    const PINNED_42: u128 = 0x6683_66a6_7ecb_e7ad_8f09_cf65_866a_f2e8;

    #[test]
    fn fingerprints_tell_contents_apart_and_are_stable() {
        assert_eq!(fingerprint_of(&[1u32, 2, 3][..]), fingerprint_of(&[1u32, 2, 3][..]));
        assert_ne!(fingerprint_of(&[1u32, 2, 3][..]), fingerprint_of(&[1u32, 2, 4][..]));
        assert_ne!(fingerprint_of("ab"), fingerprint_of("ba"));
        // A pinned value: the fingerprint must not change between builds or platforms, or disk
        // caches go stale.
        println!("fingerprint of 42u64: {:#034x}", fingerprint_of(&42u64).0);
        assert_eq!(fingerprint_of(&42u64).0, PINNED_42);
    }
}
