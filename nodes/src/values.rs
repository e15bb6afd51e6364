//! The values that flow between the catalogue's nodes, each with a content fingerprint.

use std::any::Any;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;
use std::sync::Arc;

use sample_descriptor::Match;
use sample_descriptor::bvh::TriangleBvh;
use sample_descriptor::frames::Frames;
use sample_descriptor::zernike::Moments;
use sample_engine::value::FingerprintHasher;
use sample_engine::{Fingerprint, PortValue};
use sample_mesh::Mesh;

fn floats(h: &mut FingerprintHasher, values: impl Iterator<Item = f32>) {
    for v in values {
        h.write_u32(v.to_bits());
    }
}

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
        for t in mesh.triangles() {
            t.hash(&mut h);
        }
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
}

impl PortValue for MeshValue {
    fn fingerprint(&self) -> Fingerprint {
        self.fp
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// What heightmaps are cast from: the mesh, its frames and BVH, eps and the grid.
pub struct HeightmapField {
    /// The mesh.
    pub mesh: Arc<Mesh>,
    /// Its fingerprint (frames and BVH follow from it).
    pub mesh_fp: Fingerprint,
    /// Per-vertex frames.
    pub frames: Frames,
    /// The triangle BVH.
    pub bvh: TriangleBvh,
    /// The radius in mesh units.
    pub eps: f32,
    /// Cells per side.
    pub resolution: usize,
}

impl std::fmt::Debug for HeightmapField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "HeightmapField({} vertices, eps {}, {}x{})",
            self.mesh.vertex_count(),
            self.eps,
            self.resolution,
            self.resolution
        )
    }
}

impl PortValue for HeightmapField {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.mesh_fp.hash(&mut h);
        self.eps.to_bits().hash(&mut h);
        self.resolution.hash(&mut h);
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// Per-vertex descriptors (raw moments or blurred).
#[derive(Debug)]
pub struct MomentsValue {
    /// The radius they were computed at.
    pub eps: f32,
    /// One per vertex.
    pub values: Vec<Moments>,
    /// Which vertices had a frame.
    pub valid: Vec<bool>,
}

impl PortValue for MomentsValue {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.eps.to_bits().hash(&mut h);
        floats(&mut h, self.values.iter().flatten().copied());
        self.valid.hash(&mut h);
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// A query's matches.
#[derive(Debug)]
pub struct Matches {
    /// The query vertex.
    pub query: u32,
    /// The radius.
    pub eps: f32,
    /// Best first.
    pub matches: Vec<Match>,
}

impl PortValue for Matches {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.query.hash(&mut h);
        self.eps.to_bits().hash(&mut h);
        for m in &self.matches {
            m.vertex.hash(&mut h);
            floats(&mut h, [m.distance, m.angle].into_iter());
            m.mirrored.hash(&mut h);
        }
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// A file a save node wrote.
#[derive(Debug)]
pub struct Written {
    /// Where.
    pub path: PathBuf,
    /// Fingerprint of what was written.
    pub content: Fingerprint,
}

impl PortValue for Written {
    fn fingerprint(&self) -> Fingerprint {
        self.content
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}
