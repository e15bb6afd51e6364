//! `displace` and `edit_difference`: edits made once on the exemplar, as displacement fields in
//! its local frame. `displace` is procedural (a Gaussian extrusion or a crater, the paper's
//! Fig. 8); `edit_difference` takes an edited copy of the mesh (same vertices, made in any
//! modeller) and keeps edited minus original on the patch.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, downcast};
use sample_propagate::edits::{Profile, difference, procedural};

use crate::{ExemplarValue, FieldKind, FieldValue, MeshValue, PortValue};

pub(crate) struct Displace;
pub(crate) struct EditDifference;

fn exemplar_port() -> PortSpec {
    PortSpec {
        name: "exemplar",
        ty: "Exemplar",
        doc: "from `exemplar`",
    }
}

fn field_port() -> PortSpec {
    PortSpec {
        name: "displacement",
        ty: "Field",
        doc: "displacement vectors in the exemplar's frame",
    }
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
                ParamSpec {
                    name: "shape",
                    kind: ParamKind::Text,
                    default: ParamValue::Text("gaussian".into()),
                    doc: "`gaussian` (a bump, or a dent with a negative height) or `crater`",
                },
                ParamSpec {
                    name: "radius",
                    kind: ParamKind::Float { min: 0.01, max: 10.0 },
                    default: ParamValue::Float(0.8),
                    doc: "the edit's radius, as a fraction of the exemplar's radius",
                },
                ParamSpec {
                    name: "height",
                    kind: ParamKind::Float { min: -10.0, max: 10.0 },
                    default: ParamValue::Float(0.3),
                    doc: "the edit's height, in eps (negative: inwards)",
                },
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let e = downcast::<ExemplarValue>(&inputs[0]).ok_or("input `exemplar` has the wrong type")?;
        let profile = match params.text("shape").unwrap_or("gaussian") {
            "gaussian" => Profile::Gaussian,
            "crater" => Profile::Crater,
            other => {
                return Err(format!(
                    "parameter `shape`: `{other}` is neither `gaussian` nor `crater`"
                ));
            }
        };
        let radius = params.float("radius").unwrap_or(0.8) as f32 * e.radius;
        let height = params.float("height").unwrap_or(0.3) as f32 * e.eps;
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
                PortSpec {
                    name: "edited",
                    ty: "Mesh",
                    doc: "the edited copy (same vertices as the exemplar's mesh)",
                },
            ],
            outputs: vec![field_port()],
            params: vec![],
        }
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let e = downcast::<ExemplarValue>(&inputs[0]).ok_or("input `exemplar` has the wrong type")?;
        let edited = downcast::<MeshValue>(&inputs[1]).ok_or("input `edited` has the wrong type")?;
        let (n, m) = (e.mesh.vertex_count(), edited.mesh.vertex_count());
        if n != m {
            return Err(format!(
                "the edited copy has {m} vertices, the original {n}: an edit transfer needs the same vertices"
            ));
        }
        Ok(vec![Arc::new(FieldValue {
            kind: FieldKind::Displacement,
            values: difference(&e.patch, e.mesh.positions(), edited.mesh.positions(), &e.frame),
            exemplar: e.fingerprint(),
        })])
    }
}
