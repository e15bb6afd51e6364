//! Local frames per vertex (paper section 3.1): the area-weighted normal and the principal
//! curvature directions, which orient the heightmap grid and, later, the propagation.
//!
//! Principal directions come from a least-squares quadric fit over the one-ring: in a
//! tangent basis (e1, e2) at the vertex, neighbours' heights `z = a x² + b x y + c y²` give
//! the second fundamental form `[[2a, b], [b, 2c]]`, whose eigenvectors are the principal
//! directions. Where they are undefined (fewer than three neighbours, a flat or umbilic
//! region) the frame falls back to the deterministic tangent basis (e1, e2) and is counted.
//! A vertex with no incident face of non-zero area has no normal and is flagged invalid:
//! later stages leave it out.

use glam::{DVec3, Vec3};
use rayon::prelude::*;
use sample_mesh::{Mesh, VertexFaces};

use crate::blur::SourceScratch;

/// How a vertex's tangent axes were chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    /// Along the principal curvature directions.
    Principal,
    /// The deterministic fallback basis (flat, umbilic, or too few neighbours).
    Fallback,
    /// No normal: the vertex is isolated or all its faces are degenerate.
    Invalid,
}

/// An orthonormal, right-handed local frame per vertex: `tangent × bitangent = normal`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frames {
    /// Unit normals (zero where invalid).
    pub normal: Vec<Vec3>,
    /// First tangent axis: the direction of maximum curvature, or the fallback axis.
    pub tangent: Vec<Vec3>,
    /// Second tangent axis, `normal × tangent`.
    pub bitangent: Vec<Vec3>,
    /// How each frame was chosen.
    pub kind: Vec<FrameKind>,
}

impl Frames {
    /// True where the vertex has a normal and takes part in the descriptor.
    pub fn is_valid(&self, v: usize) -> bool {
        self.kind[v] != FrameKind::Invalid
    }

    /// Frames from one (normal, tangent, bitangent, kind) row per vertex.
    fn from_rows(rows: Vec<(Vec3, Vec3, Vec3, FrameKind)>) -> Self {
        let mut frames = Frames::default();
        for (n, t, b, k) in rows {
            frames.normal.push(n);
            frames.tangent.push(t);
            frames.bitangent.push(b);
            frames.kind.push(k);
        }
        frames
    }

    /// Number of vertices with each kind: (principal, fallback, invalid).
    pub fn counts(&self) -> (usize, usize, usize) {
        let count = |k| self.kind.iter().filter(|&&x| x == k).count();
        (
            count(FrameKind::Principal),
            count(FrameKind::Fallback),
            count(FrameKind::Invalid),
        )
    }
}

/// The deterministic tangent basis for a normal: `e1` is perpendicular to the normal and to
/// the world axis least aligned with it (ties broken X, Y, Z), `e2 = n × e1`.
pub fn fallback_basis(n: Vec3) -> (Vec3, Vec3) {
    let a = n.abs();
    let axis = if a.x <= a.y && a.x <= a.z {
        Vec3::X
    } else if a.y <= a.z {
        Vec3::Y
    } else {
        Vec3::Z
    };
    let e1 = n.cross(axis).normalize();
    (e1, n.cross(e1))
}

/// Relative anisotropy `|k1 - k2| * L` (L: mean neighbour distance) below which a vertex is
/// treated as umbilic or flat and gets the fallback frame.
const UMBILIC_TOLERANCE: f64 = 1e-4;

/// Computes every vertex's frame, in parallel.
pub fn compute_frames(mesh: &Mesh, adjacency: &VertexFaces) -> Frames {
    let normals = mesh.area_weighted_normals(adjacency);
    let positions = mesh.positions();
    let triangles = mesh.triangles();
    let per_vertex: Vec<(Vec3, Vec3, Vec3, FrameKind)> = (0..positions.len())
        .into_par_iter()
        .map_init(Vec::new, |ring, v| {
            let n = normals[v];
            if n == Vec3::ZERO {
                return (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, FrameKind::Invalid);
            }
            ring.clear();
            for &f in adjacency.faces(v) {
                for &u in &triangles[f as usize] {
                    if u as usize != v {
                        ring.push(u);
                    }
                }
            }
            ring.sort_unstable();
            ring.dedup();
            let (e1, e2) = fallback_basis(n);
            match principal_direction(positions[v], n, e1, e2, ring, positions) {
                Some(t1) => (n, t1, n.cross(t1), FrameKind::Principal),
                None => (n, e1, e2, FrameKind::Fallback),
            }
        })
        .collect();
    Frames::from_rows(per_vertex)
}

/// Normals of sources within this angle of a first estimate take part in the second pass of
/// [`compute_frames_at_scale`] (cos 60 degrees): the faces across a thin plate or a sharp
/// CAD edge stay out, while noise of a tenth of a feature's height tilts one-ring normals far
/// less than that on average.
const SAME_SIDE_COS: f32 = 0.5;

/// Frames estimated at a scale rather than from the one-ring (paper section 3.1 takes the
/// one-ring's area-weighted normal; on a noisy scan that tilts every heightmap). For each
/// vertex, the one-ring normals of the `sources` within `radius` are averaged with Gaussian
/// weights (sigma = radius / 2): first those in the vertex's own hemisphere, then those within
/// 60 degrees of that first average (the normal), so that the opposite side of a thin part
/// never cancels the sum. The tangent is the direction in which those normals vary most (the leading
/// eigenvector of their covariance projected on the tangent plane), which is the direction of
/// maximum curvature on a cylinder, a ridge or a rim. Vertices without a one-ring normal stay
/// invalid; where the normals do not vary (flat, or isotropic) the deterministic basis of
/// [`fallback_basis`] is used, as in [`compute_frames`].
pub fn compute_frames_at_scale(mesh: &Mesh, adjacency: &VertexFaces, radius: f32, sources: &[u32]) -> Frames {
    compute_frames_at_scale_reporting(mesh, adjacency, radius, sources, &mut |_| true)
        .expect("the progress callback never stops the work")
}

/// [`compute_frames_at_scale`], telling `progress` the share done as it goes and stopping
/// (`None`) when it returns false.
pub fn compute_frames_at_scale_reporting(
    mesh: &Mesh,
    adjacency: &VertexFaces,
    radius: f32,
    sources: &[u32],
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Frames> {
    let ring_normals = mesh.area_weighted_normals(adjacency);
    let all: Vec<u32> = (0..mesh.vertex_count() as u32).collect();
    frames_at(mesh, &ring_normals, radius, sources, &all, progress).map(Frames::from_rows)
}

/// [`compute_frames_at_scale`] where the mesh is dense: the frames are estimated at one
/// vertex per voxel of `spacing` (a fraction of the radius) and every other vertex takes its
/// voxel's frame, unless that frame's normal is more than 60 degrees from the vertex's own
/// one-ring normal (the other side of a thin part, or across a sharp edge: those vertices,
/// and those `exact` lists, are estimated themselves; `exact` is given which vertices have a
/// normal, what [`Frames::is_valid`] will say). Applied only where the voxels hold at
/// least `min_reduction` vertices each on average; else every vertex is estimated. The
/// frames' normals are averages over sigma = radius / 2, so a neighbour's frame a fraction of
/// `spacing` away differs from the vertex's own by a fraction of that: the error is measured
/// in the tests and in `docs/large-meshes.md`. `progress` is told the share done as it goes
/// and stops the work (`None`) when it returns false.
#[allow(clippy::too_many_arguments)]
pub fn compute_frames_at_scale_thinned(
    mesh: &Mesh,
    adjacency: &VertexFaces,
    radius: f32,
    sources: &[u32],
    spacing: f32,
    min_reduction: f32,
    exact: impl FnOnce(&[bool]) -> Vec<u32>,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Frames> {
    // The shares of the work, as measured at 5M vertices: the normals and the two thinnings
    // (seconds), the kept vertices' frames, then those estimated themselves (few).
    let ring_normals = mesh.area_weighted_normals(adjacency);
    let has_normal: Vec<bool> = ring_normals.par_iter().map(|&n| n != Vec3::ZERO).collect();
    let valid = has_normal.iter().filter(|&&v| v).count();
    let exact = exact(&has_normal);
    if !progress(0.15) {
        return None;
    }
    let (kept, owner) = crate::sampling::thin_with_owners(mesh.positions(), &has_normal, spacing);
    if !progress(0.3) {
        return None;
    }
    if (kept.len() as f32) * min_reduction > valid as f32 {
        let all: Vec<u32> = (0..mesh.vertex_count() as u32).collect();
        return frames_at(mesh, &ring_normals, radius, sources, &all, &mut |f| {
            progress(0.3 + 0.7 * f)
        })
        .map(Frames::from_rows);
    }
    let at_kept = frames_at(mesh, &ring_normals, radius, sources, &kept, &mut |f| {
        progress(0.3 + 0.6 * f)
    })?;
    let mut rows: Vec<(Vec3, Vec3, Vec3, FrameKind)> = (0..mesh.vertex_count())
        .into_par_iter()
        .map(|v| match owner[v] {
            u32::MAX => (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, FrameKind::Invalid),
            k => at_kept[k as usize],
        })
        .collect();
    // The vertices whose voxel's frame faces away from their own normal.
    let mut own: Vec<u32> = (0..mesh.vertex_count() as u32)
        .into_par_iter()
        .filter(|&v| {
            let (n, _, _, kind) = rows[v as usize];
            kind != FrameKind::Invalid && n.dot(ring_normals[v as usize]) <= SAME_SIDE_COS
        })
        .collect();
    own.extend(exact);
    own.par_sort_unstable();
    own.dedup();
    let at_own = frames_at(mesh, &ring_normals, radius, sources, &own, &mut |f| {
        progress(0.9 + 0.1 * f)
    })?;
    for (&v, row) in own.iter().zip(at_own) {
        rows[v as usize] = row;
    }
    Some(Frames::from_rows(rows))
}

/// One (normal, tangent, bitangent, kind) row per vertex of `targets`, in their order: the
/// estimate of [`compute_frames_at_scale`] from the one-ring normals of `sources`; `progress`
/// as in [`crate::sampling::PointGrid::map_receivers_reporting`].
fn frames_at(
    mesh: &Mesh,
    ring_normals: &[Vec3],
    radius: f32,
    sources: &[u32],
    targets: &[u32],
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<(Vec3, Vec3, Vec3, FrameKind)>> {
    let positions = mesh.positions();
    let points: Vec<Vec3> = sources.iter().map(|&i| positions[i as usize]).collect();
    let normals: Vec<Vec3> = sources.iter().map(|&i| ring_normals[i as usize]).collect();
    let grid = crate::sampling::PointGrid::new(&points, radius.max(f32::MIN_POSITIVE));
    let minus_inv_two_sigma2 = -2.0 / (radius * radius);
    let r2 = radius * radius;
    let receivers: Vec<Vec3> = targets.iter().map(|&v| positions[v as usize]).collect();
    let row = |near: &mut SourceScratch, i: usize, candidates: &crate::sampling::NearPoints| {
        let v = targets[i] as usize;
        let own = ring_normals[v];
        if own == Vec3::ZERO {
            return (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, FrameKind::Invalid);
        }
        let p = positions[v];
        // Each source within the radius with its Gaussian weight, computed once for both passes.
        near.weigh(candidates, p, r2, minus_inv_two_sigma2);
        let near = near.sources.iter().zip(&near.weights).map(|(&j, &w)| (j, f64::from(w)));
        // Pass 1: the sources in the vertex's own hemisphere.
        let mut sum = glam::DVec3::ZERO;
        for (j, w) in near.clone() {
            let n = normals[j as usize];
            if n.dot(own) > 0.0 {
                sum += n.as_dvec3() * w;
            }
        }
        let first = match sum.normalize_or_zero().as_vec3() {
            Vec3::ZERO => own,
            n => n,
        };
        // Pass 2: those within 60 degrees of the first average, with the second moments of
        // their normals (world axes) for the tangent.
        let (mut sum, mut moments, mut total) = (glam::DVec3::ZERO, [0f64; 6], 0f64);
        for (j, w) in near {
            let m = normals[j as usize];
            if m.dot(first) > SAME_SIDE_COS {
                let m = m.as_dvec3();
                sum += m * w;
                for (k, v) in [m.x * m.x, m.x * m.y, m.x * m.z, m.y * m.y, m.y * m.z, m.z * m.z]
                    .into_iter()
                    .enumerate()
                {
                    moments[k] += w * v;
                }
                total += w;
            }
        }
        let n = match sum.normalize_or_zero().as_vec3() {
            Vec3::ZERO => first,
            n => n,
        };
        let (e1, e2) = fallback_basis(n);
        // The normals' spread on the tangent plane, in the (e1, e2) basis: u^T M v.
        let [xx, xy, xz, yy, yz, zz] = moments;
        let form = |u: glam::DVec3, v: glam::DVec3| {
            u.x * (xx * v.x + xy * v.y + xz * v.z)
                + u.y * (xy * v.x + yy * v.y + yz * v.z)
                + u.z * (xz * v.x + yz * v.y + zz * v.z)
        };
        let (d1, d2) = (e1.as_dvec3(), e2.as_dvec3());
        let (a, b, c) = (form(d1, d1), form(d1, d2), form(d2, d2));
        let half_diff = 0.5 * (a - c);
        let root = (half_diff * half_diff + b * b).sqrt();
        if total == 0.0 || 2.0 * root < ANISOTROPY_TOLERANCE * total {
            return (n, e1, e2, FrameKind::Fallback);
        }
        let theta = 0.5 * (2.0 * b).atan2(a - c);
        let (e1d, e2d) = (e1.as_dvec3(), e2.as_dvec3());
        let mut t1 = e1d * theta.cos() + e2d * theta.sin();
        if t1.dot(e1d) < 0.0 || (t1.dot(e1d) == 0.0 && t1.dot(e2d) < 0.0) {
            t1 = -t1;
        }
        let t1 = t1.normalize().as_vec3();
        // Re-orthogonalise in f32 so that the frame is orthonormal to rounding.
        let t1 = (t1 - n * n.dot(t1)).normalize();
        (n, t1, n.cross(t1), FrameKind::Principal)
    };
    grid.map_receivers_reporting(&points, &receivers, row, progress)
}

/// Relative spread `|l1 - l2| / (l1 + l2 + ...)` of the normals' tangent components below which
/// [`compute_frames_at_scale`] treats a neighbourhood as flat or isotropic.
const ANISOTROPY_TOLERANCE: f64 = 1e-6;

/// The maximum-curvature direction from a quadric fit, or `None` where it is undefined.
fn principal_direction(p: Vec3, n: Vec3, e1: Vec3, e2: Vec3, ring: &[u32], positions: &[Vec3]) -> Option<Vec3> {
    if ring.len() < 3 {
        return None;
    }
    let (p, n, e1, e2) = (p.as_dvec3(), n.as_dvec3(), e1.as_dvec3(), e2.as_dvec3());
    // Normal equations of the 3-parameter fit, in f64.
    let mut ata = [[0f64; 3]; 3];
    let mut atz = [0f64; 3];
    let mut mean_dist = 0.0;
    for &u in ring {
        let d = positions[u as usize].as_dvec3() - p;
        let (x, y, z) = (d.dot(e1), d.dot(e2), d.dot(n));
        mean_dist += (x * x + y * y).sqrt();
        let row = [x * x, x * y, y * y];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += row[i] * row[j];
            }
            atz[i] += row[i] * z;
        }
    }
    mean_dist /= ring.len() as f64;
    if mean_dist <= 0.0 {
        return None;
    }
    let [a, b, c] = solve3(ata, atz)?;
    // Second fundamental form [[2a, b], [b, 2c]]: eigen-decomposition of a symmetric 2x2.
    let (l11, l12, l22) = (2.0 * a, b, 2.0 * c);
    let half_diff = 0.5 * (l11 - l22);
    let root = (half_diff * half_diff + l12 * l12).sqrt();
    if 2.0 * root * mean_dist < UMBILIC_TOLERANCE {
        return None;
    }
    // Eigenvector of the larger eigenvalue: angle theta with tan(2 theta) = 2 l12 / (l11 - l22).
    let theta = 0.5 * (2.0 * l12).atan2(l11 - l22);
    let mut t1 = e1 * theta.cos() + e2 * theta.sin();
    // An eigenvector's sign is arbitrary: fix it so the frame is deterministic.
    if t1.dot(e1) < 0.0 || (t1.dot(e1) == 0.0 && t1.dot(e2) < 0.0) {
        t1 = -t1;
    }
    let t1: DVec3 = t1.normalize();
    Some(t1.as_vec3())
}

/// Solves a 3x3 system by Gaussian elimination with partial pivoting; `None` when singular.
fn solve3(mut m: [[f64; 3]; 3], mut r: [f64; 3]) -> Option<[f64; 3]> {
    let scale = m.iter().flatten().fold(0f64, |s, x| s.max(x.abs()));
    if scale == 0.0 {
        return None;
    }
    for col in 0..3 {
        let pivot = (col..3).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() <= 1e-12 * scale {
            return None;
        }
        m.swap(col, pivot);
        r.swap(col, pivot);
        for row in col + 1..3 {
            let f = m[row][col] / m[col][col];
            for k in col..3 {
                m[row][k] -= f * m[col][k];
            }
            r[row] -= f * r[col];
        }
    }
    let mut x = [0f64; 3];
    for row in (0..3).rev() {
        let s: f64 = (row + 1..3).map(|k| m[row][k] * x[k]).sum();
        x[row] = (r[row] - s) / m[row][row];
    }
    Some(x)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A grid over [-1,1]^2 lifted onto z = f(x, y).
    pub(crate) fn grid_mesh(n: usize, f: impl Fn(f32, f32) -> f32) -> Mesh {
        let mut p = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (
                    -1.0 + 2.0 * i as f32 / (n - 1) as f32,
                    -1.0 + 2.0 * j as f32 / (n - 1) as f32,
                );
                p.push(Vec3::new(x, y, f(x, y)));
            }
        }
        let mut t = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                let n = n as u32;
                t.push([a, a + 1, a + n + 1]);
                t.push([a, a + n + 1, a + n]);
            }
        }
        Mesh::new(p, t).unwrap()
    }

    #[test]
    fn cylinder_principal_direction_is_around_it() {
        // z = 0.5 x^2 curves along x only: the maximum-curvature direction is x.
        let m = grid_mesh(21, |x, _| 0.5 * x * x);
        let frames = compute_frames(&m, &m.vertex_faces());
        let centre = 10 * 21 + 10;
        assert_eq!(frames.kind[centre], FrameKind::Principal);
        assert!(frames.tangent[centre].x.abs() > 0.999, "{:?}", frames.tangent[centre]);
        assert!((frames.normal[centre] - Vec3::Z).length() < 1e-4);
        let (t, b, n) = (frames.tangent[centre], frames.bitangent[centre], frames.normal[centre]);
        assert!((t.cross(b) - n).length() < 1e-5, "right-handed");
    }

    #[test]
    fn flat_and_isolated_vertices_fall_back_or_are_invalid() {
        let mut m = grid_mesh(5, |_, _| 0.0);
        let mut p = m.positions().to_vec();
        p.push(Vec3::splat(9.0));
        m = Mesh::new(p, m.triangles().to_vec()).unwrap();
        let frames = compute_frames(&m, &m.vertex_faces());
        assert_eq!(frames.kind[12], FrameKind::Fallback);
        assert_eq!(frames.kind[25], FrameKind::Invalid);
        let (e1, e2) = fallback_basis(Vec3::Z);
        assert_eq!(frames.tangent[12], e1);
        assert_eq!(frames.bitangent[12], e2);
        assert_eq!(frames.counts().2, 1);
    }
}
