//! Floater's mean value coordinates: a disc patch mapped into the unit disc. The boundary goes
//! to the unit circle by chord length; each interior vertex is the weighted mean of its
//! neighbours, with weights `w_ij = (tan(a/2) + tan(b/2)) / |x_i - x_j|` (a and b the angles
//! at `x_i` on either side of the edge), solved as one sparse linear system (faer's sparse LU)
//! for both coordinates.

use std::collections::BTreeMap;

use faer::Mat;
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use glam::{DVec3, Vec2, Vec3};

use crate::patch::Patch;

/// Why a parameterization failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// The patch has no interior vertex to solve for, or too few boundary vertices.
    #[error("the patch is too small to parameterize ({0} boundary vertices)")]
    TooSmall(usize),
    /// The linear system could not be factored (degenerate triangles).
    #[error("the mean value system is singular (degenerate triangles in the patch): {0}")]
    Singular(String),
}

/// Places the boundary loop on the unit circle by chord length, starting at the vertex with
/// the largest component along `axis` (so the result is aligned with the patch's frame), in
/// the loop's direction (counter-clockwise seen from the normal side).
pub fn boundary_to_circle(positions: &[Vec3], boundary: &[u32], axis: Vec3) -> Vec<(u32, Vec2)> {
    let start = (0..boundary.len())
        .max_by(|&a, &b| {
            let pa = positions[boundary[a] as usize].dot(axis);
            let pb = positions[boundary[b] as usize].dot(axis);
            pa.total_cmp(&pb).then(b.cmp(&a))
        })
        .unwrap_or(0);
    let n = boundary.len();
    let order: Vec<u32> = (0..n).map(|i| boundary[(start + i) % n]).collect();
    let lengths: Vec<f64> = (0..n)
        .map(|i| {
            let a = DVec3::from(positions[order[i] as usize]);
            let b = DVec3::from(positions[order[(i + 1) % n] as usize]);
            a.distance(b)
        })
        .collect();
    let total: f64 = lengths.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let mut s = 0.0;
    order
        .iter()
        .zip(&lengths)
        .map(|(&v, &l)| {
            let theta = std::f64::consts::TAU * s / total;
            s += l;
            (v, Vec2::new(theta.cos() as f32, theta.sin() as f32))
        })
        .collect()
}

/// UVs in the unit disc for every vertex of a disc patch (local indices), given its boundary
/// loop; `positions` are the patch's vertex positions and `axis` orients the result.
pub fn mean_value_uvs(
    positions: &[Vec3],
    patch: &Patch,
    boundary: &[u32],
    axis: Vec3,
) -> Result<Vec<Vec2>, ParamError> {
    let n = positions.len();
    if boundary.len() < 3 {
        return Err(ParamError::TooSmall(boundary.len()));
    }
    let mut uv = vec![Vec2::ZERO; n];
    let mut fixed = vec![false; n];
    for (v, p) in boundary_to_circle(positions, boundary, axis) {
        uv[v as usize] = p;
        fixed[v as usize] = true;
    }
    // Weights per directed edge (i, j), summed over the triangles around the edge.
    let mut w: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    for t in &patch.triangles {
        for k in 0..3 {
            let (i, j, l) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            let xi = DVec3::from(positions[i as usize]);
            let (dj, dl) = (
                DVec3::from(positions[j as usize]) - xi,
                DVec3::from(positions[l as usize]) - xi,
            );
            let (lj, ll) = (dj.length(), dl.length());
            if lj == 0.0 || ll == 0.0 {
                continue;
            }
            let angle = (dj.dot(dl) / (lj * ll)).clamp(-1.0, 1.0).acos();
            let half = (angle / 2.0).tan();
            *w.entry((i, j)).or_default() += half / lj;
            *w.entry((i, l)).or_default() += half / ll;
        }
    }
    // Unknowns: the interior vertices.
    let interior: Vec<usize> = (0..n).filter(|&i| !fixed[i]).collect();
    if interior.is_empty() {
        return Ok(uv);
    }
    let mut column = vec![usize::MAX; n];
    for (c, &i) in interior.iter().enumerate() {
        column[i] = c;
    }
    let m = interior.len();
    let mut entries: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    let mut rhs = Mat::<f64>::zeros(m, 2);
    for (&(i, j), &wij) in &w {
        let (i, j) = (i as usize, j as usize);
        if fixed[i] {
            continue;
        }
        let r = column[i];
        *entries.entry((r, r)).or_default() += wij;
        if fixed[j] {
            rhs[(r, 0)] += wij * f64::from(uv[j].x);
            rhs[(r, 1)] += wij * f64::from(uv[j].y);
        } else {
            *entries.entry((r, column[j])).or_default() -= wij;
        }
    }
    let triplets: Vec<Triplet<usize, usize, f64>> = entries
        .into_iter()
        .map(|((row, col), val)| Triplet { row, col, val })
        .collect();
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(m, m, &triplets)
        .map_err(|e| ParamError::Singular(format!("{e:?}")))?;
    let lu = a.sp_lu().map_err(|e| ParamError::Singular(format!("{e:?}")))?;
    let x = lu.solve(&rhs);
    for (c, &i) in interior.iter().enumerate() {
        let p = Vec2::new(x[(c, 0)] as f32, x[(c, 1)] as f32);
        if !p.is_finite() {
            return Err(ParamError::Singular("non-finite coordinates".into()));
        }
        uv[i] = p;
    }
    Ok(uv)
}
