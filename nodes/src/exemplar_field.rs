//! `exemplar_field`: any per-vertex attribute of a mesh (its vertex colours, or a named scalar
//! field) taken on the exemplar patch, for `propagate` to carry onto every match: the way to
//! replicate a painted colour or a computed scalar made once on the exemplar.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};

use crate::port_type;
use crate::{ExemplarValue, FieldKind, FieldValue, MeshValue, PortValue};

pub(crate) struct ExemplarField;

impl NodeKind for ExemplarField {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "exemplar_field",
            version: 1,
            doc: "A mesh's vertex colours or a named scalar field, taken on the exemplar patch for `propagate`.",
            inputs: vec![
                PortSpec::new("exemplar", port_type::EXEMPLAR, "from `exemplar`"),
                PortSpec::new(
                    "mesh",
                    port_type::MESH,
                    "a mesh with the same vertices carrying the attribute (e.g. a painted copy)",
                ),
            ],
            outputs: vec![PortSpec::new("field", port_type::FIELD, "the attribute on the patch")],
            params: vec![ParamSpec::text(
                "field",
                "colors",
                "`colors` for the vertex colours, or the name of a scalar field",
            )],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let e = input::<ExemplarValue>(inputs, 0, "exemplar")?;
        let m = input::<MeshValue>(inputs, 1, "mesh")?;
        if m.mesh.vertex_count() != e.mesh.vertex_count() {
            return Err(format!(
                "the mesh has {} vertices, the exemplar's {}: the attribute must be on the same vertices",
                m.mesh.vertex_count(),
                e.mesh.vertex_count()
            )
            .into());
        }
        let name = params.text("field")?;
        let (kind, values) = if name == "colors" {
            let c = m.mesh.colors().ok_or("the mesh has no vertex colours")?;
            let values = e
                .patch
                .vertices
                .iter()
                .flat_map(|&v| c[v as usize].to_array())
                .collect();
            (FieldKind::Color, values)
        } else {
            let f = m.mesh.field(name).ok_or_else(|| {
                let names: Vec<&str> = m.mesh.fields().keys().map(String::as_str).collect();
                format!("the mesh has no field `{name}` (it has: {})", names.join(", "))
            })?;
            let values = e.patch.vertices.iter().map(|&v| f[v as usize]).collect();
            (FieldKind::Scalar(name.to_owned()), values)
        };
        Ok(vec![Arc::new(FieldValue {
            kind,
            values,
            exemplar: e.fingerprint(),
        })])
    }
}
