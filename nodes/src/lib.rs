//! The node catalogue: one small file per node kind, each a thin typed adapter from library
//! code (`sample-mesh-io`, `sample-descriptor`) to the engine. [`register_all`] is the one
//! explicit registration; nothing registers itself before `main`.
//!
//! Port types: `Mesh` (a mesh with its fields), `Frames` (a mesh with its BVH and, per scale, eps,
//! frames and sources: heightmaps are cast chunk by chunk where they are consumed, never all stored),
//! `Moments` (per-vertex descriptors), `Matches` (a query's result), `Exemplar` (a disc patch
//! with its frame), `Field` (values on the exemplar patch), `Written` (a saved file).

mod clean;
mod colorize;
mod displace;
mod exemplar;
mod exemplar_field;
mod file_fingerprints;
mod files;
mod fixture;
mod group_matches;
mod heightmap;
mod knn;
mod load;
mod parameterize;
mod propagate;
mod propagation_values;
mod region_blur;
mod render;
mod repeats;
mod save;
mod similar;
mod subdivide;
mod values;
mod zernike;

use std::sync::Arc;

use sample_engine::{Registry, RegistryError};

pub use file_fingerprints::{file_fingerprint, file_fingerprint_with};
pub use propagation_values::{ExemplarValue, FieldKind, FieldValue};
pub use sample_engine::PortValue;
pub use similar::names as similar_names;
pub use values::{FramesValue, Groups, LevelMoments, Matches, MeshValue, MomentsValue, NeighboursValue, Written};

/// The catalogue's port types: a wire joins an output and an input of one type, and a cached
/// value is decoded by its type.
pub mod port_type {
    /// A mesh with its fields ([`crate::MeshValue`]).
    pub const MESH: &str = "Mesh";
    /// A mesh with its triangle BVH and, per scale, eps, local frames and the vertices
    /// heightmaps are cast at ([`crate::FramesValue`]); the heightmaps themselves are cast where
    /// they are consumed.
    pub const FRAMES: &str = "Frames";
    /// Per-vertex descriptors, per scale ([`crate::MomentsValue`]).
    pub const MOMENTS: &str = "Moments";
    /// A query's result ([`crate::Matches`]).
    pub const MATCHES: &str = "Matches";
    /// Groups of repeated regions ([`crate::Groups`]).
    pub const GROUPS: &str = "Groups";
    /// The k nearest neighbours in feature space ([`crate::NeighboursValue`]).
    pub const NEIGHBOURS: &str = "Neighbours";
    /// A disc patch with its frame ([`crate::ExemplarValue`]).
    pub const EXEMPLAR: &str = "Exemplar";
    /// Values on an exemplar's patch ([`crate::FieldValue`]).
    pub const FIELD: &str = "Field";
    /// A file a node wrote ([`crate::Written`]).
    pub const WRITTEN: &str = "Written";
}

/// A registry holding the whole catalogue.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    register_all(&mut r).expect("the catalogue registers each kind once");
    r
}

/// Registers every kind of the catalogue.
pub fn register_all(registry: &mut Registry) -> Result<(), RegistryError> {
    registry.register(Arc::new(load::Load::default()))?;
    registry.register(Arc::new(clean::Clean))?;
    registry.register(Arc::new(heightmap::Heightmap))?;
    registry.register(Arc::new(zernike::Zernike))?;
    registry.register(Arc::new(region_blur::RegionBlur))?;
    registry.register(Arc::new(similar::Similar))?;
    registry.register(Arc::new(colorize::Colorize))?;
    registry.register(Arc::new(save::Save))?;
    registry.register(Arc::new(save::SaveMatches))?;
    registry.register(Arc::new(knn::Knn))?;
    registry.register(Arc::new(save::SaveNeighbours))?;
    registry.register(Arc::new(repeats::Repeats))?;
    registry.register(Arc::new(save::SaveGroups))?;
    registry.register(Arc::new(group_matches::GroupMatches))?;
    registry.register(Arc::new(exemplar::Exemplar))?;
    registry.register(Arc::new(parameterize::Parameterize))?;
    registry.register(Arc::new(displace::Displace))?;
    registry.register(Arc::new(displace::EditDifference))?;
    registry.register(Arc::new(propagate::Propagate))?;
    registry.register(Arc::new(render::Render))?;
    registry.register(Arc::new(render::RenderMatches))?;
    registry.register(Arc::new(render::RenderGroups))?;
    registry.register(Arc::new(subdivide::Subdivide))?;
    registry.register(Arc::new(fixture::Fixture))?;
    registry.register(Arc::new(exemplar_field::ExemplarField))?;
    values::register_decoders(registry)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_registers_once_with_consistent_declarations() {
        let mut r = Registry::new();
        register_all(&mut r).unwrap();
        assert!(register_all(&mut r).is_err(), "a second registration is refused");
        let mut count = 0;
        for k in r.kinds() {
            count += 1;
            assert!(!k.doc().is_empty(), "{}", k.id());
            for p in k.params() {
                assert_eq!(
                    p.check(&p.default),
                    Ok(p.default.clone()),
                    "{}.{}: default outside its own range",
                    k.id(),
                    p.name
                );
            }
            let mut names: Vec<&str> = k.inputs().iter().map(|p| p.name).collect();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), k.inputs().len(), "{}: duplicate input names", k.id());
        }
        assert_eq!(count, 25);
    }

    /// Runs a graph and returns the fractions strictly between 0 and 1 that `node` reported
    /// (the engine itself reports only 0 and 1).
    fn reported_between(spec: &sample_engine::GraphSpec, registry: &Registry, node: &'static str) -> Vec<f32> {
        use sample_engine::{Engine, Graph, RunOptions};
        let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = seen.clone();
        let opts = RunOptions {
            progress: Some(Arc::new(move |n: &str, f: f32| {
                if n == node && f > 0.0 && f < 1.0 {
                    sink.lock().unwrap().push(f);
                }
            })),
            ..RunOptions::default()
        };
        let e = Engine::new().run_with(&Graph::build(spec, registry).unwrap(), &opts);
        assert!(e.ok(), "{:?}", e.log);
        seen.lock().unwrap().clone()
    }

    /// Saving a large mesh, and loading a large OBJ, move their progress bars.
    #[test]
    fn save_and_load_report_progress_while_they_work() {
        use sample_engine::{GraphSpec, NodeSpec, ParamValue, PortRef};
        let mut r = Registry::new();
        register_all(&mut r).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = |name: &str| {
            [(
                "path".to_owned(),
                ParamValue::Path(dir.path().join(name).display().to_string()),
            )]
        };
        let save = |name: &str| GraphSpec {
            nodes: vec![
                NodeSpec {
                    id: "mesh".into(),
                    kind: "fixture".into(),
                    params: [("vertices".to_owned(), ParamValue::Int(200_000))].into(),
                    inputs: Default::default(),
                },
                NodeSpec {
                    id: "save".into(),
                    kind: "save".into(),
                    params: path(name).into(),
                    inputs: [("mesh".to_owned(), PortRef::parse("mesh"))].into(),
                },
            ],
        };
        let saved = reported_between(&save("big.ply"), &r, "save");
        assert!(saved.len() >= 2, "{saved:?}");
        // And `load` moves its bar while it parses an OBJ written by the same route.
        reported_between(&save("big.obj"), &r, "save");
        let load = GraphSpec {
            nodes: vec![NodeSpec {
                id: "load".into(),
                kind: "load".into(),
                params: path("big.obj").into(),
                inputs: Default::default(),
            }],
        };
        let loaded = reported_between(&load, &r, "load");
        assert!(loaded.len() >= 2, "{loaded:?}");
    }

    /// `heightmap` moves its bar while it builds the BVH (its phases) and then at each scale.
    #[test]
    fn heightmap_reports_progress_through_the_bvh_and_each_scale() {
        use sample_engine::{GraphSpec, NodeSpec, ParamValue, PortRef};
        let mut r = Registry::new();
        register_all(&mut r).unwrap();
        let spec = GraphSpec {
            nodes: vec![
                NodeSpec {
                    id: "mesh".into(),
                    kind: "fixture".into(),
                    params: [("vertices".to_owned(), ParamValue::Int(20_000))].into(),
                    inputs: Default::default(),
                },
                NodeSpec {
                    id: "heightmap".into(),
                    kind: "heightmap".into(),
                    params: Default::default(),
                    inputs: [("mesh".to_owned(), PortRef::parse("mesh"))].into(),
                },
            ],
        };
        let seen = reported_between(&spec, &r, "heightmap");
        assert!(seen.iter().filter(|&&f| f <= 0.25).count() >= 2, "{seen:?}");
        assert!(seen.iter().filter(|&&f| f > 0.25).count() >= 5, "{seen:?}");
        assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{seen:?}");
    }

    /// `heightmap.exact` and `region_blur.exact` give the exact path (frames and equation (5)
    /// at every vertex, `Receivers::Every`), which differs from the default on a mesh dense
    /// enough for the receivers to be thinned.
    #[test]
    fn the_exact_flags_evaluate_frames_and_blur_at_every_vertex() {
        use sample_descriptor::scales::{LADDER, Level, Receivers, Sampling};
        use sample_engine::{Engine, Graph, GraphSpec, NodeSpec, ParamValue, PortRef};
        let mut r = Registry::new();
        register_all(&mut r).unwrap();
        let spec = |exact: bool| GraphSpec {
            nodes: vec![
                NodeSpec {
                    id: "mesh".into(),
                    kind: "fixture".into(),
                    params: [("vertices".to_owned(), ParamValue::Int(150_000))].into(),
                    inputs: Default::default(),
                },
                NodeSpec {
                    id: "heightmap".into(),
                    kind: "heightmap".into(),
                    params: [("exact".to_owned(), ParamValue::Bool(exact))].into(),
                    inputs: [("mesh".to_owned(), PortRef::parse("mesh"))].into(),
                },
                NodeSpec {
                    id: "zernike".into(),
                    kind: "zernike".into(),
                    params: Default::default(),
                    inputs: [("heightmaps".to_owned(), PortRef::parse("heightmap"))].into(),
                },
                NodeSpec {
                    id: "blur".into(),
                    kind: "region_blur".into(),
                    params: [("exact".to_owned(), ParamValue::Bool(exact))].into(),
                    inputs: [
                        ("heightmaps".to_owned(), PortRef::parse("heightmap")),
                        ("moments".to_owned(), PortRef::parse("zernike")),
                    ]
                    .into(),
                },
            ],
        };
        let run = |exact| {
            let graph = Graph::build(&spec(exact), &r).unwrap();
            let e = Engine::new().run(&graph);
            assert!(e.ok(), "{:?}", e.log);
            let out = |id: &str| e.outputs(graph.find(id).unwrap()).unwrap()[0].clone();
            (out("heightmap"), out("zernike"), out("blur"))
        };
        let (frames, moments, blurred) = run(true);
        let (thinned, _, thinned_blur) = run(false);
        let frames = sample_engine::downcast::<FramesValue>(&frames).unwrap();
        let thinned = sample_engine::downcast::<FramesValue>(&thinned).unwrap();
        let moments = sample_engine::downcast::<MomentsValue>(&moments).unwrap();
        let blurred = sample_engine::downcast::<MomentsValue>(&blurred).unwrap();
        let thinned_blur = sample_engine::downcast::<MomentsValue>(&thinned_blur).unwrap();
        let mesh = &frames.mesh;
        let adjacency = mesh.vertex_faces();
        let coarsest = LADDER.len() - 1;
        let eps = LADDER[coarsest] * mesh.diagonal();
        let every = Level::with_receivers(mesh, &adjacency, eps, Sampling::Thinned, Receivers::Every).unwrap();
        assert!(frames.levels[coarsest].frames == every.frames, "exact frames differ");
        assert!(
            thinned.levels[coarsest].frames != every.frames,
            "the fixture is too coarse to thin"
        );
        let exact_blur = frames.levels[coarsest]
            .blur_with(mesh, &moments.levels[coarsest].values, Receivers::Every, &mut |_| true)
            .unwrap();
        let bits = |d: &[sample_descriptor::zernike::Moments]| -> Vec<u32> {
            d.iter().flatten().map(|x| x.to_bits()).collect()
        };
        assert!(
            bits(&blurred.levels[coarsest].values) == bits(&exact_blur),
            "exact blur differs"
        );
        assert!(
            bits(&thinned_blur.levels[coarsest].values) != bits(&exact_blur),
            "too coarse to thin"
        );
    }
}
