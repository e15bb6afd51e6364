//! What thinning a dense level's receivers costs in accuracy: the frames and the region
//! descriptors of [`Level::new`] and [`Level::blur`] (one estimate per voxel of
//! [`RECEIVER_SPACING`] eps, spread to the other vertices) against the same level evaluated
//! at every vertex. The heightmaps are the same on both sides: every source's frame is its
//! own ([`crate::frames::compute_frames_at_scale_thinned`]), so the moments are cast once.

use sample_mesh::{Mesh, VertexFaces};

use crate::DescriptorError;
use crate::bvh::TriangleBvh;
use crate::scales::{Casting, Level, RECEIVER_SPACING, Receivers, Sampling};

/// The errors of the thinned receivers at one scale.
#[derive(Clone, Copy, Debug)]
pub struct Accuracy {
    /// Receivers (one per voxel) against the vertices.
    pub receivers: (usize, usize),
    /// The angle between the thinned and the per-vertex normals, degrees: median, 99th
    /// percentile, largest.
    pub normal_degrees: (f32, f32, f32),
    /// |thinned - per vertex| / |per vertex| of the region descriptors: median, 99th percentile.
    pub relative: (f32, f32),
    /// The same over the median distance between two descriptors: median, 99th percentile,
    /// largest.
    pub against_spread: (f32, f32, f32),
    /// What the exact descriptors themselves change by from a vertex to its neighbour (the
    /// next corner of its first face), over the same median distance: median, 99th
    /// percentile, largest. The exact blur's Gaussian is cut off at eps, so a vertex's
    /// descriptor jumps as sources cross the disc's rim: this is the field's own resolution.
    pub neighbour_change: (f32, f32, f32),
}

/// [`Accuracy`] of the level of radius `eps` on `mesh` (its BVH `bvh`), `None` where the mesh is
/// not dense enough for its receivers to be thinned.
pub fn accuracy(
    mesh: &Mesh,
    adjacency: &VertexFaces,
    bvh: &TriangleBvh,
    eps: f32,
    resolution: usize,
) -> Result<Option<Accuracy>, DescriptorError> {
    let positions = mesh.positions();
    let all = vec![true; positions.len()];
    let kept = crate::sampling::thin(positions, &all, RECEIVER_SPACING * eps).len();
    if kept as f32 * crate::scales::MIN_RECEIVER_REDUCTION > positions.len() as f32 {
        return Ok(None);
    }
    let thinned = Level::new(mesh, adjacency, eps, Sampling::Thinned)?;
    let every = Level::with_receivers(mesh, adjacency, eps, Sampling::Thinned, Receivers::Every)?;
    let frames = &every.frames;
    let moments = thinned.moments_cast(mesh, bvh, resolution, true, Casting::Lod, &mut |_| true)?;
    let fast = thinned.blur(mesh, &moments, &mut |_| true)?;
    let exact = thinned.blur_with(mesh, &moments, Receivers::Every, &mut |_| true)?;
    let crate::lod::DescriptorErrors {
        relative,
        against_spread,
    } = crate::lod::descriptor_errors(&fast, &exact)?;
    let triangles = mesh.triangles();
    let neighbour: Vec<crate::zernike::Moments> = (0..positions.len())
        .map(|v| match adjacency.faces(v).first() {
            Some(&f) => {
                let t = triangles[f as usize];
                let k = t.iter().position(|&u| u as usize == v).unwrap_or(0);
                exact[t[(k + 1) % 3] as usize]
            }
            None => exact[v],
        })
        .collect();
    let neighbour_change = crate::lod::descriptor_errors(&neighbour, &exact)?.against_spread;
    let mut angles: Vec<f32> = (0..positions.len())
        .filter(|&v| frames.is_valid(v))
        .map(|v| {
            let c = thinned.frames.normal[v].dot(frames.normal[v]).clamp(-1.0, 1.0);
            c.acos().to_degrees()
        })
        .collect();
    angles.sort_by(f32::total_cmp);
    let at = |share: f32| {
        angles
            .get(((angles.len().max(1) - 1) as f32 * share) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    Ok(Some(Accuracy {
        receivers: (kept, positions.len()),
        normal_degrees: (at(0.5), at(0.99), at(1.0)),
        relative,
        against_spread,
        neighbour_change,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::Fixture;
    use crate::scales::LADDER;

    /// The coarsest scale of a 250k-vertex planted fixture, where a voxel of eps / 16 holds
    /// about four vertices: the spread frames and descriptors stay within the contract of
    /// `docs/large-meshes.md`, their errors well under what the exact descriptors change by
    /// from one vertex to the next. Spreading by a weighted average instead of the linear fit
    /// breaks the bound at the mesh's border (largest 1.11 against the neighbours' 1.53).
    #[test]
    fn thinned_receivers_keep_frames_and_region_descriptors_within_the_contract() {
        let fixture = Fixture::generate(7, 60, 60, 250_000);
        let mesh = &fixture.mesh;
        let adjacency = mesh.vertex_faces();
        let bvh = TriangleBvh::build(mesh);
        let eps = LADDER[5] * mesh.diagonal();
        let a = accuracy(mesh, &adjacency, &bvh, eps, 16)
            .unwrap()
            .expect("dense enough to thin");
        println!("{a:?}");
        assert!(a.receivers.0 * 3 < a.receivers.1, "{a:?}");
        assert!(a.normal_degrees.0 < 0.5 && a.normal_degrees.1 < 3.0, "{a:?}");
        assert!(a.relative.0 < 0.01, "{a:?}");
        let (error, change) = (a.against_spread, a.neighbour_change);
        assert!(
            error.0 < 0.6 * change.0 && error.1 < 0.4 * change.1 && error.2 < 0.5 * change.2,
            "{a:?}"
        );
    }
}
