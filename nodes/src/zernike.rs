//! `zernike`: casts every vertex's heightmap and projects it on the 25 Zernike polynomials
//! (magnitudes, or signed m = 0 values), chunk by chunk.

use std::sync::Arc;

use sample_descriptor::{DescriptorParams, Radius, moments};
use sample_engine::{KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, downcast};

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
    fn eval(&self, inputs: &[Value], params: &Params) -> Result<Vec<Value>, String> {
        let h = downcast::<HeightmapField>(&inputs[0]).ok_or("input `heightmaps` has the wrong type")?;
        let p = DescriptorParams {
            radius: Radius::Absolute(h.eps),
            resolution: h.resolution,
            signed_m0: params.bool("signed_m0"),
        };
        let m = moments(&h.mesh, &h.frames, &h.bvh, &p).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(MomentsValue {
            eps: m.eps,
            values: m.values,
            valid: m.valid,
        })])
    }
}
