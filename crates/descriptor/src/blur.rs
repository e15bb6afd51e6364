//! Region blur (paper section 4.1, equation 5): each vertex's descriptor becomes the
//! Gaussian-weighted average of the moments of the vertices within 2 sigma = eps of it,
//! sigma = eps / 2, weights `exp(-d^2 / (2 sigma^2))`, Euclidean distance. Neighbours come from a
//! uniform grid with cells of side eps (never all pairs). Vertices without a frame are left
//! out of the sums.
//!
//! The magnitudes are averaged, not the complex coefficients: the paper's own code averages
//! complex coefficients, whose phases depend on each vertex's arbitrary tangent axis, and that
//! average is not rotation-invariant.
//!
//! Determinism: each vertex sums its neighbours in a fixed order (cells in a fixed order,
//! vertices by index within a cell), whatever the thread count.

use std::collections::HashMap;

use glam::{IVec3, Vec3, Vec4};
use rayon::prelude::*;

use crate::zernike::{MOMENTS, Moments};

/// Vertices bucketed into cubic cells, for fixed-radius neighbour queries.
pub struct SpatialGrid {
    cell: f32,
    /// Vertex indices sorted by cell, then by index.
    order: Vec<u32>,
    /// For each occupied cell, its range in `order`.
    ranges: HashMap<IVec3, (u32, u32)>,
}

/// The cell of side `cell` holding `p`.
fn cell_key(p: Vec3, cell: f32) -> IVec3 {
    (p / cell).floor().as_ivec3()
}

impl SpatialGrid {
    /// Buckets `positions` into cells of side `cell`.
    pub fn new(positions: &[Vec3], cell: f32) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "cell size must be positive");
        let mut keyed: Vec<(IVec3, u32)> = positions
            .par_iter()
            .enumerate()
            .map(|(i, &p)| (cell_key(p, cell), i as u32))
            .collect();
        keyed.par_sort_unstable_by_key(|&(k, i)| (k.x, k.y, k.z, i));
        let mut ranges = HashMap::new();
        let mut start = 0;
        for run in keyed.chunk_by(|a, b| a.0 == b.0) {
            ranges.insert(run[0].0, (start as u32, (start + run.len()) as u32));
            start += run.len();
        }
        Self {
            cell,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            ranges,
        }
    }

    /// The cell holding `p`.
    fn cell_of(&self, p: Vec3) -> IVec3 {
        cell_key(p, self.cell)
    }

    /// The ranges in `order` of the occupied cells among the 27 around (and including) cell
    /// `c`, in a fixed order.
    fn neighbour_ranges(&self, c: IVec3) -> impl Iterator<Item = (u32, u32)> + '_ {
        (-1..=1)
            .flat_map(|dz| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| IVec3::new(dx, dy, dz))))
            .filter_map(move |d| self.ranges.get(&(c + d)).copied())
    }

    /// Calls `visit(j, d²)` for every vertex `j` within `radius` (<= the cell size) of `p`, in a
    /// fixed order.
    pub fn for_each_within(&self, positions: &[Vec3], p: Vec3, radius: f32, mut visit: impl FnMut(u32, f32)) {
        debug_assert!(radius <= self.cell * 1.0001);
        let r2 = radius * radius;
        for (s, e) in self.neighbour_ranges(self.cell_of(p)) {
            for &j in &self.order[s as usize..e as usize] {
                let d2 = positions[j as usize].distance_squared(p);
                if d2 <= r2 {
                    visit(j, d2);
                }
            }
        }
    }
}

/// Equation (5) over every vertex. `valid[j]` false leaves vertex j's moments out; a vertex
/// with no valid neighbour at all gets NaN (it can then never match).
///
/// Positions and moments are first copied in the grid's order, so that a cell's vertices are
/// contiguous in memory and the neighbour scans read sequentially; vertices are processed in
/// that order too, and the results put back in index order.
pub fn region_blur(positions: &[Vec3], moments: &[Moments], valid: &[bool], eps: f32) -> Vec<Moments> {
    region_blur_with_progress(positions, moments, valid, eps, &mut |_| true).expect("never cancelled")
}

/// Vertices per chunk between two calls of the progress callback.
const BLUR_CHUNK: usize = 32 * 1024;

/// [`region_blur`], calling `progress` with the fraction done after each chunk of vertices;
/// `None` when it returned false (cancelled).
pub fn region_blur_with_progress(
    positions: &[Vec3],
    moments: &[Moments],
    valid: &[bool],
    eps: f32,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<Moments>> {
    assert_eq!(positions.len(), moments.len());
    let grid = SpatialGrid::new(positions, eps);
    let sorted_positions: Vec<Vec3> = grid.order.iter().map(|&i| positions[i as usize]).collect();
    let sorted_moments: Vec<Moments> = grid.order.iter().map(|&i| moments[i as usize]).collect();
    // Coordinates by axis in grid order, for the four-at-a-time distance test; an invalid
    // vertex's are NaN, which no distance test passes, so it is left out of every sum. Three
    // more NaN at the end let the last group of a range load four.
    let axis = |a: usize| -> Vec<f32> {
        let mut v: Vec<f32> = grid
            .order
            .iter()
            .map(|&i| {
                if valid[i as usize] {
                    positions[i as usize][a]
                } else {
                    f32::NAN
                }
            })
            .collect();
        v.extend([f32::NAN; 3]);
        v
    };
    let (xs, ys, zs) = (axis(0), axis(1), axis(2));
    let sigma = eps / 2.0;
    let inv_two_sigma2 = 1.0 / (2.0 * sigma * sigma);
    let r2 = eps * eps;
    let blur_one = |scratch: &mut Scratch, &p: &Vec3| {
        let c = grid.cell_of(p);
        if scratch.cell != Some(c) {
            // Vertices come in grid order: the neighbour cells change only with the cell.
            scratch.cell = Some(c);
            scratch.ranges.clear();
            scratch.ranges.extend(grid.neighbour_ranges(c));
        }
        // The neighbours within eps, in the fixed order (cells, then slots), with their
        // squared distances computed as `Vec3::distance_squared` does: (dx² + dy²) + dz².
        let reach: usize = scratch.ranges.iter().map(|&(s, e)| (e - s) as usize + 3).sum();
        scratch.near.resize(reach, (0, 0.0));
        let near = &mut scratch.near[..];
        let mut n = 0;
        let (px, py, pz) = (Vec4::splat(p.x), Vec4::splat(p.y), Vec4::splat(p.z));
        let r2v = Vec4::splat(r2);
        for &(s, e) in &scratch.ranges {
            let (s, e) = (s as usize, e as usize);
            let padded = (e - s).next_multiple_of(4);
            let groups = xs[s..s + padded]
                .chunks_exact(4)
                .zip(ys[s..s + padded].chunks_exact(4))
                .zip(zs[s..s + padded].chunks_exact(4));
            for (g, ((x, y), z)) in groups.enumerate() {
                let load = |a: &[f32]| Vec4::new(a[0], a[1], a[2], a[3]);
                let (dx, dy, dz) = (load(x) - px, load(y) - py, load(z) - pz);
                let d2 = dx * dx + dy * dy + dz * dz;
                let slot = s + 4 * g;
                // Lanes past the range's end belong to the next cell.
                let tail = if e - slot >= 4 { 0b1111 } else { (1 << (e - slot)) - 1 };
                let mask = d2.cmple(r2v).bitmask() & tail;
                if mask == 0 {
                    continue;
                }
                // Without a branch per lane: write all four, keep those inside.
                let d2 = d2.to_array();
                for (l, &d2) in d2.iter().enumerate() {
                    near[n] = ((slot + l) as u32, d2);
                    n += (mask >> l) as usize & 1;
                }
            }
        }
        scratch.near.truncate(n);
        // Each sum adds the same terms in the same order as one loop over the neighbours
        // would; only the loops are nested the other way, so the moments stay in registers.
        let mut total = 0f32;
        scratch.weights.clear();
        for &(_, d2) in &scratch.near {
            let w = (-d2 * inv_two_sigma2).exp();
            total += w;
            scratch.weights.push(w);
        }
        if total > 0.0 {
            let mut acc = [0f32; MOMENTS];
            for (&(slot, _), &w) in scratch.near.iter().zip(&scratch.weights) {
                let z = &sorted_moments[slot as usize];
                for q in 0..MOMENTS {
                    acc[q] += w * z[q];
                }
            }
            acc.iter_mut().for_each(|a| *a /= total);
            acc
        } else {
            [f32::NAN; MOMENTS]
        }
    };
    let mut blurred: Vec<Moments> = Vec::with_capacity(positions.len());
    for chunk in sorted_positions.chunks(BLUR_CHUNK) {
        blurred.par_extend(chunk.par_iter().map_init(Scratch::default, blur_one));
        if !progress(blurred.len() as f32 / positions.len() as f32) {
            return None;
        }
    }
    let mut out = vec![[0f32; MOMENTS]; positions.len()];
    for (slot, &i) in grid.order.iter().enumerate() {
        out[i as usize] = blurred[slot];
    }
    Some(out)
}

/// A blurring thread's reused buffers.
#[derive(Default)]
struct Scratch {
    /// The cell whose neighbour ranges `ranges` holds.
    cell: Option<IVec3>,
    ranges: Vec<(u32, u32)>,
    /// Slots within eps of the vertex being blurred, with their squared distances.
    near: Vec<(u32, f32)>,
    weights: Vec<f32>,
}

/// Scales each dimension by its standard deviation over the valid (finite) descriptors, so
/// that the large low-order moments do not drown the high-order ones. A dimension with no
/// spread is left as it is.
pub fn standardize(descriptors: &mut [Moments]) {
    let mut sum = [0f64; MOMENTS];
    let mut sum2 = [0f64; MOMENTS];
    let mut n = 0f64;
    for d in descriptors.iter().filter(|d| d[0].is_finite()) {
        for q in 0..MOMENTS {
            sum[q] += f64::from(d[q]);
            sum2[q] += f64::from(d[q]) * f64::from(d[q]);
        }
        n += 1.0;
    }
    if n < 2.0 {
        return;
    }
    let scale: Vec<f32> = (0..MOMENTS)
        .map(|q| {
            let var = (sum2[q] / n - (sum[q] / n).powi(2)).max(0.0);
            let sd = var.sqrt();
            if sd > 0.0 { (1.0 / sd) as f32 } else { 1.0 }
        })
        .collect();
    descriptors.par_iter_mut().for_each(|d| {
        for q in 0..MOMENTS {
            d[q] *= scale[q];
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_finds_exactly_the_brute_force_neighbours() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let positions: Vec<Vec3> = (0..2000)
            .map(|_| Vec3::new(next(), next(), next()) * 3.0 - 1.0)
            .collect();
        let grid = SpatialGrid::new(&positions, 0.3);
        for i in (0..positions.len()).step_by(37) {
            let mut found = Vec::new();
            grid.for_each_within(&positions, positions[i], 0.3, |j, _| found.push(j));
            found.sort_unstable();
            let expected: Vec<u32> = (0..positions.len() as u32)
                .filter(|&j| positions[j as usize].distance_squared(positions[i]) <= 0.09)
                .collect();
            assert_eq!(found, expected);
        }
    }

    #[test]
    fn blur_is_a_weighted_average_that_skips_invalid_vertices() {
        let positions = vec![
            Vec3::ZERO,
            Vec3::new(0.5, 0.0, 0.0),
            Vec3::new(0.9, 0.0, 0.0),
            Vec3::new(5.0, 0.0, 0.0),
        ];
        let mut moments = vec![[0f32; MOMENTS]; 4];
        moments[0][0] = 1.0;
        moments[1][0] = 3.0;
        moments[2][0] = 100.0;
        let valid = [true, true, false, true];
        let out = region_blur(&positions, &moments, &valid, 1.0);
        let w = (-0.25f32 / 0.5).exp();
        assert!((out[0][0] - (1.0 + 3.0 * w) / (1.0 + w)).abs() < 1e-6);
        assert_eq!(out[3][0], 0.0, "alone: its own moments");
    }
}
