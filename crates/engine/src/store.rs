//! The interface to a persistent cache. The engine does no IO: a store (the `sample-cache`
//! crate's directory of entries, or a test's map) is handed in, and the engine asks it for
//! entries by key. An entry records, per output, its port type and fingerprint (cheap to read:
//! keys downstream are computed from fingerprints alone) and the encoded value (read only when
//! a node that must compute needs it).

use crate::error::StoreError;
use crate::value::Fingerprint;

/// What an entry records of one output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredOutput {
    /// The port type the value was encoded as.
    pub ty: String,
    /// The value's fingerprint.
    pub fingerprint: Fingerprint,
}

/// A persistent cache of node results.
pub trait Store: Send + Sync {
    /// The outputs recorded under a key, or `None` when there is no usable entry.
    fn lookup(&self, key: Fingerprint) -> Option<Vec<StoredOutput>>;

    /// The encoded value of one output of an entry; an error when it is gone or corrupt.
    fn load(&self, key: Fingerprint, output: usize) -> Result<Vec<u8>, StoreError>;

    /// Records a node's outputs under a key. `kind` labels the entry for statistics.
    fn save(&self, key: Fingerprint, kind: &str, outputs: &[(StoredOutput, Vec<u8>)]) -> Result<(), StoreError>;

    /// Drops an entry that turned out unusable.
    fn forget(&self, key: Fingerprint);
}
