//! `zernike`: casts every vertex's heightmap and projects it on the 25 Zernike polynomials
//! (magnitudes, or signed m = 0 values), chunk by chunk.

use std::sync::Arc;

use sample_descriptor::{DescriptorError, DescriptorParams, Radius, moments_with_progress};
use sample_engine::{Context, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, downcast};

use crate::{HeightmapField, MomentsValue};

pub(crate) struct Zernike;

impl NodeKind for Zernike {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "zernike",
            version: 1,
            doc: "Per-vertex heightmaps projected on the 25 Zernike polynomials (order <= 8, m >= 0).",
            inputs: vec![PortSpec {
                name: "heightmaps",
                ty: "Heightmaps",
                doc: "from `heightmap`",
            }],
            outputs: vec![PortSpec {
                name: "moments",
                ty: "Moments",
                doc: "25 values per vertex",
            }],
            params: vec![ParamSpec {
                name: "signed_m0",
                kind: ParamKind::Bool,
                default: ParamValue::Bool(false),
                doc: "keep the sign of the m = 0 moments (a bump and a dent then differ)",
            }],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let h = downcast::<HeightmapField>(&inputs[0]).ok_or("input `heightmaps` has the wrong type")?;
        let p = DescriptorParams {
            radius: Radius::Absolute(h.eps),
            resolution: h.resolution,
            signed_m0: params.bool("signed_m0"),
        };
        let mut progress = |f| {
            ctx.progress(f);
            !ctx.is_cancelled()
        };
        let (m, _) = moments_with_progress(&h.mesh, &h.frames, &h.bvh, &p, &mut progress).map_err(|e| match e {
            DescriptorError::Cancelled => sample_engine::context::CANCELLED.to_owned(),
            e => e.to_string(),
        })?;
        Ok(vec![Arc::new(MomentsValue {
            eps: m.eps,
            values: m.values,
            valid: m.valid,
        })])
    }
}
