//! `repeats`: every group of mutually similar regions on the mesh, found without a pick
//! (`sample_descriptor::repeats`), and the mesh with a `group` field and a colour per group.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, Params, PortSpec, Value, input};

use crate::port_type;
use crate::{FramesValue, Groups, MeshValue, MomentsValue};

pub(crate) struct Repeats;

impl NodeKind for Repeats {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "repeats",
            version: 4,
            doc: "Every group of repeated regions, found without a pick: seeds spread over the mesh, each queried as `similar` would be (its own scale, separation and count); groups with a clear jump, largest first. The mesh gets a `group` field (1 + the group's index within 2 eps of its members, 0 elsewhere) and a colour per group (grey elsewhere).",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "frames and BVH, for alpha"),
                PortSpec::new("descriptors", port_type::MOMENTS, "from `region_blur`"),
            ],
            outputs: vec![
                PortSpec::new(
                    "groups",
                    port_type::GROUPS,
                    "largest first; members with angle and mirrored relative to the first",
                ),
                PortSpec::new(
                    "mesh",
                    port_type::MESH,
                    "the mesh with a `group` field and colours by group",
                ),
            ],
            params: vec![crate::similar::angle_step_param()],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let views = crate::similar::views(h, d)?;
        let angle_step = crate::similar::angle_step(params)?;
        let progress = |f: f32| {
            ctx.progress(f);
            !ctx.is_cancelled()
        };
        let groups = sample_descriptor::repeats::find(&h.mesh, &h.bvh, &views, h.resolution, angle_step, &progress)
            .map_err(|e| match e {
                sample_descriptor::DescriptorError::Cancelled => NodeError::Cancelled,
                e => e.to_string().into(),
            })?;
        let mut mesh = (*h.mesh).clone();
        let field = sample_descriptor::repeats::group_field(mesh.positions(), &groups);
        let colours = field.iter().map(|&g| group_colour(g as usize)).collect();
        mesh.set_field("group", field).map_err(|e| e.to_string())?;
        mesh.set_colors(Some(colours)).map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(Groups { groups }), Arc::new(MeshValue::new(mesh))])
    }
}

/// A vertex's colour for its `group` value: light grey outside every group, else a hue per
/// group, successive groups a golden-ratio turn of the colour wheel apart (neighbours in the
/// ranking never look alike).
fn group_colour(group: usize) -> glam::Vec3 {
    if group == 0 {
        return glam::Vec3::splat(0.7);
    }
    let h = ((group - 1) as f32 * 0.618_034).fract() * 6.0;
    let (s, v) = (0.75, 0.95);
    let f = h.fract();
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let (r, g, b) = match h as u32 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    glam::Vec3::new(r, g, b)
}
