//! `similar`: the distance in feature space from a query vertex to every vertex, and the
//! matches (non-overlapping), each with its rotation angle and mirror flag. The scale, the
//! separation and the number of matches are chosen from the query unless set
//! (`sample_descriptor::scales::choose`).

use std::sync::{Arc, Mutex, Weak};

use glam::Vec3;
use sample_descriptor::scales::View;
use sample_descriptor::{Overrides, ScaleChoice, choose_matches, choose_scale};
use sample_engine::{
    Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, PortValue, Value, VertexParam, input,
};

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

/// A recent query's scale choice and distance field, with the very input values they came
/// from. A re-run that changes only `threshold`, `k` or `separation` (a save under `sample
/// watch`, the editor's tau preview) finds its inputs here and skips the distances at every
/// level and the copy of the mesh: at 1M vertices most of the query's time. The weak
/// references keep the inputs' allocations, so an input value dropped and another allocated
/// never passes for it.
struct Recent {
    node: String,
    heightmaps: Weak<dyn PortValue>,
    descriptors: Weak<dyn PortValue>,
    vertex: usize,
    choice: Arc<ScaleChoice>,
    field: Value,
}

/// How many `similar` nodes' latest queries are remembered (one each, the latest first).
const RECENT_NODES: usize = 8;

/// The remembered queries.
static RECENT: Mutex<Vec<Recent>> = Mutex::new(Vec::new());

impl Recent {
    fn alive(&self) -> bool {
        self.heightmaps.strong_count() > 0 && self.descriptors.strong_count() > 0
    }

    fn of(node: &str, inputs: &[Value], vertex: usize) -> Option<(Arc<ScaleChoice>, Value)> {
        let recent = RECENT.lock().unwrap_or_else(|e| e.into_inner());
        let same = |w: &Weak<dyn PortValue>, v: &Value| w.upgrade().is_some_and(|a| Arc::ptr_eq(&a, v));
        recent
            .iter()
            .find(|r| {
                r.node == node
                    && r.vertex == vertex
                    && same(&r.heightmaps, &inputs[0])
                    && same(&r.descriptors, &inputs[1])
            })
            .map(|r| (r.choice.clone(), r.field.clone()))
    }

    /// Remembers a node's latest query in place of its previous one; queries whose inputs
    /// are gone are dropped with their fields.
    fn remember(node: &str, inputs: &[Value], vertex: usize, choice: Arc<ScaleChoice>, field: Value) {
        let mut recent = RECENT.lock().unwrap_or_else(|e| e.into_inner());
        recent.retain(|r| r.node != node && r.alive());
        recent.insert(
            0,
            Recent {
                node: node.to_owned(),
                heightmaps: Arc::downgrade(&inputs[0]),
                descriptors: Arc::downgrade(&inputs[1]),
                vertex,
                choice,
                field,
            },
        );
        recent.truncate(RECENT_NODES);
    }
}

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
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let views = views(h, d)?;
        let positive = |x: f64| (x > 0.0).then_some(x);
        let overrides = Overrides {
            threshold: positive(params.float(names::THRESHOLD)?).map(|t| t as f32),
            k: Some(params.int(names::K)?).filter(|&k| k > 0).map(|k| k as usize),
            separation: positive(params.float("separation")?).map(|s| s as f32),
        };
        let (query, query_point) = query_of(h, params)?;
        let angle_step = crate::similar::angle_step(params)?;
        let (choice, field) = choice_of(h, &views, inputs, ctx, query)?;
        let (matches, tau) = choose_matches(
            &h.mesh,
            &h.bvh,
            &views,
            h.resolution,
            query,
            &choice,
            &overrides,
            angle_step,
        )
        .map_err(|e| e.to_string())?;
        Ok(vec![
            Arc::new(Matches {
                query: query as u32,
                query_position: h.mesh.positions()[query],
                query_point,
                eps: choice.chosen.eps,
                level: choice.chosen.level as u32,
                tau,
                matches,
            }),
            field,
        ])
    }

    /// The scale choice and the distance field of the query, remembered as an evaluation
    /// remembers them: the next evaluation with another `threshold`, `k` or `separation`
    /// (the first save under a watcher started on a warm cache) only cuts and aligns.
    fn prepare(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<bool, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let (query, _) = query_of(h, params)?;
        if Recent::of(ctx.node(), inputs, query).is_some() {
            return Ok(false);
        }
        choice_of(h, &views(h, d)?, inputs, ctx, query).map(|_| true)
    }
}

/// The query vertex of the `query` parameter, and the point it was picked at when given as one.
fn query_of(h: &FramesValue, params: &Params) -> Result<(usize, Option<Vec3>), NodeError> {
    Ok(match params.vertex(names::QUERY)? {
        VertexParam::Index(v) => (v as usize, None),
        VertexParam::Point(p) => {
            let point = Vec3::from_array(p.map(|c| c as f32));
            let pick = h
                .mesh
                .pick(point)
                .ok_or_else(|| format!("parameter `{}`: no surface to pick from", names::QUERY))?;
            (pick.vertex as usize, Some(point))
        }
    })
}

/// The query's scale choice and its distance field (the mesh with a `distance` field): the
/// node's remembered ones when they came from these very inputs (and the evaluation is not
/// verifying), else computed and remembered.
fn choice_of(
    h: &FramesValue,
    views: &[View<'_>],
    inputs: &[Value],
    ctx: &Context<'_>,
    query: usize,
) -> Result<(Arc<ScaleChoice>, Value), NodeError> {
    let node = ctx.node();
    if !ctx.is_verifying()
        && let Some(hit) = Recent::of(node, inputs, query)
    {
        return Ok(hit);
    }
    let choice = Arc::new(choose_scale(&h.mesh, views, query).map_err(|e| e.to_string())?);
    let mut mesh = (*h.mesh).clone();
    mesh.set_field("distance", choice.chosen.distances.clone())
        .map_err(|e| e.to_string())?;
    let field: Value = Arc::new(MeshValue::new(mesh));
    Recent::remember(node, inputs, query, choice.clone(), field.clone());
    Ok((choice, field))
}

#[cfg(test)]
mod tests {
    use sample_engine::{CancelToken, Engine, Evaluation, Graph, GraphSpec, NodeSpec, ParamValue, PortRef, Registry};

    use super::*;

    fn spec(query: i64, threshold: f64) -> GraphSpec {
        spec_named(names::KIND, query, threshold)
    }

    /// The graph with the `similar` node named `id` (the remembered queries are kept per node
    /// id, and tests run at once).
    fn spec_named(id: &str, query: i64, threshold: f64) -> GraphSpec {
        let node = |id: &str, kind: &str, params: Vec<(&str, ParamValue)>, inputs: &[(&str, &str)]| NodeSpec {
            id: id.into(),
            kind: kind.into(),
            params: params.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
            inputs: inputs.iter().map(|&(k, v)| (k.to_owned(), PortRef::parse(v))).collect(),
        };
        GraphSpec {
            nodes: vec![
                node("mesh", "fixture", vec![("vertices", ParamValue::Int(6000))], &[]),
                node("heightmap", "heightmap", vec![], &[("mesh", "mesh")]),
                node("zernike", "zernike", vec![], &[("heightmaps", "heightmap")]),
                node(
                    "blur",
                    "region_blur",
                    vec![],
                    &[("heightmaps", "heightmap"), ("moments", "zernike")],
                ),
                node(
                    id,
                    names::KIND,
                    vec![
                        (names::QUERY, ParamValue::Int(query)),
                        (names::THRESHOLD, ParamValue::Float(threshold)),
                    ],
                    &[("heightmaps", "heightmap"), ("descriptors", "blur")],
                ),
            ],
        }
    }

    fn similar(engine: &mut Engine, query: i64, threshold: f64) -> (Vec<Value>, Evaluation) {
        let mut r = Registry::new();
        crate::register_all(&mut r).unwrap();
        let graph = Graph::build(&spec(query, threshold), &r).unwrap();
        let e = engine.run(&graph);
        assert!(e.ok(), "{:?}", e.log);
        (e.outputs(graph.find("similar").unwrap()).unwrap().to_vec(), e)
    }

    fn matches(v: &[Value]) -> &Matches {
        sample_engine::downcast::<Matches>(&v[0]).unwrap()
    }

    /// A re-run that changes only the threshold takes the scale choice and the distance field
    /// from the run before (the same field value), and gives what a fresh evaluation gives; a
    /// new query computes its own.
    #[test]
    fn a_new_threshold_reuses_the_query_and_matches_a_fresh_run() {
        let mut engine = Engine::new();
        let (first, _) = similar(&mut engine, 10, 1e30);
        let (second, _) = similar(&mut engine, 10, 0.0);
        let (other, _) = similar(&mut engine, 11, 0.0);
        assert!(Arc::ptr_eq(&first[1], &second[1]), "the distance field is reused");
        assert!(!Arc::ptr_eq(&second[1], &other[1]), "another query has its own");
        assert_ne!(matches(&first).matches.len(), matches(&second).matches.len());
        let (fresh, _) = similar(&mut Engine::new(), 10, 0.0);
        assert_eq!(second[0].fingerprint(), fresh[0].fingerprint());
        assert_eq!(second[1].fingerprint(), fresh[1].fingerprint());
        let (other_fresh, _) = similar(&mut Engine::new(), 11, 0.0);
        assert_eq!(other[0].fingerprint(), other_fresh[0].fingerprint());
        assert_eq!(other[1].fingerprint(), other_fresh[1].fingerprint());
    }

    /// A `similar` node found in the cache, whose query is not remembered (a new process on a
    /// warm cache), has it remembered by [`Evaluation::prepare`] from the values the
    /// evaluation holds: the next run with a new threshold takes its distance field from there.
    #[test]
    fn a_cached_query_is_prepared_for_the_next_threshold() {
        const ID: &str = "prepared_similar";
        let mut r = Registry::new();
        crate::register_all(&mut r).unwrap();
        let graph_of = |threshold| Graph::build(&spec_named(ID, 12, threshold), &r).unwrap();
        let mut engine = Engine::new();
        let graph = graph_of(1e30);
        assert!(engine.run(&graph).ok());
        RECENT.lock().unwrap().retain(|r| r.node != ID);
        let cached = engine.run(&graph);
        assert_eq!(
            cached.with_status(sample_engine::Status::Cached).len(),
            5,
            "{:?}",
            cached.log
        );
        let input = |id: &str| cached.outputs(graph.find(id).unwrap()).unwrap()[0].clone();
        let inputs = [input("heightmap"), input("blur")];
        assert!(Recent::of(ID, &inputs, 12).is_none());
        assert_eq!(cached.prepare(&graph, &CancelToken::default()), 1);
        let (_, field) = Recent::of(ID, &inputs, 12).expect("the query is remembered");
        assert_eq!(cached.prepare(&graph, &CancelToken::default()), 0, "prepared once");
        let next = engine.run(&graph_of(0.0));
        let outputs = next.outputs(graph.find(ID).unwrap()).unwrap();
        assert!(
            Arc::ptr_eq(&outputs[1], &field),
            "the next run takes the prepared field"
        );
    }

    /// A verifying evaluation computes the query afresh: its distance field is a new value
    /// (equal to the remembered one), not the one the process remembered.
    #[test]
    fn a_verifying_run_does_not_take_the_remembered_query() {
        const ID: &str = "verified_similar";
        let mut r = Registry::new();
        crate::register_all(&mut r).unwrap();
        let graph = Graph::build(&spec_named(ID, 14, 0.0), &r).unwrap();
        let mut engine = Engine::new();
        let first = engine.run(&graph);
        assert!(first.ok());
        let field = first.outputs(graph.find(ID).unwrap()).unwrap()[1].clone();
        let opts = sample_engine::RunOptions {
            verify: true,
            ..Default::default()
        };
        let verified = engine.run_with(&graph, &opts);
        assert!(verified.ok(), "{:?}", verified.log);
        let again = verified.outputs(graph.find(ID).unwrap()).unwrap()[1].clone();
        assert_eq!(again.fingerprint(), field.fingerprint());
        let (_, remembered) = Recent::of(
            ID,
            &[
                first_input(&verified, &graph, "heightmap"),
                first_input(&verified, &graph, "blur"),
            ],
            14,
        )
        .unwrap();
        assert!(
            !Arc::ptr_eq(&remembered, &field),
            "the verifying run computed its own field"
        );
    }

    fn first_input(e: &Evaluation, graph: &Graph, id: &str) -> Value {
        e.outputs(graph.find(id).unwrap()).unwrap()[0].clone()
    }
}
