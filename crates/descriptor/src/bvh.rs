//! One BVH over all of a mesh's triangles (obvhs `Bvh2`, built in parallel), queried by box.
//!
//! obvhs 0.4 panics in release builds on triangles with infinite, huge or NaN coordinates and
//! degrades badly on thousands of identical triangles, so those are dropped before building,
//! together with degenerate (zero-area) ones, which no ray can hit. The counts are kept for
//! reports. Rays are never traced through obvhs's own traversal (its CWBVH clamps `tmin` to an
//! absolute 1e-4 and culls what lies behind the origin); callers get candidate triangles from
//! a box query and run their own exact tests, so results do not depend on the mesh's scale.

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::triangle::Triangle;
use rayon::prelude::*;
use sample_mesh::Mesh;

/// Coordinates beyond this magnitude are treated as broken (obvhs cannot bound them).
const MAX_COORDINATE: f32 = 1e18;

/// How many triangles were left out of the BVH, and why.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Dropped {
    /// Zero area (repeated index, collinear corners).
    pub degenerate: usize,
    /// A coordinate beyond 1e18 in magnitude.
    pub huge: usize,
    /// The same three corner positions as a triangle kept earlier.
    pub duplicate: usize,
}

/// Triangles in obvhs's aligned layout.
fn simd_triangles(corners: &[[Vec3; 3]]) -> Vec<Triangle> {
    corners
        .par_iter()
        .map(|c| Triangle {
            v0: Vec3A::from(c[0]),
            v1: Vec3A::from(c[1]),
            v2: Vec3A::from(c[2]),
        })
        .collect()
}

/// One BVH node as plain data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhNodeParts {
    /// Box minimum.
    pub min: Vec3,
    /// Box maximum.
    pub max: Vec3,
    /// Triangles in a leaf; 0 for an inner node.
    pub prim_count: u32,
    /// First triangle of a leaf, or first child of an inner node.
    pub first_index: u32,
}

/// A [`TriangleBvh`] as plain data.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhParts {
    /// The nodes, root first.
    pub nodes: Vec<BvhNodeParts>,
    /// Corner positions per kept triangle, in leaf order.
    pub corners: Vec<[Vec3; 3]>,
    /// Mesh face index per kept triangle.
    pub face: Vec<u32>,
    /// What was left out.
    pub dropped: Dropped,
    /// The traversal stack size the tree needs.
    pub max_depth: usize,
}

/// A [`TriangleBvh`]'s [`BvhParts`], borrowed ([`TriangleBvh::parts`]).
pub struct BorrowedParts<'a> {
    bvh: &'a Bvh2,
    /// Corner positions per kept triangle, in leaf order.
    pub corners: &'a [[Vec3; 3]],
    /// Mesh face index per kept triangle.
    pub face: &'a [u32],
    /// What was left out.
    pub dropped: Dropped,
    /// The traversal stack size the tree needs.
    pub max_depth: usize,
}

impl BorrowedParts<'_> {
    /// How many nodes the tree has.
    pub fn node_count(&self) -> usize {
        self.bvh.nodes.len()
    }

    /// The nodes, root first.
    pub fn nodes(&self) -> impl Iterator<Item = BvhNodeParts> + '_ {
        self.bvh.nodes.iter().map(|n| BvhNodeParts {
            min: Vec3::from(n.aabb.min),
            max: Vec3::from(n.aabb.max),
            prim_count: n.prim_count,
            first_index: n.first_index,
        })
    }
}

/// The triangles that can be hit, and a BVH over them.
pub struct TriangleBvh {
    bvh: Bvh2,
    /// Corner positions of kept triangle `i` (triangles are numbered in the BVH's leaf order).
    corners: Vec<[Vec3; 3]>,
    /// Index in the mesh of kept triangle `i`.
    face: Vec<u32>,
    /// Bounds of kept triangle `i`.
    bounds: Vec<Aabb>,
    /// Kept triangle `i` in obvhs's aligned layout.
    simd: Vec<Triangle>,
    /// What was left out.
    pub dropped: Dropped,
}

/// Why [`TriangleBvh::from_parts`] refuses its parts (a corrupt cache entry, say).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InvalidBvh {
    /// Deeper than any tree the builder makes.
    #[error("a tree depth of {0}")]
    TooDeep(usize),
    /// Triangle corners and face indices of different lengths.
    #[error("{triangles} triangles but {faces} face indices")]
    Mismatch {
        /// Triangles.
        triangles: usize,
        /// Face indices.
        faces: usize,
    },
    /// Nodes without triangles, or triangles without nodes.
    #[error("nodes and triangles disagree on emptiness")]
    Emptiness,
    /// A leaf whose triangle range runs past the triangles.
    #[error("leaf {0} refers past the triangles")]
    LeafPastTriangles(usize),
    /// An inner node whose children are outside the tree (or the root).
    #[error("node {0} refers outside the tree")]
    ChildOutside(usize),
    /// A node that is the child of two nodes.
    #[error("node {0} has two parents")]
    TwoParents(usize),
}

/// obvhs's build of the tree over `triangles`.
fn build_tree(triangles: &[Triangle]) -> Bvh2 {
    if triangles.is_empty() {
        return Bvh2::default();
    }
    let mut build_time = Duration::ZERO;
    obvhs::bvh2::builder::build_bvh2_from_tris(triangles, BvhBuildParams::fast_build(), &mut build_time)
}

/// [`build_tree`] on a thread of its own, in a pool as large as the caller's, reporting every
/// [`TICK`] and giving up on a cancel: `None` then, while the thread finishes and drops its
/// tree. The caller's thread waits meanwhile. The tree's shape changes no result, since every
/// query is by box and every test after it exact. Where no thread can be started, the tree is
/// built here.
fn build_tree_cancellable(
    triangles: &std::sync::Arc<Vec<Triangle>>,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Bvh2> {
    let (send, receive) = std::sync::mpsc::channel();
    let threads = rayon::current_num_threads();
    let shared = std::sync::Arc::clone(triangles);
    let started = std::thread::Builder::new().name("bvh build".into()).spawn(move || {
        let tree = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(pool) => pool.install(|| build_tree(&shared)),
            Err(_) => build_tree(&shared),
        };
        // The receiver is gone after a cancel: the tree is dropped here.
        let _ = send.send(tree);
    });
    if started.is_err() {
        return Some(build_tree(triangles));
    }
    // About the seconds the tree takes on this project's 2-core machine: it only shapes the
    // bar, which stays below the next phase's 0.85 until the tree is done.
    let expected = 5e-7 * triangles.len() as f64;
    let start = std::time::Instant::now();
    let mut share = 0.0;
    loop {
        if !progress(0.3 + 0.55 * share) {
            return None;
        }
        match receive.recv_timeout(TICK) {
            Ok(tree) => return Some(tree),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                share = (1.0 - (-start.elapsed().as_secs_f64() / expected).exp()) as f32;
            }
            // The thread ended without a tree (it panicked inside obvhs): build it here, where
            // the same panic is the caller's to see.
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return Some(build_tree(triangles)),
        }
    }
}

/// How often [`TriangleBvh::build_reporting`] reports while the tree is built.
pub const TICK: Duration = Duration::from_millis(250);

/// Triangles from which [`TriangleBvh::build_reporting`] reports while the tree is built (a
/// smaller tree takes less than a tick).
const TICKING_TRIANGLES: usize = 200_000;

impl TriangleBvh {
    /// Builds the BVH over a mesh's triangles, dropping what cannot or need not be hit.
    pub fn build(mesh: &Mesh) -> Self {
        Self::build_reporting(mesh, &|_| {})
    }

    /// [`TriangleBvh::build`], telling `progress` the share done (0 to 1) after each of its
    /// phases (the faces kept, the tree built, its triangles laid out) and, while the tree is
    /// built (obvhs's one call: seconds at 5M vertices), every [`TICK`], with a share
    /// estimated from the time the build has taken so far.
    pub fn build_reporting(mesh: &Mesh, progress: &(dyn Fn(f32) + Sync)) -> Self {
        Self::build_cancellable(mesh, &mut |f| {
            progress(f);
            true
        })
        .expect("a build nobody cancels ends")
    }

    /// [`TriangleBvh::build_reporting`] that stops with `None` once `progress` returns false:
    /// it is told the share done (and asked whether to go on) between the phases and, while
    /// obvhs builds the tree, before every [`TICK`] of waiting for it, always on the caller's
    /// thread. That one call cannot be stopped (3-4 s at 5M vertices), so a large tree is
    /// built on a thread of its own, in a pool of as many threads as the caller's, and a
    /// cancel returns at the next tick and leaves that thread to finish and drop its tree.
    pub fn build_cancellable(mesh: &Mesh, progress: &mut dyn FnMut(f32) -> bool) -> Option<Self> {
        let tris = mesh.triangles();
        let keep: Vec<u8> = (0..tris.len())
            .into_par_iter()
            .map(|f| {
                let c = mesh.triangle_positions(f);
                if c.iter().any(|p| p.abs().max_element() > MAX_COORDINATE) {
                    1
                } else if sample_mesh::is_degenerate(tris[f], c) {
                    2
                } else {
                    0
                }
            })
            .collect();
        // A duplicate has the same three corners, in any order, as an earlier face: the faces
        // are sorted (in parallel) by their sorted corners, then by index, and each run of
        // equal corners keeps its first face.
        let mut keyed: Vec<([u32; 9], u32)> = keep
            .par_iter()
            .enumerate()
            .filter(|&(_, &k)| k == 0)
            .map(|(f, _)| {
                let mut key = mesh.triangle_positions(f).map(sample_mesh::position_key);
                key.sort_unstable();
                let flat: [u32; 9] = key.as_flattened().try_into().expect("nine words");
                (flat, f as u32)
            })
            .collect();
        if !progress(0.1) {
            return None;
        }
        keyed.par_sort_unstable();
        let mut duplicate = vec![false; tris.len()];
        for pair in keyed.windows(2) {
            if pair[0].0 == pair[1].0 {
                duplicate[pair[1].1 as usize] = true;
            }
        }
        drop(keyed);
        let mut dropped = Dropped::default();
        let mut corners = Vec::with_capacity(tris.len());
        let mut face = Vec::with_capacity(tris.len());
        for (f, &k) in keep.iter().enumerate() {
            match k {
                1 => dropped.huge += 1,
                2 => dropped.degenerate += 1,
                _ if duplicate[f] => dropped.duplicate += 1,
                _ => {
                    corners.push(mesh.triangle_positions(f));
                    face.push(f as u32);
                }
            }
        }
        let triangles = std::sync::Arc::new(simd_triangles(&corners));
        if !progress(0.3) {
            return None;
        }
        let mut bvh = if triangles.len() < TICKING_TRIANGLES {
            build_tree(&triangles)
        } else {
            build_tree_cancellable(&triangles, progress)?
        };
        if !progress(0.85) {
            return None;
        }
        // Lay the triangles out in the BVH's leaf order, so that a leaf's triangles are
        // contiguous in memory, and make the BVH index them directly.
        let order = std::mem::take(&mut bvh.primitive_indices);
        let corners: Vec<[Vec3; 3]> = order.iter().map(|&i| corners[i as usize]).collect();
        let face: Vec<u32> = order.iter().map(|&i| face[i as usize]).collect();
        let simd: Vec<Triangle> = order.iter().map(|&i| triangles[i as usize]).collect();
        bvh.primitive_indices = (0..order.len() as u32).collect();
        let built = Self::assemble(bvh, corners, face, simd, dropped);
        progress(1.0).then_some(built)
    }

    /// The BVH with its triangles in leaf order, as the builder and the cache both end.
    fn assemble(bvh: Bvh2, corners: Vec<[Vec3; 3]>, face: Vec<u32>, simd: Vec<Triangle>, dropped: Dropped) -> Self {
        let bounds = simd.par_iter().map(|t| t.aabb()).collect();
        Self {
            bvh,
            corners,
            face,
            bounds,
            simd,
            dropped,
        }
    }

    /// The BVH as plain data, for a persistent cache (rebuilding takes longer than reading:
    /// 0.15 s against a few ms for 200k triangles).
    pub fn to_parts(&self) -> BvhParts {
        let parts = self.parts();
        BvhParts {
            nodes: parts.nodes().collect(),
            corners: parts.corners.to_vec(),
            face: parts.face.to_vec(),
            dropped: parts.dropped,
            max_depth: parts.max_depth,
        }
    }

    /// What [`to_parts`](Self::to_parts) copies, borrowed: to write a large BVH out without
    /// a copy of it.
    pub fn parts(&self) -> BorrowedParts<'_> {
        BorrowedParts {
            bvh: &self.bvh,
            corners: &self.corners,
            face: &self.face,
            dropped: self.dropped,
            max_depth: self.bvh.max_depth,
        }
    }

    /// Rebuilds the BVH from [`to_parts`](Self::to_parts)'s data, checking that every index
    /// is in range and every inner node's children come after it (so traversal ends).
    pub fn from_parts(parts: BvhParts) -> Result<Self, InvalidBvh> {
        let BvhParts {
            nodes,
            corners,
            face,
            dropped,
            max_depth,
        } = parts;
        if max_depth > 1 << 16 {
            return Err(InvalidBvh::TooDeep(max_depth));
        }
        if corners.len() != face.len() {
            return Err(InvalidBvh::Mismatch {
                triangles: corners.len(),
                faces: face.len(),
            });
        }
        if nodes.is_empty() != corners.is_empty() {
            return Err(InvalidBvh::Emptiness);
        }
        // A tree: leaves in range, the root nobody's child, no node anybody's child twice (so
        // traversal from the root visits each node once and ends), and its depth measured.
        let mut parent_seen = vec![false; nodes.len()];
        for (i, n) in nodes.iter().enumerate() {
            if n.prim_count > 0 {
                if n.first_index as u64 + n.prim_count as u64 > corners.len() as u64 {
                    return Err(InvalidBvh::LeafPastTriangles(i));
                }
                continue;
            }
            let first = n.first_index as usize;
            if first == 0 || first + 1 >= nodes.len() {
                return Err(InvalidBvh::ChildOutside(i));
            }
            for c in [first, first + 1] {
                if std::mem::replace(&mut parent_seen[c], true) {
                    return Err(InvalidBvh::TwoParents(c));
                }
            }
        }
        let mut depth = 0;
        let mut level = if nodes.is_empty() { vec![] } else { vec![0usize] };
        while !level.is_empty() {
            depth += 1;
            level = level
                .iter()
                .filter(|&&i| nodes[i].prim_count == 0)
                .flat_map(|&i| [nodes[i].first_index as usize, nodes[i].first_index as usize + 1])
                .collect();
        }
        let max_depth = max_depth.max(depth + 1);
        let mut bvh = Bvh2 {
            nodes: nodes
                .par_iter()
                .map(|n| {
                    obvhs::bvh2::node::Bvh2Node::new(
                        Aabb::new(Vec3A::from(n.min), Vec3A::from(n.max)),
                        n.prim_count,
                        n.first_index,
                    )
                })
                .collect(),
            primitive_indices: (0..corners.len() as u32).into_par_iter().collect(),
            max_depth,
            ..Bvh2::default()
        };
        bvh.children_are_ordered_after_parents = true;
        let simd = simd_triangles(&corners);
        Ok(Self::assemble(bvh, corners, face, simd, dropped))
    }

    /// Number of triangles in the BVH.
    pub fn len(&self) -> usize {
        self.corners.len()
    }

    /// True when no triangle can be hit.
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    /// Corner positions of kept triangle `i`.
    pub fn corners(&self, i: usize) -> &[Vec3; 3] {
        &self.corners[i]
    }

    /// Corner positions of kept triangle `i`, SIMD-aligned.
    #[inline]
    pub fn corners_simd(&self, i: usize) -> [Vec3A; 3] {
        let t = &self.simd[i];
        [t.v0, t.v1, t.v2]
    }

    /// The mesh's index of kept triangle `i`.
    pub fn mesh_face(&self, i: usize) -> u32 {
        self.face[i]
    }

    /// Calls `visit` with every kept triangle whose bounding box overlaps `[min, max]`.
    pub fn for_each_overlapping(&self, min: Vec3, max: Vec3, mut visit: impl FnMut(usize)) {
        if self.corners.is_empty() {
            return;
        }
        let query = Aabb::new(Vec3A::from(min), Vec3A::from(max));
        let (min, max) = (Vec3A::from(min), Vec3A::from(max));
        self.bvh.aabb_traverse(query, |bvh, node_index| {
            let node = &bvh.nodes[node_index as usize];
            for t in node.first_index as usize..(node.first_index + node.prim_count) as usize {
                // A leaf holds several triangles: test each one's own box.
                let b = &self.bounds[t];
                if b.min.cmple(max).all() && b.max.cmpge(min).all() {
                    visit(t);
                }
            }
            true
        });
    }

    /// The closest hit of a ray (any direction, `t` in `[t_min, t_max]`) and its triangle.
    pub fn closest_hit(&self, origin: Vec3, direction: Vec3, t_min: f32, t_max: f32) -> Option<(f32, usize)> {
        if self.corners.is_empty() {
            return None;
        }
        let ray = obvhs::ray::Ray::new(Vec3A::from(origin), Vec3A::from(direction), t_min, t_max);
        let mut best: Option<(f32, usize)> = None;
        let mut hit = obvhs::ray::RayHit::none();
        self.bvh.ray_traverse(ray, &mut hit, |ray, prim| {
            let c = &self.corners[prim];
            match intersect_ray(Vec3::from(ray.origin), Vec3::from(ray.direction), c) {
                Some(t) if t >= t_min && t <= t_max && best.is_none_or(|(b, i)| t < b || (t == b && prim < i)) => {
                    best = Some((t, prim));
                    t
                }
                _ => f32::INFINITY,
            }
        });
        best
    }
}

/// Möller–Trumbore: the ray parameter where the line `origin + t direction` crosses the
/// triangle, if it does (both signs of `t`).
pub fn intersect_ray(origin: Vec3, direction: Vec3, [a, b, c]: &[Vec3; 3]) -> Option<f32> {
    let (e1, e2) = (*b - *a, *c - *a);
    let p = direction.cross(e2);
    let det = e1.dot(p);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - *a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = direction.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some(e2.dot(q) * inv)
}
