//! The interface to a persistent cache. The engine does no IO: a store (the `sample-cache`
//! crate's directory of entries, or a test's map) is handed in, and the engine asks it for
//! entries by key. An entry records, per output, its port type and fingerprint (cheap to read:
//! keys downstream are computed from fingerprints alone) and the encoded value (read only when
//! a node that must compute needs it).

use std::io::{self, Write};

use crate::codec::ByteReader;
use crate::error::{CodecError, StoreError};
use crate::value::{Fingerprint, Value};

/// What an entry records of one output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredOutput {
    /// The port type the value was encoded as.
    pub ty: String,
    /// The value's fingerprint.
    pub fingerprint: Fingerprint,
}

/// What turns an entry's bytes back into a value ([`Store::load`]).
pub type Decode<'a> = dyn FnMut(&mut ByteReader<'_>) -> Result<Value, CodecError> + 'a;

/// One output to record: what the entry says of it, and how to write its bytes.
pub struct Payload<'a> {
    /// Its port type and fingerprint.
    pub output: StoredOutput,
    /// Writes the encoded value to the sink it is given.
    pub write: &'a (dyn Fn(&mut dyn Write) -> io::Result<()> + Sync),
}

impl Payload<'_> {
    /// The encoded value in memory (for a store that keeps bytes, not files).
    pub fn bytes(&self) -> io::Result<Vec<u8>> {
        let mut bytes = Vec::new();
        (self.write)(&mut bytes)?;
        Ok(bytes)
    }
}

/// A persistent cache of node results.
pub trait Store: Send + Sync {
    /// The outputs recorded under a key, or `None` when there is no usable entry.
    fn lookup(&self, key: Fingerprint) -> Option<Vec<StoredOutput>>;

    /// One output of an entry, decoded by `decode` from the reader the store gives it (which
    /// may stream from a file: no copy of the bytes is kept); an error when the entry is gone
    /// or corrupt, or `decode` fails.
    fn load(&self, key: Fingerprint, output: usize, decode: &mut Decode<'_>) -> Result<Value, StoreError>;

    /// Records a node's outputs under a key, each written by its payload's `write` as the
    /// store streams it (no copy of a large value in memory). `kind` labels the entry for
    /// statistics.
    fn save(&self, key: Fingerprint, kind: &str, outputs: &[Payload<'_>]) -> Result<(), StoreError>;

    /// [`Store::save`] with outputs already encoded.
    fn save_bytes(&self, key: Fingerprint, kind: &str, outputs: &[(StoredOutput, Vec<u8>)]) -> Result<(), StoreError> {
        let writers: Vec<_> = outputs
            .iter()
            .map(|(_, bytes)| move |sink: &mut dyn Write| sink.write_all(bytes))
            .collect();
        let payloads: Vec<Payload<'_>> = outputs
            .iter()
            .zip(&writers)
            .map(|((output, _), write)| Payload {
                output: output.clone(),
                write,
            })
            .collect();
        self.save(key, kind, &payloads)
    }

    /// Drops an entry that turned out unusable.
    fn forget(&self, key: Fingerprint);

    /// An evaluation starts: the entries it looks up and saves from now on are its working
    /// set, which a bounded store keeps while it evicts older ones.
    fn begin_evaluation(&self) {}

    /// The evaluation has finished: what the user should know about the store after it (a
    /// bounded store whose working set alone is larger than its bound says so).
    fn end_evaluation(&self) -> Option<String> {
        None
    }
}
