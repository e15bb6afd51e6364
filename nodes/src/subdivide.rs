//! `subdivide`: midpoint subdivision, `levels` times: each triangle into four. Coarse CAD-like
//! meshes (a gear's teeth, a connector's pins) get enough vertices for heightmaps and
//! propagation; original vertices keep their indices, so a query picked on the coarse mesh
//! stays valid.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};

use crate::MeshValue;
use crate::port_type;

pub(crate) struct Subdivide;

impl NodeKind for Subdivide {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "subdivide",
            version: 1,
            doc: "Midpoint subdivision (each triangle into four), `levels` times; original vertices keep their indices.",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "the mesh")],
            outputs: vec![PortSpec::new(
                "mesh",
                port_type::MESH,
                "the subdivided mesh (normals and UVs dropped)",
            )],
            params: vec![ParamSpec::int(
                "levels",
                1,
                0..=6,
                "how many times (faces grow 4x each)",
            )],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let levels = params.int("levels")?;
        let mut mesh = (*m.mesh).clone();
        for _ in 0..levels {
            ctx.check()?;
            if mesh.triangle_count() > 16_000_000 {
                return Err(format!(
                    "{} triangles: subdividing further would exceed 64M",
                    mesh.triangle_count()
                )
                .into());
            }
            mesh = mesh.subdivide_midpoint();
        }
        Ok(vec![Arc::new(MeshValue::new(mesh))])
    }
}
