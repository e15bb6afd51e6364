//! `zernike`: casts every vertex's heightmap and projects it on the 25 Zernike polynomials
//! (magnitudes, or signed m = 0 values), chunk by chunk; at coarse scales of a dense mesh
//! through its level of detail (`sample_descriptor::lod`) unless `exact` is set.

use std::sync::Arc;

use sample_descriptor::DescriptorError;
use sample_descriptor::scales::Casting;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};

use crate::port_type;
use crate::{FramesValue, LevelMoments, MomentsValue};

pub(crate) struct Zernike;

impl NodeKind for Zernike {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "zernike",
            version: 4,
            doc: "Heightmaps cast at every scale's sources, projected on the 25 Zernike polynomials (order <= 8, m >= 0).",
            inputs: vec![PortSpec::new("heightmaps", port_type::FRAMES, "from `heightmap`")],
            outputs: vec![PortSpec::new(
                "moments",
                port_type::MOMENTS,
                "25 values per source vertex, per scale",
            )],
            params: vec![
                ParamSpec::bool(
                    "signed_m0",
                    true,
                    "keep the sign of the m = 0 moments, so that a bump and the same dent differ (false: magnitudes only, as the paper)",
                ),
                ParamSpec::bool(
                    "exact",
                    false,
                    "cast through the whole mesh at every scale (false: through a level of detail where the mesh is much finer than a heightmap cell; docs/large-meshes.md gives its error)",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let signed_m0 = params.bool("signed_m0")?;
        let casting = if params.bool("exact")? {
            Casting::Exact
        } else {
            Casting::Lod
        };
        let count = h.levels.len().max(1) as f32;
        let mut levels = Vec::with_capacity(h.levels.len());
        for (i, level) in h.levels.iter().enumerate() {
            let mut progress = |f: f32| {
                ctx.progress((i as f32 + f) / count);
                !ctx.is_cancelled()
            };
            let values = level
                .moments_cast(&h.mesh, &h.bvh, h.resolution, signed_m0, casting, &mut progress)
                .map_err(|e| match e {
                    DescriptorError::Cancelled => NodeError::Cancelled,
                    e => NodeError::Failed(e.to_string()),
                })?;
            levels.push(LevelMoments { eps: level.eps, values });
        }
        Ok(vec![Arc::new(MomentsValue { levels })])
    }
}
