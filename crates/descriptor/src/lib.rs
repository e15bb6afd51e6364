//! The SAMPLE descriptor as plain library code: local frames, BVH heightmaps, Zernike
//! moments, region blur and similarity queries (paper sections 3, 4.1, 4.2 and the rotation
//! angle of 4.3). The engine's nodes wrap these functions; benchmarks call them directly.
//!
//! Architecture invariant: no IO and no engine types here. Every per-vertex loop runs on
//! rayon, and every result is the same whatever the thread count: work is split in fixed-size
//! pieces and each value is reduced in a fixed order.
//!
//! The pipeline, for a mesh and [`DescriptorParams`]:
//! [`frames::compute_frames`] -> [`bvh::TriangleBvh::build`] -> [`moments`] (heightmaps in
//! chunks, each projected on the [`zernike::Basis`] and dropped, so that a 1M-vertex mesh never
//! holds all its heightmaps) -> [`blur::region_blur`] -> optional [`blur::standardize`] ->
//! [`query`].

// Numeric kernels index several arrays in step; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod blur;
pub mod bvh;
pub mod fixture;
pub mod frames;
pub mod heightmap;
pub mod knn;
pub mod lod;
pub mod query;
pub mod receivers;
pub mod repeats;
pub mod retrieval;
pub mod sampling;
pub mod scales;
pub mod zernike;

use glam::Vec3;
use rayon::prelude::*;
use sample_mesh::Mesh;

use crate::bvh::TriangleBvh;
use crate::frames::Frames;
use crate::heightmap::{Grid, LocalFrame};
use crate::zernike::{Basis, Moments};

/// The descriptor's radius eps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Radius {
    /// A fraction of the bounding-box diagonal (the paper: 0.025).
    Relative(f32),
    /// A length in the mesh's units.
    Absolute(f32),
}

impl Default for Radius {
    fn default() -> Self {
        Radius::Relative(0.025)
    }
}

/// Why the descriptor cannot be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DescriptorError {
    /// eps came out zero, negative or not finite (an empty or single-point mesh, a bad value).
    #[error("the descriptor radius eps = {0} is not a positive length")]
    BadRadius(f32),
    /// The grid resolution is outside what makes sense.
    #[error("heightmap resolution {0} is outside 4..=128")]
    BadResolution(usize),
    /// A query vertex does not exist.
    #[error("vertex {vertex} does not exist (the mesh has {count} vertices)")]
    NoSuchVertex {
        /// The vertex asked for.
        vertex: usize,
        /// How many there are.
        count: usize,
    },
    /// A query vertex has no descriptor (isolated, or all its faces degenerate).
    #[error("vertex {0} has no descriptor: it has no normal (isolated, or only degenerate faces around it)")]
    NoDescriptor(usize),
    /// The caller's progress callback asked to stop.
    #[error("cancelled")]
    Cancelled,
}

impl Radius {
    /// eps in the mesh's units.
    pub fn resolve(self, diagonal: f32) -> Result<f32, DescriptorError> {
        let eps = match self {
            Radius::Relative(f) => f * diagonal,
            Radius::Absolute(r) => r,
        };
        if eps.is_finite() && eps > 0.0 {
            Ok(eps)
        } else {
            Err(DescriptorError::BadRadius(eps))
        }
    }
}

/// Parameters of the heightmap and moment stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DescriptorParams {
    /// The disc radius eps.
    pub radius: Radius,
    /// Cells per side of the heightmap grid (the paper: 16).
    pub resolution: usize,
    /// Keep the sign of the real m = 0 moments (a bump and the same dent then differ).
    pub signed_m0: bool,
}

impl Default for DescriptorParams {
    fn default() -> Self {
        Self {
            radius: Radius::default(),
            resolution: 16,
            signed_m0: false,
        }
    }
}

/// Heightmap cells per chunk in [`moments`]: bounds memory (cells x 4 bytes, 16 MiB) and the
/// time between two progress reports (and cancellation checks), whatever the resolution.
pub const CHUNK_CELLS: usize = 16 * 1024 * 256;

/// Vertices per chunk at a resolution: 16k at the default 16 x 16, fewer for finer grids.
pub fn chunk_vertices(resolution: usize) -> usize {
    (CHUNK_CELLS / (resolution * resolution).max(1)).max(64)
}

/// Per-vertex Zernike moments, with the eps they were computed at.
#[derive(Clone, Debug, PartialEq)]
pub struct VertexMoments {
    /// The radius in mesh units.
    pub eps: f32,
    /// One descriptor per vertex (magnitudes, or signed m = 0 values).
    pub values: Vec<Moments>,
    /// Whether each vertex had a frame (the others are left out of the blur).
    pub valid: Vec<bool>,
}

/// Seconds spent in each part of [`moments`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MomentTimings {
    /// Casting the heightmaps.
    pub heightmap_secs: f64,
    /// Projecting them on the Zernike basis.
    pub zernike_secs: f64,
}

/// Heightmaps and their moments for every vertex, chunk by chunk: only [`chunk_vertices`]
/// heightmaps are alive at a time.
pub fn moments(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    params: &DescriptorParams,
) -> Result<VertexMoments, DescriptorError> {
    moments_timed(mesh, frames, bvh, params).map(|(m, _)| m)
}

/// [`moments`], with the time spent in each part.
pub fn moments_timed(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    params: &DescriptorParams,
) -> Result<(VertexMoments, MomentTimings), DescriptorError> {
    moments_with_progress(mesh, frames, bvh, params, &mut |_| true)
}

/// [`moments_timed`], calling `progress` with the fraction done after each chunk of
/// [`chunk_vertices`]; when it returns false the work stops with [`DescriptorError::Cancelled`].
pub fn moments_with_progress(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    params: &DescriptorParams,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Result<(VertexMoments, MomentTimings), DescriptorError> {
    if !(4..=128).contains(&params.resolution) {
        return Err(DescriptorError::BadResolution(params.resolution));
    }
    let eps = params.radius.resolve(mesh.diagonal())?;
    let grid = Grid::new(params.resolution);
    let basis = Basis::new(&grid);
    let n = mesh.vertex_count();
    let mut values = Vec::with_capacity(n);
    let mut timings = MomentTimings::default();
    let chunk = chunk_vertices(params.resolution);
    for start in (0..n).step_by(chunk) {
        let range = start..(start + chunk).min(n);
        let t = std::time::Instant::now();
        let hm = heightmap::heightmaps(bvh, &grid, frames, mesh.positions(), eps, range.clone(), true);
        timings.heightmap_secs += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        values.extend(basis.project(&hm, params.signed_m0));
        timings.zernike_secs += t.elapsed().as_secs_f64();
        if !progress(range.end as f32 / n as f32) {
            return Err(DescriptorError::Cancelled);
        }
    }
    let valid = (0..n).map(|v| frames.is_valid(v)).collect();
    Ok((VertexMoments { eps, values, valid }, timings))
}

/// The full-grid heightmap of one vertex (cells outside the disc included, for re-sampling).
pub fn vertex_heightmap(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    grid: &Grid,
    eps: f32,
    v: usize,
) -> Option<Vec<f32>> {
    let frame = LocalFrame::of_vertex(frames, mesh.positions(), v, eps)?;
    let mut hm = vec![heightmap::MISS_HEIGHT; grid.cells()];
    heightmap::heightmap(bvh, grid, &frame, false, &mut hm);
    Some(hm)
}

/// Matches are re-centred within this fraction of eps (see [`run_query`]).
pub const CENTRE_SEARCH_RADIUS: f32 = 0.25;
/// At most this many nearby vertices are tried as a match's centre.
pub const MAX_CENTRE_CANDIDATES: usize = 12;

/// A similarity query: which vertex, which matches, and how alignment is searched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryParams {
    /// The exemplar's centre vertex.
    pub vertex: usize,
    /// Threshold, count and separation.
    pub selection: query::Selection,
    /// Rotation step for alpha, radians (default 1 degree).
    pub angle_step: f32,
}

/// One match of a query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// The match's centre vertex.
    pub vertex: u32,
    /// Its distance in feature space.
    pub distance: f32,
    /// Its position.
    pub position: Vec3,
    /// Rotation about the normal aligning it with the query (see [`query`]'s convention).
    pub angle: f32,
    /// Whether it is the query's mirror image.
    pub mirrored: bool,
}

/// The result of a query: the distance field and the matches, best first.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryResult {
    /// Distance in feature space from the query to every vertex.
    pub distances: Vec<f32>,
    /// The matches, sorted by distance.
    pub matches: Vec<Match>,
}

/// Distances, selection, and alpha for every match (heightmaps cast afresh for just the
/// query and the vertices around its matches).
///
/// Each selected match is re-centred: among the vertices within [`CENTRE_SEARCH_RADIUS`] eps
/// of it, the one whose heightmap aligns best with the query's becomes the match (the blurred
/// descriptor finds the region, the heightmap finds its centre). Its distance is its own;
/// matches are then sorted by distance again.
#[allow(clippy::too_many_arguments)]
pub fn run_query(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    descriptors: &[Moments],
    eps: f32,
    resolution: usize,
    q: &QueryParams,
) -> Result<QueryResult, DescriptorError> {
    let n = mesh.vertex_count();
    if q.vertex >= n {
        return Err(DescriptorError::NoSuchVertex {
            vertex: q.vertex,
            count: n,
        });
    }
    if !frames.is_valid(q.vertex) || !descriptors[q.vertex][0].is_finite() {
        return Err(DescriptorError::NoDescriptor(q.vertex));
    }
    let distances = query::distances(descriptors, q.vertex);
    let selected = query::select(mesh.positions(), &distances, q.vertex, &q.selection, None);
    let matches = refine_matches(
        mesh,
        frames,
        bvh,
        &distances,
        eps,
        resolution,
        q.vertex,
        &selected,
        q.angle_step,
    )?;
    Ok(QueryResult { distances, matches })
}

/// Re-centres and aligns selected matches (see [`run_query`]), sorted by distance.
#[allow(clippy::too_many_arguments)]
pub fn refine_matches(
    mesh: &Mesh,
    frames: &Frames,
    bvh: &TriangleBvh,
    distances: &[f32],
    eps: f32,
    resolution: usize,
    vertex: usize,
    selected: &[(u32, f32)],
    angle_step: f32,
) -> Result<Vec<Match>, DescriptorError> {
    let grid = Grid::new(resolution);
    let query_hm =
        vertex_heightmap(mesh, frames, bvh, &grid, eps, vertex).ok_or(DescriptorError::NoDescriptor(vertex))?;
    let positions = mesh.positions();
    let radius2 = (CENTRE_SEARCH_RADIUS * eps).powi(2);
    let aligner = query::Aligner::new(&grid);
    let cells = grid.cells();
    let mut matches = selected
        .par_iter()
        .map(|&(v, distance)| {
            // The feature-space neighbour can sit a vertex or two off its region's centre;
            // the vertex nearby whose heightmap aligns best with the query's is the centre.
            // Nearby vertices come from the triangles the BVH finds around the match (no scan
            // of the whole mesh); a vertex none of whose triangles is in the BVH has no frame.
            let p = positions[v as usize];
            let r = Vec3::splat(CENTRE_SEARCH_RADIUS * eps);
            let mut around = Vec::new();
            bvh.for_each_overlapping(p - r, p + r, |t| {
                around.extend(mesh.triangles()[bvh.mesh_face(t) as usize]);
            });
            around.sort_unstable();
            around.dedup();
            let mut near: Vec<(f32, u32)> = around
                .into_iter()
                .map(|i| (positions[i as usize].distance_squared(p), i))
                .filter(|&(d2, i)| d2 <= radius2 && frames.is_valid(i as usize))
                .collect();
            near.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            near.truncate(MAX_CENTRE_CANDIDATES);
            let near: Vec<usize> = near.into_iter().map(|(_, i)| i as usize).collect();
            // Their full-grid heightmaps in one batched call (they are close together, so they
            // share BVH queries): the same bits as one vertex at a time.
            let all = heightmap::heightmaps_of(bvh, &grid, frames, positions, eps, &near, false);
            let heightmaps: Vec<&[f32]> = all.chunks_exact(cells).collect();
            match aligner.refined(&query_hm, &heightmaps, angle_step) {
                Some((k, a)) => {
                    let centre = near[k] as u32;
                    Match {
                        vertex: centre,
                        distance: distances[centre as usize],
                        position: positions[centre as usize],
                        angle: a.angle,
                        mirrored: a.mirrored,
                    }
                }
                None => Match {
                    vertex: v,
                    distance,
                    position: p,
                    angle: 0.0,
                    mirrored: false,
                },
            }
        })
        .collect::<Vec<_>>();
    matches.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.vertex.cmp(&b.vertex)));
    Ok(matches)
}

/// What a user may still fix in an automatic query; everything left `None` is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overrides {
    /// Keep the matches closer than this (instead of the jump's tau).
    pub threshold: Option<f32>,
    /// Keep this many matches (instead of the jump's count).
    pub k: Option<usize>,
    /// Separation in eps (instead of [`scales::SEPARATION`]).
    pub separation: Option<f32>,
}

/// The result of an automatic query.
#[derive(Clone, Debug, PartialEq)]
pub struct AutoResult {
    /// The level chosen.
    pub level: usize,
    /// Its eps, in mesh units.
    pub eps: f32,
    /// The threshold the matches were cut at (the jump's, or the override).
    pub tau: f32,
    /// The jump's score at every level looked at: (eps, score), NaN where there was no jump.
    pub scores: Vec<(f32, f32)>,
    /// The distance field at the chosen level and the matches.
    pub result: QueryResult,
}

/// A query's scale chosen ([`scales::choose`]): everything [`run_auto_query`] computes
/// before the overrides, a function of the feature space and the query vertex alone (so a
/// re-run that changes only the overrides may reuse it).
#[derive(Clone, Debug)]
pub struct ScaleChoice {
    /// The level chosen, with its distance field and ranking.
    pub chosen: scales::LevelChoice,
    /// The jump's score at every level looked at: (eps, score), NaN where there was no jump.
    pub scores: Vec<(f32, f32)>,
}

/// The first step of [`run_auto_query`]: the query's scale.
pub fn choose_scale(mesh: &Mesh, views: &[scales::View<'_>], vertex: usize) -> Result<ScaleChoice, DescriptorError> {
    let n = mesh.vertex_count();
    if vertex >= n {
        return Err(DescriptorError::NoSuchVertex { vertex, count: n });
    }
    let (levels, best) = scales::choose(mesh.positions(), views, vertex);
    let pick = best
        .or((!levels.is_empty()).then_some(0))
        .ok_or(DescriptorError::NoDescriptor(vertex))?;
    let scores = levels
        .iter()
        .map(|l| (l.eps, l.cut.map_or(f32::NAN, |c| c.score)))
        .collect();
    let chosen = levels.into_iter().nth(pick).expect("an index into levels");
    Ok(ScaleChoice { chosen, scores })
}

/// The second step of [`run_auto_query`]: the matches at the chosen scale, cut by the jump
/// or by the overrides, re-centred and aligned; with the tau they were cut at.
#[allow(clippy::too_many_arguments)]
pub fn choose_matches(
    mesh: &Mesh,
    bvh: &TriangleBvh,
    views: &[scales::View<'_>],
    resolution: usize,
    vertex: usize,
    choice: &ScaleChoice,
    overrides: &Overrides,
    angle_step: f32,
) -> Result<(Vec<Match>, f32), DescriptorError> {
    let chosen = &choice.chosen;
    let view = views[chosen.level];
    let (selected, tau) = if *overrides == Overrides::default() {
        let tau = chosen.cut.map_or(f32::INFINITY, |c| c.tau);
        let count = chosen.cut.map_or(chosen.ranked.len(), |c| c.count);
        (chosen.ranked[..count].to_vec(), tau)
    } else {
        let tau = match (overrides.threshold, overrides.k) {
            (Some(t), _) => t,
            (None, Some(_)) => f32::INFINITY,
            (None, None) => chosen.cut.map_or(f32::INFINITY, |c| c.tau),
        };
        let selection = query::Selection {
            threshold: Some(tau),
            k: overrides.k,
            separation: overrides.separation.unwrap_or(scales::SEPARATION) * view.eps,
        };
        (
            query::select(
                mesh.positions(),
                &chosen.distances,
                vertex,
                &selection,
                Some(view.vertex_grid(mesh.positions())),
            ),
            tau,
        )
    };
    let matches = refine_matches(
        mesh,
        view.frames,
        bvh,
        &chosen.distances,
        view.eps,
        resolution,
        vertex,
        &selected,
        angle_step,
    )?;
    Ok((matches, tau))
}

/// A query over the levels of a feature space with its scale, separation and number of
/// matches chosen ([`choose_scale`], then [`choose_matches`]), re-centred and aligned as in
/// [`run_query`].
pub fn run_auto_query(
    mesh: &Mesh,
    bvh: &TriangleBvh,
    views: &[scales::View<'_>],
    resolution: usize,
    vertex: usize,
    overrides: &Overrides,
    angle_step: f32,
) -> Result<AutoResult, DescriptorError> {
    let choice = choose_scale(mesh, views, vertex)?;
    let (matches, tau) = choose_matches(mesh, bvh, views, resolution, vertex, &choice, overrides, angle_step)?;
    let ScaleChoice { chosen, scores } = choice;
    Ok(AutoResult {
        level: chosen.level,
        eps: chosen.eps,
        tau,
        scores,
        result: QueryResult {
            distances: chosen.distances,
            matches,
        },
    })
}

#[cfg(test)]
mod tests;
