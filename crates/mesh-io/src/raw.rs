//! What a format module hands back before validation: plain arrays, plus warnings. The one
//! validation layer between every parser and [`Mesh`] lives here.

use std::collections::BTreeMap;
use std::path::PathBuf;

use glam::{Vec2, Vec3};
use sample_mesh::{Mesh, MeshError};

use crate::Format;
use crate::error::{Parse, malformed};

#[derive(Debug, Default)]
pub(crate) struct RawMesh {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    pub normals: Option<Vec<Vec3>>,
    pub uvs: Option<Vec<Vec2>>,
    pub colors: Option<Vec<Vec3>>,
    pub fields: BTreeMap<String, Vec<f32>>,
    pub warnings: Vec<String>,
    pub texture: Option<PathBuf>,
    /// Set when the module found a more precise format than the sniffer (e.g. PLY encoding).
    pub format: Option<Format>,
}

impl RawMesh {
    pub(crate) fn into_mesh(self) -> Parse<(Mesh, Vec<String>)> {
        // The place names the vertex or face; the message says what is wrong there.
        let wrap = |e: MeshError| match e {
            MeshError::NonFinitePosition { vertex, position } => {
                malformed(format!("vertex {vertex}"), format!("non-finite position {position:?}"))
            }
            MeshError::IndexOutOfRange {
                face,
                index,
                vertex_count,
            } => malformed(
                format!("face {face}"),
                format!("vertex index {index} out of range ({vertex_count} vertices)"),
            ),
            MeshError::AttributeLength { ref name, .. } => malformed(format!("attribute {name}"), e.to_string()),
            MeshError::TooManyVertices(_) => malformed("vertices", e.to_string()),
        };
        let mut mesh = Mesh::new(self.positions, self.triangles).map_err(wrap)?;
        // Attributes that are not finite are dropped rather than refused: they are not
        // geometry, and a renderer or a stage downstream would only be misled by them.
        let finite3 = |v: &Option<Vec<Vec3>>| v.as_ref().is_none_or(|v| v.iter().all(|x| x.is_finite()));
        let mut warnings = self.warnings;
        let normals = if finite3(&self.normals) {
            self.normals
        } else {
            warnings.push("normals with NaN or infinite values dropped".into());
            None
        };
        mesh.set_normals(normals).map_err(wrap)?;
        mesh.set_uvs(self.uvs).map_err(wrap)?;
        mesh.set_colors(self.colors).map_err(wrap)?;
        for (name, values) in self.fields {
            mesh.set_field(&name, values).map_err(wrap)?;
        }
        Ok((mesh, warnings))
    }
}

/// Fan-triangulates a polygon of already validated vertex indices.
pub(crate) fn fan(polygon: &[u32], out: &mut Vec<[u32; 3]>) {
    for i in 1..polygon.len().saturating_sub(1) {
        out.push([polygon[0], polygon[i], polygon[i + 1]]);
    }
}

/// Triangles of a strip, with `restart` (if any) starting a new strip; winding alternates.
pub(crate) fn strip(indices: &[u32], restart: Option<u32>, out: &mut Vec<[u32; 3]>) {
    for run in indices.split(|&i| Some(i) == restart) {
        for k in 2..run.len() {
            let (a, b, c) = (run[k - 2], run[k - 1], run[k]);
            if k % 2 == 0 {
                out.push([a, b, c]);
            } else {
                out.push([b, a, c]);
            }
        }
    }
}
