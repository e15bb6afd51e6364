//! `Written`: a file a node wrote, with what it was written from and its content's
//! fingerprint, so a cached entry is trusted only while the file is unchanged.

use super::*;
use sample_engine::{CodecError, NodeError};

/// A file a save node wrote.
#[derive(Debug)]
pub struct Written {
    /// Where.
    pub path: PathBuf,
    /// Fingerprint of what was written (the value saved).
    pub content: Fingerprint,
    /// Fingerprint of the file's bytes, to tell whether it is still there as written.
    pub file: Fingerprint,
}

impl Written {
    /// Records a file just written by someone else, reading back its bytes' fingerprint.
    pub fn record(path: PathBuf, content: Fingerprint) -> Result<Self, NodeError> {
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self::of_bytes(path, content, &bytes))
    }

    /// Records a file just written with these bytes (no read back).
    pub fn of_bytes(path: PathBuf, content: Fingerprint, bytes: &[u8]) -> Self {
        Self {
            path,
            content,
            file: sample_engine::fingerprint_of(bytes),
        }
    }

    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let path = PathBuf::from(r.str()?);
        let content = Fingerprint(r.u128()?);
        let file = Fingerprint(r.u128()?);
        r.finish()?;
        Ok(Arc::new(Self { path, content, file }))
    }
}

impl PortValue for Written {
    fn fingerprint(&self) -> Fingerprint {
        self.content
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn persisted(&self) -> bool {
        self.path.to_str().is_some()
    }
    fn encode_to(&self, w: &mut ByteWriter<'_>) {
        w.str(self.path.to_str().unwrap_or_default())
            .u128(self.content.0)
            .u128(self.file.0);
    }
    /// The file is still there with the bytes written (someone may have deleted or edited it).
    fn still_valid(&self) -> bool {
        crate::file_fingerprints::file_fingerprint(&self.path).is_ok_and(|f| f == self.file)
    }
}
