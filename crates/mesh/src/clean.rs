//! Cleaning a scan for the pipeline: degenerate and duplicate faces removed, non-manifold
//! edges and vertices split so that every edge has at most two faces and the faces around
//! every vertex form one fan, small components dropped on request, vertices welded by exact
//! position on request, and unreferenced vertices removed. Every step is a sort or a pass
//! over the faces (no quadratic loop), and the result depends on the input's order only,
//! never on the thread count.
//!
//! Surviving vertices keep their relative order and the copies made by splitting come after
//! them, so on a mesh that needs no change the indices are unchanged.

use petgraph::unionfind::UnionFind;
use rayon::prelude::*;

use crate::adjacency::VertexFaces;
use crate::stats::is_degenerate;
use crate::{Mesh, MeshError};

/// What [`Mesh::clean`] does beyond what it always does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanOptions {
    /// Merge vertices at bit-for-bit equal positions first (as [`Mesh::weld_exact`]).
    pub weld: bool,
    /// Drop connected components (faces joined through edges) with fewer faces than this;
    /// 0 keeps every component.
    pub min_component_faces: usize,
}

/// What [`Mesh::clean`] changed, in counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanReport {
    /// Vertices merged into an earlier one at the same position (with `weld`).
    pub welded_vertices: usize,
    /// Faces removed for a repeated vertex or zero area.
    pub degenerate_faces: usize,
    /// Faces removed for having the same three vertices as an earlier face.
    pub duplicate_faces: usize,
    /// Edges that had more than two faces (after the removals above), now split.
    pub nonmanifold_edges: usize,
    /// Copies of vertices made to split non-manifold edges and vertices.
    pub split_vertices: usize,
    /// Components dropped for having fewer faces than `min_component_faces`.
    pub small_components: usize,
    /// The faces those components had.
    pub small_component_faces: usize,
    /// Vertices removed because no face uses them any more (or none ever did).
    pub unreferenced_vertices: usize,
}

impl CleanReport {
    /// Whether anything changed.
    pub fn changed(&self) -> bool {
        *self != CleanReport::default()
    }

    /// Each change as a phrase, e.g. `"1250 duplicate faces removed"`, in a fixed order.
    pub fn changes(&self) -> Vec<String> {
        [
            (self.welded_vertices, "vertices welded at equal positions"),
            (self.degenerate_faces, "degenerate faces removed"),
            (self.duplicate_faces, "duplicate faces removed"),
            (self.nonmanifold_edges, "non-manifold edges split"),
            (self.split_vertices, "vertex copies made to split them and bowties"),
            (self.small_components, "small components removed"),
            (self.small_component_faces, "faces in those components"),
            (self.unreferenced_vertices, "unreferenced vertices removed"),
        ]
        .into_iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect()
    }
}

/// A cleaned mesh, with where each of its vertices came from.
#[derive(Clone, Debug)]
pub struct Cleaned {
    /// The mesh.
    pub mesh: Mesh,
    /// For each vertex of `mesh`, the vertex of the input it copies.
    pub source: Vec<u32>,
    /// What changed.
    pub report: CleanReport,
}

/// The undirected key of an edge.
fn edge_key(a: u32, b: u32) -> u64 {
    (u64::from(a.min(b)) << 32) | u64::from(a.max(b))
}

/// For every face and each of its edges `(t[k], t[k + 1])`, how many faces use that edge.
fn edge_face_counts(triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut edges: Vec<(u64, u32)> = triangles
        .par_iter()
        .enumerate()
        .flat_map_iter(|(f, t)| (0..3).map(move |k| (edge_key(t[k], t[(k + 1) % 3]), (f * 3 + k) as u32)))
        .collect();
    edges.par_sort_unstable();
    let mut counts = vec![[0u32; 3]; triangles.len()];
    for run in edges.chunk_by(|a, b| a.0 == b.0) {
        for &(_, slot) in run {
            counts[slot as usize / 3][slot as usize % 3] = run.len() as u32;
        }
    }
    counts
}

/// Splits every vertex whose faces form more than one fan, faces joined through the edges at
/// the vertex that have exactly two faces (an edge with more joins none of them). The fan
/// holding the vertex's lowest face keeps it; each other fan gets a copy, numbered after
/// every existing vertex in (vertex, fan) order. `counts` are [`edge_face_counts`] of the
/// triangles. Returns the copies' sources.
fn split_fans(vertex_count: usize, triangles: &mut [[u32; 3]], counts: &[[u32; 3]]) -> Vec<u32> {
    let adjacency = VertexFaces::new(vertex_count, triangles);
    let tris: &[[u32; 3]] = triangles;
    // Per vertex: the fan of each of its faces (in adjacency order) and the number of fans.
    let fans: Vec<(Vec<u32>, u32)> = (0..vertex_count)
        .into_par_iter()
        .map(|v| {
            let faces = adjacency.faces(v);
            if faces.len() < 2 {
                return (Vec::new(), 1);
            }
            let mut corners: Vec<(u32, u32)> = Vec::with_capacity(2 * faces.len());
            for (i, &f) in faces.iter().enumerate() {
                let t = tris[f as usize];
                for k in 0..3 {
                    let (a, b) = (t[k], t[(k + 1) % 3]);
                    if counts[f as usize][k] == 2 && (a as usize == v) != (b as usize == v) {
                        corners.push((if a as usize == v { b } else { a }, i as u32));
                    }
                }
            }
            corners.sort_unstable();
            let mut sets = UnionFind::<u32>::new(faces.len());
            for run in corners.chunk_by(|a, b| a.0 == b.0) {
                for w in run.windows(2) {
                    sets.union(w[0].1, w[1].1);
                }
            }
            // Label the fans in order of their lowest face.
            let mut label_of_root = vec![u32::MAX; faces.len()];
            let mut labels = Vec::with_capacity(faces.len());
            let mut next = 0;
            for i in 0..faces.len() {
                let root = sets.find_mut(i as u32) as usize;
                if label_of_root[root] == u32::MAX {
                    label_of_root[root] = next;
                    next += 1;
                }
                labels.push(label_of_root[root]);
            }
            (labels, next)
        })
        .collect();
    // Number the copies: vertex v's fan j > 0 becomes first_copy[v] + j - 1.
    let mut first_copy = Vec::with_capacity(vertex_count);
    let mut sources = Vec::new();
    for (v, (_, count)) in fans.iter().enumerate() {
        first_copy.push((vertex_count + sources.len()) as u32);
        sources.extend(std::iter::repeat_n(v as u32, *count as usize - 1));
    }
    if sources.is_empty() {
        return sources;
    }
    triangles.par_iter_mut().enumerate().for_each(|(f, t)| {
        for c in t.iter_mut() {
            let v = *c as usize;
            let (labels, _) = &fans[v];
            if labels.is_empty() {
                continue;
            }
            let i = adjacency
                .faces(v)
                .binary_search(&(f as u32))
                .expect("a face is listed under its corners");
            let label = labels[i];
            if label > 0 {
                *c = first_copy[v] + label - 1;
            }
        }
    });
    sources
}

impl Mesh {
    /// The mesh cleaned for the pipeline (see the module's documentation), with a report of
    /// what changed and the source of every vertex.
    pub fn clean(&self, options: &CleanOptions) -> Result<Cleaned, MeshError> {
        let mut report = CleanReport::default();
        let (base, mut source): (std::borrow::Cow<'_, Mesh>, Vec<u32>) = if options.weld {
            let (welded, remap) = self.weld_exact();
            let mut first = vec![u32::MAX; welded.vertex_count()];
            for (old, &new) in remap.iter().enumerate().rev() {
                first[new as usize] = old as u32;
            }
            report.welded_vertices = self.vertex_count() - welded.vertex_count();
            (std::borrow::Cow::Owned(welded), first)
        } else {
            (
                std::borrow::Cow::Borrowed(self),
                (0..self.vertex_count() as u32).collect(),
            )
        };
        let mesh: &Mesh = &base;

        // Degenerate faces, then exact duplicates (same three vertices in any order): the
        // first occurrence is kept.
        let degenerate: Vec<bool> = (0..mesh.triangle_count())
            .into_par_iter()
            .map(|f| is_degenerate(mesh.triangles()[f], mesh.triangle_positions(f)))
            .collect();
        report.degenerate_faces = degenerate.iter().filter(|&&d| d).count();
        let mut keyed: Vec<([u32; 3], u32)> = mesh
            .triangles()
            .par_iter()
            .enumerate()
            .filter(|(f, _)| !degenerate[*f])
            .map(|(f, t)| {
                let mut k = *t;
                k.sort_unstable();
                (k, f as u32)
            })
            .collect();
        keyed.par_sort_unstable();
        let mut keep = vec![false; mesh.triangle_count()];
        for run in keyed.chunk_by(|a, b| a.0 == b.0) {
            keep[run[0].1 as usize] = true;
            report.duplicate_faces += run.len() - 1;
        }
        let mut triangles: Vec<[u32; 3]> = mesh
            .triangles()
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(t, _)| *t)
            .collect();

        // Non-manifold edges and vertices: split the fans. That is enough for edges too: at a
        // vertex, each face has two edges, so a fan (joined through two-face edges only) is a
        // path or a cycle of faces, and a face on an edge with more than two faces is joined
        // through its other edge only: an end of a path. So a fan holds at most two of that
        // edge's faces, and after the split no edge has more than two.
        let counts = edge_face_counts(&triangles);
        {
            let mut keys: Vec<u64> = triangles
                .par_iter()
                .zip(&counts)
                .flat_map_iter(|(t, c)| {
                    (0..3)
                        .filter(|&k| c[k] > 2)
                        .map(move |k| edge_key(t[k], t[(k + 1) % 3]))
                })
                .collect();
            keys.par_sort_unstable();
            keys.dedup();
            report.nonmanifold_edges = keys.len();
        }
        let before = source.len();
        let copies = split_fans(source.len(), &mut triangles, &counts);
        let copied: Vec<u32> = copies.iter().map(|&v| source[v as usize]).collect();
        source.extend(copied);
        report.split_vertices = source.len() - before;

        // Small components: faces joined through shared vertices (after splitting, that is
        // through edges or manifold vertices).
        if options.min_component_faces > 0 {
            let mut sets = UnionFind::<u32>::new(source.len());
            for t in &triangles {
                sets.union(t[0], t[1]);
                sets.union(t[0], t[2]);
            }
            let roots: Vec<u32> = triangles.iter().map(|t| sets.find_mut(t[0])).collect();
            let mut size = vec![0usize; source.len()];
            for &r in &roots {
                size[r as usize] += 1;
            }
            let small = |r: u32| size[r as usize] < options.min_component_faces;
            report.small_components = size
                .iter()
                .filter(|&&s| s > 0 && s < options.min_component_faces)
                .count();
            report.small_component_faces = roots.iter().filter(|&&r| small(r)).count();
            triangles = triangles
                .into_iter()
                .zip(roots)
                .filter(|&(_, r)| !small(r))
                .map(|(t, _)| t)
                .collect();
        }

        // Compact: drop vertices no face uses, keeping the order.
        let mut used = vec![false; source.len()];
        for t in &triangles {
            for &v in t {
                used[v as usize] = true;
            }
        }
        let mut new_index = vec![u32::MAX; source.len()];
        let mut kept = Vec::with_capacity(source.len());
        for (v, &u) in used.iter().enumerate() {
            if u {
                new_index[v] = kept.len() as u32;
                kept.push(v);
            }
        }
        // Copies were each made for a face; the vertices dropped are the input's (or copies
        // whose faces went with a small component, which the input's count then includes).
        report.unreferenced_vertices = source.len() - kept.len();
        for t in &mut triangles {
            *t = t.map(|v| new_index[v as usize]);
        }
        let source: Vec<u32> = kept.iter().map(|&v| source[v]).collect();
        let cleaned = self.gather(&source, triangles)?;
        Ok(Cleaned {
            mesh: cleaned,
            source,
            report,
        })
    }

    /// A mesh whose vertex `i` copies vertex `source[i]` of this one (position, attributes and
    /// fields), with new triangles.
    fn gather(&self, source: &[u32], triangles: Vec<[u32; 3]>) -> Result<Mesh, MeshError> {
        let pick = |i: &u32| *i as usize;
        let mut out = Mesh::new(source.iter().map(|i| self.positions[pick(i)]).collect(), triangles)?;
        out.normals = self
            .normals
            .as_deref()
            .map(|n| source.iter().map(|i| n[pick(i)]).collect());
        out.uvs = self.uvs.as_deref().map(|n| source.iter().map(|i| n[pick(i)]).collect());
        out.colors = self
            .colors
            .as_deref()
            .map(|n| source.iter().map(|i| n[pick(i)]).collect());
        for (name, values) in &self.fields {
            out.fields
                .insert(name.clone(), source.iter().map(|i| values[pick(i)]).collect());
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;

    fn stats_clean(m: &Mesh) {
        let s = m.stats();
        assert_eq!(s.nonmanifold_edges, 0, "{s:?}");
        assert_eq!(s.nonmanifold_vertices, 0, "{s:?}");
        assert_eq!(s.duplicate_faces, 0, "{s:?}");
        assert_eq!(s.degenerate_faces, 0, "{s:?}");
        assert_eq!(s.isolated_vertices, 0, "{s:?}");
    }

    /// A closed octahedron: clean already.
    fn octahedron() -> Mesh {
        let p = vec![Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z];
        let t = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        Mesh::new(p, t).unwrap()
    }

    #[test]
    fn a_clean_mesh_is_unchanged() {
        let m = octahedron();
        let c = m.clean(&CleanOptions::default()).unwrap();
        assert!(!c.report.changed(), "{:?}", c.report);
        assert_eq!(c.mesh.triangles(), m.triangles());
        assert_eq!(c.mesh.positions(), m.positions());
        assert_eq!(c.source, (0..6).collect::<Vec<u32>>());
    }

    #[test]
    fn a_fin_on_an_edge_and_duplicates_are_split_and_removed() {
        let mut p = octahedron().positions().to_vec();
        p.push(Vec3::new(2.0, 2.0, 0.0)); // 6: a fin on edge 0-2
        p.push(Vec3::new(9.0, 9.0, 9.0)); // 7: isolated
        let mut t = octahedron().triangles().to_vec();
        t.push([0, 2, 6]); // the fin
        t.push([4, 2, 0]); // face 0 again, wound the other way
        t.push([0, 0, 2]); // degenerate
        let m = Mesh::new(p, t).unwrap();
        assert!(m.stats().nonmanifold_edges > 0);
        let c = m.clean(&CleanOptions::default()).unwrap();
        stats_clean(&c.mesh);
        assert_eq!(c.report.duplicate_faces, 1, "{:?}", c.report);
        assert_eq!(c.report.degenerate_faces, 1, "{:?}", c.report);
        assert_eq!(c.report.nonmanifold_edges, 1, "{:?}", c.report);
        assert_eq!(c.report.split_vertices, 2, "the fin gets its own copies of 0 and 2");
        assert_eq!(c.report.unreferenced_vertices, 1, "{:?}", c.report);
        assert_eq!(c.mesh.triangle_count(), 9);
        // Every vertex copies one of the input at the same position.
        for (i, &s) in c.source.iter().enumerate() {
            assert_eq!(c.mesh.positions()[i], m.positions()[s as usize]);
        }
        // The octahedron is intact: the fin's copies sit at 0 and 2's positions.
        assert_eq!(&c.mesh.triangles()[..8], octahedron().triangles());
    }

    #[test]
    fn a_bowtie_vertex_is_split_and_small_components_dropped() {
        // Two triangles touching at vertex 0 only, and a lone triangle far away.
        let p = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            -Vec3::X,
            -Vec3::Y,
            Vec3::splat(5.0),
            Vec3::new(6.0, 5.0, 5.0),
            Vec3::new(5.0, 6.0, 5.0),
        ];
        let t = vec![[0, 1, 2], [0, 3, 4], [5, 6, 7]];
        let m = Mesh::new(p, t).unwrap();
        assert_eq!(m.stats().nonmanifold_vertices, 1);
        let c = m
            .clean(&CleanOptions {
                min_component_faces: 2,
                ..CleanOptions::default()
            })
            .unwrap();
        // After the split, each triangle is its own component, smaller than 2: all dropped.
        assert_eq!(c.report.split_vertices, 1);
        assert_eq!(c.report.small_components, 3, "{:?}", c.report);
        assert_eq!(c.mesh.triangle_count(), 0);
        let kept = m.clean(&CleanOptions::default()).unwrap();
        stats_clean(&kept.mesh);
        assert_eq!(kept.mesh.vertex_count(), 9);
        assert_eq!(kept.source[8], 0, "the copy of the bowtie's centre comes last");
    }

    #[test]
    fn four_sheets_on_one_edge_paired_differently_at_its_ends_are_separated() {
        // Faces 0-1-a, 0-1-b, 0-1-c, 0-1-d; around vertex 0 the first two are joined (through
        // 0-a-b) and the last two (0-c-d), around vertex 1 the first and third (1-a-c) and the
        // second and fourth (1-b-d).
        let p = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(0.5, 1.0, 0.0),
            Vec3::new(0.5, 0.0, 1.0),
            Vec3::new(0.5, -1.0, 0.0),
            Vec3::new(0.5, 0.0, -1.0),
        ];
        let (a, b, c, d) = (2, 3, 4, 5);
        let t = vec![
            [0, 1, a],
            [1, 0, b],
            [0, 1, c],
            [1, 0, d],
            [0, a, b],
            [0, c, d],
            [1, a, c],
            [1, b, d],
        ];
        let m = Mesh::new(p, t).unwrap();
        assert_eq!(m.stats().nonmanifold_edges, 1);
        let c = m.clean(&CleanOptions::default()).unwrap();
        stats_clean(&c.mesh);
        assert_eq!(c.report.nonmanifold_edges, 1);
        assert_eq!(c.report.split_vertices, 2, "{:?}", c.report);
        assert_eq!(c.mesh.triangle_count(), 8);
        assert_eq!(c.source[6..], [0, 1]);
    }

    #[test]
    fn welding_merges_exact_positions_and_reports_them() {
        // Two triangles of a square, unwelded along the diagonal.
        let p = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::ZERO,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::Y,
        ];
        let m = Mesh::new(p, vec![[0, 1, 2], [3, 4, 5]]).unwrap();
        let c = m
            .clean(&CleanOptions {
                weld: true,
                ..CleanOptions::default()
            })
            .unwrap();
        assert_eq!(c.report.welded_vertices, 2);
        assert_eq!(c.mesh.vertex_count(), 4);
        assert_eq!(c.mesh.stats().boundary_edges, 4);
        assert_eq!(c.source, vec![0, 1, 2, 5]);
    }

    proptest::proptest! {
        /// Any soup of triangles over a few vertices (so that edges are shared by many faces,
        /// duplicates and bowties are common) comes out with every edge on at most two faces,
        /// one fan per vertex, no duplicate, degenerate or unused element, and every vertex
        /// where its source is.
        #[test]
        fn any_soup_comes_out_manifold(
            faces in proptest::collection::vec((0u32..7, 0u32..7, 0u32..7), 1..40),
            weld in proptest::bool::ANY,
        ) {
            let p: Vec<Vec3> = (0..8)
                .map(|i| {
                    let i = i % 7; // vertex 7 sits where vertex 0 is
                    Vec3::new(i as f32, (i * i % 5) as f32, (i * 3 % 7) as f32)
                })
                .collect();
            let t: Vec<[u32; 3]> = faces.iter().map(|&(a, b, c)| [a, b, if c == 0 { 7 } else { c }]).collect();
            let m = Mesh::new(p, t).unwrap();
            let c = m.clean(&CleanOptions { weld, min_component_faces: 0 }).unwrap();
            stats_clean(&c.mesh);
            for (i, &s) in c.source.iter().enumerate() {
                proptest::prop_assert_eq!(c.mesh.positions()[i], m.positions()[s as usize]);
            }
            let again = c.mesh.clean(&CleanOptions::default()).unwrap();
            proptest::prop_assert!(!again.report.changed(), "{:?}", again.report);
        }
    }
}
