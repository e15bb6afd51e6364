//! `heightmap`: the triangle BVH of a mesh, the grid, and per scale eps, frames estimated at
//! that scale and the vertices heightmaps are cast at: everything the heightmaps are cast
//! from. With no `radius` the scales are the automatic ladder (`sample_descriptor::scales`),
//! each cast at thinned sources; with a `radius`, one scale cast at every vertex, the paper's
//! pipeline. Casting itself happens chunk by chunk in `zernike`, so that the heightmaps of a
//! large mesh are never all in memory.

use std::sync::Arc;

use sample_descriptor::Radius;
use sample_descriptor::bvh::TriangleBvh;
use sample_descriptor::scales::{LADDER, Level, Receivers, Sampling};
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, PortValue, Value, input};

use crate::port_type;
use crate::{FramesValue, MeshValue};

pub(crate) struct Heightmap;

impl NodeKind for Heightmap {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "heightmap",
            version: 8,
            doc: "The BVH the heightmaps are cast through and, per scale, eps and local frames (normal, principal direction) estimated at that scale: the automatic ladder of 6 scales, or one given `radius`.",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "the mesh")],
            outputs: vec![PortSpec::new(
                "heightmaps",
                port_type::FRAMES,
                "BVH, grid, and per scale eps, frames and sources",
            )],
            params: vec![
                ParamSpec::float(
                    "radius",
                    0.0,
                    0.0..=1e9,
                    "eps: 0 chooses it per query from a ladder of scales (0.47% to 4.9% of the diagonal); otherwise a fraction of the bounding-box diagonal (the paper: 0.025), or a length with `absolute`, cast at every vertex",
                ),
                ParamSpec::bool("absolute", false, "read `radius` as a length in mesh units"),
                ParamSpec::int("resolution", 16, 4..=128, "heightmap cells per side"),
                ParamSpec::bool(
                    "exact",
                    false,
                    "estimate the frames at every vertex (false: where the mesh is dense, at one vertex per voxel of eps/16, each other vertex taking its voxel's frame; every source keeps its own; docs/large-meshes.md)",
                ),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let r = params.float("radius")? as f32;
        let diagonal = m.mesh.diagonal();
        let (ladder, sampling) = if r == 0.0 {
            (
                LADDER.iter().map(|f| f * diagonal).collect::<Vec<f32>>(),
                Sampling::Thinned,
            )
        } else {
            let radius = if params.bool("absolute")? {
                Radius::Absolute(r)
            } else {
                Radius::Relative(r)
            };
            (
                vec![radius.resolve(diagonal).map_err(|e| e.to_string())?],
                Sampling::Every,
            )
        };
        let resolution = params.int("resolution")? as usize;
        let receivers = Receivers::exact(params.bool("exact")?);
        let adjacency = m.mesh.vertex_faces();
        // The BVH first (about a quarter of the time at 5M vertices), reporting its phases,
        // then a scale at a time.
        const BVH_SHARE: f32 = 0.25;
        let bvh = TriangleBvh::build_cancellable(&m.mesh, &mut |f| {
            ctx.progress(BVH_SHARE * f);
            !ctx.is_cancelled()
        })
        .ok_or(NodeError::Cancelled)?;
        ctx.check()?;
        let mut levels = Vec::with_capacity(ladder.len());
        for (i, eps) in ladder.iter().enumerate() {
            let mut progress = |f: f32| {
                ctx.progress(BVH_SHARE + (1.0 - BVH_SHARE) * (i as f32 + f) / ladder.len() as f32);
                !ctx.is_cancelled()
            };
            let level = Level::with_progress(&m.mesh, &adjacency, *eps, sampling, receivers, &mut progress);
            match level {
                Err(sample_descriptor::DescriptorError::Cancelled) => return Err(NodeError::Cancelled),
                level => levels.push(level.map_err(|e| e.to_string())?),
            }
            ctx.check()?;
            // The voxels every query ranks its regions among, built now so that the cache
            // entry keeps them: a new process's first query then reads them instead of
            // sorting every vertex per scale (1 s at 1M vertices, 5 s at 5M).
            levels[i].query_candidates(m.mesh.positions());
            ctx.check()?;
        }
        Ok(vec![Arc::new(FramesValue::with_bvh(
            m.mesh.clone(),
            m.fingerprint(),
            bvh,
            levels,
            resolution,
        ))])
    }
}
