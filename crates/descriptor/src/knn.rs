//! k nearest neighbours in feature space: for each candidate centre of a level, the k centres
//! whose region descriptors are nearest (Euclidean, as a query's distances), never one within
//! the separation of the centre itself (a region is not its own neighbour). The paper's
//! figures 9-12 show what these reveal: the neighbours of a toe are the other toes.
//!
//! Candidate centres are the level's valid vertices (a frame and a finite descriptor) thinned
//! to one per voxel of [`CENTRE_SPACING`] eps: the descriptor is an average over a disc of
//! radius eps (sigma = eps / 2), so it changes little over half of eps, and a centre per half
//! eps keeps at least one on every copy of a feature while the count of centres stops growing
//! with the mesh's density (a 1M-vertex mesh has no more centres than the surface holds half
//! discs). Neighbours are drawn from the same centres, so one copy can appear several times in
//! a list (its centres half an eps apart), as the paper's per-vertex lists do.
//!
//! Two exact indices give the same lists, float for float (each squared distance is summed in
//! moment order by both; ties go to the lower vertex index):
//! - [`Index::Tree`]: a k-d tree over the descriptors, split at the median of the widest of
//!   the 25 dimensions, a cell passed over by its whole distance from the query (the offsets
//!   of every dimension split on, summed). The descriptors are a smooth function of a
//!   2-dimensional surface, so their intrinsic dimension is low and the tree prunes most of
//!   the set.
//! - [`Index::BruteForce`]: every centre against every other, eight centres at a time
//!   against each candidate (the block's descriptors stay in registers; the sums of the block
//!   are independent): quadratic in the centres.
//!
//! The node uses the tree: measured in `docs/repeats.md` (`sample bench --repeats
//! --brute-force`).

use glam::Vec3;
use rayon::prelude::*;

use crate::DescriptorError;
use crate::query::{LANES as BLOCK, squared_distance};
use crate::scales::View;
use crate::zernike::{MOMENTS, Moments};

/// Spacing of the candidate centres, in eps.
pub const CENTRE_SPACING: f32 = 0.5;

/// Neighbours per centre when a graph does not say.
pub const DEFAULT_K: usize = 16;

/// The rounding of the ranked descriptors, as a share of their typical length ([`snapped`]).
pub const QUANTUM: f32 = 1e-3;

/// Points per leaf of the tree.
const LEAF: usize = 12;

/// Which index finds the neighbours (both exact).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Index {
    /// A k-d tree over the descriptors.
    Tree,
    /// Every centre against every other, in blocks.
    BruteForce,
}

/// The k nearest neighbours of every candidate centre of one level.
#[derive(Clone, Debug, PartialEq)]
pub struct Neighbours {
    /// The level's radius (mesh units).
    pub eps: f32,
    /// Neighbours per centre.
    pub k: usize,
    /// No neighbour lies within this distance (mesh units) of its centre.
    pub separation: f32,
    /// The centres, ascending vertex indices.
    pub centres: Vec<u32>,
    /// `k` per centre, nearest first: the neighbour's vertex and its feature-space distance.
    /// Lists shorter than `k` (fewer centres outside the separation) are padded with
    /// `(u32::MAX, f32::INFINITY)`.
    pub lists: Vec<(u32, f32)>,
}

impl Neighbours {
    /// The neighbours of the `i`-th centre, nearest first (padding left out).
    pub fn of(&self, i: usize) -> impl Iterator<Item = (u32, f32)> + '_ {
        self.lists[i * self.k..(i + 1) * self.k]
            .iter()
            .copied()
            .take_while(|&(v, _)| v != u32::MAX)
    }
}

/// A level's candidate centres: its valid vertices (a frame and a finite descriptor), one per
/// voxel of `spacing` eps ([`CENTRE_SPACING`] for the neighbours), ascending.
pub fn centres(positions: &[Vec3], view: &View<'_>, spacing: f32) -> Vec<u32> {
    let valid: Vec<bool> = (0..positions.len())
        .into_par_iter()
        .map(|v| view.frames.is_valid(v) && view.descriptors[v].iter().all(|z| z.is_finite()))
        .collect();
    crate::sampling::thin(positions, &valid, spacing * view.eps)
}

/// The `k` nearest neighbours of every candidate centre of a level ([`centres`]), none within
/// `separation` (mesh units) of its centre. `progress` gets the fraction of centres done and
/// stops the work when it returns false. Deterministic whatever the thread count.
pub fn knn(
    positions: &[Vec3],
    view: &View<'_>,
    k: usize,
    separation: f32,
    index: Index,
    progress: &(dyn Fn(f32) -> bool + Sync),
) -> Result<Neighbours, DescriptorError> {
    let centres = centres(positions, view, CENTRE_SPACING);
    let exact: Vec<Moments> = centres.iter().map(|&v| view.descriptors[v as usize]).collect();
    let points = on_principal_axes(&snapped(&exact));
    let places: Vec<Vec3> = centres.iter().map(|&v| positions[v as usize]).collect();
    let k = k.max(1);
    let mut lists = vec![(u32::MAX, f32::INFINITY); centres.len() * k];
    let sep2 = separation * separation;
    let tree = (index == Index::Tree).then(|| Tree::build(&points, &places));
    let done = std::sync::atomic::AtomicUsize::new(0);
    let cancelled = std::sync::atomic::AtomicBool::new(false);
    // Chunks of whole blocks, so the brute force's blocks never straddle two chunks.
    const CHUNK: usize = 64 * BLOCK;
    lists.par_chunks_mut(CHUNK * k).enumerate().for_each(|(c, out)| {
        if cancelled.load(std::sync::atomic::Ordering::Relaxed) {
            return;
        }
        let first = c * CHUNK;
        let count = out.len() / k;
        match &tree {
            Some(tree) => {
                let mut best = Best::new(k);
                for (i, out) in (first..first + count).zip(out.chunks_exact_mut(k)) {
                    best.clear();
                    tree.search(&points, &places, i, sep2, &mut best);
                    best.write(&centres, &exact, i, out);
                }
            }
            None => brute_force(&points, &exact, &places, &centres, first, count, k, sep2, out),
        }
        let n = done.fetch_add(count, std::sync::atomic::Ordering::Relaxed) + count;
        if !progress(n as f32 / centres.len().max(1) as f32) {
            cancelled.store(true, std::sync::atomic::Ordering::Relaxed);
        }
    });
    if cancelled.into_inner() {
        return Err(DescriptorError::Cancelled);
    }
    Ok(Neighbours {
        eps: view.eps,
        k,
        separation,
        centres,
        lists,
    })
}

/// The descriptors the neighbours are ranked by: each component rounded to a multiple of
/// [`QUANTUM`] times the 90th percentile of the descriptors' lengths. Differences that small
/// are float noise (a flat face's descriptors differ in their last bits), and in 25
/// dimensions noise defeats any tree: before rounding, a query on the 100k fixture's flat
/// plate looked at half of the 80k centres of the finest scale. Rounded, they are equal, and
/// equal descriptors are pruned by index ([`Node`]). The distances reported are the exact
/// ones, each list sorted by them.
fn snapped(exact: &[Moments]) -> Vec<Moments> {
    let step = crate::scales::length_percentile(exact, 0.9).unwrap_or(0.0) * QUANTUM;
    if !(step > 0.0 && step.is_finite()) {
        return exact.to_vec();
    }
    exact.par_iter().map(|z| z.map(|x| (x / step).round() * step)).collect()
}

/// The ranked descriptors turned onto their principal axes, the axis of largest variance
/// first (an orthonormal rotation, so distances are kept up to rounding; both indices rank by
/// the same turned points, so their lists stay equal). The 25 moments vary together (the
/// descriptors are a smooth function of a 2-dimensional surface), and axis-aligned splits
/// of the tree over the raw moments cut across that spread; on the principal axes the first
/// few dimensions hold most of it, so the tree's splits and the partial distances' first
/// terms ([`distance2_within`]) prune more. The covariance is summed in one fixed order,
/// so the rotation does not depend on the thread count.
pub(crate) fn on_principal_axes(points: &[Moments]) -> Vec<Moments> {
    if points.len() < 2 {
        return points.to_vec();
    }
    let n = points.len() as f64;
    let mut mean = [0f64; MOMENTS];
    for p in points {
        for m in 0..MOMENTS {
            mean[m] += f64::from(p[m]);
        }
    }
    mean.iter_mut().for_each(|x| *x /= n);
    let mut cov = [[0f64; MOMENTS]; MOMENTS];
    for p in points {
        let d: [f64; MOMENTS] = std::array::from_fn(|m| f64::from(p[m]) - mean[m]);
        for a in 0..MOMENTS {
            for b in a..MOMENTS {
                cov[a][b] += d[a] * d[b];
            }
        }
    }
    for a in 0..MOMENTS {
        for b in 0..a {
            cov[a][b] = cov[b][a];
        }
    }
    let axes = eigenvectors_by_eigenvalue(cov);
    let axes: [[f32; MOMENTS]; MOMENTS] = std::array::from_fn(|a| std::array::from_fn(|m| axes[a][m] as f32));
    points
        .par_iter()
        .map(|p| {
            std::array::from_fn(|a| {
                let mut s = 0f32;
                for m in 0..MOMENTS {
                    s += axes[a][m] * p[m];
                }
                s
            })
        })
        .collect()
}

/// The unit eigenvectors of a symmetric matrix (rows of the result), largest eigenvalue first
/// (ties: the lower original axis): cyclic Jacobi rotations until the off-diagonal part is
/// negligible.
fn eigenvectors_by_eigenvalue(mut a: [[f64; MOMENTS]; MOMENTS]) -> [[f64; MOMENTS]; MOMENTS] {
    let mut v = [[0f64; MOMENTS]; MOMENTS];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let scale: f64 = (0..MOMENTS).map(|i| a[i][i].abs()).sum::<f64>().max(f64::MIN_POSITIVE);
    for _sweep in 0..64 {
        let off: f64 = (0..MOMENTS)
            .flat_map(|p| ((p + 1)..MOMENTS).map(move |q| (p, q)))
            .map(|(p, q)| a[p][q] * a[p][q])
            .sum();
        if off.sqrt() <= 1e-13 * scale {
            break;
        }
        for p in 0..MOMENTS {
            for q in (p + 1)..MOMENTS {
                if a[p][q].abs() <= f64::MIN_POSITIVE {
                    continue;
                }
                // The rotation in the (p, q) plane that zeroes a[p][q].
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..MOMENTS {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..MOMENTS {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    // Column i of `v` is the eigenvector of eigenvalue a[i][i].
    let mut order: Vec<usize> = (0..MOMENTS).collect();
    order.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]).then(i.cmp(&j)));
    std::array::from_fn(|r| std::array::from_fn(|m| v[m][order[r]]))
}

/// [`squared_distance`] if it does not exceed `bound`: the sum is abandoned once a partial sum
/// exceeds it (partial sums only grow, in floats too), most of it in the first dimensions,
/// the principal axes of largest variance ([`on_principal_axes`]). Four first terms measured
/// faster than eight in three alternating pairs on the 100k fixture (every scale 1.01, 0.92,
/// 1.09 s against 1.23, 1.13, 1.19 s).
#[inline]
fn distance2_within(a: &Moments, b: &Moments, bound: f32) -> Option<f32> {
    const FIRST: usize = 4;
    let mut s = 0f32;
    for m in 0..FIRST {
        let d = a[m] - b[m];
        s += d * d;
    }
    if s > bound {
        return None;
    }
    for m in FIRST..MOMENTS {
        let d = a[m] - b[m];
        s += d * d;
    }
    (s <= bound).then_some(s)
}

/// The best `k` so far, nearest first, by (squared distance, index into the centres).
struct Best {
    k: usize,
    items: Vec<(f32, u32)>,
}

impl Best {
    fn new(k: usize) -> Self {
        Self {
            k,
            items: Vec::with_capacity(k + 1),
        }
    }

    fn clear(&mut self) {
        self.items.clear();
    }

    /// The squared distance a newcomer must not exceed to be kept (ties by index decide).
    #[inline]
    fn bound(&self) -> f32 {
        if self.items.len() < self.k {
            f32::INFINITY
        } else {
            self.items[self.k - 1].0
        }
    }

    /// The index of the current k-th (`u32::MAX` while the list is short).
    #[inline]
    fn worst(&self) -> u32 {
        if self.items.len() < self.k {
            u32::MAX
        } else {
            self.items[self.k - 1].1
        }
    }

    #[inline]
    fn offer(&mut self, d2: f32, j: u32) {
        if d2 > self.bound() {
            return;
        }
        let at = self.items.partition_point(|&(d, i)| d < d2 || (d == d2 && i < j));
        if at >= self.k {
            return;
        }
        self.items.insert(at, (d2, j));
        self.items.truncate(self.k);
    }

    /// The list of centre `i` into `out` (padding beyond what was found): the vertices with
    /// their distances from the exact descriptors, in that order (ties: the lower vertex).
    fn write(&self, centres: &[u32], exact: &[Moments], i: usize, out: &mut [(u32, f32)]) {
        for (o, &(_, j)) in out.iter_mut().zip(&self.items) {
            *o = (
                centres[j as usize],
                squared_distance(&exact[i], &exact[j as usize]).sqrt(),
            );
        }
        out[..self.items.len()].sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    }
}

/// Centres `first..first + count` against every centre, eight at a time.
#[allow(clippy::too_many_arguments)]
fn brute_force(
    points: &[Moments],
    exact: &[Moments],
    places: &[Vec3],
    centres: &[u32],
    first: usize,
    count: usize,
    k: usize,
    sep2: f32,
    out: &mut [(u32, f32)],
) {
    let mut best: Vec<Best> = (0..BLOCK).map(|_| Best::new(k)).collect();
    for block in (first..first + count).step_by(BLOCK) {
        let n = BLOCK.min(first + count - block);
        let mut q = [[0f32; MOMENTS]; BLOCK];
        for b in 0..n {
            q[b] = points[block + b];
            best[b].clear();
        }
        let mut bounds = [f32::INFINITY; BLOCK];
        for (j, p) in points.iter().enumerate() {
            // The block's descriptors in a local array, so that they stay in registers (through
            // `query::squared_distances`' references this loop measured 1.6 times slower).
            let mut s = [0f32; BLOCK];
            for m in 0..MOMENTS {
                for b in 0..BLOCK {
                    let d = q[b][m] - p[m];
                    s[b] += d * d;
                }
            }
            for b in 0..n {
                let i = block + b;
                if s[b] <= bounds[b] && j != i && places[j].distance_squared(places[i]) >= sep2 {
                    best[b].offer(s[b], j as u32);
                    bounds[b] = best[b].bound();
                }
            }
        }
        for b in 0..n {
            let at = (block + b - first) * k;
            best[b].write(centres, exact, block + b, &mut out[at..at + k]);
        }
    }
}

/// A k-d tree over descriptors: nodes in one vector, leaves holding ranges of `order`.
struct Tree {
    nodes: Vec<Node>,
    /// Indices into the points, each leaf's a contiguous run.
    order: Vec<u32>,
    /// The points (descriptors and places) in `order`: a leaf's are contiguous in memory, so
    /// a search reads them in a row instead of from all over the centres.
    ordered: Vec<(Moments, Vec3)>,
}

/// A node, with the least point index in its subtree (`first`): among points at the same
/// distance the lower index wins, so a subtree that can only tie the current k-th is skipped
/// when all its indices are higher. Without this, a flat face's identical descriptors (zero
/// heightmaps) made every query on it visit all of them.
enum Node {
    Leaf {
        start: u32,
        end: u32,
        first: u32,
    },
    Split {
        dim: u8,
        value: f32,
        left: u32,
        right: u32,
        first: u32,
    },
}

impl Node {
    fn first(&self) -> u32 {
        match *self {
            Node::Leaf { first, .. } | Node::Split { first, .. } => first,
        }
    }
}

/// What a search looks for: the query's (ranked) descriptor, its index, its place and the
/// squared separation.
struct Query<'q> {
    q: &'q Moments,
    query: usize,
    here: Vec3,
    sep2: f32,
}

/// How far below the exact squared distance a point's f32 sum of 25 squares may fall
/// (relative; about 25 roundings of 2^-24 each, with room to spare), and so how much of a
/// cell's gap [`Tree::visit`] does not count on.
const GAP_SLACK: f64 = 1e-5;

impl Tree {
    fn build(points: &[Moments], places: &[Vec3]) -> Self {
        let mut tree = Self {
            nodes: Vec::with_capacity(2 * points.len() / LEAF + 1),
            order: (0..points.len() as u32).collect(),
            ordered: Vec::new(),
        };
        if !points.is_empty() {
            let mut order = std::mem::take(&mut tree.order);
            tree.split(points, &mut order, 0);
            tree.order = order;
        }
        tree.ordered = tree
            .order
            .iter()
            .map(|&i| (points[i as usize], places[i as usize]))
            .collect();
        tree
    }

    /// Builds the subtree over `order[..]` (which starts at `offset` in the whole order) and
    /// returns its node's index.
    fn split(&mut self, points: &[Moments], order: &mut [u32], offset: usize) -> u32 {
        let id = self.nodes.len() as u32;
        let first = order.iter().copied().min().expect("a node holds points");
        if order.len() <= LEAF {
            self.nodes.push(Node::Leaf {
                start: offset as u32,
                end: (offset + order.len()) as u32,
                first,
            });
            return id;
        }
        let mut lo = [f32::INFINITY; MOMENTS];
        let mut hi = [f32::NEG_INFINITY; MOMENTS];
        for &i in order.iter() {
            for m in 0..MOMENTS {
                lo[m] = lo[m].min(points[i as usize][m]);
                hi[m] = hi[m].max(points[i as usize][m]);
            }
        }
        let dim = (0..MOMENTS)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])).then(b.cmp(&a)))
            .expect("25 dimensions");
        let mid = order.len() / 2;
        let key = |&i: &u32| (points[i as usize][dim], i);
        order.select_nth_unstable_by(mid, |a, b| {
            let (ka, kb) = (key(a), key(b));
            ka.0.total_cmp(&kb.0).then(ka.1.cmp(&kb.1))
        });
        let value = points[order[mid] as usize][dim];
        self.nodes.push(Node::Split {
            dim: dim as u8,
            value,
            left: 0,
            right: 0,
            first,
        });
        let (left_half, right_half) = order.split_at_mut(mid);
        let left = self.split(points, left_half, offset);
        let right = self.split(points, right_half, offset + mid);
        self.nodes[id as usize] = Node::Split {
            dim: dim as u8,
            value,
            left,
            right,
            first,
        };
        id
    }

    /// Offers `best` every point that can be among the query's `k` nearest, none within the
    /// separation (`sep2`, squared) of the query or the query itself.
    fn search(&self, points: &[Moments], places: &[Vec3], query: usize, sep2: f32, best: &mut Best) {
        if self.nodes.is_empty() {
            return;
        }
        let mut offsets = [0f64; MOMENTS];
        let at = Query {
            q: &points[query],
            query,
            here: places[query],
            sep2,
        };
        self.visit(&at, 0, 0.0, &mut offsets, best);
    }

    /// [`Tree::search`] below `node`, whose cell lies at least `gap2` (squared) from the
    /// query: the sum over dimensions of the squared offset from the query to the cell's slab
    /// in that dimension (`offsets`, for the dimensions split on above; Arya and Mount's
    /// incremental distance), in f64. Depth first, the near side first (on the split itself,
    /// the lower side: lower indices among ties); a far side is visited while its cell can
    /// still hold a point nearer than the current k-th, or as near with a lower index. A
    /// point's squared distance is summed in f32 over 25 terms, within [`GAP_SLACK`] of its
    /// exact value, so a cell is passed over only when its gap less that share is beyond the
    /// bound: the lists are the brute force's, float for float. Against the largest single
    /// offset (the bound before), the 100k fixture's every scale took 0.83-0.95 s against
    /// 1.01-1.12 s, in two alternating pairs (docs/repeats.md).
    fn visit(&self, at: &Query<'_>, node: u32, gap2: f64, offsets: &mut [f64; MOMENTS], best: &mut Best) {
        let bound = best.bound() as f64;
        let node = &self.nodes[node as usize];
        let gap = gap2 * (1.0 - GAP_SLACK);
        if gap > bound || (gap == bound && node.first() > best.worst()) {
            return;
        }
        match *node {
            Node::Leaf { start, end, .. } => {
                let (start, end) = (start as usize, end as usize);
                for (&j, (point, place)) in self.order[start..end].iter().zip(&self.ordered[start..end]) {
                    let Some(d2) = distance2_within(at.q, point, best.bound()) else {
                        continue;
                    };
                    if j as usize != at.query && place.distance_squared(at.here) >= at.sep2 {
                        best.offer(d2, j);
                    }
                }
            }
            Node::Split {
                dim,
                value,
                left,
                right,
                ..
            } => {
                let dim = dim as usize;
                let diff = at.q[dim] as f64 - value as f64;
                let (near, far) = if diff <= 0.0 { (left, right) } else { (right, left) };
                self.visit(at, near, gap2, offsets, best);
                let old = offsets[dim];
                offsets[dim] = diff;
                self.visit(at, far, gap2 - old * old + diff * diff, offsets, best);
                offsets[dim] = old;
            }
        }
    }
}
