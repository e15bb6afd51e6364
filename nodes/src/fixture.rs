//! `fixture`: the planted test surface of `sample-descriptor` as a mesh: copies of one key
//! shape at random rotations among distractors (round bumps, dents, ridges) on a jittered,
//! irregular triangulation. Deterministic for a seed; a `centre` field marks each feature's
//! centre vertex (1 for keys, 2 for distractors), so queries can be picked without a viewer.

use std::sync::Arc;

use sample_descriptor::fixture::{Fixture as Planted, Shape};
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value};

use crate::MeshValue;
use crate::port_type;

pub(crate) struct Fixture;

impl NodeKind for Fixture {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "fixture",
            version: 1,
            doc: "A generated planted surface: key shapes at random rotations among distractors (feature radius 1).",
            inputs: vec![],
            outputs: vec![PortSpec::new(
                "mesh",
                port_type::MESH,
                "the surface, with a `centre` field (1 at key centres, 2 at distractor centres)",
            )],
            params: vec![
                ParamSpec::int("seed", 7, 0..=i64::MAX, "the random seed"),
                ParamSpec::int("keys", 8, 0..=10_000, "copies of the key shape"),
                ParamSpec::int("distractors", 8, 0..=10_000, "other shapes"),
                ParamSpec::int("vertices", 25_000, 16..=50_000_000, "about this many vertices"),
            ],
        }
    }
    fn eval(&self, _inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let p = |n| params.int(n).map(|v| v as usize);
        let f = Planted::generate(p("seed")? as u64, p("keys")?, p("distractors")?, p("vertices")?);
        let mut mesh = f.mesh;
        let mut centre = vec![0f32; mesh.vertex_count()];
        for (k, feature) in f.features.iter().enumerate() {
            centre[f.centres[k]] = if feature.shape == Shape::Key { 1.0 } else { 2.0 };
        }
        mesh.set_field("centre", centre).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(MeshValue::new(mesh))])
    }
}
