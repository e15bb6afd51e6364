//! `MeshValue`: a mesh on a port, fingerprinted once by its content.

use super::*;
use sample_engine::CodecError;

/// A mesh on a port.
#[derive(Debug)]
pub struct MeshValue {
    /// The mesh (shared with values derived from it).
    pub mesh: Arc<Mesh>,
    fp: Fingerprint,
}

impl MeshValue {
    /// Wraps a mesh, fingerprinting its content once.
    pub fn new(mesh: Mesh) -> Self {
        let mut h = FingerprintHasher::default();
        vector_slice(&mut h, mesh.positions());
        word_slice(&mut h, mesh.triangles().as_flattened());
        if let Some(n) = mesh.normals() {
            vector_slice(&mut h, n);
        }
        if let Some(uv) = mesh.uvs() {
            vector_slice(&mut h, uv);
        }
        if let Some(c) = mesh.colors() {
            vector_slice(&mut h, c);
        }
        for (name, f) in mesh.fields() {
            name.hash(&mut h);
            float_slice(&mut h, f);
        }
        Self {
            mesh: Arc::new(mesh),
            fp: h.finish128(),
        }
    }

    pub(super) fn decode(r: &mut ByteReader<'_>) -> Result<Value, CodecError> {
        let mesh = decode_mesh(r)?;
        r.finish()?;
        Ok(Arc::new(Self::new(mesh)))
    }
}

impl PortValue for MeshValue {
    fn fingerprint(&self) -> Fingerprint {
        self.fp
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn persisted(&self) -> bool {
        true
    }
    fn encode_to(&self, w: &mut ByteWriter<'_>) {
        encode_mesh(w, &self.mesh);
    }
}
