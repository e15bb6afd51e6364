//! `parameterize`: Floater mean value coordinates on the exemplar patch, the boundary on the
//! unit circle by chord length (starting along the frame's tangent), the interior from one
//! sparse solve. The UVs are a field on the patch that `propagate` carries to every match.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, PortSpec, Value, input};
use sample_propagate::mvc::mean_value_uvs;

use crate::port_type;
use crate::{ExemplarValue, FieldKind, FieldValue, PortValue};

pub(crate) struct Parameterize;

impl NodeKind for Parameterize {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "parameterize",
            version: 1,
            doc: "UVs on the exemplar patch by Floater's mean value coordinates (boundary on the unit circle).",
            inputs: vec![PortSpec::new("exemplar", port_type::EXEMPLAR, "from `exemplar`")],
            outputs: vec![PortSpec::new(
                "uv",
                port_type::FIELD,
                "UVs in the unit disc per patch vertex",
            )],
            params: vec![],
        }
    }
    fn eval(
        &self,
        inputs: &[Value],
        _params: &sample_engine::Params,
        _ctx: &Context<'_>,
    ) -> Result<Vec<Value>, NodeError> {
        let e = input::<ExemplarValue>(inputs, 0, "exemplar")?;
        let positions: Vec<_> = e
            .patch
            .vertices
            .iter()
            .map(|&v| e.mesh.positions()[v as usize])
            .collect();
        let uv = mean_value_uvs(&positions, &e.patch, &e.boundary, e.frame.tangent).map_err(|x| x.to_string())?;
        Ok(vec![Arc::new(FieldValue {
            kind: FieldKind::Uv,
            values: uv.iter().flat_map(|p| p.to_array()).collect(),
            exemplar: e.fingerprint(),
        })])
    }
}
