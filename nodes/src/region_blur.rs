//! `region_blur`: at every scale, the Gaussian-weighted average of the sources' moments within
//! eps of each vertex (paper equation 5), optionally standardised per dimension.

use std::sync::Arc;

use sample_descriptor::DescriptorError;
use sample_descriptor::blur::standardize;
use sample_descriptor::scales::Receivers;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};

use crate::port_type;
use crate::{FramesValue, LevelMoments, MomentsValue};

pub(crate) struct RegionBlur;

impl NodeKind for RegionBlur {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "region_blur",
            version: 5,
            doc: "Region descriptors at every scale: Gaussian average (sigma = eps/2) of the moments within eps.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "for the positions and eps"),
                PortSpec::new("moments", port_type::MOMENTS, "from `zernike`"),
            ],
            outputs: vec![PortSpec::new(
                "descriptors",
                port_type::MOMENTS,
                "the feature space, R^25 per vertex and scale",
            )],
            params: vec![
                ParamSpec::bool(
                    "standardize",
                    false,
                    "scale each dimension by its standard deviation over the mesh",
                ),
                ParamSpec::bool(
                    "exact",
                    false,
                    "evaluate equation (5) at every vertex (false: where the mesh is dense, at one vertex per voxel of eps/16 and spread to the others by a linear fit; docs/large-meshes.md)",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let m = input::<MomentsValue>(inputs, 1, "moments")?;
        if m.levels.len() != h.levels.len() {
            return Err(format!(
                "moments at {} scales for a heightmap field of {} (are both from the same `heightmap` node?)",
                m.levels.len(),
                h.levels.len()
            )
            .into());
        }
        let receivers = Receivers::exact(params.bool("exact")?);
        let count = h.levels.len().max(1) as f32;
        let mut levels = Vec::with_capacity(h.levels.len());
        for (i, (level, moments)) in h.levels.iter().zip(&m.levels).enumerate() {
            if moments.values.len() != level.source_count() {
                return Err(format!(
                    "{} moments for {} source vertices at eps = {}",
                    moments.values.len(),
                    level.source_count(),
                    level.eps
                )
                .into());
            }
            let mut progress = |f: f32| {
                ctx.progress((i as f32 + f) / count);
                !ctx.is_cancelled()
            };
            let mut d = level
                .blur_with(&h.mesh, &moments.values, receivers, &mut progress)
                .map_err(|e| match e {
                    DescriptorError::Cancelled => NodeError::Cancelled,
                    e => NodeError::Failed(e.to_string()),
                })?;
            if params.bool("standardize")? {
                standardize(&mut d);
            }
            levels.push(LevelMoments {
                eps: level.eps,
                values: d,
            });
        }
        Ok(vec![Arc::new(MomentsValue { levels })])
    }
}
