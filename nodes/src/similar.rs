//! `similar`: the distance in feature space from a query vertex to every vertex, and the
//! matches (non-overlapping), each with its rotation angle and mirror flag. The scale, the
//! separation and the number of matches are chosen from the query unless set
//! (`sample_descriptor::scales::choose`).

use std::sync::Arc;

use glam::Vec3;
use sample_descriptor::scales::View;
use sample_descriptor::{Overrides, run_auto_query};
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, VertexParam, input};

use crate::port_type;
use crate::{FramesValue, Matches, MeshValue, MomentsValue};

/// The kind's id and the parameters the editor's query controls set (the picked vertex, tau
/// from the histogram, k), named once for both.
pub mod names {
    /// The kind's id.
    pub const KIND: &str = "similar";
    /// The exemplar's centre: a vertex index or a point `[x, y, z]`.
    pub const QUERY: &str = "query";
    /// tau.
    pub const THRESHOLD: &str = "threshold";
    /// The number of matches kept.
    pub const K: &str = "k";
}

pub(crate) struct Similar;

/// The rotation step of the alpha search, for every kind that aligns regions.
pub(crate) fn angle_step_param() -> ParamSpec {
    ParamSpec::float(
        "angle_step",
        1.0,
        0.01..=90.0,
        "rotation step of the alpha search, degrees",
    )
}

/// [`angle_step_param`]'s value, in radians.
pub(crate) fn angle_step(params: &Params) -> Result<f32, NodeError> {
    Ok((params.float("angle_step")? as f32).to_radians())
}

/// The levels of a feature space as a query sees them: the frames of a `heightmap` node with
/// the region descriptors computed from them (the kinds that query take both).
pub(crate) fn views<'a>(h: &'a FramesValue, d: &'a MomentsValue) -> Result<Vec<View<'a>>, NodeError> {
    if d.levels.len() != h.levels.len() {
        return Err(format!(
            "descriptors at {} scales for a heightmap field of {} (are both from the same `heightmap` node?)",
            d.levels.len(),
            h.levels.len()
        )
        .into());
    }
    Ok(h.levels.iter().zip(&d.levels).map(|(l, m)| l.view(&m.values)).collect())
}

impl NodeKind for Similar {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: names::KIND,
            version: 4,
            doc: "Regions similar to a query vertex's: a per-vertex distance field and the matches with alpha; scale, separation and count chosen from the query unless set.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "frames and BVH, for alpha"),
                PortSpec::new("descriptors", port_type::MOMENTS, "from `region_blur`"),
            ],
            outputs: vec![
                PortSpec::new("matches", port_type::MATCHES, "best first, with angle and mirrored"),
                PortSpec::new("distances", port_type::MESH, "the mesh with a `distance` field"),
            ],
            params: vec![
                ParamSpec::vertex(
                    names::QUERY,
                    "the exemplar's centre: a vertex index, or a point [x, y, z] (mesh units) for the vertex nearest the surface there",
                ),
                ParamSpec::float(
                    names::THRESHOLD,
                    0.0,
                    0.0..=1e30,
                    "keep matches closer than this in feature space (tau); 0: where the sorted distances jump",
                ),
                ParamSpec::int(
                    names::K,
                    0,
                    0..=1_000_000,
                    "keep at most this many matches; 0: as many as lie before the jump (or below `threshold`)",
                ),
                ParamSpec::float(
                    "separation",
                    0.0,
                    0.0..=1e3,
                    "minimum distance between matches and the query, in eps; 0: 1 eps (no match's centre inside another's disc)",
                ),
                crate::similar::angle_step_param(),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let views = views(h, d)?;
        let positive = |x: f64| (x > 0.0).then_some(x);
        let overrides = Overrides {
            threshold: positive(params.float(names::THRESHOLD)?).map(|t| t as f32),
            k: Some(params.int(names::K)?).filter(|&k| k > 0).map(|k| k as usize),
            separation: positive(params.float("separation")?).map(|s| s as f32),
        };
        let (query, query_point) = match params.vertex(names::QUERY)? {
            VertexParam::Index(v) => (v as usize, None),
            VertexParam::Point(p) => {
                let point = Vec3::from_array(p.map(|c| c as f32));
                let pick = h
                    .mesh
                    .pick(point)
                    .ok_or_else(|| format!("parameter `{}`: no surface to pick from", names::QUERY))?;
                (pick.vertex as usize, Some(point))
            }
        };
        let angle_step = crate::similar::angle_step(params)?;
        let r = run_auto_query(&h.mesh, &h.bvh, &views, h.resolution, query, &overrides, angle_step)
            .map_err(|e| e.to_string())?;
        let mut mesh = (*h.mesh).clone();
        mesh.set_field("distance", r.result.distances)
            .map_err(|e| e.to_string())?;
        Ok(vec![
            Arc::new(Matches {
                query: query as u32,
                query_position: h.mesh.positions()[query],
                query_point,
                eps: r.eps,
                level: r.level as u32,
                tau: r.tau,
                matches: r.result.matches,
            }),
            Arc::new(MeshValue::new(mesh)),
        ])
    }
}
