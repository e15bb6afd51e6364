//! `knn`: the k nearest neighbours in feature space of every candidate centre, at every scale
//! of the feature space (`sample_descriptor::knn`: centres half an eps apart, none within the
//! separation of its centre, a k-d tree).

use std::sync::Arc;

use sample_descriptor::knn::{DEFAULT_K, Index, knn};
use sample_descriptor::scales::SEPARATION;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};

use crate::port_type;
use crate::{FramesValue, MomentsValue, NeighboursValue};

pub(crate) struct Knn;

impl NodeKind for Knn {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "knn",
            version: 1,
            doc: "The k nearest neighbours in feature space of every candidate centre (valid vertices half an eps apart), at every scale: nearest first, never a centre within the separation (1 eps) of its own, found exactly by a k-d tree.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "frames and positions, per scale"),
                PortSpec::new("descriptors", port_type::MOMENTS, "from `region_blur`"),
            ],
            outputs: vec![PortSpec::new(
                "neighbours",
                port_type::NEIGHBOURS,
                "per scale, each centre's k nearest, with their distances",
            )],
            params: vec![ParamSpec::int(
                "k",
                DEFAULT_K as i64,
                1..=1024,
                "neighbours per centre (the paper's figures use 0.5% of the vertices)",
            )],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let views = crate::similar::views(h, d)?;
        let k = params.int("k")? as usize;
        let positions = h.mesh.positions();
        let mut levels = Vec::with_capacity(views.len());
        for (i, view) in views.iter().enumerate() {
            let progress = |f: f32| {
                ctx.progress((i as f32 + f) / views.len() as f32);
                !ctx.is_cancelled()
            };
            let found =
                knn(positions, view, k, SEPARATION * view.eps, Index::Tree, &progress).map_err(|e| match e {
                    sample_descriptor::DescriptorError::Cancelled => NodeError::Cancelled,
                    e => e.to_string().into(),
                })?;
            levels.push(found);
        }
        Ok(vec![Arc::new(NeighboursValue { levels })])
    }
}
