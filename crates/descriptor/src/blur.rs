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
//! Each pair of vertices within eps is visited once and its weight added to both vertices'
//! sums (w_ij = w_ji), the weights by a four-lane polynomial exponential. The tasks writing
//! at once write disjoint cells (a colouring of the grid); each holds its cells' slices of the
//! sums through uncontended locks, so the sharing is checked by the compiler, not by `unsafe`.
//! Measured against the `unsafe` pointer version it replaced, on the 100k-vertex fixture at
//! eps = 2.5% (2 threads, `sample bench --radius 0.025`, alternating binaries, 3 runs each):
//! 0.242-0.250 s against 0.206-0.217 s, +17% on the blur and about 1.5% of the whole feature
//! space (2.5 s); the results are bit-identical. Determinism: every
//! sum receives its terms in a fixed order (see [`region_blur_with_progress`]), whatever the
//! thread count.

use std::collections::HashMap;
use std::sync::Mutex;

use glam::{IVec3, Vec3, Vec4};
use rayon::prelude::*;

use crate::zernike::{MOMENTS, Moments};

/// Vertices bucketed into cubic cells of side eps, so that every pair within eps lies in one
/// cell or in two neighbouring ones.
struct SpatialGrid {
    /// Vertex indices sorted by cell, then by index.
    order: Vec<u32>,
    /// For each occupied cell, its range in `order`.
    ranges: HashMap<IVec3, (u32, u32)>,
}

impl SpatialGrid {
    /// Buckets `positions` into cells of side `cell`.
    fn new(positions: &[Vec3], cell: f32) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "cell size must be positive");
        let keyed = crate::sampling::by_cell_along(positions, cell, [0, 1, 2]);
        let mut ranges = HashMap::new();
        let mut start = 0;
        for run in keyed.chunk_by(|a, b| a.0 == b.0) {
            ranges.insert(run[0].0, (start as u32, (start + run.len()) as u32));
            start += run.len();
        }
        Self {
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            ranges,
        }
    }
}

/// Equation (5) over every vertex. `valid[j]` false leaves vertex j's moments out; a vertex
/// with no valid neighbour at all gets NaN (it can then never match).
///
/// Each pair of vertices within eps is visited once: its distance and weight serve both
/// vertices (w_ij = w_ji), which halves the distance tests and the exponentials. Positions and
/// moments are copied in the grid's order, so a cell's vertices are contiguous in memory; a
/// cell is paired with itself and with the 13 neighbour cells that come after it, so that every
/// pair of neighbour cells is visited once.
pub fn region_blur(positions: &[Vec3], moments: &[Moments], valid: &[bool], eps: f32) -> Vec<Moments> {
    region_blur_with_progress(positions, moments, valid, eps, &mut |_| true).expect("never cancelled")
}

/// Lanes of a padded moment vector: the 25 moments, the weight (1 for a valid vertex, 0 for an
/// invalid one, so the weights are summed with the moments) and two zeros.
const LANES: usize = (MOMENTS + 1).next_multiple_of(4);
type Padded = [Vec4; LANES / 4];

/// The 13 neighbour-cell offsets after (0, 0, 0) in (z, y, x) order: with the cell itself, each
/// pair of neighbour cells once.
fn forward_offsets() -> impl Iterator<Item = IVec3> {
    (-1..=1)
        .flat_map(|dz| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| IVec3::new(dx, dy, dz))))
        .filter(|d| (d.z, d.y, d.x) > (0, 0, 0))
}

/// The colour of a cell: cells of one colour are three cells apart on some axis, so the cells a
/// cell writes to (itself and its forward neighbours, all within one cell of it) never overlap
/// another same-coloured cell's.
fn colour(c: IVec3) -> usize {
    let m = c.rem_euclid(IVec3::splat(3));
    (m.z * 9 + m.y * 3 + m.x) as usize
}

/// [`region_blur`], calling `progress` with the fraction done after each of the 27 colours of
/// cells; `None` when it returned false (cancelled).
///
/// Determinism: every vertex's sums receive their terms in a fixed order (colours in order;
/// within a colour each vertex is written by one cell's task, which visits its cell pairs and
/// vertex pairs in a fixed order), whatever the thread count.
pub fn region_blur_with_progress(
    positions: &[Vec3],
    moments: &[Moments],
    valid: &[bool],
    eps: f32,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<Moments>> {
    assert_eq!(positions.len(), moments.len());
    assert_eq!(positions.len(), valid.len());
    let grid = SpatialGrid::new(positions, eps);
    // Coordinates by axis in grid order, for the four-at-a-time distance test; three NaN at the
    // end let a range's last group load four (NaN passes no distance test).
    let axis = |a: usize| -> Vec<f32> {
        let mut v: Vec<f32> = grid.order.iter().map(|&i| positions[i as usize][a]).collect();
        v.extend([f32::NAN; 3]);
        v
    };
    let (xs, ys, zs) = (axis(0), axis(1), axis(2));
    // An invalid vertex's padded moments are all zero, weight included: it adds exactly nothing
    // to its neighbours' sums, yet receives theirs.
    let padded: Vec<Padded> = grid
        .order
        .iter()
        .map(|&i| {
            let mut lanes = [0f32; LANES];
            if valid[i as usize] {
                lanes[..MOMENTS].copy_from_slice(&moments[i as usize]);
                lanes[MOMENTS] = 1.0;
            }
            std::array::from_fn(|k| Vec4::from_slice(&lanes[4 * k..]))
        })
        .collect();
    // Each vertex's own term (weight exp(0) = 1) first.
    let mut sums: Vec<Padded> = padded.clone();
    let mut cells: Vec<(IVec3, (u32, u32))> = grid.ranges.iter().map(|(&c, &r)| (c, r)).collect();
    cells.sort_unstable_by_key(|&(_, (s, _))| s);
    let mut colours: Vec<Vec<usize>> = vec![Vec::new(); 27];
    for (k, &(c, _)) in cells.iter().enumerate() {
        colours[colour(c)].push(k);
    }
    let kernel = PairKernel {
        xs: &xs,
        ys: &ys,
        zs: &zs,
        padded: &padded,
        minus_inv_two_sigma2: -2.0 / (eps * eps),
        r2: eps * eps,
    };
    // Each occupied cell's index in `cells`, to find a neighbour's lock.
    let index_of: HashMap<IVec3, usize> = cells.iter().enumerate().map(|(k, &(c, _))| (c, k)).collect();
    let shared = CellSums::new(&mut sums, &cells);
    let mut done = 0;
    for colour in &colours {
        colour.par_iter().for_each_init(Scratch::default, |scratch, &k| {
            let (c, (s, e)) = cells[k];
            // The cell itself first, then its forward neighbours in a fixed order.
            scratch.ranges.clear();
            scratch.ranges.push((s as usize, e as usize));
            // The slices it writes, in the order of `scratch.ranges`.
            let mut held = vec![shared.0[k].lock().unwrap_or_else(|p| p.into_inner())];
            for d in forward_offsets() {
                if let Some(&n) = index_of.get(&(c + d)) {
                    let (_, (bs, be)) = cells[n];
                    scratch.ranges.push((bs as usize, be as usize));
                    held.push(shared.0[n].lock().unwrap_or_else(|p| p.into_inner()));
                }
            }
            let mut views: Vec<&mut [Padded]> = held.iter_mut().map(|g| &mut ***g).collect();
            for i in s as usize..e as usize {
                kernel.vertex(&mut views, i, scratch);
            }
        });
        done += colour.len();
        if !progress(done as f32 / cells.len().max(1) as f32) {
            return None;
        }
    }
    let mut out = vec![[0f32; MOMENTS]; positions.len()];
    for (sum, &i) in sums.iter().zip(&grid.order) {
        let lanes: [f32; LANES] = std::array::from_fn(|k| sum[k / 4][k % 4]);
        let total = lanes[MOMENTS];
        out[i as usize] = if total > 0.0 {
            std::array::from_fn(|q| lanes[q] / total)
        } else {
            [f32::NAN; MOMENTS]
        };
    }
    Some(out)
}

/// Receivers per progress report (and cancellation check) in [`blur_from_sources`], over 8.
const RECEIVER_CHUNK: usize = 4096;

/// Equation (5) with the sums taken over a thinned set of `sources` (vertex indices, with
/// `moments[i]` the moments of `sources[i]`) and evaluated at every vertex: each vertex's
/// descriptor is the Gaussian-weighted average (sigma = eps / 2, cut off at eps) of the
/// sources' moments around it, NaN where no source lies within eps. With every valid vertex a
/// source this is [`region_blur`]'s average (summed in another order). The weights come from
/// the four-lane exp of [`region_blur`], the sums are f32 (about 80 sources each at the
/// default spacing: rounding stays near 1e-6 relative), and each receiver visits its sources
/// in the fixed order of [`crate::sampling::PointGrid`], so the result does not depend on
/// the thread count.
pub fn blur_from_sources(
    positions: &[Vec3],
    sources: &[u32],
    moments: &[Moments],
    eps: f32,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<Moments>> {
    assert_eq!(sources.len(), moments.len());
    let points: Vec<Vec3> = sources.iter().map(|&i| positions[i as usize]).collect();
    blur_at(&points, moments, eps, positions, progress)
}

/// [`blur_from_sources`] where the mesh is dense: equation (5) is evaluated at one vertex per
/// voxel of `spacing` (a fraction of eps), and every other vertex takes the value at its own
/// position of a linear fit made at its voxel's vertex ([`linear_fits`]). Applied only where
/// the voxels hold at least `min_reduction` vertices each on average; else every vertex is a
/// receiver. Deterministic as [`blur_from_sources`] is.
pub fn blur_from_sources_thinned(
    positions: &[Vec3],
    sources: &[u32],
    moments: &[Moments],
    eps: f32,
    spacing: f32,
    min_reduction: f32,
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<Moments>> {
    assert_eq!(sources.len(), moments.len());
    let every = vec![true; positions.len()];
    let (kept, owner) = crate::sampling::thin_with_owners(positions, &every, spacing);
    if (kept.len() as f32) * min_reduction > positions.len() as f32 {
        return blur_from_sources(positions, sources, moments, eps, progress);
    }
    let points: Vec<Vec3> = sources.iter().map(|&i| positions[i as usize]).collect();
    let receivers: Vec<Vec3> = kept.iter().map(|&i| positions[i as usize]).collect();
    let at_kept = blur_at(&points, moments, eps, &receivers, &mut |f| progress(0.8 * f))?;
    let fits = linear_fits(&receivers, &at_kept, 2.0 * spacing);
    if !progress(0.9) {
        return None;
    }
    Some(
        (0..positions.len())
            .into_par_iter()
            .map(|v| {
                let k = owner[v] as usize;
                let (value, gradient) = &fits[k];
                let d = positions[v] - receivers[k];
                std::array::from_fn(|q| value[q] + gradient[q].dot(d))
            })
            .collect(),
    )
}

/// The value and the gradient of a field of moments (`values` at `points`) at each point: the
/// Gaussian-weighted (sigma = `radius` / 2, cut off at `radius`) least-squares linear fit to
/// the finite values around it (moving least squares of degree one). A linear field is
/// reproduced exactly, so a vertex near a mesh's border, whose neighbours all lie on one
/// side, is not pulled towards the inside as a weighted average would pull it (that was 33%
/// of the median distance between two descriptors at the 99th percentile on the planted
/// fixture's border). The gradient's terms get a small ridge, which keeps the fit defined
/// along the normal, where points on a surface do not spread. NaN where the point's own
/// value is NaN.
fn linear_fits(points: &[Vec3], values: &[Moments], radius: f32) -> Vec<(Moments, [Vec3; MOMENTS])> {
    let finite: Vec<u32> = (0..points.len() as u32)
        .filter(|&i| values[i as usize][0].is_finite())
        .collect();
    let grid = crate::sampling::PointGrid::of_subset(points, &finite, radius);
    let minus_inv_two_sigma2 = -2.0 / (radius * radius);
    let inv = 1.0 / f64::from(radius);
    let undefined = ([f32::NAN; MOMENTS], [Vec3::splat(f32::NAN); MOMENTS]);
    (0..points.len())
        .into_par_iter()
        .map_init(Vec::new, |near: &mut Vec<(u32, f64)>, k| {
            if !values[k][0].is_finite() {
                return undefined;
            }
            let p = points[k];
            near.clear();
            grid.for_each_within(points, p, radius, |j, d2| {
                near.push((j, f64::from(d2 * minus_inv_two_sigma2).exp()));
            });
            // The weighted normal equations of (1, d), d the offset in radii.
            let mut m = glam::DMat4::ZERO;
            for &(j, w) in near.iter() {
                let d = (points[j as usize] - p).as_dvec3() * inv;
                let x = glam::DVec4::new(1.0, d.x, d.y, d.z);
                m += glam::DMat4::from_cols(x * x.x, x * x.y, x * x.z, x * x.w) * w;
            }
            let ridge = 1e-3 * m.x_axis.x;
            m.y_axis.y += ridge;
            m.z_axis.z += ridge;
            m.w_axis.w += ridge;
            let m = m.inverse();
            // The fit's value and gradient: M^-1 times the weighted sums of x z, per moment
            // (the gradient back in mesh units).
            let (mut value, mut gradient) = ([0f32; MOMENTS], [Vec3::ZERO; MOMENTS]);
            let scale = inv as f32;
            for &(j, w) in near.iter() {
                let d = (points[j as usize] - p).as_dvec3() * inv;
                let c = (m * glam::DVec4::new(1.0, d.x, d.y, d.z)) * w;
                let (c0, cg) = (c.x as f32, Vec3::new(c.y as f32, c.z as f32, c.w as f32) * scale);
                let z = &values[j as usize];
                for q in 0..MOMENTS {
                    value[q] += c0 * z[q];
                    gradient[q] += cg * z[q];
                }
            }
            (value, gradient)
        })
        .collect()
}

/// The Gaussian-weighted average (sigma = eps / 2, cut off at eps) of `moments` at `points`,
/// evaluated at each of `receivers`; NaN where no point lies within eps.
fn blur_at(
    points: &[Vec3],
    moments: &[Moments],
    eps: f32,
    receivers: &[Vec3],
    progress: &mut dyn FnMut(f32) -> bool,
) -> Option<Vec<Moments>> {
    let grid = crate::sampling::PointGrid::new(points, eps);
    let minus_inv_two_sigma2 = -2.0 / (eps * eps);
    let r2 = eps * eps;
    let mut out = Vec::with_capacity(receivers.len());
    for (c, chunk) in receivers.chunks(RECEIVER_CHUNK * 8).enumerate() {
        let part = grid.map_receivers(points, chunk, |near: &mut SourceScratch, i, candidates| {
            near.weigh(candidates, chunk[i], r2, minus_inv_two_sigma2);
            let mut sum = [0f32; MOMENTS];
            let mut total = 0f32;
            for (&j, &w) in near.sources.iter().zip(&near.weights) {
                let z = &moments[j as usize];
                for q in 0..MOMENTS {
                    sum[q] += w * z[q];
                }
                total += w;
            }
            if total > 0.0 {
                std::array::from_fn(|q| sum[q] / total)
            } else {
                [f32::NAN; MOMENTS]
            }
        });
        out.extend(part);
        if !progress(((c + 1) * RECEIVER_CHUNK * 8).min(receivers.len()) as f32 / receivers.len().max(1) as f32) {
            return None;
        }
    }
    Some(out)
}

/// The sums in grid order, one slice per occupied cell (cells are contiguous in grid order),
/// each behind its own lock. A task holds the locks of its cell and its forward neighbours;
/// tasks of one colour never share a cell (see `colour`), so no lock is ever contended or
/// waited for: the locks only let the compiler prove what the colouring guarantees.
struct CellSums<'a>(Vec<Mutex<&'a mut [Padded]>>);

impl<'a> CellSums<'a> {
    /// Splits `sums` at the cells' ends (`cells` in grid order, covering every slot).
    fn new(mut sums: &'a mut [Padded], cells: &[(IVec3, (u32, u32))]) -> Self {
        let mut out = Vec::with_capacity(cells.len());
        for &(_, (s, e)) in cells {
            let (cell, rest) = sums.split_at_mut((e - s) as usize);
            out.push(Mutex::new(cell));
            sums = rest;
        }
        Self(out)
    }
}

/// `sum += w * v`.
#[inline(always)]
fn add(sum: &mut Padded, w: Vec4, v: &Padded) {
    for (s, v) in sum.iter_mut().zip(v) {
        *s += w * *v;
    }
}

/// What the pair visits read.
struct PairKernel<'a> {
    xs: &'a [f32],
    ys: &'a [f32],
    zs: &'a [f32],
    padded: &'a [Padded],
    minus_inv_two_sigma2: f32,
    r2: f32,
}

impl PairKernel<'_> {
    /// Adds each pair (i, j) within eps to both vertices' sums, for j in `scratch.ranges` (the
    /// first one i's own cell, of which only j > i).
    fn vertex(&self, sums: &mut [&mut [Padded]], i: usize, scratch: &mut Scratch) {
        let (px, py, pz) = (
            Vec4::splat(self.xs[i]),
            Vec4::splat(self.ys[i]),
            Vec4::splat(self.zs[i]),
        );
        let r2 = Vec4::splat(self.r2);
        // The neighbours within eps, in a fixed order (ranges, then slots).
        let reach: usize = scratch.ranges.iter().map(|&(s, e)| e - s + 3).sum();
        scratch.near.resize(reach + 3, Near::default());
        let near = &mut scratch.near[..];
        let mut n = 0;
        for (r, &(s, e)) in scratch.ranges.iter().enumerate() {
            let from = if r == 0 { i + 1 } else { s };
            if from >= e {
                continue;
            }
            let padded_end = from + (e - from).next_multiple_of(4);
            let groups = self.xs[from..padded_end]
                .chunks_exact(4)
                .zip(self.ys[from..padded_end].chunks_exact(4))
                .zip(self.zs[from..padded_end].chunks_exact(4));
            for (g, ((x, y), z)) in groups.enumerate() {
                let load = |a: &[f32]| Vec4::new(a[0], a[1], a[2], a[3]);
                let (dx, dy, dz) = (load(x) - px, load(y) - py, load(z) - pz);
                let d2 = dx * dx + dy * dy + dz * dz;
                let slot = from + 4 * g;
                // Lanes past the range's end belong to the next cell.
                let tail = if e - slot >= 4 { 0b1111 } else { (1 << (e - slot)) - 1 };
                let mask = d2.cmple(r2).bitmask() & tail;
                if mask == 0 {
                    continue;
                }
                // Without a branch per lane: write all four, keep those inside.
                let d2 = d2.to_array();
                for (l, &d2) in d2.iter().enumerate() {
                    near[n] = Near {
                        slot: (slot + l) as u32,
                        offset: (slot + l - s) as u32,
                        range: r as u8,
                        d2,
                    };
                    n += (mask >> l) as usize & 1;
                }
            }
        }
        // The weights four at a time (the last group padded with zero distances).
        near[n..n + 3].fill(Near::default());
        scratch.weights.clear();
        for group in near[..n.next_multiple_of(4)].chunks_exact(4) {
            let d2 = Vec4::new(group[0].d2, group[1].d2, group[2].d2, group[3].d2);
            scratch
                .weights
                .extend(exp_0_to_minus_2(d2 * self.minus_inv_two_sigma2).to_array());
        }
        let mine = &self.padded[i];
        let gives = mine[MOMENTS / 4][MOMENTS % 4] > 0.0;
        let mut own: Padded = [Vec4::ZERO; LANES / 4];
        for (near, &w) in near[..n].iter().zip(&scratch.weights) {
            let w = Vec4::splat(w);
            add(&mut own, w, &self.padded[near.slot as usize]);
            if gives {
                add(&mut sums[near.range as usize][near.offset as usize], w, mine);
            }
        }
        add(&mut sums[0][i - scratch.ranges[0].0], Vec4::ONE, &own);
    }
}

/// A slot within eps of the vertex being blurred.
#[derive(Clone, Copy, Default)]
struct Near {
    /// Its slot in grid order (for its moments).
    slot: u32,
    /// Its place in its range (for its sums).
    offset: u32,
    /// Which of the held ranges it is in (at most 14).
    range: u8,
    /// Its squared distance.
    d2: f32,
}

/// A blurring thread's reused buffers.
#[derive(Default)]
struct Scratch {
    /// The slot ranges of the cell being blurred and of its forward neighbours.
    ranges: Vec<(usize, usize)>,
    /// The slots within eps of the vertex being blurred.
    near: Vec<Near>,
    weights: Vec<f32>,
}

/// The candidates within a radius of one receiver and their Gaussian weights, reused from
/// receiver to receiver of a cell.
#[derive(Default)]
pub(crate) struct SourceScratch {
    /// The candidates within the radius, in the candidates' order.
    pub sources: Vec<u32>,
    /// Their squared distances, then (after [`SourceScratch::weigh`]) their weights.
    pub weights: Vec<f32>,
    /// Every candidate's squared distance.
    all: Vec<f32>,
}

impl SourceScratch {
    /// Keeps the points of `near` whose squared distance to `p` is at most `r2`, each with the
    /// weight `exp(d2 * minus_inv_two_sigma2)`, four at a time ([`exp_0_to_minus_2`]: the
    /// exponent lies in [-2, 0] when `r2 * minus_inv_two_sigma2 = -2`). The distances are
    /// computed from the coordinates in a row
    /// ([`crate::sampling::NearPoints::distances_squared`]), then the points within the
    /// radius kept.
    pub fn weigh(&mut self, near: &crate::sampling::NearPoints, p: Vec3, r2: f32, minus_inv_two_sigma2: f32) {
        near.distances_squared(p, &mut self.all);
        // Kept without a branch per candidate (about half of them lie outside the radius):
        // each is written at the end and the end moves past it when it is inside.
        let n = near.indices.len().min(self.all.len());
        self.sources.resize(n, 0);
        self.weights.resize(n, 0.0);
        let mut kept = 0;
        for (&j, &d) in near.indices.iter().zip(&self.all) {
            self.sources[kept] = j;
            self.weights[kept] = d;
            kept += usize::from(d <= r2);
        }
        self.sources.truncate(kept);
        self.weights.truncate(kept);
        let scale = Vec4::splat(minus_inv_two_sigma2);
        let mut quads = self.weights.chunks_exact_mut(4);
        for q in &mut quads {
            let w = exp_0_to_minus_2(Vec4::from_slice(q) * scale);
            w.write_to_slice(q);
        }
        let rest = quads.into_remainder();
        if !rest.is_empty() {
            let mut lanes = [0f32; 4];
            lanes[..rest.len()].copy_from_slice(rest);
            let w = exp_0_to_minus_2(Vec4::from_array(lanes) * scale).to_array();
            rest.copy_from_slice(&w[..rest.len()]);
        }
    }
}

/// exp(x) on four lanes for x in [-2, 0] (a weight's exponent; lanes outside are clamped into
/// it): e^-1 times the degree-10 Taylor polynomial of e^t about 0 at t = x + 1 in [-1, 1],
/// whose truncation error is below 1/11! (2.5e-8). Within 1e-6 of `f64::exp` relatively
/// (tested), deterministic, and four times cheaper than four calls of `f32::exp`.
pub(crate) fn exp_0_to_minus_2(x: Vec4) -> Vec4 {
    let t = x.clamp(Vec4::splat(-2.0), Vec4::ZERO) + Vec4::ONE;
    // 1/k! for k = 10 down to 0.
    const INV_FACTORIALS: [f32; 11] = [
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ];
    let mut p = Vec4::splat(INV_FACTORIALS[0]);
    for &c in &INV_FACTORIALS[1..] {
        p = p * t + Vec4::splat(c);
    }
    p * Vec4::splat(std::f32::consts::E.recip())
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
    fn blur_equals_the_all_pairs_sum() {
        let mut rng = crate::fixture::Rng::new(11);
        let mut next = || rng.unit();
        // Clusters on both sides of the origin (cells with negative keys), exact duplicates,
        // a lone vertex and invalid vertices with moments that must not leak.
        let mut positions: Vec<Vec3> = (0..3000)
            .map(|k| {
                let centre = [Vec3::new(-2.0, 0.5, 1.0), Vec3::new(1.5, -1.0, -0.25), Vec3::ZERO][k % 3];
                centre + Vec3::new(next(), next(), next()) * 1.4 - 0.7
            })
            .collect();
        positions.extend_from_within(..40);
        positions.push(Vec3::new(40.0, 40.0, 40.0));
        let moments: Vec<Moments> = (0..positions.len())
            .map(|_| std::array::from_fn(|_| next() * 2.0 - 0.5))
            .collect();
        let valid: Vec<bool> = (0..positions.len()).map(|k| k % 17 != 5).collect();
        let mut moments = moments;
        for (m, &v) in moments.iter_mut().zip(&valid) {
            if !v {
                m[3] = f32::NAN;
            }
        }
        for eps in [0.13, 0.4] {
            let out = region_blur(&positions, &moments, &valid, eps);
            let r2 = eps * eps;
            for i in 0..positions.len() {
                let (mut sum, mut total) = ([0f64; MOMENTS], 0f64);
                for j in 0..positions.len() {
                    let d = positions[j] - positions[i];
                    let d2 = d.x * d.x + d.y * d.y + d.z * d.z;
                    if valid[j] && d2 <= r2 {
                        let w = (-f64::from(d2) * 2.0 / f64::from(r2)).exp();
                        total += w;
                        for q in 0..MOMENTS {
                            sum[q] += w * f64::from(moments[j][q]);
                        }
                    }
                }
                for q in 0..MOMENTS {
                    let expected = sum[q] / total;
                    let got = f64::from(out[i][q]);
                    if total == 0.0 {
                        assert!(got.is_nan(), "vertex {i} has no valid neighbour");
                    } else {
                        assert!(
                            (got - expected).abs() <= 2e-6 * (1.0 + expected.abs()),
                            "eps {eps}, vertex {i}, moment {q}: {got} against {expected}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_weights_exponential_is_within_1e_6_of_f64() {
        let mut worst = 0f64;
        for k in 0..=200_000 {
            let x = -2.0 * k as f32 / 200_000.0;
            let got = exp_0_to_minus_2(Vec4::splat(x)).x;
            let exact = f64::from(x).exp();
            worst = worst.max((f64::from(got) - exact).abs() / exact);
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
        assert_eq!(
            exp_0_to_minus_2(Vec4::splat(-5.0)).x,
            exp_0_to_minus_2(Vec4::splat(-2.0)).x
        );
    }

    #[test]
    fn the_colours_keep_every_cell_written_at_once_apart() {
        // A cell's task writes the cell and its forward neighbours; two cells of one colour
        // must never reach the same cell.
        let mut writer = HashMap::new();
        for x in -4..5 {
            for y in -4..5 {
                for z in -4..5 {
                    let c = IVec3::new(x, y, z);
                    for d in std::iter::once(IVec3::ZERO).chain(forward_offsets()) {
                        if let Some(&other) = writer.get(&(c + d, colour(c))) {
                            panic!("cells {c} and {other} of one colour both write {}", c + d);
                        }
                        writer.insert((c + d, colour(c)), c);
                    }
                }
            }
        }
        assert_eq!(forward_offsets().count(), 13);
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
