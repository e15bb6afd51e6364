//! `exemplar`: the region around the query of `similar`: the vertices within a geodesic
//! radius (Dijkstra over the mesh's edges), grown from the query through manifold edges
//! (duplicate faces and fins stepped around), islands the ball left out filled, and where it
//! is still not a topological disc the largest smaller radius that gives one
//! ([`sample_propagate::patch::disc_patch`], noted for the user); where the mesh's triangles at
//! the query are larger than the radius (a CAD part's), the radius raised to hold them (noted
//! too). When no radius gives a disc, the message names the problem (a hole, a non-manifold
//! edge or vertex, a handle, a closed surface) and what to do.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};
use sample_propagate::patch::disc_patch;
use sample_propagate::transfer::Frame;

use sample_descriptor::scales::Level;

use crate::port_type;
use crate::{ExemplarValue, FramesValue, Matches};

pub(crate) struct Exemplar;

/// The local frame of a vertex at the scale a query chose.
pub(crate) fn vertex_frame(h: &FramesValue, level: &Level, v: usize) -> Result<Frame, NodeError> {
    let frames = &level.frames;
    if !frames.is_valid(v) {
        return Err(format!("vertex {v} has no frame (isolated, or only degenerate faces around it)").into());
    }
    Ok(Frame {
        origin: h.mesh.positions()[v],
        tangent: frames.tangent[v],
        bitangent: frames.bitangent[v],
        normal: frames.normal[v],
    })
}

impl NodeKind for Exemplar {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "exemplar",
            version: 3,
            doc: "The exemplar region around the query vertex: a geodesic disc, checked to be a topological disc.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "the mesh with its frames and eps"),
                PortSpec::new(
                    "matches",
                    port_type::MATCHES,
                    "from `similar`: its query is the exemplar's centre",
                ),
            ],
            outputs: vec![PortSpec::new(
                "exemplar",
                port_type::EXEMPLAR,
                "the patch with its frame",
            )],
            params: vec![ParamSpec::float(
                "radius",
                2.0,
                0.01..=100.0,
                "geodesic radius, in eps of the scale the query chose; 2: the region a region descriptor sums up (heightmaps of radius eps around every vertex within eps)",
            )],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let m = input::<Matches>(inputs, 1, "matches")?;
        let centre = m.query as usize;
        let level = h.level(m.level as usize)?;
        let frame = vertex_frame(h, level, centre)?;
        let radius = params.float("radius")? as f32 * level.eps;
        let adjacency = h.mesh.vertex_faces();
        let disc = disc_patch(&h.mesh, &adjacency, m.query, radius)
            .map_err(|e| format!("exemplar at vertex {centre}, radius {radius} (mesh units): {e}"))?;
        if disc.radius > radius {
            let local = disc.patch.vertices.binary_search(&m.query).ok();
            let held = disc
                .patch
                .triangles
                .iter()
                .filter(|t| local.is_some_and(|c| t.contains(&(c as u32))))
                .count();
            ctx.note(format!(
                "every triangle at vertex {centre} reaches beyond the radius {radius} ({} eps, the mesh is coarser than the scale there): the radius is raised to {} ({:.2} eps), where the patch holds {held} of its {} triangles (a `subdivide` node after `load` gives a patch all round it)",
                params.float("radius")?,
                disc.radius,
                disc.radius / level.eps,
                adjacency.faces(centre).len(),
            ));
        } else if disc.radius < radius {
            ctx.note(format!(
                "the patch at radius {radius} is not a disc; the largest that is, radius {} ({:.0}%), is used",
                disc.radius,
                100.0 * disc.radius / radius
            ));
        }
        let (p, boundary, radius) = (disc.patch, disc.boundary, disc.radius);
        Ok(vec![Arc::new(ExemplarValue::new(
            h.mesh.clone(),
            h.mesh_fp,
            p,
            boundary,
            frame,
            radius,
            level.eps,
        ))])
    }
}
