//! `clean`: a scan made fit for the pipeline ([`sample_mesh::Mesh::clean`]): duplicate and
//! degenerate faces removed, non-manifold edges and vertices split, small components dropped
//! and exact positions welded on request, unreferenced vertices removed. What changed is
//! noted for the user (a warning in `run`'s output, with the counts).

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};
use sample_mesh::CleanOptions;

use crate::MeshValue;
use crate::port_type;

pub(crate) struct Clean;

impl NodeKind for Clean {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "clean",
            version: 1,
            doc: "Cleans a scan: removes duplicate and degenerate faces and unreferenced vertices, splits non-manifold edges and vertices (every edge on at most two faces), optionally welds exact positions and drops small components; notes what it changed.",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "the mesh")],
            outputs: vec![PortSpec::new(
                "mesh",
                port_type::MESH,
                "the cleaned mesh: kept vertices in their order, split copies after them",
            )],
            params: vec![
                ParamSpec::bool(
                    "weld",
                    false,
                    "first merge vertices at exactly equal positions (an unwelded CAD export)",
                ),
                ParamSpec::int(
                    "min_component_faces",
                    0,
                    0..=1_000_000_000,
                    "drop connected pieces with fewer faces than this (scanner debris); 0 keeps all",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let options = CleanOptions {
            weld: params.bool("weld")?,
            min_component_faces: params.int("min_component_faces")? as usize,
        };
        let cleaned = m.mesh.clean(&options).map_err(|e| e.to_string())?;
        if cleaned.mesh.triangle_count() == 0 {
            return Err(format!(
                "no face is left after cleaning ({}): lower `min_component_faces`",
                cleaned.report.changes().join(", ")
            )
            .into());
        }
        if cleaned.report.changed() {
            ctx.note(format!(
                "cleaned: {} ({} vertices, {} faces now)",
                cleaned.report.changes().join(", "),
                cleaned.mesh.vertex_count(),
                cleaned.mesh.triangle_count()
            ));
        }
        Ok(vec![Arc::new(MeshValue::new(cleaned.mesh))])
    }
}
