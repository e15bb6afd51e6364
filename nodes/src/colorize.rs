//! `colorize`: a per-vertex scalar field to vertex colours, blue (low, similar) through green
//! to red (high, dissimilar), as in the paper's figures. Non-finite values are grey.

use std::sync::Arc;

use glam::Vec3;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};
use sample_render::ramp;

use crate::MeshValue;
use crate::port_type;

pub(crate) struct Colorize;

/// Blue → cyan → green → yellow → red over [0, 1].
impl NodeKind for Colorize {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "colorize",
            version: 1,
            doc: "Vertex colours from a scalar field: blue = low (similar) to red = high (dissimilar).",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "a mesh with the field")],
            outputs: vec![PortSpec::new("mesh", port_type::MESH, "the mesh with colours")],
            params: vec![
                ParamSpec::text("field", "distance", "the field to colour by"),
                ParamSpec::bool(
                    "rank",
                    true,
                    "colour by rank (distance order, as the paper's figures) instead of by value",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let name = params.text("field")?;
        let f = m
            .mesh
            .field(name)
            .ok_or_else(|| format!("the mesh has no field `{name}`"))?;
        let finite: Vec<usize> = (0..f.len()).filter(|&i| f[i].is_finite()).collect();
        let mut t = vec![f32::NAN; f.len()];
        if params.bool("rank")? {
            let mut order = finite.clone();
            order.sort_by(|&a, &b| f[a].total_cmp(&f[b]).then(a.cmp(&b)));
            let n = order.len().max(2) - 1;
            for (r, &i) in order.iter().enumerate() {
                t[i] = r as f32 / n as f32;
            }
        } else {
            let (lo, hi) = finite.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &i| {
                (a.min(f[i]), b.max(f[i]))
            });
            let span = (hi - lo).max(f32::MIN_POSITIVE);
            for &i in &finite {
                t[i] = (f[i] - lo) / span;
            }
        }
        let colors = t
            .iter()
            .map(|&x| if x.is_finite() { ramp(x) } else { Vec3::splat(0.5) })
            .collect();
        let mut mesh = (*m.mesh).clone();
        mesh.set_colors(Some(colors)).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(MeshValue::new(mesh))])
    }
}
