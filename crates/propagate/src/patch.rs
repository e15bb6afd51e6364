//! Geodesic patches: the vertices within a geodesic distance of a centre, measured along mesh
//! edges (Dijkstra), the triangles among them, and a check that the patch is a topological
//! disc (one boundary loop, Euler characteristic 1), as a parameterization needs.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, HashMap};

use sample_mesh::{Mesh, VertexFaces};

/// A region of a mesh around a centre.
#[derive(Clone, Debug, PartialEq)]
pub struct Patch {
    /// The centre vertex.
    pub centre: u32,
    /// The patch's vertices (mesh indices), sorted.
    pub vertices: Vec<u32>,
    /// Geodesic distance of each of `vertices` from the centre.
    pub distance: Vec<f32>,
    /// The patch's triangles in local indices (into `vertices`).
    pub triangles: Vec<[u32; 3]>,
}

/// Why a patch is not a disc.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PatchError {
    /// The centre does not exist or is on no triangle.
    #[error("vertex {0} is on no triangle: the patch is empty")]
    Empty(u32),
    /// The centre's triangles all reach beyond the radius: the mesh is coarser than the scale.
    #[error(
        "every triangle at vertex {vertex} reaches beyond the radius {radius}: the nearest reaches {reach} from it; raise `exemplar.radius` (in eps) so the radius is at least that, or refine the mesh with a `subdivide` node after `load`"
    )]
    Coarse {
        /// The centre.
        vertex: u32,
        /// How far the centre's nearest triangle reaches: its farthest corner (mesh units).
        reach: f32,
        /// The radius asked for (mesh units).
        radius: f32,
    },
    /// An edge shared by more than two of the patch's triangles.
    #[error(
        "the patch has a non-manifold edge between vertices {0} and {1}: put a `clean` node after `load` (it splits such edges), or lower `exemplar.radius`"
    )]
    NonManifoldEdge(u32, u32),
    /// A vertex where the boundary touches itself.
    #[error(
        "the patch has a non-manifold vertex {0} (its boundary passes through it twice): put a `clean` node after `load`, or change `exemplar.radius` a little"
    )]
    NonManifoldVertex(u32),
    /// No boundary: the radius swallowed a closed component.
    #[error("the patch is closed (no boundary): the radius covers a whole closed component; lower `exemplar.radius`")]
    Closed,
    /// Several boundary loops: a hole inside the patch.
    #[error(
        "the patch has {0} boundary loops: there is a hole inside it (or the radius reaches around a handle); lower `exemplar.radius` to stay inside the hole's rim"
    )]
    Holes(usize),
    /// One loop but not a disc.
    #[error("the patch has Euler characteristic {0}, not 1: it has a handle; lower `exemplar.radius`")]
    Handles(i64),
}

#[derive(PartialEq)]
struct Item(f32, u32);

impl Eq for Item {}

impl Ord for Item {
    fn cmp(&self, other: &Self) -> Ordering {
        // A min-heap on distance; ties by index, so the order is deterministic.
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Geodesic distances (along edges) from `centre` to every vertex within `radius`.
pub fn geodesic_ball(mesh: &Mesh, adjacency: &VertexFaces, centre: u32, radius: f32) -> BTreeMap<u32, f32> {
    let positions = mesh.positions();
    let triangles = mesh.triangles();
    let mut done: BTreeMap<u32, f32> = BTreeMap::new();
    let mut best: HashMap<u32, f32> = HashMap::new();
    let mut heap = BinaryHeap::new();
    if (centre as usize) < positions.len() {
        heap.push(Item(0.0, centre));
        best.insert(centre, 0.0);
    }
    while let Some(Item(d, v)) = heap.pop() {
        if done.contains_key(&v) {
            continue;
        }
        done.insert(v, d);
        for &f in adjacency.faces(v as usize) {
            for &w in &triangles[f as usize] {
                if w == v || done.contains_key(&w) {
                    continue;
                }
                let nd = d + positions[v as usize].distance(positions[w as usize]);
                if nd <= radius && best.get(&w).is_none_or(|&b| nd < b) {
                    best.insert(w, nd);
                    heap.push(Item(nd, w));
                }
            }
        }
    }
    done
}

/// The patch of vertices within geodesic `radius` of `centre`: the triangles whose three
/// corners are within it, grown from the centre's first such triangle through edges shared by
/// exactly two of them. So a scan's flaws inside the radius are stepped around rather than
/// fatal: of faces with the same three vertices only the first counts, and a fin or a second
/// sheet on an edge is not entered through that edge. Not checked for topology; see
/// [`Patch::check_disc`].
pub fn patch(mesh: &Mesh, adjacency: &VertexFaces, centre: u32, radius: f32) -> Result<Patch, PatchError> {
    let ball = geodesic_ball(mesh, adjacency, centre, radius);
    let kept = patch_faces(mesh, adjacency, centre, radius, &ball)?;
    Ok(assemble(mesh, centre, &kept, &ball))
}

/// [`patch`]'s faces (mesh indices), cut from `ball`, the geodesic ball of `radius`.
fn patch_faces(
    mesh: &Mesh,
    adjacency: &VertexFaces,
    centre: u32,
    radius: f32,
    ball: &BTreeMap<u32, f32>,
) -> Result<BTreeSet<u32>, PatchError> {
    let triangles = mesh.triangles();
    let inside = |f: u32| triangles[f as usize].iter().all(|v| ball.contains_key(v));
    let mut faces: Vec<u32> = ball
        .keys()
        .flat_map(|&v| adjacency.faces(v as usize).iter().copied())
        .filter(|&f| inside(f))
        .collect();
    faces.sort_unstable();
    faces.dedup();
    // Duplicates: the first face with a set of three vertices stands for all.
    let mut first_with: HashMap<[u32; 3], u32> = HashMap::new();
    faces.retain(|&f| {
        let mut key = triangles[f as usize];
        key.sort_unstable();
        key[0] != key[1] && key[1] != key[2] && *first_with.entry(key).or_insert(f) == f
    });
    let mut edge_faces: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for &f in &faces {
        let t = triangles[f as usize];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            edge_faces.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let Some(&start) = faces.iter().find(|&&f| triangles[f as usize].contains(&centre)) else {
        let at = mesh.positions().get(centre as usize);
        // How far the centre's nearest triangle reaches: its farther corner along an edge.
        let reach = at.and_then(|&p| {
            adjacency
                .faces(centre as usize)
                .iter()
                .map(|&f| {
                    triangles[f as usize]
                        .iter()
                        .map(|&w| p.distance(mesh.positions()[w as usize]))
                        .fold(0.0f32, f32::max)
                })
                .min_by(f32::total_cmp)
        });
        return Err(match reach {
            Some(reach) => PatchError::Coarse {
                vertex: centre,
                reach,
                radius,
            },
            None => PatchError::Empty(centre),
        });
    };
    let mut kept: BTreeSet<u32> = [start].into();
    let mut stack = vec![start];
    while let Some(f) = stack.pop() {
        let t = triangles[f as usize];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let across = &edge_faces[&(a.min(b), a.max(b))];
            if across.len() != 2 {
                continue;
            }
            for &g in across {
                if kept.insert(g) {
                    stack.push(g);
                }
            }
        }
    }
    Ok(kept)
}

/// The patch made of the faces `kept`, with each vertex's geodesic distance: from `ball`, or
/// for a vertex beyond it (added by [`disc_patch`]'s filling) through its nearest corner
/// within it.
fn assemble(mesh: &Mesh, centre: u32, kept: &BTreeSet<u32>, ball: &BTreeMap<u32, f32>) -> Patch {
    let triangles = mesh.triangles();
    let positions = mesh.positions();
    let mut vertices: Vec<u32> = kept.iter().flat_map(|&f| triangles[f as usize]).collect();
    vertices.sort_unstable();
    vertices.dedup();
    let mut beyond: HashMap<u32, f32> = HashMap::new();
    for &f in kept {
        let t = triangles[f as usize];
        for &w in &t {
            if ball.contains_key(&w) {
                continue;
            }
            let through = t
                .iter()
                .filter_map(|u| {
                    ball.get(u)
                        .map(|d| d + positions[*u as usize].distance(positions[w as usize]))
                })
                .min_by(f32::total_cmp);
            if let Some(d) = through {
                let e = beyond.entry(w).or_insert(d);
                *e = e.min(d);
            }
        }
    }
    let far = ball.values().copied().fold(0.0f32, f32::max);
    let local: HashMap<u32, u32> = vertices.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
    Patch {
        centre,
        distance: vertices
            .iter()
            .map(|v| ball.get(v).or(beyond.get(v)).copied().unwrap_or(far))
            .collect(),
        triangles: kept.iter().map(|&f| triangles[f as usize].map(|v| local[&v])).collect(),
        vertices,
    }
}

/// A disc around a centre, as an exemplar needs one: the patch, its boundary loop, the radius
/// it was cut at and how many faces filling added.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscPatch {
    /// The patch.
    pub patch: Patch,
    /// Its one boundary loop (local indices).
    pub boundary: Vec<u32>,
    /// The geodesic radius used (mesh units): at most the radius asked for, unless the mesh's
    /// triangles at the centre all reach beyond it (see [`disc_patch`]).
    pub radius: f32,
    /// Faces beyond the radius added to fill islands the ball left out.
    pub filled: usize,
}

/// How many times [`disc_patch`] lowers the radius, and by what factor each time.
const SHRINK_STEPS: usize = 10;
const SHRINK: f32 = 0.85;

/// The disc an exemplar needs around `centre`: [`patch`] at `radius`, with the islands the
/// edge-geodesic ball leaves out filled (a vertex just beyond the radius ringed by vertices
/// within it makes a hole that the surface does not have); where that is still not a disc (a
/// hole in the mesh, a small closed part, a flaw the patch cannot step around) the largest
/// radius below it, in steps of 15% down to a fifth, that gives one. Where every triangle at
/// the centre reaches beyond `radius` (a CAD part's long triangles, a mesh coarser than the
/// scale) there is no patch at that radius, so it is raised to the least that holds one of
/// them whole (the reach of [`PatchError::Coarse`]; the caller sees it in
/// [`DiscPatch::radius`]). The error, when no radius does, is the one at the radius asked for.
pub fn disc_patch(mesh: &Mesh, adjacency: &VertexFaces, centre: u32, radius: f32) -> Result<DiscPatch, PatchError> {
    let first = disc_patch_within(mesh, adjacency, centre, radius);
    match first {
        Err(PatchError::Coarse { reach, .. }) if reach > radius => {
            disc_patch_within(mesh, adjacency, centre, reach).or(first)
        }
        _ => first,
    }
}

/// [`disc_patch`] at `radius` and below, never above.
fn disc_patch_within(mesh: &Mesh, adjacency: &VertexFaces, centre: u32, radius: f32) -> Result<DiscPatch, PatchError> {
    let mut first_error = None;
    // One Dijkstra: a smaller radius's ball is this one's vertices within it, at the same
    // distances (their shortest paths stay inside the smaller ball).
    let whole = geodesic_ball(mesh, adjacency, centre, radius);
    let mut r = radius;
    for _ in 0..=SHRINK_STEPS {
        let ball: BTreeMap<u32, f32> = whole.iter().filter(|e| *e.1 <= r).map(|(&v, &d)| (v, d)).collect();
        match patch_faces(mesh, adjacency, centre, r, &ball) {
            Ok(mut kept) => {
                let before = kept.len();
                fill_islands(mesh, adjacency, &mut kept);
                let p = assemble(mesh, centre, &kept, &ball);
                match p.check_disc() {
                    Ok(boundary) => {
                        return Ok(DiscPatch {
                            patch: p,
                            boundary,
                            radius: r,
                            filled: kept.len() - before,
                        });
                    }
                    Err(e) => {
                        first_error.get_or_insert(e);
                    }
                }
            }
            // Smaller radii only make a coarse mesh's problem worse.
            Err(e @ (PatchError::Coarse { .. } | PatchError::Empty(_))) => return Err(first_error.unwrap_or(e)),
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
        r *= SHRINK;
    }
    Err(first_error.expect("at least one radius was tried"))
}

/// Adds the mesh's faces across every boundary loop of `kept` but the longest (the outer
/// rim), a ring at a time, while that finds faces (at most a few rings: islands are small).
fn fill_islands(mesh: &Mesh, adjacency: &VertexFaces, kept: &mut BTreeSet<u32>) {
    let triangles = mesh.triangles();
    let positions = mesh.positions();
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let sorted = |f: u32| {
        let mut k = triangles[f as usize];
        k.sort_unstable();
        k
    };
    for _ in 0..4 {
        let mut count: HashMap<(u32, u32), usize> = HashMap::new();
        for &f in kept.iter() {
            let t = triangles[f as usize];
            for k in 0..3 {
                *count.entry(key(t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        // Boundary edges, grouped into loops by the vertices they share (union of edges).
        let boundary: Vec<(u32, u32)> = {
            let mut b: Vec<(u32, u32)> = count.iter().filter(|e| *e.1 == 1).map(|e| *e.0).collect();
            b.sort_unstable();
            b
        };
        if boundary.is_empty() {
            return;
        }
        let mut index: HashMap<u32, usize> = HashMap::new();
        for &(a, b) in &boundary {
            for v in [a, b] {
                let n = index.len();
                index.entry(v).or_insert(n);
            }
        }
        let mut sets = petgraph::unionfind::UnionFind::<usize>::new(index.len());
        for &(a, b) in &boundary {
            sets.union(index[&a], index[&b]);
        }
        let mut length: HashMap<usize, f32> = HashMap::new();
        for &(a, b) in &boundary {
            *length.entry(sets.find_mut(index[&a])).or_default() +=
                positions[a as usize].distance(positions[b as usize]);
        }
        let Some(outer) = length
            .iter()
            .max_by(|x, y| x.1.total_cmp(y.1).then(y.0.cmp(x.0)))
            .map(|(&root, _)| root)
        else {
            return;
        };
        let present: std::collections::HashSet<[u32; 3]> = kept.iter().map(|&f| sorted(f)).collect();
        let mut add: BTreeSet<u32> = BTreeSet::new();
        for &(a, b) in &boundary {
            if sets.find_mut(index[&a]) == outer {
                continue;
            }
            for &f in adjacency.faces(a as usize) {
                let t = triangles[f as usize];
                let k = sorted(f);
                if kept.contains(&f) || !t.contains(&b) || k[0] == k[1] || k[1] == k[2] || present.contains(&k) {
                    continue;
                }
                add.insert(f);
            }
        }
        if add.is_empty() {
            return;
        }
        kept.extend(add);
    }
}

impl Patch {
    /// The boundary loops, each a cycle of local vertex indices in the direction the
    /// triangles' orientation gives (interior on the left); non-manifold edges or vertices
    /// are errors.
    pub fn boundary_loops(&self) -> Result<Vec<Vec<u32>>, PatchError> {
        let mut count: HashMap<(u32, u32), usize> = HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        let mut edges: Vec<(u32, u32)> = count.iter().filter(|e| *e.1 > 2).map(|e| *e.0).collect();
        edges.sort_unstable();
        if let Some(&(a, b)) = edges.first() {
            return Err(PatchError::NonManifoldEdge(
                self.vertices[a as usize],
                self.vertices[b as usize],
            ));
        }
        // Boundary edges, oriented as in their triangle.
        let mut next: BTreeMap<u32, u32> = BTreeMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if count[&(a.min(b), a.max(b))] == 1 && next.insert(a, b).is_some() {
                    return Err(PatchError::NonManifoldVertex(self.vertices[a as usize]));
                }
            }
        }
        let mut loops = Vec::new();
        while let Some((&start, _)) = next.iter().next() {
            let mut cycle = vec![start];
            let mut at = next.remove(&start).expect("present");
            while at != start {
                cycle.push(at);
                at = next
                    .remove(&at)
                    .ok_or(PatchError::NonManifoldVertex(self.vertices[at as usize]))?;
            }
            loops.push(cycle);
        }
        Ok(loops)
    }

    /// The single boundary loop of a topological disc, or why the patch is not one.
    pub fn check_disc(&self) -> Result<Vec<u32>, PatchError> {
        let loops = self.boundary_loops()?;
        let mut edges: Vec<(u32, u32)> = self
            .triangles
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]))))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        let chi = self.vertices.len() as i64 - edges.len() as i64 + self.triangles.len() as i64;
        match loops.len() {
            0 => Err(PatchError::Closed),
            1 if chi == 1 => Ok(loops.into_iter().next().expect("one loop")),
            1 => Err(PatchError::Handles(chi)),
            n => Err(PatchError::Holes(n)),
        }
    }
}
