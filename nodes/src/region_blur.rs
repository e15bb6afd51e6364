//! `region_blur`: the Gaussian-weighted average of each vertex's neighbours' moments within
//! eps (paper equation 5), optionally standardised per dimension.

use std::sync::Arc;

use sample_descriptor::blur::{region_blur_with_progress, standardize};
use sample_engine::{Context, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, downcast};

use crate::{HeightmapField, MomentsValue};

pub(crate) struct RegionBlur;

impl NodeKind for RegionBlur {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "region_blur",
            version: 2,
            doc: "Region descriptors: Gaussian average (sigma = eps/2) of the moments within eps.",
            inputs: vec![
                PortSpec {
                    name: "heightmaps",
                    ty: "Heightmaps",
                    doc: "for the positions and eps",
                },
                PortSpec {
                    name: "moments",
                    ty: "Moments",
                    doc: "from `zernike`",
                },
            ],
            outputs: vec![PortSpec {
                name: "descriptors",
                ty: "Moments",
                doc: "the feature space, R^25 per vertex",
            }],
            params: vec![ParamSpec {
                name: "standardize",
                kind: ParamKind::Bool,
                default: ParamValue::Bool(false),
                doc: "scale each dimension by its standard deviation over the mesh",
            }],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let h = downcast::<HeightmapField>(&inputs[0]).ok_or("input `heightmaps` has the wrong type")?;
        let m = downcast::<MomentsValue>(&inputs[1]).ok_or("input `moments` has the wrong type")?;
        if m.values.len() != h.mesh.vertex_count() {
            return Err(format!(
                "{} moments for {} vertices",
                m.values.len(),
                h.mesh.vertex_count()
            ));
        }
        let mut progress = |f| {
            ctx.progress(f);
            !ctx.is_cancelled()
        };
        let mut d = region_blur_with_progress(h.mesh.positions(), &m.values, &m.valid, h.eps, &mut progress)
            .ok_or(sample_engine::context::CANCELLED)?;
        if params.bool("standardize") {
            standardize(&mut d);
        }
        Ok(vec![Arc::new(MomentsValue {
            eps: h.eps,
            values: d,
            valid: m.valid.clone(),
        })])
    }
}
