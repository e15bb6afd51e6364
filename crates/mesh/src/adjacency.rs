//! Vertex-to-face adjacency in compressed-row form: one allocation for all rows, faces of a
//! vertex in increasing order so that every sum over them is deterministic.

/// For each vertex, the faces that use it.
#[derive(Clone, Debug)]
pub struct VertexFaces {
    offsets: Vec<u32>,
    faces: Vec<u32>,
}

impl VertexFaces {
    /// Builds the adjacency of `vertex_count` vertices from triangles whose indices are in range.
    pub fn new(vertex_count: usize, triangles: &[[u32; 3]]) -> Self {
        let mut offsets = vec![0u32; vertex_count + 1];
        for t in triangles {
            for &v in t {
                offsets[v as usize + 1] += 1;
            }
        }
        for i in 0..vertex_count {
            offsets[i + 1] += offsets[i];
        }
        let mut cursor = offsets.clone();
        let mut faces = vec![0u32; offsets[vertex_count] as usize];
        for (f, t) in triangles.iter().enumerate() {
            for &v in t {
                let slot = &mut cursor[v as usize];
                faces[*slot as usize] = f as u32;
                *slot += 1;
            }
        }
        Self { offsets, faces }
    }

    /// The faces incident to vertex `v`, in increasing order (a face that uses `v` twice,
    /// as a degenerate one may, appears twice).
    pub fn faces(&self, v: usize) -> &[u32] {
        &self.faces[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }

    /// Number of vertices covered.
    pub fn vertex_count(&self) -> usize {
        self.offsets.len() - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_sorted() {
        let adj = VertexFaces::new(4, &[[0, 1, 2], [2, 1, 3], [3, 0, 2]]);
        assert_eq!(adj.faces(0), &[0, 2]);
        assert_eq!(adj.faces(2), &[0, 1, 2]);
        assert_eq!(adj.faces(3), &[1, 2]);
        assert_eq!(adj.vertex_count(), 4);
    }
}
