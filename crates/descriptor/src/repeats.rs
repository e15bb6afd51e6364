//! Repeats: every group of mutually similar regions on a mesh, found without a pick.
//!
//! Seeds are spread over the mesh (one valid vertex per voxel of [`SEED_SPACING`] times the
//! bounding-box diagonal). Each seed is queried as a user's pick would be
//! ([`crate::scales::choose_among`]: its own scale, separation and count, the regions ranked
//! among each level's valid vertices [`CANDIDATE_SPACING`] eps apart; eight seeds at a time,
//! [`crate::scales::choose_among_candidates`]), so a group's scale is chosen as in the
//! zero-parameter retrieval. A seed makes a candidate group when its chosen
//! level has a clear jump ([`crate::scales::CLEAR_JUMP`]) with at least one match before it
//! and the seed is not [`plain`] there (featureless, or like most of the mesh: a flat face or
//! its noise; when that finds no group at all, the search runs again without the "like most
//! of the mesh" part where it calls every vertex plain, as on a CAD part whose vertices all
//! lie on its features). Members on one extended feature (within [`CHAIN`] eps of another
//! member, or whose regions one eps along the feature both ways would be members too,
//! [`EXTENDED_STEP`]: an edge matching itself along its length) are removed, and a seed on
//! one makes no group; so flat areas and long edges do not form a giant group. Candidate
//! groups are then taken tightest first (see [`select`]): one that shares more than half of
//! its members with groups already taken is the same group seen from another seed and is
//! dropped (or, found at a finer scale and holding nearly all of that group and a few copies
//! more, takes its place: [`widened`]), and members already in a taken group are removed
//! from the others. Each group
//! taken is then queried again from its medoid, the member most like the others
//! ([`reseed`]), which can reach copies past the seed's own jump, and the groups are selected
//! once more. A group whose members come several to a copy (alike spots of a larger
//! feature: a square pin end's corners) is queried again with the copies' extent as the
//! separation, one member per copy ([`as_instances`]), and the groups are selected again.
//! Each is then completed with the
//! regions as like its members as they are like each other ([`complete`]: a few copies the
//! seed's jump left out, never a continuum), and selected again, leaving out before and
//! after that selection a group on other spots of a larger group's copies ([`other_spots`]).
//! The groups kept are re-centred and aligned as a query's matches are, and listed largest
//! first.

use glam::Vec3;
use rayon::prelude::*;
use sample_mesh::Mesh;

use crate::bvh::TriangleBvh;
use crate::query::Cut;
use crate::scales::{
    CLEAR_JUMP, Candidates, FEATURELESS_SHARE, LevelChoice, SEPARATION, View, choose_among_candidates, featureless,
    length, length_percentile,
};
use crate::{DescriptorError, Match};

/// Seed spacing, as a fraction of the bounding-box diagonal (twice the eps of the ladder's
/// 3.07% rung): about 16 seeds along the diagonal. One seed on any copy of a feature is enough
/// to find the others.
pub const SEED_SPACING: f32 = 0.0614;

/// Spacing of the vertices a seed's regions are ranked among, in eps (one valid vertex per
/// voxel; see [`crate::knn::centres`]). Ranking among every vertex, each seed marked every
/// vertex of each region's disc, six scales over: at coarse scales of a dense mesh a disc
/// holds thousands. Among vertices this far apart a disc holds about 140 at any density.
/// The groups kept are re-centred on the best vertex near each member ([`align`]). Measured
/// on the 1M-vertex fixture: 23.0 s every vertex, 6.9 s at 0.15, 5.6 s at 0.25; at 0.25 and
/// 0.5 the planted keys' recall fell (0.5 to 0.25 on two cases at 0.25), at 0.15 it is as
/// with every vertex or better (docs/repeats.md).
pub const CANDIDATE_SPACING: f32 = 0.15;

/// One group of repeated regions.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// The scale the group was found at (mesh units).
    pub eps: f32,
    /// Which level of the feature space that is.
    pub level: u32,
    /// The least distance between two members' centres (mesh units): [`SEPARATION`] eps, or
    /// more where each member stands for an instance of a larger feature ([`as_instances`]).
    pub separation: f32,
    /// The members, the seed first (angle 0, distance 0), the others best first with their
    /// rotation and mirror flag relative to the seed.
    pub members: Vec<Match>,
}

impl Group {
    /// Whether each member stands for an instance of a larger feature ([`as_instances`]):
    /// the members are farther apart than [`SEPARATION`] eps.
    pub fn of_instances(&self) -> bool {
        self.separation > SEPARATION * self.eps
    }

    /// Mean feature-space distance of the members other than the first.
    pub fn spread(&self) -> f32 {
        let others = &self.members[1..];
        others.iter().map(|m| m.distance).sum::<f32>() / others.len().max(1) as f32
    }
}

/// The seeds: one valid vertex (with a descriptor at every level) per voxel of
/// [`SEED_SPACING`] times the diagonal of the points' bounding box, ascending.
pub fn seeds(positions: &[Vec3], views: &[View<'_>]) -> Vec<u32> {
    let (lo, hi) = positions.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    if views.is_empty() || positions.is_empty() {
        return Vec::new();
    }
    let valid: Vec<bool> = (0..positions.len())
        .map(|v| {
            views
                .iter()
                .all(|l| l.frames.is_valid(v) && l.descriptors[v][0].is_finite())
        })
        .collect();
    crate::sampling::thin(positions, &valid, SEED_SPACING * lo.distance(hi))
}

/// Every group of repeated regions, largest first; `progress` gets the fraction of seeds
/// queried and stops the work when it returns false.
pub fn find(
    mesh: &Mesh,
    bvh: &TriangleBvh,
    views: &[View<'_>],
    resolution: usize,
    angle_step: f32,
    progress: &(dyn Fn(f32) -> bool + Sync),
) -> Result<Vec<Group>, DescriptorError> {
    let positions = mesh.positions();
    let centres: Vec<Candidates> = views
        .iter()
        .map(|v| Candidates::new(positions, v, crate::knn::centres(positions, v, CANDIDATE_SPACING)))
        .collect();
    let bounds: Vec<PlainBounds> = views.iter().map(|v| PlainBounds::of(v.descriptors)).collect();
    let found = find_with(mesh, bvh, views, &centres, &bounds, resolution, angle_step, progress)?;
    // A level where the percentile rule calls every vertex plain tells nothing about what is
    // background there: a CAD part has vertices only where its features are (an extruded
    // heatsink's fin corners), so its percentile is a feature's. When no group is found with
    // the rule, it is left out at those levels (the featureless rule stays).
    let telling: Vec<PlainBounds> = bounds.iter().map(PlainBounds::telling).collect();
    if !found.is_empty() || telling == bounds {
        return Ok(found);
    }
    find_with(mesh, bvh, views, &centres, &telling, resolution, angle_step, progress)
}

/// [`find`] with the plain rule's bounds given per level.
#[allow(clippy::too_many_arguments)]
fn find_with(
    mesh: &Mesh,
    bvh: &TriangleBvh,
    views: &[View<'_>],
    centres: &[Candidates],
    bounds: &[PlainBounds],
    resolution: usize,
    angle_step: f32,
    progress: &(dyn Fn(f32) -> bool + Sync),
) -> Result<Vec<Group>, DescriptorError> {
    let positions = mesh.positions();
    let seeds = seeds(positions, views);
    // A seed that is plain at every level makes no group whatever level its query chooses:
    // it is passed over before the query (most seeds of a mostly flat mesh).
    let plain_everywhere = |seed: usize| views.iter().zip(bounds).all(|(v, b)| b.plain(v.descriptors, seed));
    let scene = Scene {
        positions,
        views,
        centres,
        bounds,
    };
    let queried: Vec<usize> = seeds
        .iter()
        .map(|&s| s as usize)
        .filter(|&s| !plain_everywhere(s))
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let cancelled = std::sync::atomic::AtomicBool::new(false);
    let candidates: Vec<Option<Group>> = queried
        .par_chunks(crate::query::LANES)
        .flat_map_iter(|block| {
            if cancelled.load(std::sync::atomic::Ordering::Relaxed) {
                return Vec::new();
            }
            let groups = seed_groups(&scene, block);
            let n = done.fetch_add(block.len(), std::sync::atomic::Ordering::Relaxed) + block.len();
            if !progress(n as f32 / queried.len().max(1) as f32) {
                cancelled.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            groups
        })
        .collect();
    if cancelled.into_inner() {
        return Err(DescriptorError::Cancelled);
    }
    let first = select(
        positions,
        views,
        candidates.into_iter().flatten().map(|g| (g, None)).collect(),
    );
    // Each stage keeps the rank a group inherited in a selection ([`widened`]).
    let stage = |groups: Vec<Ranked>, f: &(dyn Fn(Group) -> Group + Sync)| -> Vec<Ranked> {
        groups.into_par_iter().map(|(g, rank)| (f(g), rank)).collect()
    };
    let reseeded = stage(first, &|g| reseed(&scene, g));
    let instanced = stage(select(positions, views, reseeded), &|g| settled_instances(&scene, g));
    let completed = stage(select(positions, views, instanced), &|g| complete(&scene, g));
    let kept = select(positions, views, without_other_spots(completed));
    without_other_spots(kept)
        .into_iter()
        .map(|(g, _)| align(mesh, bvh, views, resolution, angle_step, g))
        .collect()
}

/// A group with the spread it inherited in a selection, if any ([`select`]).
type Ranked = (Group, Option<f32>);

/// The groups without those that are [`other_spots`] of another's copies.
fn without_other_spots(ranked: Vec<Ranked>) -> Vec<Ranked> {
    let groups: Vec<&Group> = ranked.iter().map(|(g, _)| g).collect();
    let other: Vec<bool> = (0..groups.len()).map(|g| other_spots(g, &groups)).collect();
    ranked
        .into_iter()
        .zip(other)
        .filter(|&(_, other)| !other)
        .map(|(g, _)| g)
        .collect()
}

/// What the steps after the seeds read: the mesh's positions, and per level of the feature
/// space its view, its candidates and the bounds of its plain regions.
#[derive(Clone, Copy)]
struct Scene<'s, 'v> {
    positions: &'s [Vec3],
    views: &'s [View<'v>],
    centres: &'s [Candidates],
    bounds: &'s [PlainBounds],
}

/// Whether group `g` of `groups` is other spots of copies another group holds, and tells
/// nothing that group does not: each of its members lies on a copy of the other's, and it has
/// fewer members (or as many, and comes later in `groups`). On a copy means within the other
/// group's separation when that group is of instances ([`as_instances`]; then `g` may have as
/// many members: on the pinion, the tip corners of 18 of the teeth the group of all 20 tooth
/// ends holds; or more, when it has a member on every one of those copies), and otherwise
/// within [`SUPPORT`] times the smaller of the two groups' eps (on the planted r2.0 case at
/// 100 vertices per feature, two keys' other spots at a finer scale, taken first for being
/// tighter, took the sixth key from the group of the other five).
fn other_spots<G: std::borrow::Borrow<Group>>(g: usize, groups: &[G]) -> bool {
    let group = groups[g].borrow();
    groups.iter().map(G::borrow).enumerate().any(|(o, other)| {
        let by_instances = other.of_instances() && !group.of_instances();
        let (r, larger) = if by_instances {
            // One member a copy: a group with a member on every one of those copies, at
            // several spots of each, is the same copies whatever its size (on a coupling
            // disc, 18 rim spots of the 3 holes a group of instances holds one a hole).
            let r = other.separation;
            let on_every_copy = || {
                other.members.iter().all(|n| {
                    group
                        .members
                        .iter()
                        .any(|m| m.position.distance_squared(n.position) <= r * r)
                })
            };
            (r, other.members.len() >= group.members.len() || on_every_copy())
        } else {
            let (a, b) = (other.members.len(), group.members.len());
            (SUPPORT * other.eps.min(group.eps), a > b || (a == b && o < g))
        };
        o != g
            && larger
            && group.members.iter().all(|m| {
                other
                    .members
                    .iter()
                    .any(|n| n.position.distance_squared(m.position) <= r * r)
            })
    })
}

/// A region descriptor of radius eps sums up the heightmaps (radius eps) of the vertices
/// within eps: what it sees lies within this many eps of its centre.
pub const SUPPORT: f32 = 2.0;

/// Members a group's completion compares candidates with (the seed and the best after it).
const COMPLETE_MEMBERS: usize = 64;

/// The group with the candidates of its level that are about as like its members as they are
/// like each other: a candidate joins when its mean feature-space distance to the members (the
/// first [`COMPLETE_MEMBERS`]) is no more than [`COMPLETE_MARGIN`] times the largest mean
/// distance of a member to the others, it is not [`plain`], and it lies farther than
/// [`CHAIN`] eps from every member (taken nearest first). A seed's jump cuts its own sorted distances, and a copy the seed
/// sees a little less alike than the jump's edge is left out although the group as a whole
/// holds it well inside its spread. Groups of fewer than three members have no spread to
/// compare with and stay as they are.
fn complete(scene: &Scene<'_, '_>, mut group: Group) -> Group {
    let Scene {
        positions,
        views,
        centres,
        bounds,
    } = *scene;
    let level = group.level as usize;
    let view = &views[level];
    let d = |a: u32, b: u32| {
        crate::query::squared_distance(&view.descriptors[a as usize], &view.descriptors[b as usize]).sqrt()
    };
    let members: Vec<u32> = group.members.iter().take(COMPLETE_MEMBERS).map(|m| m.vertex).collect();
    if members.len() < 3 {
        return group;
    }
    let n = members.len() as f32;
    let mean_to_members = |c: u32| members.iter().map(|&m| d(c, m)).sum::<f32>() / n;
    let spread = members
        .iter()
        .map(|&a| members.iter().map(|&b| d(a, b)).sum::<f32>() / (n - 1.0))
        .fold(0f32, f32::max);
    // By the triangle inequality a candidate's mean distance to the members is at least its
    // distance to the medoid less the medoid's mean distance to them: most candidates are
    // ruled out by that one distance.
    let medoid = medoid(view, &group);
    let medoid_mean = mean_to_members(medoid);
    let to_medoid = centres[level].distances_from(view.descriptors, medoid as usize);
    let mut joining: Vec<(f32, u32)> = centres[level]
        .vertices
        .par_iter()
        .zip(&to_medoid)
        .filter_map(|(&c, &from_medoid)| {
            if from_medoid - medoid_mean > COMPLETE_MARGIN * spread {
                return None;
            }
            let mean = mean_to_members(c);
            (mean <= COMPLETE_MARGIN * spread && !bounds[level].plain(view.descriptors, c as usize))
                .then_some((mean, c))
        })
        .collect();
    joining.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let apart = (CHAIN * group.eps).max(group.separation);
    let mut taken = crate::sampling::GrowingGrid::new(apart);
    for m in &group.members {
        taken.insert(m.position);
    }
    let seed = group.members[0].vertex;
    let mut added = Vec::new();
    for (_, c) in joining {
        let p = positions[c as usize];
        if taken.any_closer(p) {
            continue;
        }
        taken.insert(p);
        added.push(Match {
            vertex: c,
            distance: d(c, seed),
            position: p,
            angle: 0.0,
            mirrored: false,
        });
    }
    // A few copies left out complete a group; many more regions as alike as its members are
    // not copies but a continuum its members were spots of (a plane, a long face): then the
    // group stays as its seed's jump made it.
    if added.len() <= group.members.len().div_ceil(COMPLETE_SHARE) {
        group.members.extend(added);
    }
    group
}

/// How much farther than the members are from each other a candidate may be ([`complete`]).
/// At 1 the BGA's group kept 59 of its 60 balls; at 1.25 it holds all 60 (the BGA is a tuning
/// case for this value), and the planted family's key groups are the same at both.
const COMPLETE_MARGIN: f32 = 1.25;

/// A completion adds at most one member per this many the group has ([`complete`]).
const COMPLETE_SHARE: usize = 2;

/// Members a medoid is looked for among (the seed and the best after it): the medoid's cost
/// is this times the group's size.
const MEDOID_CANDIDATES: usize = 256;

/// The member whose region descriptor is nearest the others' (least sum of feature-space
/// distances to every member, at the group's level), among the first [`MEDOID_CANDIDATES`];
/// ties: the earlier member.
fn medoid(view: &View<'_>, group: &Group) -> u32 {
    let d = |a: u32, b: u32| {
        crate::query::squared_distance(&view.descriptors[a as usize], &view.descriptors[b as usize]).sqrt()
    };
    let mut best = (f32::INFINITY, group.members[0].vertex);
    for c in group.members.iter().take(MEDOID_CANDIDATES) {
        let sum: f32 = group.members.iter().map(|m| d(c.vertex, m.vertex)).sum();
        if sum < best.0 {
            best = (sum, c.vertex);
        }
    }
    best.1
}

/// A group queried again from its [`medoid`]: a seed is wherever the spread of seeds put it
/// (the side of a ball, near where the package's long triangles meet), and from there the
/// jump in its sorted distances can come before copies it sees less alike. The medoid is the
/// member most like the others, so their distances from it are the smallest. The new group
/// replaces the old one when it is [`discrete`], larger, and holds nearly all of it (each of
/// at least [`RESEED_KEPT`] of the old members within the old eps of a new member): a larger
/// group of the same copies, not another kind.
fn reseed(scene: &Scene<'_, '_>, group: Group) -> Group {
    let views = scene.views;
    let centre = medoid(&views[group.level as usize], &group);
    if centre == group.members[0].vertex {
        return group;
    }
    let Some(again) = seed_group(scene, centre as usize).and_then(discrete) else {
        return group;
    };
    if again.members.len() <= group.members.len() {
        return group;
    }
    let r2 = group.eps * group.eps;
    let kept = group
        .members
        .iter()
        .filter(|m| {
            again
                .members
                .iter()
                .any(|n| n.position.distance_squared(m.position) < r2)
        })
        .count();
    if (kept as f32) < RESEED_KEPT * group.members.len() as f32 {
        return group;
    }
    again
}

/// See [`reseed`].
pub const RESEED_KEPT: f32 = 0.9;

/// The group a seed's automatic choice makes ([`crate::scales::choose`]: its scale and the
/// regions before its jump), if the jump is clear and the seed is not plain there ([`plain`]);
/// the members are not yet re-centred or aligned (see [`align`]).
fn seed_group(scene: &Scene<'_, '_>, seed: usize) -> Option<Group> {
    seed_groups(scene, &[seed]).pop().flatten()
}

/// [`seed_group`] of each of `seeds`, in their order, their choices made together
/// ([`choose_among_candidates`]: each level's descriptors read once for up to
/// [`crate::query::LANES`] seeds).
fn seed_groups(scene: &Scene<'_, '_>, seeds: &[usize]) -> Vec<Option<Group>> {
    let refs: Vec<&Candidates> = scene.centres.iter().collect();
    choose_among_candidates(scene.positions, scene.views, seeds, &refs)
        .into_iter()
        .zip(seeds)
        .map(|((levels, best), &seed)| group_of_choice(scene, seed, &levels, best))
        .collect()
}

/// The group a seed's choice makes: [`group_of`] its chosen level's ranking.
fn group_of_choice(scene: &Scene<'_, '_>, seed: usize, levels: &[LevelChoice], best: Option<usize>) -> Option<Group> {
    let chosen = &levels[best?];
    let ranking = Ranking {
        level: chosen.level,
        separation: SEPARATION * chosen.eps,
        ranked: &chosen.ranked,
        cut: chosen.cut?,
    };
    group_of(scene, seed, &ranking)
}

/// A seed's regions at one level, best first, and where their distances jump.
struct Ranking<'r> {
    level: usize,
    /// The least distance between two regions' centres (mesh units).
    separation: f32,
    ranked: &'r [(u32, f32)],
    cut: Cut,
}

/// The group a seed's ranking makes: the regions before the jump, if the jump is clear and
/// the seed is not [`plain`] there, less the members on an extended feature.
fn group_of(scene: &Scene<'_, '_>, seed: usize, ranking: &Ranking<'_>) -> Option<Group> {
    let Scene {
        positions,
        views,
        centres,
        bounds,
    } = *scene;
    let (level, cut) = (ranking.level, ranking.cut);
    let view = &views[level];
    if cut.score < CLEAR_JUMP || cut.count == 0 || bounds[level].plain(view.descriptors, seed) {
        return None;
    }
    let member = |v: u32, distance: f32| Match {
        vertex: v,
        distance,
        position: positions[v as usize],
        angle: 0.0,
        mirrored: false,
    };
    // A region whose neighbours EXTENDED_STEP along its frame's bitangent, both ways, would
    // be members too (closer to the seed than the cut's tau) lies on a continuum (an edge, a
    // rim, a ridge: the bitangent runs along it), not on a copy.
    let candidates = &centres[level];
    let like_seed_at = |p: Vec3| {
        let mut nearest = (f32::INFINITY, u32::MAX);
        candidates
            .grid
            .for_each_within(positions, p, EXTENDED_REACH * view.eps, |j, d2| {
                if (d2, j) < nearest {
                    nearest = (d2, j);
                }
            });
        nearest.1 != u32::MAX
            && crate::query::squared_distance(&view.descriptors[nearest.1 as usize], &view.descriptors[seed])
                < cut.tau * cut.tau
    };
    let extended = |v: u32| {
        let (p, b) = (positions[v as usize], view.frames.bitangent[v as usize]);
        let step = EXTENDED_STEP * view.eps * b;
        b != Vec3::ZERO && like_seed_at(p + step) && like_seed_at(p - step)
    };
    if extended(seed as u32) {
        return None;
    }
    let mut members = vec![member(seed as u32, 0.0)];
    members.extend(
        ranking.ranked[..cut.count]
            .iter()
            .filter(|&&(v, _)| !extended(v))
            .map(|&(v, d)| member(v, d)),
    );
    Some(Group {
        eps: view.eps,
        level: level as u32,
        separation: ranking.separation,
        members,
    })
}

/// Members this many eps apart or less (single linkage) may be spots of one instance of a
/// larger feature: the four corners of a square pin's end, each like the others turned a
/// quarter turn ([`as_instances`]).
pub const INSTANCE_LINK: f32 = 3.0;

/// In a group that is already of instances, members this many times its separation apart or
/// less may be spots of one still larger instance: its members lie at least the separation
/// apart, and where the first extent fell short of the feature (a hole in a face, whose rim
/// spots first link in arcs: on a plate with four holes the first pass left four spots a
/// hole, 6.4-11 mesh units apart at a separation of 5.05) they link across it
/// ([`settled_instances`]).
pub const INSTANCE_RELINK: f32 = 2.0;

/// At most this many passes of [`as_instances`] ([`settled_instances`]).
pub const INSTANCE_ROUNDS: usize = 3;

/// [`as_instances`] again while the group is of instances and changes, at most
/// [`INSTANCE_ROUNDS`] passes: each pass's separation is the instances' extent as its members
/// show it, and a feature larger than that (a hole's rim) shows again as several members a
/// copy ([`INSTANCE_RELINK`]).
fn settled_instances(scene: &Scene<'_, '_>, group: Group) -> Group {
    let mut group = as_instances(scene, group);
    for _ in 1..INSTANCE_ROUNDS {
        if !group.of_instances() {
            break;
        }
        let again = as_instances(scene, group.clone());
        if again == group {
            break;
        }
        group = again;
    }
    group
}

/// Spots are taken as one instance's only when the instances stand apart: every member of
/// another instance at least this many times the instances' extent away.
pub const INSTANCE_APART: f32 = 1.5;

/// Members are spots of instances when the instances hold this many members on average or
/// more. A gear's tooth end shows two alike spots, one on each flank (mirror images): the
/// bundled pinion's largest group held 37 of its 40 flank spots, on all 20 tooth ends, 1.85
/// an instance, which 2 passed over.
pub const INSTANCE_SPOTS: f32 = 1.5;

/// Instances are at most one in this many of the regions ranked at their separation
/// ([`crate::query::MAX_SHARE`] at one eps): spaced that far apart, few regions fit between
/// them (the pin header's 80 pin ends are a third of its 243).
pub const INSTANCE_SHARE: usize = 2;

/// The group's members as instances ([`INSTANCE_LINK`]): the members of each (indices), and
/// their extent (the median of their diameters, over those of two members or more), when
/// the members come in instances of [`INSTANCE_SPOTS`] or more on average that stand apart
/// ([`INSTANCE_APART`]); else `None`. Groups hold at most [`crate::scales::MAX_RANKED`] + 1
/// members, so the pairwise passes are bounded.
fn instances(group: &Group) -> Option<(Vec<Vec<usize>>, f32)> {
    let p: Vec<Vec3> = group.members.iter().map(|m| m.position).collect();
    let n = p.len();
    let link = if group.of_instances() {
        (INSTANCE_LINK * group.eps).max(INSTANCE_RELINK * group.separation)
    } else {
        INSTANCE_LINK * group.eps
    };
    let link2 = link * link;
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            if p[i].distance_squared(p[j]) <= link2 {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for i in 0..n {
        let r = root(&mut parent, i);
        by_root.entry(r).or_default().push(i);
    }
    let parts: Vec<Vec<usize>> = by_root.into_values().collect();
    if parts.len() < 2 || (n as f32) < INSTANCE_SPOTS * parts.len() as f32 {
        return None;
    }
    let mut diameters: Vec<f32> = parts
        .iter()
        .filter(|part| part.len() >= 2)
        .map(|part| {
            let mut d2 = 0f32;
            for (k, &a) in part.iter().enumerate() {
                for &b in &part[k + 1..] {
                    d2 = d2.max(p[a].distance_squared(p[b]));
                }
            }
            d2.sqrt()
        })
        .collect();
    diameters.sort_by(f32::total_cmp);
    let extent = diameters[diameters.len() / 2];
    let mut part_of = vec![0usize; n];
    for (k, part) in parts.iter().enumerate() {
        for &i in part {
            part_of[i] = k;
        }
    }
    let apart2 = (INSTANCE_APART * extent).powi(2);
    let stand_apart =
        (0..n).all(|i| (i + 1..n).all(|j| part_of[i] == part_of[j] || p[i].distance_squared(p[j]) >= apart2));
    stand_apart.then_some((parts, extent))
}

/// A group whose members are spots of larger instances ([`instances`]: several alike spots
/// on each, which the separation of one eps keeps apart) queried again from its medoid, at
/// its level and each coarser one, with the instances' extent plus that level's eps as the
/// separation: one member per instance. A level's result counts when it is [`discrete`],
/// smaller than the old group, and has a member within the separation of at least
/// [`RESEED_KEPT`] of the old instances; the one with the most members replaces the group
/// (ties: the finer). A coarser level sees the whole instance, where a spot's triangulation
/// can differ from one copy to the next (the pin header: 37 of its 40 pins at the group's
/// level, all 40 two levels up).
fn as_instances(scene: &Scene<'_, '_>, group: Group) -> Group {
    let Scene {
        positions,
        views,
        centres,
        ..
    } = *scene;
    let Some((parts, extent)) = instances(&group) else {
        return group;
    };
    let seed = medoid(&views[group.level as usize], &group) as usize;
    let at_level = |level: usize| -> Option<Group> {
        let view = &views[level];
        if !view.frames.is_valid(seed) || !view.descriptors[seed][0].is_finite() {
            return None;
        }
        let separation = extent + view.eps;
        let selection = crate::query::Selection {
            threshold: None,
            k: Some(crate::scales::MAX_RANKED),
            separation,
        };
        let ranked = centres[level].ranked_from(positions, view.descriptors, seed, &selection);
        let sorted: Vec<f32> = ranked.iter().map(|&(_, d)| d).collect();
        let ranking = Ranking {
            level,
            separation,
            ranked: &ranked,
            cut: crate::query::gap_cut_within(&sorted, INSTANCE_SHARE)?,
        };
        let again = group_of(scene, seed, &ranking).and_then(discrete)?;
        if again.members.len() >= group.members.len() {
            return None;
        }
        let r2 = separation * separation;
        let covered = parts
            .iter()
            .filter(|part| {
                part.iter().any(|&i| {
                    let p = group.members[i].position;
                    again.members.iter().any(|m| m.position.distance_squared(p) <= r2)
                })
            })
            .count();
        ((covered as f32) >= RESEED_KEPT * parts.len() as f32).then_some(again)
    };
    let found: Vec<Group> = (group.level as usize..views.len()).filter_map(at_level).collect();
    found
        .into_iter()
        .reduce(|best, g| if g.members.len() > best.members.len() { g } else { best })
        .unwrap_or(group)
}

/// Re-centres the members other than the first and aligns them with it, as a query's
/// matches are ([`crate::refine_matches`]).
fn align(
    mesh: &Mesh,
    bvh: &TriangleBvh,
    views: &[View<'_>],
    resolution: usize,
    angle_step: f32,
    group: Group,
) -> Result<Group, DescriptorError> {
    let view = views[group.level as usize];
    let seed = group.members[0].vertex as usize;
    let distances = crate::query::distances(view.descriptors, seed);
    let selected: Vec<(u32, f32)> = group.members[1..].iter().map(|m| (m.vertex, m.distance)).collect();
    let aligned = crate::refine_matches(
        mesh,
        view.frames,
        bvh,
        &distances,
        view.eps,
        resolution,
        seed,
        &selected,
        angle_step,
    )?;
    let mut members = vec![group.members[0]];
    members.extend(aligned);
    Ok(Group { members, ..group })
}

/// A seed whose region descriptor is no longer than [`PLAIN_FACTOR`] times the 20th
/// percentile of the level's lengths (over about 4096 vertices spread through the list) sees
/// what most of the mesh looks like: a flat face, or a flat face's noise. Those regions are
/// alike, and grouping them would make one giant group of background; with the percentile at
/// zero (an exact CAD face) the featureless rule of the query decides
/// ([`crate::scales::featureless`]).
pub fn plain(descriptors: &[crate::zernike::Moments], seed: usize) -> bool {
    featureless(descriptors, seed)
        || length_percentile(descriptors, 0.2).is_some_and(|low| length(&descriptors[seed]) <= PLAIN_FACTOR * low)
}

/// See [`plain`].
pub const PLAIN_FACTOR: f32 = 2.0;

/// A level's lengths [`plain`] compares with, computed once for every seed.
#[derive(Clone, Debug, PartialEq)]
struct PlainBounds {
    /// The median length ([`featureless`]).
    median: Option<f32>,
    /// The 20th percentile.
    low: Option<f32>,
    /// The longest (of the same sample of lengths).
    top: Option<f32>,
}

impl PlainBounds {
    fn of(descriptors: &[crate::zernike::Moments]) -> Self {
        Self {
            median: length_percentile(descriptors, 0.5),
            low: length_percentile(descriptors, 0.2),
            top: length_percentile(descriptors, 1.0),
        }
    }

    /// The bounds without the percentile rule where it calls every sampled length plain
    /// (the longest no more than [`PLAIN_FACTOR`] times the 20th percentile).
    fn telling(&self) -> Self {
        match (self.low, self.top) {
            (Some(low), Some(top)) if top <= PLAIN_FACTOR * low => Self {
                low: None,
                ..self.clone()
            },
            _ => self.clone(),
        }
    }

    /// [`plain`], with the bounds computed once.
    fn plain(&self, descriptors: &[crate::zernike::Moments], seed: usize) -> bool {
        let l = length(&descriptors[seed]);
        self.median.is_some_and(|m| l < FEATURELESS_SHARE * m) || self.low.is_some_and(|low| l <= PLAIN_FACTOR * low)
    }
}

/// Keeps the [`discrete`] part of every candidate group, then takes the groups of instances
/// ([`as_instances`]) first and the rest after them, each tightest first (smallest
/// [`Group::spread`]; ties: the larger, then the lower seed), dropping one whose members are
/// mostly within the eps of members already taken and removing from the others their
/// members taken (within the smaller of the two groups' eps); the groups taken are listed
/// largest first (ties: tighter).
/// Tightest first, because a loose group that reached a few copies past its own kind would
/// otherwise claim them before the copies' own tight group. Groups of instances before the
/// rest, because such a group was checked to reach its copies one member each, while a
/// tighter group at a finer scale may hold a few of the same spots: on the pinion a group
/// of 4 flank spots at the finest scale took one tooth end from the group of all 20.
///
/// Each group is ranked by the spread it inherited, if any, else its own: a candidate that
/// is the same group as one taken but holds its copies and a few more takes its place and its
/// rank ([`widened`]), so that later selections take it as early.
fn select(positions: &[Vec3], views: &[View<'_>], candidates: Vec<Ranked>) -> Vec<Ranked> {
    let rank = |(g, inherited): &Ranked| inherited.unwrap_or_else(|| g.spread());
    let mut candidates: Vec<Ranked> = candidates
        .into_iter()
        .filter_map(|(g, r)| discrete(g).map(|g| (g, r)))
        .collect();
    candidates.sort_by(|a, b| {
        b.0.of_instances()
            .cmp(&a.0.of_instances())
            .then(rank(a).total_cmp(&rank(b)))
            .then(b.0.members.len().cmp(&a.0.members.len()))
            .then(a.0.members[0].vertex.cmp(&b.0.members[0].vertex))
    });
    let mut taken: Vec<Ranked> = Vec::new();
    // A group is the same group seen from another seed, and is dropped, when most of its
    // members (or its seed) lie within the disc (eps) of a member taken. Otherwise only the
    // members within the smaller of the two groups' discs of one taken are removed: a coarse
    // group's disc holds finer features whole, and on the planted r0.3 case a group of two at
    // 6.5 times the keys' eps took two keys from the keys' group. Between two groups of
    // instances ([`as_instances`]) the radius is at least the smaller of their separations:
    // two such groups reach one instance at different spots of it.
    // Each claim: a member's centre, its group's eps and separation (if of instances), and
    // the index of its group in `taken`.
    let mut claimed: Vec<(Vec3, f32, Option<f32>, usize)> = Vec::new();
    // The disc each group taken claims with: its eps, or the wider one of a group it replaced.
    let mut discs: Vec<f32> = Vec::new();
    for (mut g, inherited) in candidates {
        let own = g.of_instances().then_some(g.separation);
        let claims = |m: &Match, strict: bool, by: &(Vec3, f32, Option<f32>, usize)| {
            let &(q, eps, separation, _) = by;
            let disc = if strict { eps.min(g.eps) } else { eps };
            let r = match (separation, own) {
                (Some(a), Some(b)) => a.min(b).max(disc),
                _ => disc,
            };
            positions[m.vertex as usize].distance_squared(q) < r * r
        };
        let is_claimed = |m: &Match, strict: bool| claimed.iter().any(|c| claims(m, strict, c));
        let overlap = g.members.iter().filter(|m| is_claimed(m, false)).count();
        if 2 * overlap > g.members.len() {
            if let Some(t) = widened(views, &taken, &discs, &g) {
                let (a, a_rank) = (&taken[t].0, rank(&taken[t]));
                // The same copies and a few more: `g` takes that group's place, less the
                // members other groups hold.
                let others: Vec<_> = claimed.iter().filter(|c| c.3 != t).copied().collect();
                let seed_held = others.iter().any(|c| claims(&g.members[0], false, c));
                g.members.retain(|m| !others.iter().any(|c| claims(m, true, c)));
                if !seed_held && g.members.len() > a.members.len() {
                    // The claims keep the wider disc of the two, so that candidates which
                    // were the same group as the one replaced still are.
                    let (eps, separation) = (g.eps.max(discs[t]), own);
                    discs[t] = eps;
                    claimed.retain(|c| c.3 != t);
                    claimed.extend(
                        g.members
                            .iter()
                            .map(|m| (positions[m.vertex as usize], eps, separation, t)),
                    );
                    taken[t] = (g, Some(a_rank));
                }
            }
            continue;
        }
        if overlap > 0 {
            if is_claimed(&g.members[0], false) {
                continue; // its seed belongs to another group: the alignment would be to it
            }
            g.members.retain(|m| !is_claimed(m, true));
        }
        if g.members.len() < 2 {
            continue;
        }
        let (eps, separation, t) = (g.eps, own, taken.len());
        discs.push(eps);
        claimed.extend(
            g.members
                .iter()
                .map(|m| (positions[m.vertex as usize], eps, separation, t)),
        );
        taken.push((g, inherited));
    }
    taken.sort_by(|a, b| {
        b.0.members
            .len()
            .cmp(&a.0.members.len())
            .then(a.0.spread().total_cmp(&b.0.spread()))
    });
    taken
}

/// The group taken that candidate `g`, "the same group" as groups taken ([`select`]), widens:
/// the one group of the same kind (of instances or not), at a coarser scale, that `g` holds
/// nearly all of (each of at least [`RESEED_KEPT`] of its members within the disc of its
/// claims, `discs`: its eps, or the wider one of a group it replaced), if `g` is larger by
/// at most one member per [`COMPLETE_SHARE`] it has, as [`reseed`] and [`complete`] widen a
/// group, and that group is not [`other_spots`] of a larger one. When `g` holds several, the
/// one whose members its own are most like (at that group's scale, in its spread) is the one:
/// a coarse group's discs may hold the copies of another kind. The tighter group is taken
/// first, and at the coarsest scales every distance is small: there a copy near the part's
/// rim, whose region reaches the rim, is missing, while a candidate at a finer scale holds it
/// too (the planted keys at 100-400 vertices per feature, docs/repeats.md).
fn widened(views: &[View<'_>], taken: &[Ranked], discs: &[f32], g: &Group) -> Option<usize> {
    let holds = |t: usize| {
        let a = &taken[t].0;
        let r2 = discs[t] * discs[t];
        let held = a
            .members
            .iter()
            .filter(|m| g.members.iter().any(|o| o.position.distance_squared(m.position) < r2))
            .count();
        (held as f32) >= RESEED_KEPT * a.members.len() as f32
    };
    // How unlike `a`'s members `g`'s are, at `a`'s scale, in `a`'s own spread.
    let unlike = |a: &Group| {
        let view = &views[a.level as usize];
        let d = |u: u32, v: u32| {
            crate::query::squared_distance(&view.descriptors[u as usize], &view.descriptors[v as usize]).sqrt()
        };
        let n = a.members.len() as f32;
        let mean = |c: u32| a.members.iter().map(|m| d(c, m.vertex)).sum::<f32>() / n;
        let spread = a
            .members
            .iter()
            .map(|m| mean(m.vertex))
            .fold(f32::MIN_POSITIVE, f32::max);
        g.members.iter().map(|m| mean(m.vertex)).sum::<f32>() / (g.members.len() as f32 * spread)
    };
    let held: Vec<usize> = (0..taken.len())
        .filter(|&t| {
            let a = &taken[t].0;
            a.level > g.level && a.of_instances() == g.of_instances() && holds(t)
        })
        .collect();
    let t = match held[..] {
        [] => return None,
        [t] => t,
        _ => {
            held.iter()
                .map(|&t| (unlike(&taken[t].0), t))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))?
                .1
        }
    };
    let (n, more) = (taken[t].0.members.len(), g.members.len());
    // A group on other spots of a larger group's copies is left out later
    // ([`other_spots`]): widened, it would stay beside that group as a second one.
    let groups: Vec<&Group> = taken.iter().map(|(a, _)| a).collect();
    (more > n && more <= n + n.div_ceil(COMPLETE_SHARE) && !other_spots(t, &groups)).then_some(t)
}

/// Members within this many eps of another member lie on one extended feature (an edge, a
/// ridge, a cylinder), which matches itself all along its length one disc apart.
pub const CHAIN: f32 = 1.5;

/// How far along its frame's bitangent (the direction along an edge or a ridge; the normals
/// vary most across it) a seed's region and its members look for themselves, in eps: a
/// region whose neighbours this far on both sides would be members too lies on a continuum.
/// On the planted family the rim of the fixture's top face made groups of 153 and 194
/// members 1.5-2.5 eps apart (past the [`CHAIN`] rule), which this removes (docs/repeats.md).
pub const EXTENDED_STEP: f32 = 1.0;

/// The region looked at is the candidate nearest the point within this many eps.
pub const EXTENDED_REACH: f32 = 0.5;

/// The group without its members on an extended feature (within [`CHAIN`] eps of another
/// member); none when its seed is on one, or fewer than two members are left. Repeated
/// features are discrete copies; a long edge would otherwise be the largest group of a CAD
/// part, and the background of a noisy scan with it.
fn discrete(mut g: Group) -> Option<Group> {
    let r2 = (CHAIN * g.eps) * (CHAIN * g.eps);
    let chained: Vec<bool> = g
        .members
        .iter()
        .enumerate()
        .map(|(i, m)| {
            g.members
                .iter()
                .enumerate()
                .any(|(j, o)| j != i && m.position.distance_squared(o.position) < r2)
        })
        .collect();
    if chained[0] {
        return None;
    }
    let mut keep = chained.iter().map(|&c| !c);
    g.members.retain(|_| keep.next().expect("a flag per member"));
    (g.members.len() >= 2).then_some(g)
}

/// A per-vertex field: 1 + the group's index for vertices within 2 of its eps of a member's
/// centre (the region a region descriptor sums up; the first group that claims a vertex keeps
/// it), 0 outside every group.
pub fn group_field(positions: &[Vec3], groups: &[Group]) -> Vec<f32> {
    let mut field = vec![0f32; positions.len()];
    for (g, group) in groups.iter().enumerate() {
        let radius = (SUPPORT * group.eps).max(group.separation);
        let grid = crate::sampling::PointGrid::new(positions, radius);
        for m in &group.members {
            grid.for_each_within(positions, m.position, radius, |v, _| {
                if field[v as usize] == 0.0 {
                    field[v as usize] = (g + 1) as f32;
                }
            });
        }
    }
    field
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::{Group, PlainBounds, plain, select};
    use crate::Match;

    /// [`select`] of groups that no wider candidate replaces (so no feature space is read).
    fn select_groups(positions: &[Vec3], candidates: Vec<Group>) -> Vec<Group> {
        let ranked = candidates.into_iter().map(|g| (g, None)).collect();
        select(positions, &[], ranked).into_iter().map(|(g, _)| g).collect()
    }

    /// The bounds computed once per level give every seed the same answer as [`plain`].
    #[test]
    fn plain_bounds_answer_as_plain_does() {
        let mut rng = crate::fixture::Rng::new(5);
        // Lengths spread over three orders of magnitude, a few featureless, one invalid.
        let mut descriptors: Vec<crate::zernike::Moments> = (0..5000)
            .map(|_| {
                let scale = 10f32.powf(rng.range(-3.0, 0.0));
                std::array::from_fn(|_| scale * rng.range(-1.0, 1.0))
            })
            .collect();
        descriptors[7] = [0.0; crate::zernike::MOMENTS];
        descriptors[8] = [f32::NAN; crate::zernike::MOMENTS];
        let bounds = PlainBounds::of(&descriptors);
        let (mut yes, mut no) = (0, 0);
        for v in 0..descriptors.len() {
            let p = plain(&descriptors, v);
            assert_eq!(bounds.plain(&descriptors, v), p, "vertex {v}");
            if p { yes += 1 } else { no += 1 }
        }
        assert!(yes > 100 && no > 100, "both answers occur: {yes} plain, {no} not");
    }

    /// Where every length is within twice the 20th percentile (a part whose vertices all sit
    /// on its features) the percentile rule calls every vertex plain and is left out of the
    /// second pass's bounds; where lengths spread, the bounds stay as they are.
    #[test]
    fn the_percentile_rule_is_left_out_only_where_it_calls_every_vertex_plain() {
        let mut rng = crate::fixture::Rng::new(9);
        let alike: Vec<crate::zernike::Moments> = (0..3000)
            .map(|_| std::array::from_fn(|_| rng.range(0.9, 1.1)))
            .collect();
        let bounds = PlainBounds::of(&alike);
        assert!(
            (0..alike.len()).all(|v| bounds.plain(&alike, v)),
            "every vertex plain with the rule"
        );
        let telling = bounds.telling();
        assert_eq!(telling.low, None);
        assert_eq!(telling.median, bounds.median, "the featureless rule stays");
        assert!(
            (0..alike.len()).all(|v| !telling.plain(&alike, v)),
            "none plain without it"
        );
        let spread: Vec<crate::zernike::Moments> = (0..3000)
            .map(|_| {
                let scale = 10f32.powf(rng.range(-2.0, 0.0));
                std::array::from_fn(|_| scale * rng.range(0.5, 1.0))
            })
            .collect();
        let bounds = PlainBounds::of(&spread);
        assert_eq!(bounds.telling(), bounds);
    }

    fn group(eps: f32, vertices: &[u32], spread: f32) -> Group {
        Group {
            eps,
            level: 0,
            separation: eps,
            members: vertices
                .iter()
                .enumerate()
                .map(|(i, &v)| Match {
                    vertex: v,
                    distance: if i == 0 { 0.0 } else { spread },
                    position: Vec3::new(v as f32 * 10.0, 0.0, 0.0),
                    angle: 0.0,
                    mirrored: false,
                })
                .collect(),
        }
    }

    #[test]
    fn the_same_group_seen_from_two_seeds_is_taken_once_and_groups_are_listed_largest_first() {
        let positions: Vec<Vec3> = (0..20).map(|i| Vec3::new(i as f32 * 10.0, 0.0, 0.0)).collect();
        let groups = select_groups(
            &positions,
            vec![
                group(1.0, &[3, 0, 6, 9], 0.1), // the pins seen from pin 3
                group(1.0, &[0, 3, 6, 9], 0.1), // the same pins from pin 0
                group(1.0, &[12, 15, 18], 0.2), // another kind
                group(1.0, &[1, 2], 0.05),      // a pair
                group(1.0, &[2, 12], 0.3),      // one member taken: the rest is too few
            ],
        );
        let seeds: Vec<u32> = groups.iter().map(|g| g.members[0].vertex).collect();
        assert_eq!(seeds, vec![0, 12, 1], "{groups:?}");
        assert_eq!(groups[0].members.len(), 4);
    }

    /// Members at `points`, the group's eps 1.
    fn at_points(points: &[Vec3], separation: f32) -> Group {
        Group {
            eps: 1.0,
            level: 0,
            separation,
            members: points
                .iter()
                .enumerate()
                .map(|(i, &p)| Match {
                    vertex: i as u32,
                    distance: 0.1,
                    position: p,
                    angle: 0.0,
                    mirrored: false,
                })
                .collect(),
        }
    }

    #[test]
    fn spots_several_to_a_copy_are_instances_and_one_to_a_copy_are_not() {
        // Four copies 10 eps apart, each with spots at the corners of a square of side 2.
        let square = [(0.0, 0.0), (2.0, 0.0), (0.0, 2.0), (2.0, 2.0)];
        let spots: Vec<Vec3> = (0..4)
            .flat_map(|c| square.map(|(x, y)| Vec3::new(10.0 * c as f32 + x, y, 0.0)))
            .collect();
        let (parts, extent) = super::instances(&at_points(&spots, 1.0)).expect("four instances");
        assert_eq!(
            parts,
            vec![
                vec![0, 1, 2, 3],
                vec![4, 5, 6, 7],
                vec![8, 9, 10, 11],
                vec![12, 13, 14, 15]
            ]
        );
        assert!((extent - 8f32.sqrt()).abs() < 1e-6, "the square's diagonal: {extent}");
        // One member a copy.
        let one: Vec<Vec3> = (0..4).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect();
        assert!(super::instances(&at_points(&one, 1.0)).is_none());
        // Squares 4 eps apart: within 1.5 extents of each other, not standing apart.
        let close: Vec<Vec3> = (0..4)
            .flat_map(|c| square.map(|(x, y)| Vec3::new(5.5 * c as f32 + x, y, 0.0)))
            .collect();
        assert!(super::instances(&at_points(&close, 1.0)).is_none());
    }

    #[test]
    fn groups_of_instances_claim_their_separation_from_each_other_only() {
        // Two groups of instances reach the same four copies at spots 2 apart (their
        // separation 3): the second is the first seen again. A group of one-eps regions 2
        // from the instances' members keeps its members.
        let a: Vec<Vec3> = (0..4).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect();
        let b: Vec<Vec3> = a.iter().map(|p| *p + Vec3::new(2.0, 0.0, 0.0)).collect();
        let c: Vec<Vec3> = a.iter().map(|p| *p + Vec3::new(0.0, 2.0, 0.0)).collect();
        let positions: Vec<Vec3> = a.iter().chain(&b).chain(&c).copied().collect();
        let with = |points: &[Vec3], first: u32, separation: f32, distance: f32| {
            let mut g = at_points(points, separation);
            for (k, m) in g.members.iter_mut().enumerate() {
                m.vertex = first + k as u32;
                m.distance = if k == 0 { 0.0 } else { distance };
            }
            g
        };
        let groups = select_groups(
            &positions,
            vec![with(&a, 0, 3.0, 0.1), with(&b, 4, 3.0, 0.2), with(&c, 8, 1.0, 0.3)],
        );
        let firsts: Vec<u32> = groups.iter().map(|g| g.members[0].vertex).collect();
        assert_eq!(firsts, vec![0, 8], "{groups:?}");
        assert!(groups.iter().all(|g| g.members.len() == 4));
    }

    /// Five copies 10 apart: a tight group at a coarse scale (level 3, eps 4) holds four of
    /// them, a looser candidate at a finer scale (level 1, eps 1) all five at other spots of
    /// them (1.5 off). The finer one takes the coarse one's place (one group, five members,
    /// its scale), and keeps its rank: a third group, tighter than the finer candidate but
    /// looser than the coarse group, whose seed lies in the finer group's disc, is dropped in
    /// a selection after it. At the coarse group's own scale, or larger by more than one
    /// member per two, a candidate replaces nothing.
    #[test]
    fn a_finer_candidate_holding_a_coarse_groups_copies_and_more_takes_its_place_and_rank() {
        let copies: Vec<Vec3> = (0..5).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect();
        let off: Vec<Vec3> = copies.iter().map(|p| *p + Vec3::new(0.0, 1.5, 0.0)).collect();
        let beside = Vec3::new(0.0, 2.0, 0.0);
        // Six copies' spots 3 off, for a still finer candidate.
        let finest: Vec<Vec3> = (0..6).map(|c| Vec3::new(10.0 * c as f32, 3.0, 0.0)).collect();
        let positions: Vec<Vec3> = copies
            .iter()
            .chain(&off)
            .chain([&beside])
            .chain(&finest)
            .copied()
            .collect();
        let make = |points: &[Vec3], first: u32, eps: f32, level: u32, distance: f32| {
            let mut g = at_points(points, eps);
            g.eps = eps;
            g.level = level;
            for (k, m) in g.members.iter_mut().enumerate() {
                m.vertex = first + k as u32;
                m.distance = if k == 0 { 0.0 } else { distance };
            }
            g
        };
        let coarse = make(&copies[..4], 0, 4.0, 3, 0.01);
        let finer = make(&off, 5, 1.0, 1, 0.05);
        let members = |groups: &[(Group, Option<f32>)]| -> Vec<(u32, Vec<u32>)> {
            groups
                .iter()
                .map(|(g, _)| (g.level, g.members.iter().map(|m| m.vertex).collect()))
                .collect()
        };
        let ranked = |gs: Vec<Group>| gs.into_iter().map(|g| (g, None)).collect::<Vec<_>>();
        let first = select(&positions, &[], ranked(vec![finer.clone(), coarse.clone()]));
        assert_eq!(members(&first), vec![(1, vec![5, 6, 7, 8, 9])]);
        // A candidate at a still finer scale whose spots lie 1.5 from the finer group's
        // (beyond its eps, within the coarse group's disc its claims kept) widens it again.
        let six = make(&finest, 11, 0.5, 0, 0.08);
        let wider = select(&positions, &[], ranked(vec![finer.clone(), coarse.clone(), six]));
        assert_eq!(members(&wider), vec![(0, (11..17).collect())]);
        // The finer group's disc (1) holds the third group's seed (0.5 from its first member):
        // taken after it, the third is the same group; taken before it, it would stay.
        let mut third = make(&[beside, copies[4] + Vec3::new(0.0, -3.0, 0.0)], 10, 1.0, 1, 0.03);
        third.members[1].vertex = 4;
        let mut again = first.clone();
        again.push((third, None));
        assert_eq!(members(&select(&positions, &[], again)), vec![(1, vec![5, 6, 7, 8, 9])]);
        // At the coarse group's scale the candidate is left to the completion.
        let mut same_scale = finer.clone();
        same_scale.level = 3;
        same_scale.eps = 4.0;
        let kept = select(&positions, &[], ranked(vec![same_scale, coarse.clone()]));
        assert_eq!(members(&kept), vec![(3, vec![0, 1, 2, 3])]);
        // Seven copies, a coarse group of four and a finer candidate of all seven (the same
        // group: four of its seven members are the coarse group's): three new members for
        // four, more than one per two, and the coarse group stays.
        let copies: Vec<Vec3> = (0..7).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect();
        let off: Vec<Vec3> = copies.iter().map(|p| *p + Vec3::new(0.0, 1.5, 0.0)).collect();
        let positions: Vec<Vec3> = copies.iter().chain(&off).copied().collect();
        let four = make(&copies[..4], 0, 4.0, 3, 0.01);
        let seven = make(&off, 7, 1.0, 1, 0.05);
        let kept = select(&positions, &[], ranked(vec![seven, four]));
        assert_eq!(members(&kept), vec![(3, vec![0, 1, 2, 3])]);
    }

    #[test]
    fn a_group_of_instances_is_taken_before_a_tighter_group_on_one_of_its_spots() {
        // Four instances one member each (separation 3, looser), and a tight pair at a finer
        // scale (eps 0.25) whose second member is the instances' third: the instances keep
        // all four, and the pair, left with one member, is dropped.
        let mut positions: Vec<Vec3> = (0..4).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect();
        positions.push(Vec3::new(5.0, 5.0, 0.0));
        let instances = at_points(&positions[..4], 3.0);
        let mut pair = at_points(&[positions[4], positions[2]], 0.25);
        pair.eps = 0.25;
        pair.members[0].vertex = 4;
        pair.members[1].vertex = 2;
        for m in &mut pair.members {
            m.distance = 0.01;
        }
        assert!(pair.spread() < instances.spread() && instances.of_instances() && !pair.of_instances());
        let groups = select_groups(&positions, vec![pair, instances]);
        let members: Vec<Vec<u32>> = groups
            .iter()
            .map(|g| g.members.iter().map(|m| m.vertex).collect())
            .collect();
        assert_eq!(members, vec![vec![0, 1, 2, 3]]);
    }

    #[test]
    fn spots_of_instances_larger_than_their_first_extent_link_again() {
        // A group of instances (separation 4) with four members around each of four holes,
        // at the hole's rim (radius 4, neighbours 5.66 apart): farther apart than 3 eps, within
        // twice the separation. They are instances again, of the holes' diameter.
        let rim = [(4.0, 0.0), (0.0, 4.0), (-4.0, 0.0), (0.0, -4.0)];
        let spots: Vec<Vec3> = (0..4)
            .flat_map(|c| rim.map(|(x, y)| Vec3::new(40.0 * c as f32 + x, y, 0.0)))
            .collect();
        let (parts, extent) = super::instances(&at_points(&spots, 4.0)).expect("the four holes");
        assert_eq!(parts.len(), 4);
        assert!(parts.iter().all(|p| p.len() == 4), "{parts:?}");
        assert!((extent - 8.0).abs() < 1e-5, "the hole's diameter: {extent}");
        // The same members in a group that is not of instances link within 3 eps only.
        assert!(super::instances(&at_points(&spots, 1.0)).is_none());
    }

    #[test]
    fn other_spots_of_the_copies_a_larger_group_holds_are_left_out() {
        // Four instances (separation 3), a group of spots 2 from three of them, and a group
        // with one member 4 away: the first is the instances' other spots, the second is not.
        let instances = at_points(
            &(0..4).map(|c| Vec3::new(10.0 * c as f32, 0.0, 0.0)).collect::<Vec<_>>(),
            3.0,
        );
        let near = at_points(
            &(0..3)
                .map(|c| Vec3::new(10.0 * c as f32 + 2.0, 0.0, 0.0))
                .collect::<Vec<_>>(),
            1.0,
        );
        let mut apart = near.clone();
        apart.members[2].position.y = 4.0;
        let groups = [instances.clone(), near.clone(), apart.clone()];
        assert!(super::other_spots(1, &groups));
        assert!(!super::other_spots(2, &groups));
        assert!(!super::other_spots(0, &groups));
        // More members than the instances, three on each of the four copies: other spots too;
        // with one copy left without a member, not (it may be another feature beside them).
        let around = |copies: usize| {
            at_points(
                &(0..copies)
                    .flat_map(|c| (0..3).map(move |k| Vec3::new(10.0 * c as f32 + k as f32 - 1.0, 1.0, 0.0)))
                    .collect::<Vec<_>>(),
                1.0,
            )
        };
        assert!(super::other_spots(1, &[instances.clone(), around(4)]));
        assert!(!super::other_spots(1, &[instances.clone(), around(3)]));
        // Without instances: a pair at eps 0.5 whose members lie 0.9 from two of the larger
        // group's (within twice the smaller eps) is other spots of its copies; moved 1.1 away
        // it is not, and neither is the larger group; of two as large, the later one is.
        let copies = at_points(&[Vec3::ZERO, Vec3::new(10.0, 0.0, 0.0), Vec3::new(20.0, 0.0, 0.0)], 1.0);
        let mut pair = at_points(&[Vec3::new(0.9, 0.0, 0.0), Vec3::new(10.0, 0.9, 0.0)], 0.5);
        pair.eps = 0.5;
        let mut off = pair.clone();
        off.members[1].position.y = 1.1;
        let mut two = copies.clone();
        two.members.pop();
        let groups = [copies.clone(), pair];
        assert!(super::other_spots(1, &groups) && !super::other_spots(0, &groups));
        assert!(!super::other_spots(1, &[copies, off]));
        let pairs = [two, groups[1].clone()];
        assert!(super::other_spots(1, &pairs) && !super::other_spots(0, &pairs));
    }

    #[test]
    fn members_along_an_extended_feature_are_not_repeats() {
        // Members 1.2 eps apart along a line (an edge matching itself), and two copies far
        // away: the chained members go, the copies stay; a seed on the line makes no group.
        let mut positions: Vec<Vec3> = (0..10).map(|i| Vec3::new(i as f32 * 1.2, 0.0, 0.0)).collect();
        positions.extend([
            Vec3::new(50.0, 0.0, 0.0),
            Vec3::new(90.0, 0.0, 0.0),
            Vec3::new(130.0, 0.0, 0.0),
        ]);
        let at = |vertices: &[u32]| Group {
            eps: 1.0,
            level: 0,
            separation: 1.0,
            members: vertices
                .iter()
                .map(|&v| Match {
                    vertex: v,
                    distance: 0.1,
                    position: positions[v as usize],
                    angle: 0.0,
                    mirrored: false,
                })
                .collect(),
        };
        let groups = select_groups(&positions, vec![at(&[10, 1, 2, 3, 4, 11, 12])]);
        let kept: Vec<u32> = groups[0].members.iter().map(|m| m.vertex).collect();
        assert_eq!(kept, vec![10, 11, 12]);
        assert!(
            select_groups(&positions, vec![at(&[5, 6, 7, 11, 12])]).is_empty(),
            "a seed on the line"
        );
    }
}
