//! Geodesic patches: the vertices within a geodesic distance of a centre, measured along mesh
//! edges (Dijkstra), the triangles among them, and a check that the patch is a topological
//! disc (one boundary loop, Euler characteristic 1), as a parameterization needs.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap, HashMap};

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
    /// The centre does not exist or has no triangle within the radius.
    #[error(
        "vertex {0} has no triangle within the radius: the patch is empty (radius too small, or an isolated vertex)"
    )]
    Empty(u32),
    /// An edge shared by more than two of the patch's triangles.
    #[error("the patch has a non-manifold edge between vertices {0} and {1}")]
    NonManifoldEdge(u32, u32),
    /// A vertex where the boundary touches itself.
    #[error("the patch has a non-manifold vertex {0} (its boundary passes through it twice)")]
    NonManifoldVertex(u32),
    /// No boundary: the radius swallowed a closed component.
    #[error("the patch is closed (no boundary): the radius covers a whole closed component")]
    Closed,
    /// Several boundary loops: a hole inside the patch.
    #[error("the patch has {0} boundary loops: there is a hole inside it (or the radius reaches around a handle)")]
    Holes(usize),
    /// One loop but not a disc.
    #[error("the patch has Euler characteristic {0}, not 1: it has a handle")]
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
/// corners are within it, the edge-connected piece containing the centre. Not checked for
/// topology; see [`Patch::check_disc`].
pub fn patch(mesh: &Mesh, adjacency: &VertexFaces, centre: u32, radius: f32) -> Result<Patch, PatchError> {
    let ball = geodesic_ball(mesh, adjacency, centre, radius);
    let triangles = mesh.triangles();
    // Candidate faces: every corner in the ball, reached from the centre's faces through
    // shared edges.
    let inside = |f: u32| triangles[f as usize].iter().all(|v| ball.contains_key(v));
    let mut edge_faces: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    let mut faces: Vec<u32> = ball
        .keys()
        .flat_map(|&v| adjacency.faces(v as usize).iter().copied())
        .filter(|&f| inside(f))
        .collect();
    faces.sort_unstable();
    faces.dedup();
    for &f in &faces {
        let t = triangles[f as usize];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            edge_faces.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let start: Vec<u32> = faces
        .iter()
        .copied()
        .filter(|&f| triangles[f as usize].contains(&centre))
        .collect();
    if start.is_empty() {
        return Err(PatchError::Empty(centre));
    }
    let mut kept: std::collections::BTreeSet<u32> = start.iter().copied().collect();
    let mut stack = start;
    while let Some(f) = stack.pop() {
        let t = triangles[f as usize];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            for &g in &edge_faces[&(a.min(b), a.max(b))] {
                if kept.insert(g) {
                    stack.push(g);
                }
            }
        }
    }
    let mut vertices: Vec<u32> = kept.iter().flat_map(|&f| triangles[f as usize]).collect();
    vertices.sort_unstable();
    vertices.dedup();
    let local: HashMap<u32, u32> = vertices.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
    Ok(Patch {
        centre,
        distance: vertices.iter().map(|v| ball[v]).collect(),
        triangles: kept.iter().map(|&f| triangles[f as usize].map(|v| local[&v])).collect(),
        vertices,
    })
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
