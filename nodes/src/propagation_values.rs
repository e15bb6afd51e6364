//! The values of the propagation nodes: an exemplar region with its frame, and a field made on
//! it. Both are cheap to recompute from their inputs, so they are not persisted (a new process
//! recomputes them; their dependants' cache keys, made of fingerprints, still hit).

use std::any::Any;
use std::hash::Hash;
use std::sync::Arc;

use sample_engine::value::FingerprintHasher;
use sample_engine::{Fingerprint, PortValue};
use sample_mesh::Mesh;
use sample_propagate::patch::Patch;
use sample_propagate::transfer::Frame;

/// The exemplar region: a disc patch around the query vertex, with its local frame.
#[derive(Debug)]
pub struct ExemplarValue {
    /// The mesh it lies on.
    pub mesh: Arc<Mesh>,
    /// That mesh's fingerprint.
    pub mesh_fp: Fingerprint,
    /// The patch (vertices, geodesic distances, triangles).
    pub patch: Patch,
    /// Its boundary loop (patch-local indices).
    pub boundary: Vec<u32>,
    /// The frame at the centre.
    pub frame: Frame,
    /// The geodesic radius, mesh units.
    pub radius: f32,
    /// eps, mesh units.
    pub eps: f32,
    fp: Fingerprint,
}

impl ExemplarValue {
    /// Wraps a patch, fingerprinting it with the mesh it lies on.
    pub fn new(
        mesh: Arc<Mesh>,
        mesh_fp: Fingerprint,
        patch: Patch,
        boundary: Vec<u32>,
        frame: Frame,
        radius: f32,
        eps: f32,
    ) -> Self {
        let mut h = FingerprintHasher::default();
        mesh_fp.hash(&mut h);
        patch.vertices.hash(&mut h);
        patch.triangles.hash(&mut h);
        let frame_words = [radius, eps]
            .into_iter()
            .chain(frame.origin.to_array())
            .chain(frame.tangent.to_array())
            .chain(frame.normal.to_array());
        crate::values::words(&mut h, frame_words.map(f32::to_bits));
        Self {
            mesh,
            mesh_fp,
            patch,
            boundary,
            frame,
            radius,
            eps,
            fp: h.finish128(),
        }
    }
}

impl PortValue for ExemplarValue {
    fn fingerprint(&self) -> Fingerprint {
        self.fp
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// What a field's values mean, which decides how propagation applies them.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum FieldKind {
    /// Texture coordinates in the unit disc (2 values).
    Uv,
    /// Displacement vectors in the exemplar's local frame (3 values).
    Displacement,
    /// Vertex colours (3 values).
    Color,
    /// A named scalar field (1 value).
    Scalar(String),
}

impl FieldKind {
    /// Values per vertex.
    pub fn dim(&self) -> usize {
        match self {
            FieldKind::Uv => 2,
            FieldKind::Displacement | FieldKind::Color => 3,
            FieldKind::Scalar(_) => 1,
        }
    }
}

/// A per-vertex field on the exemplar patch.
#[derive(Debug)]
pub struct FieldValue {
    /// What it means.
    pub kind: FieldKind,
    /// `dim` values per patch vertex, in the patch's vertex order.
    pub values: Vec<f32>,
    /// Fingerprint of the exemplar it was made on.
    pub exemplar: Fingerprint,
}

impl PortValue for FieldValue {
    fn fingerprint(&self) -> Fingerprint {
        let mut h = FingerprintHasher::default();
        self.kind.hash(&mut h);
        self.exemplar.hash(&mut h);
        crate::values::float_slice(&mut h, &self.values);
        h.finish128()
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}
