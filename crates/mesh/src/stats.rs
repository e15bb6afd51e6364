//! Topology statistics of a mesh, as `sample info` reports them. Everything is computed
//! from vertex indices as stored: unwelded patches count as separate components, exactly as a
//! user's file is.

use glam::Vec3;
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
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let up = parent[parent[x as usize] as usize];
            parent[x as usize] = up;
            x = up;
        }
        x
    }
    let mut used = vec![false; n];
    for t in tris {
        for &v in t {
            used[v as usize] = true;
        }
        for &v in &t[1..] {
            let (ra, rb) = (find(&mut parent, t[0]), find(&mut parent, v));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    let mut components = 0;
    let mut isolated_vertices = 0;
    for (v, &is_used) in used.iter().enumerate() {
        if !is_used {
            isolated_vertices += 1;
        } else if find(&mut parent, v as u32) == v as u32 {
            components += 1;
        }
    }

    // Edges: sort the undirected keys, then count run lengths.
    let mut edges: Vec<u64> = tris
        .par_iter()
        .flat_map_iter(|t| {
            [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]
                .into_iter()
                .filter(|(a, b)| a != b)
                .map(|(a, b)| (u64::from(a.min(b)) << 32) | u64::from(a.max(b)))
        })
        .collect();
    edges.par_sort_unstable();
    let (mut boundary_edges, mut nonmanifold_edges) = (0, 0);
    for run in edges.chunk_by(|a, b| a == b) {
        match run.len() {
            1 => boundary_edges += 1,
            2 => {}
            _ => nonmanifold_edges += 1,
        }
    }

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
    }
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
        let m = Mesh::new(p, t).unwrap();
        let s = m.stats();
        assert_eq!(s.components, 2);
        assert_eq!(s.isolated_vertices, 1);
        assert_eq!(s.nonmanifold_edges, 1);
        // 0-1, 0-2, 1-3, 3-2, 1-4, 2-4 once each, plus the degenerate one's three edges.
        assert_eq!(s.boundary_edges, 9);
        assert_eq!(s.degenerate_faces, 1);
        assert_eq!(s.duplicate_positions, 0);
    }
}
