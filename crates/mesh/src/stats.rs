//! Topology statistics of a mesh, as `sample info` reports them. Everything is computed
//! from vertex indices as stored: unwelded patches count as separate components, exactly as a
//! user's file is.

use glam::Vec3;
use petgraph::unionfind::UnionFind;
use rayon::prelude::*;

use crate::Mesh;

/// Counts that describe how clean a mesh is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MeshStats {
    /// Connected components of the faces (two faces are connected when they share a vertex).
    pub components: usize,
    /// Vertices used by no face.
    pub isolated_vertices: usize,
    /// Undirected edges used by exactly one face.
    pub boundary_edges: usize,
    /// Undirected edges used by more than two faces.
    pub nonmanifold_edges: usize,
    /// Faces with a repeated vertex index or (relative to their longest edge) zero area.
    pub degenerate_faces: usize,
    /// Vertices whose position equals that of an earlier vertex exactly.
    pub duplicate_positions: usize,
    /// Faces with the same three vertices as an earlier face (in any order): the pair makes
    /// its edges look closed.
    pub duplicate_faces: usize,
    /// Edges shared by exactly two faces that run along it the same way: one of the two is
    /// wound the other way round (flipped normals).
    pub inconsistent_edges: usize,
    /// Vertices whose faces form more than one fan (faces joined through edges at the
    /// vertex): a bowtie, two sheets touching at a point.
    pub nonmanifold_vertices: usize,
}

/// Relative height below which a triangle counts as having zero area: the area over the
/// squared longest edge, i.e. the sliver's height over its base.
const DEGENERATE_RELATIVE_HEIGHT: f32 = 1e-7;

/// True when the triangle has a repeated index or no area to speak of.
pub fn is_degenerate(t: [u32; 3], [a, b, c]: [Vec3; 3]) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return true;
    }
    let longest = (b - a)
        .length_squared()
        .max((c - b).length_squared())
        .max((a - c).length_squared());
    let twice_area = (b - a).cross(c - a).length();
    twice_area <= DEGENERATE_RELATIVE_HEIGHT * longest
}

pub(crate) fn compute(mesh: &Mesh) -> MeshStats {
    let tris = mesh.triangles();
    let n = mesh.vertex_count();

    // Components by union-find over vertices.
    let mut sets = UnionFind::<u32>::new(n);
    let mut used = vec![false; n];
    for t in tris {
        for &v in t {
            used[v as usize] = true;
        }
        for &v in &t[1..] {
            sets.union(t[0], v);
        }
    }
    let mut components = 0;
    let mut isolated_vertices = 0;
    for (v, &is_used) in used.iter().enumerate() {
        if !is_used {
            isolated_vertices += 1;
        } else if sets.find_mut(v as u32) == v as u32 {
            components += 1;
        }
    }

    // Edges: sort the undirected keys (with the direction each face runs along them), then
    // count run lengths.
    let mut edges: Vec<(u64, bool)> = tris
        .par_iter()
        .flat_map_iter(|t| {
            [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]
                .into_iter()
                .filter(|(a, b)| a != b)
                .map(|(a, b)| ((u64::from(a.min(b)) << 32) | u64::from(a.max(b)), a < b))
        })
        .collect();
    edges.par_sort_unstable();
    let (mut boundary_edges, mut nonmanifold_edges, mut inconsistent_edges) = (0, 0, 0);
    for run in edges.chunk_by(|a, b| a.0 == b.0) {
        match run.len() {
            1 => boundary_edges += 1,
            2 => inconsistent_edges += usize::from(run[0].1 == run[1].1),
            _ => nonmanifold_edges += 1,
        }
    }

    let mut faces: Vec<[u32; 3]> = tris
        .par_iter()
        .map(|t| {
            let mut k = *t;
            k.sort_unstable();
            k
        })
        .collect();
    faces.par_sort_unstable();
    let duplicate_faces = faces.windows(2).filter(|w| w[0] == w[1]).count();

    let nonmanifold_vertices = nonmanifold_vertex_count(mesh);

    let degenerate_faces = (0..tris.len())
        .into_par_iter()
        .filter(|&f| is_degenerate(tris[f], mesh.triangle_positions(f)))
        .count();

    let mut keys: Vec<[u32; 3]> = mesh
        .positions()
        .par_iter()
        .map(|p| (*p + Vec3::ZERO).to_array().map(f32::to_bits))
        .collect();
    keys.par_sort_unstable();
    let duplicate_positions = keys.windows(2).filter(|w| w[0] == w[1]).count();

    MeshStats {
        components,
        isolated_vertices,
        boundary_edges,
        nonmanifold_edges,
        degenerate_faces,
        duplicate_positions,
        duplicate_faces,
        inconsistent_edges,
        nonmanifold_vertices,
    }
}

/// Vertices around which the faces form more than one fan: faces are joined when they share
/// an edge at the vertex (the vertex and one more), and a manifold vertex has one group.
fn nonmanifold_vertex_count(mesh: &Mesh) -> usize {
    let adjacency = mesh.vertex_faces();
    let tris = mesh.triangles();
    (0..mesh.vertex_count())
        .into_par_iter()
        .filter(|&v| {
            let faces = adjacency.faces(v);
            if faces.len() < 2 {
                return false;
            }
            // The other two corners of each face, sorted: faces listed under one corner share
            // the edge from the vertex to it. Union-find over the faces (d log d, so a cone's
            // apex with thousands of faces is no problem).
            let mut corners: Vec<(u32, u32)> = Vec::with_capacity(2 * faces.len());
            for (k, &f) in faces.iter().enumerate() {
                let t = tris[f as usize];
                corners.extend(t.iter().filter(|&&x| x as usize != v).map(|&x| (x, k as u32)));
            }
            corners.sort_unstable();
            let mut fans = UnionFind::<u32>::new(faces.len());
            for run in corners.chunk_by(|a, b| a.0 == b.0) {
                for w in run.windows(2) {
                    fans.union(w[0].1, w[1].1);
                }
            }
            let first = fans.find_mut(0);
            (1..faces.len() as u32).any(|k| fans.find_mut(k) != first)
        })
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_on_a_small_mess() {
        // Two triangles sharing an edge, a third on the same edge (non-manifold), a separate
        // degenerate triangle, and an isolated vertex.
        let p = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::Z,
            Vec3::new(5.0, 0.0, 0.0),
            Vec3::new(6.0, 0.0, 0.0),
            Vec3::new(7.0, 0.0, 0.0),
            Vec3::new(9.0, 9.0, 9.0),
        ];
        let t = vec![[0, 1, 2], [1, 3, 2], [1, 2, 4], [5, 6, 7]];
        let m = Mesh::new(p.clone(), t).unwrap();
        let s = m.stats();
        assert_eq!(s.components, 2);
        assert_eq!(s.isolated_vertices, 1);
        assert_eq!(s.nonmanifold_edges, 1);
        // 0-1, 0-2, 1-3, 3-2, 1-4, 2-4 once each, plus the degenerate one's three edges.
        assert_eq!(s.boundary_edges, 9);
        assert_eq!(s.degenerate_faces, 1);
        assert_eq!(s.duplicate_positions, 0);
        assert_eq!(
            (s.duplicate_faces, s.inconsistent_edges, s.nonmanifold_vertices),
            (0, 0, 0)
        );
    }

    #[test]
    fn duplicate_faces_flipped_winding_and_bowties_are_counted() {
        // A square of two triangles, the second flipped; the first again, reordered; and a
        // triangle touching the square at vertex 3 only (a bowtie).
        let p = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(2.0, 1.0, 0.0),
            Vec3::new(1.0, 2.0, 0.0),
        ];
        let t = vec![[0, 1, 2], [1, 2, 3], [2, 0, 1], [3, 4, 5]];
        let s = Mesh::new(p, t).unwrap().stats();
        assert_eq!(s.duplicate_faces, 1);
        // 1-2 runs 1->2 in both [0, 1, 2] and [1, 2, 3] (and the duplicate makes it
        // non-manifold); 0-1 and 2-0 run the same way in the face and its duplicate.
        assert_eq!(s.inconsistent_edges, 2);
        assert_eq!(s.nonmanifold_vertices, 1);
    }
}
