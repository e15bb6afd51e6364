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
        floats(&mut h, mesh.positions().iter().flat_map(|p| p.to_array()));
        words(&mut h, mesh.triangles().iter().flatten().copied());
        if let Some(n) = mesh.normals() {
            floats(&mut h, n.iter().flat_map(|p| p.to_array()));
        }
        if let Some(uv) = mesh.uvs() {
            floats(&mut h, uv.iter().flat_map(|p| p.to_array()));
        }
        if let Some(c) = mesh.colors() {
            floats(&mut h, c.iter().flat_map(|p| p.to_array()));
        }
        for (name, f) in mesh.fields() {
            name.hash(&mut h);
            floats(&mut h, f.iter().copied());
        }
        Self {
            mesh: Arc::new(mesh),
            fp: h.finish128(),
        }
    }

    pub(super) fn decode(bytes: &[u8]) -> Result<Value, CodecError> {
        let mut r = ByteReader::new(bytes);
        let mesh = decode_mesh(&mut r)?;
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
    fn encode(&self) -> Option<Vec<u8>> {
        let mut w = ByteWriter::new();
        encode_mesh(&mut w, &self.mesh);
        Some(w.finish())
    }
}
