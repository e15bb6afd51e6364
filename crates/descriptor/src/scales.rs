//! The feature space at a ladder of scales, and the query that chooses its own scale, its
//! separation and its number of matches (the paper fixes eps at 2.5% of the diagonal and
//! names a multi-scale descriptor as future work, section 8; section 4.3 says the exemplar's
//! size must match the heightmap's).
//!
//! A [`Level`] is one scale: eps, frames estimated at that scale
//! ([`crate::frames::compute_frames_at_scale`]) and the *sources* whose heightmaps are cast.
//! With [`Sampling::Thinned`] the sources are one vertex per voxel of [`SOURCE_SPACING`] eps,
//! so that a scale's cost does not grow with eps (a disc holds eps² more triangles, and there
//! are eps² fewer sources); with [`Sampling::Every`] every vertex is a source and the result is
//! the paper's single-scale pipeline. The region blur then evaluates equation (5) at every
//! vertex from the sources around it.
//!
//! A query ([`choose`]) looks at every level: the distances from the query to every vertex,
//! the best non-overlapping regions in order (separation [`SEPARATION`] eps: a match's centre
//! never inside another's disc; ranked at voxels of [`QUERY_CANDIDATE_SPACING`] eps, each at
//! its best vertex, [`Voxels`]), and where their distances jump ([`crate::query::gap_cut`]).
//! The level whose jump stands out most is the query's scale: there the copies are far from
//! everything else. The jump gives the number of matches and tau.

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;
use sample_mesh::{Mesh, VertexFaces};

use crate::bvh::TriangleBvh;
use crate::frames::{Frames, compute_frames_at_scale_reporting, compute_frames_at_scale_thinned};
use crate::heightmap::{self, Grid};
use crate::query::{self, Cut, Selection};
use crate::sampling::PointGrid;
use crate::zernike::{Basis, MOMENTS, Moments};
use crate::{DescriptorError, chunk_vertices};

/// The automatic ladder: eps as fractions of the bounding-box diagonal, 0.47% to 4.9% (0.19
/// to 2 times the paper's 2.5%) in steps of 1.6. On the retrieval benchmark a feature is found
/// best at an eps of 0.3 to 1 times its radius, so features of radius 0.75% to 5% of the
/// diagonal (0.3 to 2 times the paper's eps) each have two rungs in that range, and larger
/// ones (a scan's legs) the coarsest. A first ladder of 0.75% to 4.9% left the smallest
/// features one rung, 1 radius, where their jump was weak (docs/retrieval.md).
pub const LADDER: [f32; 6] = [0.004_687_5, 0.0075, 0.012, 0.0192, 0.030_72, 0.049_152];

/// Spacing of a thinned level's sources, in eps: about 80 sources in a disc of radius eps.
pub const SOURCE_SPACING: f32 = 0.2;

/// Spacing of the points the frames are estimated from, in eps.
pub const FRAME_SPACING: f32 = 0.125;

/// Radius of the neighbourhood the frames are estimated over, in eps.
pub const FRAME_RADIUS: f32 = 0.5;

/// Spacing of a dense level's receivers, in eps: where the mesh is finer than this, the
/// frames and the region blur are evaluated at one vertex per voxel of this side and spread to
/// the others ([`crate::frames::compute_frames_at_scale_thinned`],
/// [`crate::blur::blur_from_sources_thinned`]), so that their cost per scale stops growing
/// with the vertex count.
pub const RECEIVER_SPACING: f32 = 1.0 / 16.0;

/// Receivers are thinned only where a voxel holds at least this many vertices on average.
pub const MIN_RECEIVER_REDUCTION: f32 = 2.0;

/// Least distance between a match's centre and the query's or another match's, in eps: each
/// centre lies outside every other's disc, so features packed at a pitch close to their own
/// width are all found.
pub const SEPARATION: f32 = 1.0;

/// At most this many regions are ranked per level when looking for the jump.
pub const MAX_RANKED: usize = 2000;

/// Spacing of the vertices a query ranks its regions among, in eps (one vertex with a frame
/// per voxel; [`Level::query_candidates`]); the matches are then re-centred on the vertex
/// near each whose heightmap aligns best (within [`crate::CENTRE_SEARCH_RADIUS`] eps, more
/// than this voxel's half-diagonal). Ranking among every vertex marked every vertex of each
/// kept region's disc, at six scales: at the coarse scales of a dense mesh a disc holds
/// thousands, and the scale choice took 186 ms at 1M vertices (docs/large-meshes.md). The
/// same spacing as a group seed's ([`crate::repeats::CANDIDATE_SPACING`]).
pub const QUERY_CANDIDATE_SPACING: f32 = 0.15;

/// What a level's heightmaps are cast through.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Casting {
    /// The level of detail of the scale where the mesh is much finer than a heightmap cell
    /// ([`crate::lod`]), else the mesh.
    Lod,
    /// Always the whole mesh (the reference the level of detail is measured against).
    Exact,
}

/// Where a level's frames and region descriptors are evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Receivers {
    /// At one vertex per voxel of [`RECEIVER_SPACING`] eps where the mesh is that dense (and
    /// at every source), spread to the other vertices.
    Thinned,
    /// At every vertex (the reference the thinned receivers are measured against).
    Every,
}

impl Receivers {
    /// [`Receivers::Every`] for the exact path (a node's `exact` parameter), else thinned.
    pub fn exact(exact: bool) -> Self {
        if exact { Self::Every } else { Self::Thinned }
    }
}

/// Which vertices a level casts heightmaps at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampling {
    /// Every vertex (the paper's pipeline).
    Every,
    /// One vertex per voxel of [`SOURCE_SPACING`] eps.
    Thinned,
}

/// One scale of the feature space before its moments: eps, frames, and the sources.
#[derive(Clone, Debug)]
pub struct Level {
    /// The radius in mesh units.
    pub eps: f32,
    /// Frames of every vertex, estimated at this scale (at one vertex per voxel of
    /// [`RECEIVER_SPACING`] eps where the mesh is dense, and at every source).
    pub frames: Frames,
    /// The vertices heightmaps are cast at, ascending; empty: every vertex.
    pub sources: Vec<u32>,
    /// The mesh's vertices in cells of [`SEPARATION`] eps, built on first use (see
    /// [`Level::vertex_grid`]); not part of the level's value or its cache entry.
    vertex_grid: OnceLock<Arc<PointGrid>>,
    /// The vertices a query ranks regions among ([`Level::query_candidates`]), built on first
    /// use like the grid.
    query_candidates: OnceLock<Arc<Voxels>>,
}

impl Level {
    /// A level from its parts (a decoded cache entry).
    pub fn from_parts(eps: f32, frames: Frames, sources: Vec<u32>) -> Self {
        Self {
            eps,
            frames,
            sources,
            vertex_grid: OnceLock::new(),
            query_candidates: OnceLock::new(),
        }
    }

    /// The vertices with a frame thinned to one per voxel of [`QUERY_CANDIDATE_SPACING`] eps
    /// (`positions`, the mesh this level was computed on), in a grid of the separation: what
    /// a query ranks its regions among ([`choose`]). Built once per level and kept for every
    /// later query.
    pub fn query_candidates(&self, positions: &[glam::Vec3]) -> &Voxels {
        self.query_candidates.get_or_init(|| {
            let valid: Vec<bool> = (0..positions.len())
                .into_par_iter()
                .map(|v| self.frames.is_valid(v))
                .collect();
            let (vertices, owner) =
                crate::sampling::thin_with_owners(positions, &valid, QUERY_CANDIDATE_SPACING * self.eps);
            Arc::new(Voxels {
                candidates: Candidates::with_eps(positions, self.eps, vertices),
                owner,
            })
        })
    }

    /// The query's voxels as plain data, if they were built ([`Level::query_candidates`]):
    /// each voxel's vertex (ascending) and every vertex's voxel (`u32::MAX` without a frame).
    /// A cache entry keeps them: building them sorts every vertex, at 5M vertices seconds of
    /// a new process's first query.
    pub fn query_candidates_parts(&self) -> Option<(&[u32], &[u32])> {
        self.query_candidates
            .get()
            .map(|v| (&v.candidates.vertices[..], &v.owner[..]))
    }

    /// The level with its query's voxels given as [`Level::query_candidates_parts`] gave them
    /// (`positions`: the mesh the level was computed on); an error when they cannot be this
    /// level's (lengths, ranges, order).
    pub fn with_query_candidates_parts(
        self,
        positions: &[glam::Vec3],
        vertices: Vec<u32>,
        owner: Vec<u32>,
    ) -> Result<Self, String> {
        let n = positions.len();
        if owner.len() != n {
            return Err(format!("{} voxel owners for {n} vertices", owner.len()));
        }
        if vertices.windows(2).any(|w| w[0] >= w[1]) || vertices.last().is_some_and(|&v| v as usize >= n) {
            return Err("the voxels' vertices are not ascending vertices of the mesh".into());
        }
        if owner.par_iter().any(|&k| k != u32::MAX && k as usize >= vertices.len()) {
            return Err("a vertex's voxel is out of range".into());
        }
        let voxels = Voxels {
            candidates: Candidates::with_eps(positions, self.eps, vertices),
            owner,
        };
        Ok(Self {
            query_candidates: OnceLock::from(Arc::new(voxels)),
            ..self
        })
    }

    /// The mesh's vertices (`positions`, the mesh this level was computed on) bucketed in
    /// cells of the default separation: what a query's non-overlap test marks the vertices
    /// around each kept match with. Built once per level and kept for every later query.
    pub fn vertex_grid(&self, positions: &[glam::Vec3]) -> &PointGrid {
        self.vertex_grid
            .get_or_init(|| Arc::new(PointGrid::new(positions, SEPARATION * self.eps)))
    }

    /// The frames and sources of one scale.
    pub fn new(mesh: &Mesh, adjacency: &VertexFaces, eps: f32, sampling: Sampling) -> Result<Self, DescriptorError> {
        Self::with_receivers(mesh, adjacency, eps, sampling, Receivers::Thinned)
    }

    /// [`Level::new`], with the frames estimated at every vertex or at thinned receivers.
    pub fn with_receivers(
        mesh: &Mesh,
        adjacency: &VertexFaces,
        eps: f32,
        sampling: Sampling,
        receivers: Receivers,
    ) -> Result<Self, DescriptorError> {
        Self::with_progress(mesh, adjacency, eps, sampling, receivers, &mut |_| true)
    }

    /// [`Level::with_receivers`], telling `progress` the share of the frames' work done as it
    /// goes (the frames are nearly all of a level's cost before its moments) and stopping with
    /// [`DescriptorError::Cancelled`] when it returns false.
    pub fn with_progress(
        mesh: &Mesh,
        adjacency: &VertexFaces,
        eps: f32,
        sampling: Sampling,
        receivers: Receivers,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Self, DescriptorError> {
        if !(eps.is_finite() && eps > 0.0) {
            return Err(DescriptorError::BadRadius(eps));
        }
        let positions = mesh.positions();
        let has_faces: Vec<bool> = (0..positions.len())
            .into_par_iter()
            .map(|v| !adjacency.faces(v).is_empty())
            .collect();
        let frame_points = crate::sampling::thin(positions, &has_faces, FRAME_SPACING * eps);
        if !progress(0.1) {
            return Err(DescriptorError::Cancelled);
        }
        let mut progress = |f: f32| progress(0.1 + 0.9 * f);
        let progress = &mut progress;
        let radius = FRAME_RADIUS * eps;
        let cancelled = || DescriptorError::Cancelled;
        let (frames, sources) = match (sampling, receivers) {
            (Sampling::Thinned, Receivers::Every) => {
                let frames = compute_frames_at_scale_reporting(mesh, adjacency, radius, &frame_points, progress)
                    .ok_or_else(cancelled)?;
                let valid: Vec<bool> = (0..positions.len()).map(|v| frames.is_valid(v)).collect();
                let sources = crate::sampling::thin(positions, &valid, SOURCE_SPACING * eps);
                (frames, sources)
            }
            (Sampling::Every, _) => (
                compute_frames_at_scale_reporting(mesh, adjacency, radius, &frame_points, progress)
                    .ok_or_else(cancelled)?,
                Vec::new(),
            ),
            (Sampling::Thinned, Receivers::Thinned) => {
                // Every source's frame is its own: its heightmap is cast along that normal.
                let mut sources = Vec::new();
                let frames = compute_frames_at_scale_thinned(
                    mesh,
                    adjacency,
                    radius,
                    &frame_points,
                    RECEIVER_SPACING * eps,
                    MIN_RECEIVER_REDUCTION,
                    |valid| {
                        sources = crate::sampling::thin(positions, valid, SOURCE_SPACING * eps);
                        sources.clone()
                    },
                    progress,
                )
                .ok_or_else(cancelled)?;
                (frames, sources)
            }
        };
        Ok(Self::from_parts(eps, frames, sources))
    }

    /// The level as a query sees it, with its region descriptors.
    pub fn view<'a>(&'a self, descriptors: &'a [Moments]) -> View<'a> {
        View {
            eps: self.eps,
            frames: &self.frames,
            descriptors,
            median_length: length_percentile(descriptors, 0.5),
            level: self,
        }
    }

    /// The source vertices, every vertex when the list is empty.
    pub fn source_list(&self) -> Vec<usize> {
        if self.sources.is_empty() {
            (0..self.frames.kind.len()).collect()
        } else {
            self.sources.iter().map(|&v| v as usize).collect()
        }
    }

    /// How many sources.
    pub fn source_count(&self) -> usize {
        if self.sources.is_empty() {
            self.frames.kind.len()
        } else {
            self.sources.len()
        }
    }

    /// The Zernike moments of every source's heightmap (in source order), chunk by chunk,
    /// cast through the level of detail of this scale where the mesh is much finer than the
    /// heightmap's cells ([`crate::lod`]); `progress` gets the fraction done and stops the
    /// work when it returns false.
    pub fn moments(
        &self,
        mesh: &Mesh,
        bvh: &TriangleBvh,
        resolution: usize,
        signed_m0: bool,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Vec<Moments>, DescriptorError> {
        self.moments_cast(mesh, bvh, resolution, signed_m0, Casting::Lod, progress)
    }

    /// [`Level::moments`], through the level of detail or through `bvh` (the whole mesh's).
    pub fn moments_cast(
        &self,
        mesh: &Mesh,
        bvh: &TriangleBvh,
        resolution: usize,
        signed_m0: bool,
        casting: Casting,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Vec<Moments>, DescriptorError> {
        if !(4..=128).contains(&resolution) {
            return Err(DescriptorError::BadResolution(resolution));
        }
        // The simplification (1.6-2.7 s a scale at 5M vertices) and the level of detail's
        // own BVH (about a second) stop at a cancel too; the share done stays at 0 until the
        // heightmaps start.
        let lod_bvh = match casting {
            Casting::Lod => match crate::lod::for_scale_cancellable(mesh, self.eps, resolution, &mut || progress(0.0))?
            {
                Some(m) => {
                    Some(TriangleBvh::build_cancellable(&m, &mut |_| progress(0.0)).ok_or(DescriptorError::Cancelled)?)
                }
                None => None,
            },
            Casting::Exact => None,
        };
        let bvh = lod_bvh.as_ref().unwrap_or(bvh);
        let grid = Grid::new(resolution);
        let basis = Basis::new(&grid);
        let list = self.source_list();
        let mut values = Vec::with_capacity(list.len());
        let chunk = chunk_vertices(resolution);
        for (c, part) in list.chunks(chunk).enumerate() {
            let hm = heightmap::heightmaps_of(bvh, &grid, &self.frames, mesh.positions(), self.eps, part, true);
            values.extend(basis.project(&hm, signed_m0));
            if !progress(((c + 1) * chunk).min(list.len()) as f32 / list.len().max(1) as f32) {
                return Err(DescriptorError::Cancelled);
            }
        }
        Ok(values)
    }

    /// Equation (5) at every vertex from the sources' moments (at thinned receivers where the
    /// mesh is dense).
    pub fn blur(
        &self,
        mesh: &Mesh,
        moments: &[Moments],
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Vec<Moments>, DescriptorError> {
        self.blur_with(mesh, moments, Receivers::Thinned, progress)
    }

    /// [`Level::blur`], evaluated at every vertex or at thinned receivers.
    pub fn blur_with(
        &self,
        mesh: &Mesh,
        moments: &[Moments],
        receivers: Receivers,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Vec<Moments>, DescriptorError> {
        let positions = mesh.positions();
        let out = if self.sources.is_empty() {
            let valid: Vec<bool> = (0..positions.len()).map(|v| self.frames.is_valid(v)).collect();
            crate::blur::region_blur_with_progress(positions, moments, &valid, self.eps, progress)
        } else if receivers == Receivers::Every {
            crate::blur::blur_from_sources(positions, &self.sources, moments, self.eps, progress)
        } else {
            crate::blur::blur_from_sources_thinned(
                positions,
                &self.sources,
                moments,
                self.eps,
                RECEIVER_SPACING * self.eps,
                MIN_RECEIVER_REDUCTION,
                progress,
            )
        };
        out.ok_or(DescriptorError::Cancelled)
    }
}

/// One level as a query sees it.
#[derive(Clone, Copy)]
pub struct View<'a> {
    /// The radius in mesh units.
    pub eps: f32,
    /// Its frames.
    pub frames: &'a Frames,
    /// Its region descriptors, one per vertex.
    pub descriptors: &'a [Moments],
    /// The median of their lengths ([`length_percentile`]), computed once for every query
    /// made through this view ([`featureless`]).
    median_length: Option<f32>,
    level: &'a Level,
}

impl<'a> View<'a> {
    /// The mesh's vertices in cells of the separation ([`Level::vertex_grid`], built on
    /// first use): for ranking among every vertex.
    pub fn vertex_grid(&self, positions: &[glam::Vec3]) -> &'a PointGrid {
        self.level.vertex_grid(positions)
    }

    /// The vertices a query ranks its regions among at this level
    /// ([`Level::query_candidates`]).
    pub fn query_candidates(&self, positions: &[glam::Vec3]) -> &'a Voxels {
        self.level.query_candidates(positions)
    }

    /// [`featureless`] of vertex `q` among this view's descriptors, with their median length
    /// computed once.
    pub fn featureless(&self, q: usize) -> bool {
        self.median_length
            .is_some_and(|median| length(&self.descriptors[q]) < FEATURELESS_SHARE * median)
    }
}

/// What a query found at one level.
#[derive(Clone, Debug)]
pub struct LevelChoice {
    /// Which level.
    pub level: usize,
    /// Its eps.
    pub eps: f32,
    /// Distances from the query to every vertex (empty when ranked among
    /// [`Among::Candidates`], which looks at the candidates' alone).
    pub distances: Vec<f32>,
    /// The best non-overlapping regions, best first (at most [`MAX_RANKED`]).
    pub ranked: Vec<(u32, f32)>,
    /// Where their distances jump, if there are two or more.
    pub cut: Option<Cut>,
    /// Whether the query's region is featureless at this level ([`featureless`]).
    pub featureless: bool,
}

/// A query's region descriptor shorter than this share of the level's median is taken as
/// featureless: at that scale the query sees a plane (the middle of a flat pin end, a flat
/// face), which every flat place on the mesh matches.
pub const FEATURELESS_SHARE: f32 = 0.05;

/// Whether vertex `q`'s region descriptor is featureless among `descriptors`: its length is
/// below [`FEATURELESS_SHARE`] of the median length (over about 4096 vertices spread through
/// the list, those with a descriptor).
pub fn featureless(descriptors: &[Moments], q: usize) -> bool {
    length_percentile(descriptors, 0.5).is_some_and(|median| length(&descriptors[q]) < FEATURELESS_SHARE * median)
}

/// A region descriptor's length.
pub fn length(z: &Moments) -> f32 {
    z.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// The `share` percentile (0 to 1) of the descriptors' lengths, over about 4096 of them spread
/// through the list (those with a descriptor); `None` when none has one.
pub fn length_percentile(descriptors: &[Moments], share: f32) -> Option<f32> {
    let step = (descriptors.len() / 4096).max(1);
    let mut lengths: Vec<f32> = descriptors
        .iter()
        .step_by(step)
        .map(length)
        .filter(|l| l.is_finite())
        .collect();
    if lengths.is_empty() {
        return None;
    }
    let at = ((share * lengths.len() as f32) as usize).min(lengths.len() - 1);
    let (_, value, _) = lengths.select_nth_unstable_by(at, f32::total_cmp);
    Some(*value)
}

/// A jump of at least this score (the first region past it 1.5 times as far as the last one
/// before it) is a clear one.
pub const CLEAR_JUMP: f32 = 0.4;

/// For every level: the distances, the ranked regions and their jump; and the index (into
/// the returned list) of the level chosen: the finest whose jump is clear ([`CLEAR_JUMP`]),
/// else the one whose jump scores highest (ties: the finer); then, climbing while each next
/// level's clear jump picks out the same places ([`same_places`]), the last level where
/// fewer matches stood for them (duplicates on one feature merged). That is the paper's
/// "eps matched to the exemplar's size": finer rungs see part of the feature, and coarser
/// rungs its surroundings too, which differ between copies. Levels where the query vertex has
/// no descriptor are skipped; `None` when it has none anywhere.
pub fn choose(positions: &[glam::Vec3], views: &[View<'_>], vertex: usize) -> (Vec<LevelChoice>, Option<usize>) {
    let voxels: Vec<&Voxels> = views.iter().map(|v| v.query_candidates(positions)).collect();
    choose_among(positions, views, vertex, Among::Voxels(&voxels))
}

/// The vertices a level's regions may be centred at, when not every vertex.
#[derive(Debug)]
pub struct Candidates {
    /// Ascending vertex indices.
    pub vertices: Vec<u32>,
    /// The same vertices in cells of the separation, for the non-overlap test.
    pub grid: PointGrid,
    /// Their region descriptors in the same order, when they are fewer than one vertex in
    /// [`IN_A_ROW_SHARE`] ([`Candidates::new`]; empty from [`Candidates::with_eps`] and for
    /// more candidates): a seed's distances to them are read in a row, not from all over the
    /// level's descriptors.
    pub descriptors: Vec<Moments>,
}

/// Candidates keep their descriptors in a row of their own only when they are fewer than one
/// vertex in this many: more of them (a fine level, where the candidates 0.15 eps apart are
/// most vertices) lie nearly in a row in the level's own descriptors, and the copy cost their
/// whole size (about 100 MB at the finest level of a 1M-vertex mesh).
pub const IN_A_ROW_SHARE: usize = 2;

impl Candidates {
    /// A level's candidates: `vertices` (ascending) of `positions`, with their descriptors in
    /// a row when they are few ([`IN_A_ROW_SHARE`]).
    pub fn new(positions: &[glam::Vec3], view: &View<'_>, vertices: Vec<u32>) -> Self {
        let descriptors = if vertices.len() * IN_A_ROW_SHARE < view.descriptors.len() {
            vertices.iter().map(|&v| view.descriptors[v as usize]).collect()
        } else {
            Vec::new()
        };
        Self {
            descriptors,
            ..Self::with_eps(positions, view.eps, vertices)
        }
    }

    /// Candidates at a level of radius `eps`: `vertices` (ascending) of `positions`.
    pub fn with_eps(positions: &[glam::Vec3], eps: f32, vertices: Vec<u32>) -> Self {
        let grid = PointGrid::of_subset(positions, &vertices, SEPARATION * eps);
        Self {
            vertices,
            grid,
            descriptors: Vec::new(),
        }
    }

    /// The distances of `descriptors[q]` to the candidates, in their order: those
    /// [`query::distances_at`] gives, to the bit.
    pub fn distances_from(&self, descriptors: &[Moments], q: usize) -> Vec<f32> {
        if self.descriptors.len() != self.vertices.len() {
            return query::distances_at(descriptors, q, &self.vertices);
        }
        query::distances_to(&descriptors[q], &self.descriptors)
    }

    /// [`Candidates::distances_from`] of each of `qs`, one row of the candidates' count per
    /// query, in `qs`'s order: the same floats, to the bit. Each candidate's descriptor is read
    /// once for up to [`query::LANES`] queries, whose descriptors are laid out moment by moment
    /// so that each step of the eight sums is one row (no gather of eight descriptors per
    /// moment, as one query against eight candidates needs). On the 100k fixture the seeds'
    /// distances took 1,208 `perf` samples one seed at a time, 939 eight at a time with the
    /// gather, 453-630 laid out so (docs/repeats.md).
    pub fn distances_from_each(&self, descriptors: &[Moments], qs: &[usize]) -> Vec<f32> {
        let n = self.vertices.len();
        let in_a_row = self.descriptors.len() == n;
        let mut out = vec![0f32; n * qs.len()];
        for (b, block) in qs.chunks(query::LANES).enumerate() {
            let zq: [[f32; query::LANES]; MOMENTS] =
                std::array::from_fn(|k| std::array::from_fn(|j| descriptors[block[j.min(block.len() - 1)]][k]));
            let rows = &mut out[b * query::LANES * n..(b * query::LANES + block.len()) * n];
            for c in 0..n {
                let z = if in_a_row {
                    &self.descriptors[c]
                } else {
                    &descriptors[self.vertices[c] as usize]
                };
                let d = query::squared_distances_by_moment(z, &zq).map(query::finish);
                for (j, &d) in d.iter().take(block.len()).enumerate() {
                    rows[j * n + c] = d;
                }
            }
        }
        out
    }

    /// The best non-overlapping candidates for vertex `q` ([`query::select_from`] over
    /// [`Candidates::distances_from`]), best first, with their distances.
    pub fn ranked_from(
        &self,
        positions: &[glam::Vec3],
        descriptors: &[Moments],
        q: usize,
        selection: &Selection,
    ) -> Vec<(u32, f32)> {
        let distances = self.distances_from(descriptors, q);
        let at = distances.iter().zip(&self.vertices).map(|(&d, &v)| (d, v));
        query::select_from(positions, at, q, selection, Some(&self.grid))
    }
}

/// A level's vertices in voxels of [`QUERY_CANDIDATE_SPACING`] eps, for a query's ranking
/// ([`Level::query_candidates`]).
#[derive(Debug)]
pub struct Voxels {
    /// One vertex per voxel (the one nearest its centre), in a grid of the separation.
    pub candidates: Candidates,
    /// For every vertex, the position of its voxel's in `candidates.vertices` (`u32::MAX`
    /// without a frame).
    owner: Vec<u32>,
}

impl Voxels {
    /// For each voxel, in the order of `candidates.vertices`: the least of `distances` over
    /// its vertices and the vertex it is at (ties: the lower index).
    pub fn best(&self, distances: &[f32]) -> Vec<(f32, u32)> {
        let mut best = vec![(f32::INFINITY, u32::MAX); self.candidates.vertices.len()];
        for (v, (&k, &d)) in self.owner.iter().zip(distances).enumerate() {
            if k != u32::MAX && d < best[k as usize].0 {
                best[k as usize] = (d, v as u32);
            }
        }
        best
    }
}

/// What a query's regions are ranked among at each level.
#[derive(Clone, Copy, Debug)]
pub enum Among<'c> {
    /// Every vertex, with the distances to every vertex.
    Every,
    /// Each level's candidates alone, with the distances at them (every other vertex at
    /// +infinity): a group seed's, whose distances serve the ranking only. Its featureless
    /// levels are not ranked (their `ranked` is empty) unless every level is featureless:
    /// the choice passes them over and a seed's group reads its chosen level alone.
    Candidates(&'c [&'c Candidates]),
    /// Each voxel's best vertex ([`Voxels::best`]), with the distances to every vertex: a
    /// query's, which reports the distances as a field and re-centres its matches with them.
    Voxels(&'c [&'c Voxels]),
}

/// [`choose`] with the regions ranked among what `among` says.
pub fn choose_among(
    positions: &[glam::Vec3],
    views: &[View<'_>],
    vertex: usize,
    among: Among<'_>,
) -> (Vec<LevelChoice>, Option<usize>) {
    if let Among::Candidates(candidates) = among {
        let mut one = choose_among_candidates(positions, views, &[vertex], candidates);
        return one.pop().expect("one choice per vertex");
    }
    let valid = |view: &View<'_>| view.frames.is_valid(vertex) && view.descriptors[vertex][0].is_finite();
    let levels: Vec<LevelChoice> = views
        .par_iter()
        .enumerate()
        .filter(|(_, view)| valid(view))
        .map(|(i, view)| {
            let featureless = view.featureless(vertex);
            let selection = Selection {
                threshold: None,
                k: Some(MAX_RANKED),
                separation: SEPARATION * view.eps,
            };
            let (distances, ranked) = match among {
                Among::Every => {
                    let distances = query::distances(view.descriptors, vertex);
                    let ranked = query::select(
                        positions,
                        &distances,
                        vertex,
                        &selection,
                        Some(view.vertex_grid(positions)),
                    );
                    (distances, ranked)
                }
                Among::Candidates(_) => unreachable!("ranked by choose_among_candidates"),
                Among::Voxels(voxels) => {
                    // Each voxel stands at its own vertex for the non-overlap test and is
                    // ranked, and reported, at its best vertex.
                    let distances = query::distances(view.descriptors, vertex);
                    let (c, best) = (&voxels[i].candidates, voxels[i].best(&distances));
                    let at = c.vertices.iter().zip(&best).map(|(&v, &(d, _))| (d, v));
                    let ranked = query::select_from(positions, at, vertex, &selection, Some(&c.grid))
                        .into_iter()
                        .map(|(v, d)| (best[voxels[i].owner[v as usize] as usize].1, d))
                        .collect();
                    (distances, ranked)
                }
            };
            level_choice(i, view, distances, ranked, featureless)
        })
        .collect();
    let best = pick(positions, vertex, &levels);
    (levels, best)
}

/// A level's choice from its ranked regions: their jump.
fn level_choice(
    level: usize,
    view: &View<'_>,
    distances: Vec<f32>,
    ranked: Vec<(u32, f32)>,
    featureless: bool,
) -> LevelChoice {
    let sorted: Vec<f32> = ranked.iter().map(|&(_, d)| d).collect();
    let cut = query::gap_cut(&sorted);
    LevelChoice {
        level,
        eps: view.eps,
        distances,
        ranked,
        cut,
        featureless,
    }
}

/// [`choose_among`] with [`Among::Candidates`] for each of `vertices`, in their order: the
/// same choices. A level's distances are computed for all of them together
/// ([`Candidates::distances_from_each`]), so its descriptors are read once for every
/// [`query::LANES`] vertices. Only the candidates' distances: a seed's ranking looks at
/// nothing else (no vector over every vertex per seed and level).
pub fn choose_among_candidates(
    positions: &[glam::Vec3],
    views: &[View<'_>],
    vertices: &[usize],
    candidates: &[&Candidates],
) -> Vec<(Vec<LevelChoice>, Option<usize>)> {
    let valid = |view: &View<'_>, v: usize| view.frames.is_valid(v) && view.descriptors[v][0].is_finite();
    // Levels where a vertex sees a plane are passed over below while another level sees more:
    // its ranking there would never be read, so it is not computed.
    let flat_everywhere: Vec<bool> = vertices
        .iter()
        .map(|&v| views.iter().filter(|w| valid(w, v)).all(|w| w.featureless(v)))
        .collect();
    let mut by_level: Vec<Vec<Option<LevelChoice>>> = views
        .par_iter()
        .enumerate()
        .map(|(i, view)| {
            let featureless: Vec<bool> = vertices.iter().map(|&v| view.featureless(v)).collect();
            let ranks = |k: usize| valid(view, vertices[k]) && (flat_everywhere[k] || !featureless[k]);
            let ranked_here: Vec<usize> = (0..vertices.len()).filter(|&k| ranks(k)).map(|k| vertices[k]).collect();
            let among = candidates[i];
            let distances = among.distances_from_each(view.descriptors, &ranked_here);
            let n = among.vertices.len();
            let selection = Selection {
                threshold: None,
                k: Some(MAX_RANKED),
                separation: SEPARATION * view.eps,
            };
            let mut row = 0;
            (0..vertices.len())
                .map(|k| {
                    let v = vertices[k];
                    if !valid(view, v) {
                        return None;
                    }
                    let ranked = if ranks(k) {
                        let d = &distances[row * n..(row + 1) * n];
                        row += 1;
                        let at = d.iter().zip(&among.vertices).map(|(&d, &c)| (d, c));
                        query::select_from(positions, at, v, &selection, Some(&among.grid))
                    } else {
                        Vec::new()
                    };
                    Some(level_choice(i, view, Vec::new(), ranked, featureless[k]))
                })
                .collect()
        })
        .collect();
    (0..vertices.len())
        .map(|k| {
            let levels: Vec<LevelChoice> = by_level.iter_mut().filter_map(|l| l[k].take()).collect();
            let best = pick(positions, vertices[k], &levels);
            (levels, best)
        })
        .collect()
}

/// The index (into `levels`) of the level chosen for `vertex` ([`choose`]).
fn pick(positions: &[glam::Vec3], vertex: usize, levels: &[LevelChoice]) -> Option<usize> {
    // Levels where the query sees a plane are passed over while another level sees more.
    let all_flat = levels.iter().all(|l| l.featureless);
    let eligible = |l: &LevelChoice| all_flat || !l.featureless;
    let clear = levels
        .iter()
        .position(|l| eligible(l) && l.cut.is_some_and(|c| c.score >= CLEAR_JUMP));
    let best = clear.or_else(|| {
        levels
            .iter()
            .enumerate()
            .filter(|(_, l)| eligible(l))
            .filter_map(|(k, l)| l.cut.map(|c| (k, c.score)))
            .fold(None, |best: Option<(usize, f32)>, (k, s)| match best {
                Some((_, b)) if b >= s => best,
                _ => Some((k, s)),
            })
            .map(|(k, _)| k)
    });
    best.map(|start| {
        // Walk up while each next level finds the same places (see `same_places`), and keep
        // the last level that merged some: with no merge there is no reason to see more. A
        // next level that finds the same places and more, with a clearer jump ([`extends`]),
        // is kept too: it found copies the finer one missed.
        let (mut k, mut kept) = (start, start);
        let count = |l: &LevelChoice| l.cut.map_or(0, |c| c.count);
        while k + 1 < levels.len() && eligible(&levels[k + 1]) {
            let (fine, coarse) = (&levels[k], &levels[k + 1]);
            if same_places(positions, vertex, fine, coarse) {
                k += 1;
                if count(&levels[k]) < count(&levels[kept]) {
                    kept = k;
                }
            } else if extends(positions, vertex, fine, coarse) {
                k += 1;
                kept = k;
            } else {
                break;
            }
        }
        kept
    })
}

/// Whether a coarser level's jump keeps every place a finer one's does (each within the
/// coarser disc, the separation, of one of its matches or of the query) and more, and stands
/// out more clearly: the finer level's jump came early, before copies it sees less alike.
fn extends(positions: &[glam::Vec3], vertex: usize, fine: &LevelChoice, coarse: &LevelChoice) -> bool {
    let (Some(f), Some(c)) = (fine.cut, coarse.cut) else {
        return false;
    };
    if c.score < CLEAR_JUMP || c.count <= f.count || c.score <= f.score {
        return false;
    }
    let r2 = coarse.eps * coarse.eps;
    let mut by: Vec<glam::Vec3> = coarse.ranked[..c.count]
        .iter()
        .map(|&(v, _)| positions[v as usize])
        .collect();
    by.push(positions[vertex]);
    fine.ranked[..f.count]
        .iter()
        .all(|&(v, _)| by.iter().any(|q| positions[v as usize].distance_squared(*q) <= r2))
}

/// Whether a coarser level's clear jump picks out the same places as a finer one's: every
/// match of either lies within half the coarser eps of a match of the other (or of the
/// query), or within the coarser region (2 eps) when the query has a twin (a finer match
/// within that region of the query which the coarser level does not find), and the coarser
/// has no more matches. Then the feature is at least that large, and
/// several matches of the finer level on one feature (the four corners of a square pin, the
/// two sides of a flat one) become one: the feature's extent, not the finest scale that
/// finds it, sets the separation.
fn same_places(positions: &[glam::Vec3], vertex: usize, fine: &LevelChoice, coarse: &LevelChoice) -> bool {
    let (Some(f), Some(c)) = (fine.cut, coarse.cut) else {
        return false;
    };
    if c.score < CLEAR_JUMP || c.count > f.count {
        return false;
    }
    let at = |list: &[(u32, f32)], n: usize| -> Vec<glam::Vec3> {
        let mut p: Vec<glam::Vec3> = list[..n].iter().map(|&(v, _)| positions[v as usize]).collect();
        p.push(positions[vertex]);
        p
    };
    let (a, b) = (at(&fine.ranked, f.count), at(&coarse.ranked, c.count));
    let q = positions[vertex];
    let (near, region) = (0.5 * coarse.eps, 2.0 * coarse.eps);
    let close = |p: glam::Vec3, by: &[glam::Vec3], r: f32| by.iter().any(|x| p.distance_squared(*x) <= r * r);
    // A twin: a finer match within the coarser region of the query that the coarser level
    // does not find, so the query's own feature holds two alike parts.
    let twin = a[..f.count]
        .iter()
        .any(|&p| p.distance(q) <= region && !close(p, &b[..c.count], near));
    let merge = if twin { region } else { near };
    let covered = |from: &[glam::Vec3], by: &[glam::Vec3], r: f32| from.iter().all(|&p| close(p, by, r));
    covered(&a, &b, merge) && covered(&b, &a, merge)
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::{LevelChoice, extends, featureless, same_places};
    use crate::query::Cut;
    use crate::zernike::MOMENTS;

    /// A level whose jump keeps the vertices `kept` (indices into the positions).
    fn level(eps: f32, kept: &[u32]) -> LevelChoice {
        scored(eps, kept, 1.0)
    }

    /// [`level`] with the jump's score.
    fn scored(eps: f32, kept: &[u32], score: f32) -> LevelChoice {
        LevelChoice {
            level: 0,
            eps,
            distances: Vec::new(),
            ranked: kept.iter().map(|&v| (v, 0.0)).collect(),
            cut: Some(Cut {
                count: kept.len(),
                tau: 0.5,
                score,
            }),
            featureless: false,
        }
    }

    #[test]
    fn a_query_that_sees_a_plane_is_featureless() {
        // Descriptors of length 1 to 2 all over the mesh; the query's own set below.
        let unit = 1.0 / (MOMENTS as f32).sqrt();
        let mut d: Vec<[f32; MOMENTS]> = (0..10_000)
            .map(|i| [unit * (1.0 + (i % 7) as f32 / 7.0); MOMENTS])
            .collect();
        d[17] = [0.0; MOMENTS];
        assert!(featureless(&d, 17), "a plane: all zero");
        d[17] = [0.01 * unit; MOMENTS];
        assert!(featureless(&d, 17), "1% of the shortest");
        d[17] = [0.2 * unit; MOMENTS];
        assert!(!featureless(&d, 17), "a fifth of the shortest is a feature");
    }

    #[test]
    fn a_coarser_level_that_finds_more_copies_more_clearly_extends_a_finer_one() {
        // Five copies every 10 units; the query is copy 0. The finer level found two of the
        // others, 0.6 off their copy's centre; the coarser (eps 1) all four at the centres.
        let mut p: Vec<Vec3> = (0..5).map(|k| Vec3::new(10.0 * k as f32, 0.0, 0.0)).collect();
        p.extend([Vec3::new(10.6, 0.0, 0.0), Vec3::new(20.0, 0.6, 0.0)]);
        let fine = scored(0.6, &[5, 6], 0.45);
        assert!(extends(&p, 0, &fine, &scored(1.0, &[1, 2, 3, 4], 1.5)));
        assert!(
            !extends(&p, 0, &fine, &scored(1.0, &[1, 2, 3, 4], 0.4)),
            "a less clear jump"
        );
        assert!(!extends(&p, 0, &fine, &scored(1.0, &[1, 3, 4], 1.5)), "copy 2 not kept");
        assert!(
            !extends(&p, 0, &fine, &scored(0.5, &[1, 2, 3, 4], 1.5)),
            "0.6 is outside the disc"
        );
    }

    #[test]
    fn a_coarser_level_merges_the_twins_of_the_querys_own_feature() {
        // Features every 10 units along x, each with a part at x and an alike part 1 unit
        // further (the two sides of a pin): vertex 2k is feature k's part, 2k + 1 its twin.
        let p: Vec<Vec3> = (0..4)
            .flat_map(|k| {
                [
                    Vec3::new(10.0 * k as f32, 0.0, 0.0),
                    Vec3::new(10.0 * k as f32 + 1.0, 0.0, 0.0),
                ]
            })
            .collect();
        // Fine: both parts of every feature (the query is vertex 0, its twin vertex 1);
        // coarse (eps 0.8: its region of 2 eps holds the twin): one part per feature.
        let fine = level(0.4, &[1, 2, 3, 4, 5, 6, 7]);
        let coarse = level(0.8, &[2, 4, 6]);
        assert!(same_places(&p, 0, &fine, &coarse));
    }

    #[test]
    fn without_a_twin_copies_the_coarser_level_lost_are_not_merged() {
        // Features 1.5 units apart, one part each: the coarser level lost feature 2, which
        // lies within its region of another match but is no twin of the query's.
        let p: Vec<Vec3> = (0..4).map(|k| Vec3::new(1.5 * k as f32, 0.0, 0.0)).collect();
        let fine = level(0.4, &[1, 2, 3]);
        let coarse = level(0.8, &[1, 3]);
        assert!(!same_places(&p, 0, &fine, &coarse));
    }
}
