//! `similar`: the distance in feature space from a query vertex to every vertex, and the
//! matches (threshold and/or k, non-overlapping), each with its rotation angle and mirror flag.

use std::sync::Arc;

use sample_descriptor::query::Selection;
use sample_descriptor::{QueryParams, run_query};
use sample_engine::{Context, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Value, downcast};

use crate::{HeightmapField, Matches, MeshValue, MomentsValue};

pub(crate) struct Similar;

impl NodeKind for Similar {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "similar",
            version: 1,
            doc: "Regions similar to a query vertex's: a per-vertex distance field and the matches with alpha.",
            inputs: vec![
                PortSpec {
                    name: "heightmaps",
                    ty: "Heightmaps",
                    doc: "frames and BVH, for alpha",
                },
                PortSpec {
                    name: "descriptors",
                    ty: "Moments",
                    doc: "from `region_blur`",
                },
            ],
            outputs: vec![
                PortSpec {
                    name: "matches",
                    ty: "Matches",
                    doc: "best first, with angle and mirrored",
                },
                PortSpec {
                    name: "distances",
                    ty: "Mesh",
                    doc: "the mesh with a `distance` field",
                },
            ],
            params: vec![
                ParamSpec {
                    name: "query",
                    kind: ParamKind::Int {
                        min: 0,
                        max: u32::MAX as i64,
                    },
                    default: ParamValue::Int(0),
                    doc: "the exemplar's centre vertex",
                },
                ParamSpec {
                    name: "threshold",
                    kind: ParamKind::Float { min: 0.0, max: 1e30 },
                    default: ParamValue::Float(1e30),
                    doc: "keep matches closer than this in feature space (tau)",
                },
                ParamSpec {
                    name: "k",
                    kind: ParamKind::Int { min: 0, max: 1_000_000 },
                    default: ParamValue::Int(0),
                    doc: "keep at most this many matches (0: no limit)",
                },
                ParamSpec {
                    name: "separation",
                    kind: ParamKind::Float { min: 0.0, max: 1e3 },
                    default: ParamValue::Float(2.0),
                    doc: "minimum distance between matches and the query, in eps",
                },
                ParamSpec {
                    name: "angle_step",
                    kind: ParamKind::Float { min: 0.01, max: 90.0 },
                    default: ParamValue::Float(1.0),
                    doc: "rotation step of the alpha search, degrees",
                },
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let h = downcast::<HeightmapField>(&inputs[0]).ok_or("input `heightmaps` has the wrong type")?;
        let d = downcast::<MomentsValue>(&inputs[1]).ok_or("input `descriptors` has the wrong type")?;
        let k = params.int("k").unwrap_or(0) as usize;
        let q = QueryParams {
            vertex: params.int("query").unwrap_or(0) as usize,
            selection: Selection {
                threshold: params.float("threshold").map(|t| t as f32),
                k: (k > 0).then_some(k),
                separation: params.float("separation").unwrap_or(2.0) as f32 * h.eps,
            },
            angle_step: (params.float("angle_step").unwrap_or(1.0) as f32).to_radians(),
        };
        let r = run_query(&h.mesh, &h.frames, &h.bvh, &d.values, h.eps, h.resolution, &q).map_err(|e| e.to_string())?;
        let mut mesh = (*h.mesh).clone();
        mesh.set_field("distance", r.distances).map_err(|e| e.to_string())?;
        Ok(vec![
            Arc::new(Matches {
                query: q.vertex as u32,
                eps: h.eps,
                matches: r.matches,
            }),
            Arc::new(MeshValue::new(mesh)),
        ])
    }
}
