//! The triangle mesh at the centre of sample: positions, triangles, optional per-vertex
//! attributes and named scalar fields, plus the geometric queries every later stage needs
//! (bounding box, area-weighted normals, vertex-to-face adjacency, topology statistics).
//!
//! Architecture invariant: this crate knows nothing about files. A [`Mesh`] is always valid
//! (indices in range, finite positions, attribute arrays as long as the positions): the only
//! way to build one is [`Mesh::new`] (or the checked setters), which refuses anything else.
//! Welding coincident vertices is an explicit operation ([`Mesh::weld_exact`]), never implicit:
//! vertex indices are the identity that per-vertex fields and edited copies rely on. So is
//! cleaning ([`Mesh::clean`]), which reports the source of every vertex it keeps.

mod adjacency;
mod clean;
mod pick;
mod stats;

use std::collections::BTreeMap;

use glam::{Vec2, Vec3};
use rayon::prelude::*;

pub use adjacency::VertexFaces;
pub use clean::{CleanOptions, CleanReport, Cleaned};
pub use pick::{Pick, closest_point_on_triangle};
pub use stats::{MeshStats, is_degenerate};

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The smallest coordinate along each axis.
    pub min: Vec3,
    /// The largest coordinate along each axis.
    pub max: Vec3,
}

impl Aabb {
    /// The length of the box's diagonal (0 for an empty or single-point box).
    pub fn diagonal(&self) -> f32 {
        (self.max - self.min).length()
    }
}

/// Why a mesh could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    /// A position has a NaN or infinite coordinate.
    #[error("vertex {vertex} has a non-finite position {position:?}")]
    NonFinitePosition {
        /// Index of the offending vertex.
        vertex: usize,
        /// The position as stored.
        position: [f32; 3],
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but there are only {vertex_count} vertices")]
    IndexOutOfRange {
        /// Index of the offending triangle.
        face: usize,
        /// The out-of-range vertex index.
        index: u32,
        /// How many vertices the mesh has.
        vertex_count: usize,
    },
    /// A per-vertex attribute array does not have one entry per vertex.
    #[error("attribute `{name}` has {len} values for {vertex_count} vertices")]
    AttributeLength {
        /// Which attribute.
        name: String,
        /// Its length.
        len: usize,
        /// How many vertices the mesh has.
        vertex_count: usize,
    },
    /// More vertices than a `u32` index can address.
    #[error("{0} vertices is more than 32-bit indices can address")]
    TooManyVertices(usize),
}

/// A triangle mesh with optional per-vertex attributes.
///
/// Fields are private so that the invariants checked by [`Mesh::new`] always hold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    normals: Option<Vec<Vec3>>,
    uvs: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec3>>,
    fields: BTreeMap<String, Vec<f32>>,
}

/// The key two positions weld under exactly when they are equal as numbers: their bits, with
/// -0.0 made +0.0 first. `Mesh::weld_exact` and the STL loader's welding share it.
pub fn position_key(p: Vec3) -> [u32; 3] {
    (p + Vec3::ZERO).to_array().map(f32::to_bits)
}

impl Mesh {
    /// Builds a mesh from positions and triangles, checking that every position is finite
    /// and every index is in range.
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        if positions.len() > u32::MAX as usize {
            return Err(MeshError::TooManyVertices(positions.len()));
        }
        if let Some(vertex) = positions.par_iter().position_first(|p| !p.is_finite()) {
            return Err(MeshError::NonFinitePosition {
                vertex,
                position: positions[vertex].to_array(),
            });
        }
        let vertex_count = positions.len();
        if let Some(face) = triangles
            .par_iter()
            .position_first(|t| t.iter().any(|&i| i as usize >= vertex_count))
        {
            let index = *triangles[face]
                .iter()
                .find(|&&i| i as usize >= vertex_count)
                .expect("position_first found an out-of-range index");
            return Err(MeshError::IndexOutOfRange {
                face,
                index,
                vertex_count,
            });
        }
        Ok(Self {
            positions,
            triangles,
            ..Self::default()
        })
    }

    fn check_len(&self, name: &str, len: usize) -> Result<(), MeshError> {
        if len == self.positions.len() {
            Ok(())
        } else {
            Err(MeshError::AttributeLength {
                name: name.to_owned(),
                len,
                vertex_count: self.positions.len(),
            })
        }
    }

    /// Sets (or with `None` removes) the per-vertex normals.
    pub fn set_normals(&mut self, normals: Option<Vec<Vec3>>) -> Result<(), MeshError> {
        if let Some(n) = &normals {
            self.check_len("normal", n.len())?;
        }
        self.normals = normals;
        Ok(())
    }

    /// Sets (or with `None` removes) the per-vertex texture coordinates.
    pub fn set_uvs(&mut self, uvs: Option<Vec<Vec2>>) -> Result<(), MeshError> {
        if let Some(uv) = &uvs {
            self.check_len("uv", uv.len())?;
        }
        self.uvs = uvs;
        Ok(())
    }

    /// Sets (or with `None` removes) the per-vertex colours, linear RGB in `[0, 1]`.
    pub fn set_colors(&mut self, colors: Option<Vec<Vec3>>) -> Result<(), MeshError> {
        if let Some(c) = &colors {
            self.check_len("color", c.len())?;
        }
        self.colors = colors;
        Ok(())
    }

    /// Adds or replaces a named per-vertex scalar field.
    pub fn set_field(&mut self, name: &str, values: Vec<f32>) -> Result<(), MeshError> {
        self.check_len(name, values.len())?;
        self.fields.insert(name.to_owned(), values);
        Ok(())
    }

    /// Removes a named field, returning it.
    pub fn remove_field(&mut self, name: &str) -> Option<Vec<f32>> {
        self.fields.remove(name)
    }

    /// Vertex positions.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// Triangles as vertex index triples.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Per-vertex normals as stored in the file, if any.
    pub fn normals(&self) -> Option<&[Vec3]> {
        self.normals.as_deref()
    }

    /// Per-vertex texture coordinates, if any.
    pub fn uvs(&self) -> Option<&[Vec2]> {
        self.uvs.as_deref()
    }

    /// Per-vertex colours, if any.
    pub fn colors(&self) -> Option<&[Vec3]> {
        self.colors.as_deref()
    }

    /// Named per-vertex scalar fields, in name order.
    pub fn fields(&self) -> &BTreeMap<String, Vec<f32>> {
        &self.fields
    }

    /// One named field.
    pub fn field(&self, name: &str) -> Option<&[f32]> {
        self.fields.get(name).map(Vec::as_slice)
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The bounding box of all vertices, or `None` for a mesh without vertices.
    pub fn bounding_box(&self) -> Option<Aabb> {
        let first = *self.positions.first()?;
        let (min, max) = self
            .positions
            .par_iter()
            .fold(|| (first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)))
            .reduce(|| (first, first), |(a, b), (c, d)| (a.min(c), b.max(d)));
        Some(Aabb { min, max })
    }

    /// The bounding-box diagonal, 0 for an empty mesh.
    pub fn diagonal(&self) -> f32 {
        self.bounding_box().map_or(0.0, |b| b.diagonal())
    }

    /// Positions of a triangle's three corners.
    pub fn triangle_positions(&self, face: usize) -> [Vec3; 3] {
        self.triangles[face].map(|i| self.positions[i as usize])
    }

    /// A triangle's normal scaled by twice its area (the cross product of two edges).
    pub fn face_area_normal(&self, face: usize) -> Vec3 {
        let [a, b, c] = self.triangle_positions(face);
        (b - a).cross(c - a)
    }

    /// Vertex-to-face adjacency (compressed rows, faces in increasing order).
    pub fn vertex_faces(&self) -> VertexFaces {
        VertexFaces::new(self.positions.len(), &self.triangles)
    }

    /// Area-weighted vertex normals: the sum of the incident faces' area-scaled normals,
    /// normalised. A vertex with no incident face of non-zero area gets `Vec3::ZERO`.
    ///
    /// Deterministic: each vertex sums its faces in increasing face order.
    pub fn area_weighted_normals(&self, adjacency: &VertexFaces) -> Vec<Vec3> {
        let face_normals: Vec<Vec3> = (0..self.triangles.len())
            .into_par_iter()
            .map(|f| self.face_area_normal(f))
            .collect();
        (0..self.positions.len())
            .into_par_iter()
            .map(|v| {
                let sum: Vec3 = adjacency.faces(v).iter().map(|&f| face_normals[f as usize]).sum();
                sum.normalize_or_zero()
            })
            .collect()
    }

    /// Topology statistics (components, boundary and non-manifold edges, degenerate faces,
    /// duplicate positions).
    pub fn stats(&self) -> MeshStats {
        stats::compute(self)
    }

    /// Merges vertices whose positions are bit-for-bit equal (with `-0.0 == 0.0`), keeping the
    /// first occurrence. Returns the welded mesh and, for every old vertex, its new index.
    /// Attributes and fields of a merged vertex are those of its first occurrence.
    pub fn weld_exact(&self) -> (Mesh, Vec<u32>) {
        let mut first_of: std::collections::HashMap<[u32; 3], u32> =
            std::collections::HashMap::with_capacity(self.positions.len());
        let mut remap = Vec::with_capacity(self.positions.len());
        let mut kept = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            let key = position_key(*p);
            let next = kept.len() as u32;
            let id = *first_of.entry(key).or_insert_with(|| {
                kept.push(i);
                next
            });
            remap.push(id);
        }
        let pick3 = |v: &[Vec3]| kept.iter().map(|&i| v[i]).collect::<Vec<_>>();
        let mut welded = Mesh {
            positions: pick3(&self.positions),
            triangles: self.triangles.iter().map(|t| t.map(|i| remap[i as usize])).collect(),
            normals: self.normals.as_deref().map(pick3),
            uvs: self.uvs.as_deref().map(|uv| kept.iter().map(|&i| uv[i]).collect()),
            colors: self.colors.as_deref().map(pick3),
            fields: BTreeMap::new(),
        };
        for (name, values) in &self.fields {
            welded
                .fields
                .insert(name.clone(), kept.iter().map(|&i| values[i]).collect());
        }
        (welded, remap)
    }

    /// Midpoint subdivision: every triangle split in four at its edges' midpoints, which are
    /// shared between the triangles of an edge. Original vertices keep their indices (new ones
    /// follow, in edge order), so a vertex picked on the coarse mesh is the same point after.
    /// Vertex colours and scalar fields are interpolated; normals and UVs are dropped.
    pub fn subdivide_midpoint(&self) -> Mesh {
        let mut positions = self.positions.clone();
        let mut colors = self.colors.clone();
        let mut fields = self.fields.clone();
        let mut midpoint: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        let mut triangles = Vec::with_capacity(self.triangles.len() * 4);
        for t in &self.triangles {
            let mut m = [0u32; 3];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                m[k] = *midpoint.entry(key).or_insert_with(|| {
                    let (a, b) = (a as usize, b as usize);
                    positions.push((positions[a] + positions[b]) / 2.0);
                    if let Some(c) = &mut colors {
                        c.push((c[a] + c[b]) / 2.0);
                    }
                    for f in fields.values_mut() {
                        f.push((f[a] + f[b]) / 2.0);
                    }
                    (positions.len() - 1) as u32
                });
            }
            triangles.push([t[0], m[0], m[2]]);
            triangles.push([m[0], t[1], m[1]]);
            triangles.push([m[2], m[1], t[2]]);
            triangles.push([m[0], m[1], m[2]]);
        }
        Mesh {
            positions,
            triangles,
            normals: None,
            uvs: None,
            colors,
            fields,
        }
    }

    /// Replaces the positions (same count), e.g. after a displacement, checking finiteness.
    pub fn with_positions(&self, positions: Vec<Vec3>) -> Result<Mesh, MeshError> {
        self.check_len("position", positions.len())?;
        let mut out = Mesh::new(positions, self.triangles.clone())?;
        out.normals = self.normals.clone();
        out.uvs = self.uvs.clone();
        out.colors = self.colors.clone();
        out.fields = self.fields.clone();
        Ok(out)
    }
}

#[cfg(test)]
mod subdivision_tests {
    use super::*;

    #[test]
    fn midpoint_subdivision_keeps_vertices_and_shares_midpoints() {
        let m = Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(1.0, 1.0, 0.0)],
            vec![[0, 1, 2], [1, 3, 2]],
        )
        .unwrap();
        let s = m.subdivide_midpoint();
        assert_eq!(s.triangle_count(), 8);
        // 4 corners + 5 edges (the diagonal shared).
        assert_eq!(s.vertex_count(), 9);
        assert_eq!(&s.positions()[..4], m.positions());
        let area = |m: &Mesh| {
            (0..m.triangle_count())
                .map(|f| m.face_area_normal(f).length())
                .sum::<f32>()
        };
        assert!((area(&s) - area(&m)).abs() < 1e-6);
        assert!(s.stats().boundary_edges == 8, "{:?}", s.stats());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad() -> Mesh {
        Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn refuses_bad_input() {
        let err = Mesh::new(vec![Vec3::ZERO, Vec3::NAN], vec![]).unwrap_err();
        assert!(matches!(err, MeshError::NonFinitePosition { vertex: 1, .. }));
        let err = Mesh::new(vec![Vec3::ZERO], vec![[0, 0, 0], [0, 3, 0]]).unwrap_err();
        assert_eq!(
            err,
            MeshError::IndexOutOfRange {
                face: 1,
                index: 3,
                vertex_count: 1
            }
        );
        let mut m = quad();
        assert!(m.set_field("f", vec![1.0; 3]).is_err());
        assert!(m.set_field("f", vec![1.0; 4]).is_ok());
    }

    #[test]
    fn bbox_and_normals() {
        let m = quad();
        let b = m.bounding_box().unwrap();
        assert_eq!(b.min, Vec3::ZERO);
        assert_eq!(b.max, Vec3::new(1.0, 1.0, 0.0));
        assert!((m.diagonal() - 2f32.sqrt()).abs() < 1e-6);
        let n = m.area_weighted_normals(&m.vertex_faces());
        assert!(n.iter().all(|n| (*n - Vec3::Z).length() < 1e-6));
    }

    #[test]
    fn area_weighting_favours_large_faces() {
        // Vertex 0 is shared by a large face in the XY plane and a tiny one in the XZ plane.
        let m = Mesh::new(
            vec![
                Vec3::ZERO,
                Vec3::new(10.0, 0.0, 0.0),
                Vec3::new(0.0, 10.0, 0.0),
                Vec3::new(0.0, 0.0, 0.1),
            ],
            vec![[0, 1, 2], [0, 3, 1]],
        )
        .unwrap();
        let n = m.area_weighted_normals(&m.vertex_faces())[0];
        assert!(n.z > 0.99 && n.y > 0.0, "{n:?}");
    }

    #[test]
    fn weld_is_explicit() {
        let m = Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X, Vec3::ONE, Vec3::Y],
            vec![[0, 1, 2], [3, 4, 5]],
        )
        .unwrap();
        assert_eq!(m.vertex_count(), 6);
        assert_eq!(m.stats().duplicate_positions, 2);
        let (w, remap) = m.weld_exact();
        assert_eq!(w.vertex_count(), 4);
        assert_eq!(remap, vec![0, 1, 2, 1, 3, 2]);
        assert_eq!(w.triangles(), &[[0, 1, 2], [1, 3, 2]]);
        assert_eq!(w.stats().components, 1);
    }
}
