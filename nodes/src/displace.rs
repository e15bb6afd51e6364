//! `displace` and `edit_difference`: edits made once on the exemplar, as displacement fields in
//! its local frame. `displace` is procedural (a Gaussian extrusion or a crater, the paper's
//! Fig. 8); `edit_difference` takes an edited copy of the mesh (same vertices, made in any
//! modeller) and keeps edited minus original on the patch.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};
use sample_propagate::edits::{Profile, difference, procedural};

use crate::port_type;
use crate::{ExemplarValue, FieldKind, FieldValue, MeshValue, PortValue};

pub(crate) struct Displace;
pub(crate) struct EditDifference;

fn exemplar_port() -> PortSpec {
    PortSpec::new("exemplar", port_type::EXEMPLAR, "from `exemplar`")
}

fn field_port() -> PortSpec {
    PortSpec::new(
        "displacement",
        port_type::FIELD,
        "displacement vectors in the exemplar's frame",
    )
}

impl NodeKind for Displace {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "displace",
            version: 1,
            doc: "A procedural edit on the exemplar along its normals: a Gaussian extrusion or a crater.",
            inputs: vec![exemplar_port()],
            outputs: vec![field_port()],
            params: vec![
                ParamSpec::text(
                    "shape",
                    "gaussian",
                    "`gaussian` (a bump, or a dent with a negative height) or `crater`",
                ),
                ParamSpec::float(
                    "radius",
                    0.8,
                    0.01..=10.0,
                    "the edit's radius, as a fraction of the exemplar's radius",
                ),
                ParamSpec::float(
                    "height",
                    0.3,
                    -10.0..=10.0,
                    "the edit's height, in eps (negative: inwards)",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let e = input::<ExemplarValue>(inputs, 0, "exemplar")?;
        let profile = match params.text("shape")? {
            "gaussian" => Profile::Gaussian,
            "crater" => Profile::Crater,
            other => {
                return Err(format!("parameter `shape`: `{other}` is neither `gaussian` nor `crater`").into());
            }
        };
        let radius = params.float("radius")? as f32 * e.radius;
        let height = params.float("height")? as f32 * e.eps;
        let normals = e.mesh.area_weighted_normals(&e.mesh.vertex_faces());
        Ok(vec![Arc::new(FieldValue {
            kind: FieldKind::Displacement,
            values: procedural(&e.patch, &normals, &e.frame, profile, radius, height),
            exemplar: e.fingerprint(),
        })])
    }
}

impl NodeKind for EditDifference {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "edit_difference",
            version: 1,
            doc: "An edit made in any modeller: an edited copy of the mesh minus the original, on the exemplar patch.",
            inputs: vec![
                exemplar_port(),
                PortSpec::new(
                    "edited",
                    port_type::MESH,
                    "the edited copy (same vertices as the exemplar's mesh)",
                ),
            ],
            outputs: vec![field_port()],
            params: vec![],
        }
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let e = input::<ExemplarValue>(inputs, 0, "exemplar")?;
        let edited = input::<MeshValue>(inputs, 1, "edited")?;
        let (n, m) = (e.mesh.vertex_count(), edited.mesh.vertex_count());
        if n != m {
            return Err(format!(
                "the edited copy has {m} vertices, the original {n}: an edit transfer needs the same vertices"
            )
            .into());
        }
        Ok(vec![Arc::new(FieldValue {
            kind: FieldKind::Displacement,
            values: difference(&e.patch, e.mesh.positions(), edited.mesh.positions(), &e.frame),
            exemplar: e.fingerprint(),
        })])
    }
}
