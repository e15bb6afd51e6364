//! `group_matches`: one group of `repeats` as the matches of a query, so that an edit made on
//! any member is carried onto the others by the nodes that take `similar`'s matches
//! (`exemplar`, `propagate`, `render_matches`, `save_matches`). The member nearest a given
//! vertex or point (of any group, or of the group named by its number) becomes the query;
//! the other members are re-centred and aligned with it as a query's matches are (their
//! rotation and mirror flag are then relative to that member, not to the group's first).

use std::sync::Arc;

use glam::Vec3;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, VertexParam, input};

use crate::port_type;
use crate::{FramesValue, Groups, Matches, MomentsValue};

pub(crate) struct GroupMatches;

impl NodeKind for GroupMatches {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "group_matches",
            version: 2,
            doc: "One group of `repeats` as a query's matches: the member nearest `at` (of any group, or of group `group`) is the query (the exemplar's centre), the other members its matches, aligned with it.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "frames and BVH, for alpha"),
                PortSpec::new("descriptors", port_type::MOMENTS, "from `region_blur`"),
                PortSpec::new("groups", port_type::GROUPS, "from `repeats`"),
            ],
            outputs: vec![PortSpec::new(
                "matches",
                port_type::MATCHES,
                "the chosen member as the query, the other members best first with angle and mirrored",
            )],
            params: vec![
                ParamSpec::vertex(
                    "at",
                    "a vertex index, or a point [x, y, z] (mesh units), on the member you edit: the member nearest to it is the query",
                ),
                ParamSpec::int(
                    "group",
                    0,
                    0..=i64::from(u32::MAX),
                    "0: the group of the member nearest `at`; n: group n of `repeats` (1 = the largest), at its member nearest `at`, so that a graph picks a group on any mesh",
                ),
                crate::similar::angle_step_param(),
            ],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let d = input::<MomentsValue>(inputs, 1, "descriptors")?;
        let g = input::<Groups>(inputs, 2, "groups")?;
        let views = crate::similar::views(h, d)?;
        let positions = h.mesh.positions();
        let (point, given) = match params.vertex("at")? {
            VertexParam::Index(v) => {
                let p = positions.get(v as usize).ok_or_else(|| {
                    format!(
                        "parameter `at`: vertex {v} does not exist (the mesh has {} vertices)",
                        positions.len()
                    )
                })?;
                (*p, None)
            }
            VertexParam::Point(p) => {
                let p = Vec3::from_array(p.map(|c| c as f32));
                (p, Some(p))
            }
        };
        let named = params.int("group")?;
        let none = "the `repeats` node found no group on this mesh: there is nothing to take matches from";
        let (group, member) = match usize::try_from(named).ok().and_then(|n| n.checked_sub(1)) {
            None => nearest_member(&g.groups, positions, point).ok_or(none)?,
            Some(n) => {
                let Some(one) = g.groups.get(n) else {
                    return Err(format!(
                        "parameter `group`: group {named} does not exist (`repeats` found {} groups on this mesh)",
                        g.groups.len()
                    )
                    .into());
                };
                let (_, member) = nearest_member(std::slice::from_ref(one), positions, point)
                    .ok_or_else(|| format!("parameter `group`: group {named} has no member"))?;
                (n, member)
            }
        };
        let chosen = &g.groups[group];
        let query = chosen.members[member].vertex as usize;
        let Some(view) = views.get(chosen.level as usize) else {
            return Err(format!(
                "group {} lies at scale {} of a feature space of {} (are `groups` and `heightmaps` from the same mesh?)",
                group + 1,
                chosen.level,
                views.len()
            )
            .into());
        };
        // Farther than the group's scale: the member is on the feature, not at the spot given
        // (unless the group was named: then `at` only chooses among its members).
        let off = positions[query].distance(point);
        if named == 0 && off > chosen.eps {
            ctx.note(format!(
                "the member nearest `at` is {off:.4} (mesh units) from it: group {} ({} members), member {}, vertex {query}",
                group + 1,
                chosen.members.len(),
                member + 1,
            ));
        }
        let distances = sample_descriptor::query::distances(view.descriptors, query);
        let others: Vec<(u32, f32)> = chosen
            .members
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != member)
            .map(|(_, m)| (m.vertex, distances[m.vertex as usize]))
            .collect();
        let angle_step = crate::similar::angle_step(params)?;
        let matches = sample_descriptor::refine_matches(
            &h.mesh,
            view.frames,
            &h.bvh,
            &distances,
            view.eps,
            h.resolution,
            query,
            &others,
            angle_step,
        )
        .map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(Matches {
            query: query as u32,
            query_position: positions[query],
            query_point: given,
            eps: chosen.eps,
            level: chosen.level,
            tau: f32::INFINITY,
            matches,
        })])
    }
}

/// The (group, member) whose member's centre lies nearest `point`; ties: the earlier group
/// (the larger), then the earlier member. `None` when there is no member.
fn nearest_member(
    groups: &[sample_descriptor::repeats::Group],
    positions: &[Vec3],
    point: Vec3,
) -> Option<(usize, usize)> {
    let mut best: Option<(f32, usize, usize)> = None;
    for (g, group) in groups.iter().enumerate() {
        for (m, member) in group.members.iter().enumerate() {
            let d = positions[member.vertex as usize].distance_squared(point);
            if best.is_none_or(|(b, _, _)| d < b) {
                best = Some((d, g, m));
            }
        }
    }
    best.map(|(_, g, m)| (g, m))
}

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use sample_descriptor::Match;
    use sample_descriptor::repeats::Group;

    use super::nearest_member;

    #[test]
    fn the_member_nearest_the_point_is_chosen_and_ties_go_to_the_larger_group() {
        let positions = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(5.0, 0.0, 0.0)];
        let member = |vertex: u32| Match {
            vertex,
            distance: 0.0,
            position: positions[vertex as usize],
            angle: 0.0,
            mirrored: false,
        };
        let group = |vertices: &[u32]| Group {
            eps: 1.0,
            level: 0,
            separation: 1.0,
            members: vertices.iter().map(|&v| member(v)).collect(),
        };
        let groups = [group(&[0, 1]), group(&[2, 1, 3])];
        assert_eq!(
            nearest_member(&groups, &positions, Vec3::new(4.0, 0.1, 0.0)),
            Some((1, 2))
        );
        assert_eq!(
            nearest_member(&groups, &positions, Vec3::new(0.0, 0.9, 0.0)),
            Some((1, 0))
        );
        // Vertex 1 is in both groups: the first (larger) one wins.
        assert_eq!(
            nearest_member(&groups, &positions, Vec3::new(1.0, 0.0, 0.1)),
            Some((0, 1))
        );
        assert_eq!(nearest_member(&[], &positions, Vec3::ZERO), None);
    }
}
