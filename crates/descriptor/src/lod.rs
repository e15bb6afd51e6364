//! A level of detail for casting heightmaps at a coarse scale: the mesh simplified by vertex
//! clustering until its triangles are about half a heightmap cell across (issue 14), each
//! cluster's vertex placed where the planes of its faces meet best (Lindstrom's out-of-core
//! simplification, 2000: a quadric per cluster).
//!
//! A heightmap samples the surface at cell centres eps/8 apart (16 cells over 2 eps). On a
//! dense mesh at a coarse scale a cell holds many triangles, and rasterizing all of them costs
//! far more than the 256 samples are worth: at 1M vertices the 3.07% rung's disc holds about
//! 8,000 triangles. Clustering the vertices into voxels of half a cell (each cluster's vertex
//! at the least-squares meeting point of its faces' planes, pulled towards its members' mean
//! where they leave it free; triangles whose corners fall in fewer than three clusters
//! dropped) keeps the surface within about a voxel of where it was, where a cell is two
//! voxels, and casts through a few triangles per cell. Where the mesh is already that coarse
//! (fewer than [`MIN_REDUCTION`] vertices per cluster) nothing is simplified, so the
//! 100k-vertex fixture and the benchmark's meshes cast exactly as before.
//!
//! Deterministic: clusters are numbered in (voxel, lowest vertex) order and their means are
//! summed in vertex order, whatever the thread count.

use glam::{DVec3, IVec3, Vec3};
use rayon::prelude::*;
use sample_mesh::Mesh;

use crate::DescriptorError;

/// The voxel side, in heightmap cells (a cell is 2 eps / resolution).
pub const VOXEL_CELLS: f32 = 1.0;

/// Simplify only when clustering merges at least this many vertices into one on average.
pub const MIN_REDUCTION: f32 = 2.0;

/// The mesh simplified for casting heightmaps of radius `eps` on a `resolution` grid, or
/// `None` when the mesh is coarse enough already (see [`MIN_REDUCTION`]).
pub fn for_scale(mesh: &Mesh, eps: f32, resolution: usize) -> Option<Mesh> {
    for_scale_cancellable(mesh, eps, resolution, &mut || true).unwrap_or(None)
}

/// [`for_scale`], asking `go_on` between its steps and stopping with
/// [`DescriptorError::Cancelled`] when it answers false: each step is one parallel pass over
/// the vertices or the faces (measured on the 5M-vertex fixture: at most 0.54 s between two
/// questions, the whole simplification 1.6-2.7 s a scale).
pub fn for_scale_cancellable(
    mesh: &Mesh,
    eps: f32,
    resolution: usize,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<Option<Mesh>, DescriptorError> {
    let voxel = VOXEL_CELLS * 2.0 * eps / resolution as f32;
    cluster_cancellable(mesh, voxel, MIN_REDUCTION, go_on)
}

/// Vertex clustering into voxels of side `voxel`: `None` when it would keep more than one
/// vertex in `min_reduction` (or `voxel` is not a positive length).
pub fn cluster(mesh: &Mesh, voxel: f32, min_reduction: f32) -> Option<Mesh> {
    cluster_cancellable(mesh, voxel, min_reduction, &mut || true).unwrap_or(None)
}

/// [`cluster`], asking `go_on` between its steps (see [`for_scale_cancellable`]).
fn cluster_cancellable(
    mesh: &Mesh,
    voxel: f32,
    min_reduction: f32,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<Option<Mesh>, DescriptorError> {
    let mut step = || {
        if go_on() {
            Ok(())
        } else {
            Err(DescriptorError::Cancelled)
        }
    };
    if !(voxel.is_finite() && voxel > 0.0) {
        return Ok(None);
    }
    let positions = mesh.positions();
    let keyed = crate::sampling::by_cell(positions, voxel);
    step()?;
    let runs: Vec<&[(IVec3, u32)]> = keyed.chunk_by(|a, b| a.0 == b.0).collect();
    if runs.len() as f32 * min_reduction > positions.len() as f32 {
        return Ok(None);
    }
    let mut cluster_of = vec![0u32; positions.len()];
    for (c, run) in runs.iter().enumerate() {
        for &(_, v) in run.iter() {
            cluster_of[v as usize] = c as u32;
        }
    }
    let triangles = mesh.triangles();
    // Each face's plane n . x + d = 0 (n scaled by the face's area), for the quadrics.
    let planes: Vec<(DVec3, f64)> = triangles
        .par_iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| positions[v as usize].as_dvec3());
            let n = 0.5 * (b - a).cross(c - a);
            (n, -n.dot(a))
        })
        .collect();
    step()?;
    let adjacency = mesh.vertex_faces();
    step()?;
    let borders = border_planes(mesh, &adjacency);
    step()?;
    let centres: Vec<Vec3> = runs
        .par_iter()
        .map(|run| {
            let sum: DVec3 = run.iter().map(|&(_, v)| positions[v as usize].as_dvec3()).sum();
            let mean = sum / run.len() as f64;
            // The point nearest (least squares) to the planes of the faces around the
            // cluster: on a flat or gently curved patch it stays on the surface, at an edge
            // or a corner it stays on it, where the mean would cut across.
            let (mut a, mut rhs) = (glam::DMat3::ZERO, DVec3::ZERO);
            for &(_, v) in run.iter() {
                for &f in adjacency.faces(v as usize) {
                    let (n, d) = planes[f as usize];
                    let len = n.length();
                    if len > 0.0 {
                        let u = n / len;
                        a += glam::DMat3::from_cols(u * u.x, u * u.y, u * u.z) * len;
                        rhs -= u * (d / len) * len;
                    }
                }
                for &(u, d, w) in &borders[v as usize] {
                    a += glam::DMat3::from_cols(u * u.x, u * u.y, u * u.z) * w;
                    rhs -= u * d * w;
                }
            }
            // Pulled towards the mean along the directions the planes leave free.
            let lambda = 1e-3 * (a.x_axis.x + a.y_axis.y + a.z_axis.z).max(f64::MIN_POSITIVE);
            let m = a + glam::DMat3::from_diagonal(DVec3::splat(lambda));
            let x = m.inverse() * (rhs + mean * lambda);
            // Never far from the cluster: a degenerate system keeps the mean.
            if x.is_finite() && x.distance(mean) <= voxel as f64 {
                x.as_vec3()
            } else {
                mean.as_vec3()
            }
        })
        .collect();
    step()?;
    let mut triangles: Vec<[u32; 3]> = triangles
        .par_iter()
        .filter_map(|t| {
            let c = t.map(|v| cluster_of[v as usize]);
            (c[0] != c[1] && c[1] != c[2] && c[0] != c[2]).then_some(c)
        })
        .collect();
    // The same three clusters twice (either winding) cast the same heights: keep one.
    let key = |t: &[u32; 3]| {
        let mut k = *t;
        k.sort_unstable();
        k
    };
    step()?;
    triangles.par_sort_by_key(key);
    triangles.dedup_by_key(|t| key(t));
    step()?;
    // Everything collapsed (a mesh smaller than a voxel): cast through the mesh itself.
    if triangles.is_empty() {
        return Ok(None);
    }
    Ok(Mesh::new(centres, triangles).ok())
}

/// How far the region descriptors cast through the level of detail lie from the exact ones
/// at one scale (every vertex with a descriptor).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accuracy {
    /// The level of detail's vertices and faces, `None` when the scale casts exactly.
    pub lod: Option<(usize, usize)>,
    /// |fast - exact| / |exact|: median and 99th percentile.
    pub relative: (f32, f32),
    /// |fast - exact| over the median distance between two exact descriptors (what a query
    /// tells apart): median, 99th percentile and largest.
    pub against_spread: (f32, f32, f32),
}

/// [`Accuracy`] of a level's region descriptors on `mesh` (its BVH `bvh`).
pub fn accuracy(
    mesh: &Mesh,
    bvh: &crate::bvh::TriangleBvh,
    level: &crate::scales::Level,
    resolution: usize,
) -> Result<Accuracy, crate::DescriptorError> {
    use crate::scales::Casting;
    let lod = for_scale(mesh, level.eps, resolution).map(|m| (m.vertex_count(), m.triangle_count()));
    let cast = |casting| -> Result<Vec<crate::zernike::Moments>, crate::DescriptorError> {
        let m = level.moments_cast(mesh, bvh, resolution, true, casting, &mut |_| true)?;
        level.blur(mesh, &m, &mut |_| true)
    };
    let (fast, exact) = (cast(Casting::Lod)?, cast(Casting::Exact)?);
    let DescriptorErrors {
        relative,
        against_spread,
    } = descriptor_errors(&fast, &exact)?;
    Ok(Accuracy {
        lod,
        relative,
        against_spread,
    })
}

/// The errors of region descriptors against exact ones, vertex by vertex.
#[derive(Clone, Copy, Debug)]
pub struct DescriptorErrors {
    /// |fast - exact| / |exact|: median, 99th percentile.
    pub relative: (f32, f32),
    /// |fast - exact| over the median distance between two exact descriptors of 4000 pairs
    /// spread through the vertices: median, 99th percentile, largest.
    pub against_spread: (f32, f32, f32),
}

/// [`DescriptorErrors`] of `fast` against `exact`; vertices without an exact descriptor are
/// left out.
pub fn descriptor_errors(
    fast: &[crate::zernike::Moments],
    exact: &[crate::zernike::Moments],
) -> Result<DescriptorErrors, crate::DescriptorError> {
    let length = |z: &[f32]| z.iter().map(|x| x * x).sum::<f32>().sqrt();
    let gap = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
    let with: Vec<usize> = (0..exact.len()).filter(|&v| exact[v][0].is_finite()).collect();
    if with.is_empty() {
        return Err(crate::DescriptorError::NoDescriptor(0));
    }
    // 4000 pairs spread through the vertices, in a fixed order.
    let mut spread: Vec<f32> = (0..4000)
        .map(|k| {
            gap(
                &exact[with[(k * 7919) % with.len()]],
                &exact[with[(k * 104_729 + 13) % with.len()]],
            )
        })
        .collect();
    spread.sort_by(f32::total_cmp);
    let median_distance = spread[spread.len() / 2].max(f32::MIN_POSITIVE);
    let mut relative: Vec<f32> = with
        .iter()
        .map(|&v| gap(&fast[v], &exact[v]) / length(&exact[v]).max(1e-12))
        .collect();
    let mut against: Vec<f32> = with
        .iter()
        .map(|&v| gap(&fast[v], &exact[v]) / median_distance)
        .collect();
    relative.sort_by(f32::total_cmp);
    against.sort_by(f32::total_cmp);
    let at = |list: &[f32], share: f32| list[((list.len() - 1) as f32 * share) as usize];
    Ok(DescriptorErrors {
        relative: (at(&relative, 0.5), at(&relative, 0.99)),
        against_spread: (at(&against, 0.5), at(&against, 0.99), at(&against, 1.0)),
    })
}

/// Weight of a border's plane against the faces' planes, per squared edge length (Garland
/// and Heckbert's boundary constraint): the border of an open surface stays where it was, so
/// a heightmap's cells beyond it keep reading a miss and those before it a hit.
const BORDER_WEIGHT: f64 = 10.0;

/// For each vertex, the planes through its border edges (an edge of one face only),
/// perpendicular to that face: (unit normal, offset, weight).
fn border_planes(mesh: &Mesh, adjacency: &sample_mesh::VertexFaces) -> Vec<Vec<(DVec3, f64, f64)>> {
    let positions = mesh.positions();
    let triangles = mesh.triangles();
    let n = positions.len();
    // Each border edge once, from its lower vertex: (lower, upper, face).
    let edges: Vec<(u32, u32, u32)> = (0..n)
        .into_par_iter()
        .flat_map_iter(|v| {
            let mut ends: Vec<(u32, u32)> = Vec::new();
            for &f in adjacency.faces(v) {
                for &u in &triangles[f as usize] {
                    if u as usize > v {
                        ends.push((u, f));
                    }
                }
            }
            ends.sort_unstable();
            let mut border = Vec::new();
            for run in ends.chunk_by(|a, b| a.0 == b.0) {
                if run.len() == 1 {
                    border.push((v as u32, run[0].0, run[0].1));
                }
            }
            border
        })
        .collect();
    let mut planes = vec![Vec::new(); n];
    for (a, b, f) in edges {
        let [p, q, r] = triangles[f as usize].map(|v| positions[v as usize].as_dvec3());
        let normal = (q - p).cross(r - p);
        let (pa, pb) = (positions[a as usize].as_dvec3(), positions[b as usize].as_dvec3());
        let along = pb - pa;
        let u = along.cross(normal).normalize_or_zero();
        if u == DVec3::ZERO {
            continue;
        }
        let plane = (u, -u.dot(pa), BORDER_WEIGHT * along.length_squared());
        planes[a as usize].push(plane);
        planes[b as usize].push(plane);
    }
    planes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::tests::grid_mesh;

    #[test]
    fn clustering_keeps_the_surface_within_a_voxel_and_skips_coarse_meshes() {
        // A 101 x 101 grid on a gentle bump, spacing 0.02: voxels of 0.1 hold about 25 vertices.
        let mesh = grid_mesh(101, |x, y| 0.2 * (-(x * x + y * y) * 2.0).exp());
        let lod = cluster(&mesh, 0.1, 2.0).expect("25 vertices a voxel is worth simplifying");
        assert!(
            lod.vertex_count() * 16 < mesh.vertex_count(),
            "{} vertices",
            lod.vertex_count()
        );
        assert!(lod.triangle_count() * 16 < mesh.triangle_count());
        // Every cluster's vertex lies near the surface it stands for: within a voxel of the
        // bump's height at its (x, y).
        for p in lod.positions() {
            let z = 0.2 * (-(p.x * p.x + p.y * p.y) * 2.0).exp();
            assert!((p.z - z).abs() < 0.01, "{p}: {z}");
        }
        // No triangle repeats three clusters, and none is degenerate in index.
        let mut keys: Vec<[u32; 3]> = lod
            .triangles()
            .iter()
            .map(|t| {
                let mut k = *t;
                k.sort_unstable();
                k
            })
            .collect();
        assert!(keys.iter().all(|k| k[0] != k[1] && k[1] != k[2]));
        let n = keys.len();
        keys.dedup();
        assert_eq!(keys.len(), n);
        // Voxels finer than the spacing merge nothing: no simplification; voxels larger than
        // the mesh leave no triangle: none either.
        assert!(cluster(&mesh, 0.015, 2.0).is_none());
        let shifted: Vec<Vec3> = mesh.positions().iter().map(|&p| p + Vec3::splat(5.0)).collect();
        let shifted = Mesh::new(shifted, mesh.triangles().to_vec()).unwrap();
        assert!(cluster(&shifted, 100.0, 2.0).is_none());
        assert!(cluster(&mesh, 0.0, 2.0).is_none());
    }

    /// The accuracy contract: on a dense planted fixture (250k vertices; the coarsest rung's
    /// disc holds about 3,700 of them), the region descriptors cast through the level of
    /// detail are within 1% of the exact ones (median relative error; 0.83% with voxels of a
    /// cell, 0.21% with voxels of half a cell), and 99% of them are
    /// nearer their exact value than 4% of the median distance between two descriptors (what
    /// a query tells apart). Measured here: see `docs/large-meshes.md`. Without the border
    /// planes the second figure was 80% on the 1M fixture (cells at the plate's border flip
    /// between hit and miss).
    #[test]
    fn region_descriptors_through_the_level_of_detail_are_within_the_contract() {
        use crate::fixture::Fixture;
        use crate::scales::{LADDER, Level, Sampling};
        let mesh = Fixture::generate(7, 20, 20, 250_000).mesh;
        let bvh = crate::bvh::TriangleBvh::build(&mesh);
        let eps = LADDER[LADDER.len() - 1] * mesh.diagonal();
        let level = Level::new(&mesh, &mesh.vertex_faces(), eps, Sampling::Thinned).unwrap();
        let a = accuracy(&mesh, &bvh, &level, 16).unwrap();
        println!("{a:?}");
        let (_, faces) = a.lod.expect("the coarsest rung simplifies this mesh");
        assert!(faces * 2 <= mesh.triangle_count(), "{faces} triangles");
        assert!(a.relative.0 < 0.01, "median relative error {}", a.relative.0);
        assert!(
            a.against_spread.1 < 0.04,
            "p99 error / median distance {}",
            a.against_spread.1
        );
    }

    /// The simplification asks whether to go on between its steps: without a cancel it gives
    /// the mesh [`for_scale`] gives; a cancel at any of its questions stops it there, with
    /// nothing asked after.
    #[test]
    fn the_simplification_stops_at_a_cancel() {
        let mesh = crate::fixture::Fixture::generate(7, 4, 4, 100_000).mesh;
        let eps = crate::scales::LADDER[5] * mesh.diagonal();
        let mut asked = 0;
        let whole = for_scale_cancellable(&mesh, eps, 16, &mut || {
            asked += 1;
            true
        });
        let whole = whole.unwrap().expect("the coarsest rung simplifies this mesh");
        let plain = for_scale(&mesh, eps, 16).unwrap();
        assert_eq!(
            (whole.positions(), whole.triangles()),
            (plain.positions(), plain.triangles())
        );
        assert!(asked >= 7, "{asked} questions");
        for stop in 1..=asked {
            let mut n = 0;
            let cut = for_scale_cancellable(&mesh, eps, 16, &mut || {
                n += 1;
                n < stop
            });
            assert!(matches!(cut, Err(DescriptorError::Cancelled)), "stop at {stop}");
            assert_eq!(n, stop);
        }
    }

    /// A cancel while the level of detail's own BVH is built (at its first question, after
    /// the simplification's) stops the level's heightmaps before the first of them: every
    /// report is at 0 done, and nothing is asked after the cancel. (Built with the plain
    /// build, the first report after the simplification's came after the first batch of
    /// heightmaps, at more than 0.)
    #[test]
    fn a_cancel_during_the_level_of_details_bvh_stops_before_any_heightmap() {
        use crate::fixture::Fixture;
        use crate::scales::{Casting, LADDER, Level, Sampling};
        let mesh = Fixture::generate(7, 4, 4, 100_000).mesh;
        let bvh = crate::bvh::TriangleBvh::build(&mesh);
        let eps = LADDER[LADDER.len() - 1] * mesh.diagonal();
        let mut simplification = 0;
        let lod = for_scale_cancellable(&mesh, eps, 16, &mut || {
            simplification += 1;
            true
        });
        assert!(lod.unwrap().is_some(), "the coarsest rung simplifies this mesh");
        let level = Level::new(&mesh, &mesh.vertex_faces(), eps, Sampling::Thinned).unwrap();
        let mut reports = Vec::new();
        let cast = level.moments_cast(&mesh, &bvh, 16, true, Casting::Lod, &mut |f| {
            reports.push(f);
            reports.len() <= simplification
        });
        assert!(
            matches!(cast, Err(crate::DescriptorError::Cancelled)),
            "{:?}",
            cast.map(|m| m.len())
        );
        assert_eq!(reports, vec![0.0; simplification + 1]);
    }
}
