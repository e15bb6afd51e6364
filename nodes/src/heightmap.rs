//! `heightmap`: frames and the triangle BVH of a mesh, with eps and the grid: everything the
//! heightmaps are cast from. Casting itself happens chunk by chunk in `zernike`, so that the
//! heightmaps of a large mesh are never all in memory.

use std::sync::Arc;

use sample_descriptor::Radius;
use sample_descriptor::frames::compute_frames;
use sample_engine::{
    Context, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, PortValue, Value, downcast,
};

use crate::{HeightmapField, MeshValue};

pub(crate) struct Heightmap;

impl NodeKind for Heightmap {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "heightmap",
            version: 1,
            doc: "Local frames (normal, principal directions) and the BVH the per-vertex heightmaps are cast through.",
            inputs: vec![PortSpec {
                name: "mesh",
                ty: "Mesh",
                doc: "the mesh",
            }],
            outputs: vec![PortSpec {
                name: "heightmaps",
                ty: "Heightmaps",
                doc: "frames, BVH, eps and grid",
            }],
            params: vec![
                ParamSpec {
                    name: "radius",
                    kind: ParamKind::Float { min: 1e-6, max: 1e9 },
                    default: ParamValue::Float(0.025),
                    doc: "eps: a fraction of the bounding-box diagonal, or a length with `absolute`",
                },
                ParamSpec {
                    name: "absolute",
                    kind: ParamKind::Bool,
                    default: ParamValue::Bool(false),
                    doc: "read `radius` as a length in mesh units",
                },
                ParamSpec {
                    name: "resolution",
                    kind: ParamKind::Int { min: 4, max: 128 },
                    default: ParamValue::Int(16),
                    doc: "heightmap cells per side",
                },
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let m = downcast::<MeshValue>(&inputs[0]).ok_or("input `mesh` is not a mesh")?;
        let r = params.float("radius").unwrap_or(0.025) as f32;
        let radius = if params.bool("absolute") {
            Radius::Absolute(r)
        } else {
            Radius::Relative(r)
        };
        let eps = radius.resolve(m.mesh.diagonal()).map_err(|e| e.to_string())?;
        let resolution = params.int("resolution").unwrap_or(16) as usize;
        let frames = compute_frames(&m.mesh, &m.mesh.vertex_faces());
        ctx.check()?;
        Ok(vec![Arc::new(HeightmapField::new(
            m.mesh.clone(),
            m.fingerprint(),
            frames,
            eps,
            resolution,
        ))])
    }
}
