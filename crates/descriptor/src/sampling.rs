//! Spatial sampling for the multi-scale feature space: a deterministic thinning of the
//! vertices to one per voxel (the *sources* whose heightmaps are cast at a scale), and a grid
//! over points that visits every point within a radius of a query point in a fixed order.
//!
//! Why thin: at a fixed relative eps a disc holds more vertices the denser the mesh, yet the
//! region blur (sigma = eps / 2) averages them all away. Sources spaced at a fraction of eps
//! keep the blurred descriptor (it is measured against the all-vertex path in the tests and
//! in `docs/retrieval.md`) at a cost per scale that does not grow with eps.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use glam::{IVec3, Vec3};
use rayon::prelude::*;

/// A hasher for grid cells (three `i32`): a multiply and a rotate per coordinate, as FxHash
/// does. The grids only look cells up (never iterate the map), so the hash's quality only
/// sets the speed, and the standard SipHash was most of a lookup's time.
#[derive(Default)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u64(u64::from(i as u32));
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

/// A map from grid cells with [`CellHasher`].
pub type CellMap<V> = HashMap<IVec3, V, BuildHasherDefault<CellHasher>>;

/// One vertex per voxel of side `spacing`: the valid vertex nearest the voxel's centre (ties:
/// the lower index), returned in ascending vertex order. Deterministic whatever the thread
/// count. `spacing <= 0` (or not finite) keeps every valid vertex.
pub fn thin(positions: &[Vec3], valid: &[bool], spacing: f32) -> Vec<u32> {
    if !(spacing > 0.0 && spacing.is_finite()) {
        return (0..positions.len() as u32).filter(|&i| valid[i as usize]).collect();
    }
    let keyed = by_voxel(positions, valid, spacing);
    let mut kept: Vec<u32> = keyed.chunk_by(|a, b| a.0 == b.0).map(|run| run[0].1).collect();
    kept.par_sort_unstable();
    kept
}

/// Cells as 63-bit integers that order as their coordinates do, most significant axis first:
/// each axis's offset from the least cell, 21 bits apiece. Integers sort faster than tuples
/// compare; at 1M vertices a scale sorts several lists of cells (its thinnings, its grids).
#[derive(Clone, Copy)]
struct CellKeys {
    lo: IVec3,
    /// The axes from the most significant.
    axes: [usize; 3],
}

impl CellKeys {
    const BITS: u32 = 21;

    /// The keys of cells from `cells`, or `None` when they span too many along an axis (two
    /// million).
    fn of(cells: impl ParallelIterator<Item = IVec3>, axes: [usize; 3]) -> Option<Self> {
        let (lo, hi) = cells
            .fold(|| (IVec3::MAX, IVec3::MIN), |(lo, hi), c| (lo.min(c), hi.max(c)))
            .reduce(|| (IVec3::MAX, IVec3::MIN), |(a, b), (c, d)| (a.min(c), b.max(d)));
        let fits = lo.cmpgt(hi).any() || (hi.as_i64vec3() - lo.as_i64vec3()).max_element() < 1 << Self::BITS;
        fits.then_some(Self { lo, axes })
    }

    #[inline]
    fn key(&self, c: IVec3) -> u64 {
        let o = (c.as_i64vec3() - self.lo.as_i64vec3()).as_u64vec3();
        let [a, b, c] = self.axes.map(|k| o[k]);
        a << (2 * Self::BITS) | b << Self::BITS | c
    }

    #[inline]
    fn cell(&self, key: u64) -> IVec3 {
        let mask = (1u64 << Self::BITS) - 1;
        let parts = [key >> (2 * Self::BITS), (key >> Self::BITS) & mask, key & mask];
        let mut o = IVec3::ZERO;
        for (k, &axis) in self.axes.iter().enumerate() {
            o[axis] = parts[k] as i32;
        }
        self.lo + o
    }
}

/// `keyed` (cell, index) sorted by cell, the axes from the most significant as `axes` says,
/// then by index.
fn sorted_by_cell(mut keyed: Vec<(IVec3, u32)>, axes: [usize; 3]) -> Vec<(IVec3, u32)> {
    let Some(keys) = CellKeys::of(keyed.par_iter().map(|&(c, _)| c), axes) else {
        keyed.par_sort_unstable_by_key(|&(k, i)| (k[axes[0]], k[axes[1]], k[axes[2]], i));
        return keyed;
    };
    let mut packed: Vec<u128> = keyed
        .par_iter()
        .map(|&(c, i)| u128::from(keys.key(c)) << 64 | u128::from(i))
        .collect();
    drop(keyed);
    packed.par_sort_unstable();
    packed
        .into_par_iter()
        .map(|k| (keys.cell((k >> 64) as u64), k as u32))
        .collect()
}

/// The valid vertices with their voxel (of side `spacing`), sorted by voxel (x, then y, then
/// z), then by squared distance to the voxel's centre, then by index: a voxel's vertices are
/// one run, the one [`thin`] keeps first. Each comes as (its voxel's key, its index); keys
/// are equal within a voxel and differ between voxels.
///
/// Sorted as one 128-bit integer each where the voxels' coordinates fit 21 bits apiece over
/// their range (two million voxels along an axis): the voxel above the distance's bits above
/// the index, which orders as the tuple does (for a distance, its bits as `f32::total_cmp`
/// orders them). At 1M vertices a scale sorts three such lists (the frames' points, the
/// sources, the receivers); the integers sort faster than the tuples' comparisons.
fn by_voxel(positions: &[Vec3], valid: &[bool], spacing: f32) -> Vec<(u64, u32)> {
    let keyed = voxel_keys(positions, valid, spacing);
    let Some(keys) = CellKeys::of(keyed.par_iter().map(|&(c, _, _)| c), [0, 1, 2]) else {
        return by_voxel_compared(keyed);
    };
    let total = |d: f32| {
        let b = d.to_bits();
        if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
    };
    let mut packed: Vec<u128> = keyed
        .par_iter()
        .map(|&(c, d, i)| u128::from(keys.key(c)) << 64 | u128::from(total(d)) << 32 | u128::from(i))
        .collect();
    drop(keyed);
    packed.par_sort_unstable();
    packed.into_par_iter().map(|k| ((k >> 64) as u64, k as u32)).collect()
}

/// Each valid vertex's voxel (of side `spacing`), squared distance to the voxel's centre and
/// index, in vertex order.
fn voxel_keys(positions: &[Vec3], valid: &[bool], spacing: f32) -> Vec<(IVec3, f32, u32)> {
    positions
        .par_iter()
        .enumerate()
        .filter(|&(i, _)| valid[i])
        .map(|(i, &p)| {
            let cell = (p / spacing).floor();
            let centre = (cell + 0.5) * spacing;
            (cell.as_ivec3(), p.distance_squared(centre), i as u32)
        })
        .collect()
}

/// [`by_voxel`]'s order by comparing the tuples (voxel, distance, index), each voxel keyed by
/// its rank: for voxels too far apart to pack.
fn by_voxel_compared(mut keyed: Vec<(IVec3, f32, u32)>) -> Vec<(u64, u32)> {
    keyed.par_sort_unstable_by(|a, b| {
        (a.0.x, a.0.y, a.0.z)
            .cmp(&(b.0.x, b.0.y, b.0.z))
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    let mut voxel = 0u64;
    keyed
        .iter()
        .enumerate()
        .map(|(k, &(c, _, i))| {
            if k > 0 && keyed[k - 1].0 != c {
                voxel += 1;
            }
            (voxel, i)
        })
        .collect()
}

/// [`thin`], and for every vertex the position in the kept list of the vertex kept for its
/// voxel (its *owner*; `u32::MAX` where `valid` is false): what lets a dense mesh's vertices
/// take a value computed once per voxel.
pub fn thin_with_owners(positions: &[Vec3], valid: &[bool], spacing: f32) -> (Vec<u32>, Vec<u32>) {
    assert!(spacing > 0.0 && spacing.is_finite(), "spacing must be positive");
    let keyed = by_voxel(positions, valid, spacing);
    let runs: Vec<&[(u64, u32)]> = keyed.chunk_by(|a, b| a.0 == b.0).collect();
    let mut order: Vec<u32> = (0..runs.len() as u32).collect();
    order.par_sort_unstable_by_key(|&r| runs[r as usize][0].1);
    let kept: Vec<u32> = order.iter().map(|&r| runs[r as usize][0].1).collect();
    let mut owner = vec![u32::MAX; positions.len()];
    for (k, &r) in order.iter().enumerate() {
        for &(_, v) in runs[r as usize] {
            owner[v as usize] = k as u32;
        }
    }
    (kept, owner)
}

/// Points bucketed into cubic cells, for radius queries. Cells are kept in rows along x: a
/// query looks up each (y, z) row it crosses once and walks the row's cells in x order, so a
/// radius of one cell costs 9 lookups, not 27.
#[derive(Debug)]
pub struct PointGrid {
    /// The points' positions by place in `order`, made on first use ([`PointGrid::slots`]).
    slots: std::sync::OnceLock<Slots>,
    cell: f32,
    /// Point indices (into the slice given to [`PointGrid::new`]) sorted by cell (z, then y,
    /// then x), then index.
    order: Vec<u32>,
    /// The occupied cells in the same order: x, and the cell's range in `order`.
    cells: Vec<(i32, u32, u32)>,
    /// For each occupied (y, z) row, its range in `cells`.
    rows: CellMap<(u32, u32)>,
}

/// Each point's cell (of side `cell`) with its index, sorted by cell (z, then y, then x),
/// then index: a cell's points are one run, in index order.
pub fn by_cell(points: &[Vec3], cell: f32) -> Vec<(IVec3, u32)> {
    by_cell_along(points, cell, [2, 1, 0])
}

/// [`by_cell`] with the cells ordered by the axes `axes`, the most significant first.
pub(crate) fn by_cell_along(points: &[Vec3], cell: f32, axes: [usize; 3]) -> Vec<(IVec3, u32)> {
    let keyed: Vec<(IVec3, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, &p)| ((p / cell).floor().as_ivec3(), i as u32))
        .collect();
    sorted_by_cell(keyed, axes)
}

/// The squared distance from `p` to the point (x, y, z): the float `Vec3::distance_squared`
/// gives (`(x - p.x)^2 + (y - p.y)^2 + (z - p.z)^2` in that order), for loops over
/// coordinates kept one array each, which the compiler runs four points at a time.
#[inline(always)]
fn distance_squared_from(p: Vec3, x: f32, y: f32, z: f32) -> f32 {
    let (dx, dy, dz) = (x - p.x, y - p.y, z - p.z);
    dx * dx + dy * dy + dz * dz
}

impl PointGrid {
    /// Buckets `points` into cells of side `cell` (> 0).
    pub fn new(points: &[Vec3], cell: f32) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "cell size must be positive");
        let keyed = by_cell(points, cell);
        let mut cells = Vec::new();
        let mut start = 0;
        for run in keyed.chunk_by(|a, b| a.0 == b.0) {
            cells.push((run[0].0, start as u32, (start + run.len()) as u32));
            start += run.len();
        }
        let mut rows = CellMap::with_capacity_and_hasher(cells.len() / 8 + 1, Default::default());
        let mut first = 0;
        for row in cells.chunk_by(|a, b| (a.0.y, a.0.z) == (b.0.y, b.0.z)) {
            let k = row[0].0;
            rows.insert(IVec3::new(0, k.y, k.z), (first as u32, (first + row.len()) as u32));
            first += row.len();
        }
        Self {
            slots: std::sync::OnceLock::new(),
            cell,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            cells: cells.into_iter().map(|(k, a, b)| (k.x, a, b)).collect(),
            rows,
        }
    }

    /// A grid over the points `subset` of `points` (indices into `points`), which visits and
    /// reports them by those indices: [`PointGrid::for_each_within`] is then given the whole
    /// `points`.
    pub fn of_subset(points: &[Vec3], subset: &[u32], cell: f32) -> Self {
        let chosen: Vec<Vec3> = subset.iter().map(|&i| points[i as usize]).collect();
        let mut grid = Self::new(&chosen, cell);
        for i in &mut grid.order {
            *i = subset[*i as usize];
        }
        grid
    }

    /// The side of the cells.
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// The point ranges (in `order`) of the occupied cells of row (y, z) with x in `x0..=x1`,
    /// in x order.
    fn row(&self, y: i32, z: i32, x0: i32, x1: i32) -> impl Iterator<Item = (u32, u32)> + '_ {
        let cells = match self.rows.get(&IVec3::new(0, y, z)) {
            Some(&(a, b)) => &self.cells[a as usize..b as usize],
            None => &[][..],
        };
        let from = if cells.len() > 8 {
            cells.partition_point(|c| c.0 < x0)
        } else {
            cells.iter().take_while(|c| c.0 < x0).count()
        };
        cells[from..]
            .iter()
            .take_while(move |c| c.0 <= x1)
            .map(|&(_, a, b)| (a, b))
    }

    /// For each (y, z) row of cells that the cube of half-side `radius` around `p` crosses,
    /// the places in the order of the points of that row's cells within the cube's x range:
    /// a row's cells are contiguous in the order, in x order, so one range from the first to
    /// the last. Rows in (z, y) order.
    fn rows_around(&self, p: Vec3, radius: f32) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let lo = ((p - radius) / self.cell).floor().as_ivec3();
        let hi = ((p + radius) / self.cell).floor().as_ivec3();
        (lo.z..=hi.z).flat_map(move |z| {
            (lo.y..=hi.y).filter_map(move |y| {
                let mut runs = self.row(y, z, lo.x, hi.x);
                let (a, mut b) = runs.next()?;
                if let Some((_, last)) = runs.last() {
                    b = last;
                }
                Some(a as usize..b as usize)
            })
        })
    }

    /// Calls `visit(index, squared distance)` for every point within `radius` of `p`, cells in
    /// (z, y, x) order and points in index order within a cell: a fixed order for a given grid.
    pub fn for_each_within(&self, points: &[Vec3], p: Vec3, radius: f32, mut visit: impl FnMut(u32, f32)) {
        let r2 = radius * radius;
        for range in self.rows_around(p, radius) {
            for &i in &self.order[range] {
                let d2 = points[i as usize].distance_squared(p);
                if d2 <= r2 {
                    visit(i, d2);
                }
            }
        }
    }
}

/// A grid's points by their place in its order (their *slots*): the coordinates one array
/// each, so that the points of a run of cells are tested in a row (in vector lanes), and the
/// slot of each point index. Flags kept by slot are then written in a row too
/// ([`PointGrid::mark_within`]).
#[derive(Debug)]
pub struct Slots {
    /// The slot of each point index (`u32::MAX` for an index the grid does not hold).
    slot_of: Vec<u32>,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

impl Slots {
    /// The slot of point `i`, if the grid holds it.
    #[inline]
    pub fn of(&self, i: u32) -> Option<usize> {
        match self.slot_of.get(i as usize) {
            Some(&s) if s != u32::MAX => Some(s as usize),
            _ => None,
        }
    }

    /// How many slots (the grid's points).
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the grid holds no point.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

impl PointGrid {
    /// The grid's [`Slots`], with `points` the slice the grid was made over (the whole slice
    /// for [`PointGrid::of_subset`]); made on the first call, the same ever after.
    pub fn slots(&self, points: &[Vec3]) -> &Slots {
        self.slots.get_or_init(|| {
            let mut slot_of = vec![u32::MAX; points.len()];
            for (s, &i) in self.order.iter().enumerate() {
                slot_of[i as usize] = s as u32;
            }
            let at = |f: fn(&Vec3) -> f32| self.order.iter().map(|&i| f(&points[i as usize])).collect();
            Slots {
                slot_of,
                x: at(|p| p.x),
                y: at(|p| p.y),
                z: at(|p| p.z),
            }
        })
    }

    /// Sets `blocked[slot]` for every point strictly closer than `radius` to `p`: the points
    /// [`PointGrid::for_each_within`] visits with a squared distance below `radius`
    /// squared, the same floats (`(x - p.x)^2 + (y - p.y)^2 + (z - p.z)^2` in that order, as
    /// `Vec3::distance_squared` sums them).
    pub fn mark_within(&self, slots: &Slots, p: Vec3, radius: f32, blocked: &mut [bool]) {
        let r2 = radius * radius;
        for range in self.rows_around(p, radius) {
            let (xs, ys, zs) = (
                &slots.x[range.clone()],
                &slots.y[range.clone()],
                &slots.z[range.clone()],
            );
            for (k, flag) in blocked[range].iter_mut().enumerate() {
                *flag |= distance_squared_from(p, xs[k], ys[k], zs[k]) < r2;
            }
        }
    }
}

/// The points a receiver's cell looks at ([`PointGrid::map_receivers`]): their indices and,
/// one array each, their coordinates, in the same order.
#[derive(Default)]
pub struct NearPoints {
    /// The points' indices (into the slice the grid was made over).
    pub indices: Vec<u32>,
    /// Their x coordinates.
    pub x: Vec<f32>,
    /// Their y coordinates.
    pub y: Vec<f32>,
    /// Their z coordinates.
    pub z: Vec<f32>,
}

impl NearPoints {
    /// The squared distance from `p` of each point, into `out` (cleared first): the floats
    /// `Vec3::distance_squared` gives (`(x - p.x)^2 + (y - p.y)^2 + (z - p.z)^2` in that
    /// order), four at a time in the compiled loop.
    pub fn distances_squared(&self, p: Vec3, out: &mut Vec<f32>) {
        out.clear();
        out.extend(
            self.x
                .iter()
                .zip(&self.y)
                .zip(&self.z)
                .map(|((&x, &y), &z)| distance_squared_from(p, x, y, z)),
        );
    }
}

impl PointGrid {
    /// `f(scratch, i, near)` for every receiver `i`, in parallel, in receiver order: `near`
    /// holds the points of the 27 cells around the receiver's cell (`points` is the slice the
    /// grid was made over), in the order of [`PointGrid::for_each_within`] (cells in (z, y,
    /// x) order, then by index), with their coordinates. With a radius of at most the cell
    /// side, the points within it are exactly those [`PointGrid::for_each_within`] visits, in
    /// the same order. Receivers are grouped by cell, so the cell lookups and the copy of the
    /// coordinates (from the grid's [`Slots`], in a row) are made once per occupied cell, not
    /// once per receiver; `scratch` is one `S::default()` per cell, for `f`'s buffers (its
    /// contents carry nothing that `f` may rely on).
    pub fn map_receivers<S: Default, T: Send>(
        &self,
        points: &[Vec3],
        receivers: &[Vec3],
        f: impl Fn(&mut S, usize, &NearPoints) -> T + Sync,
    ) -> Vec<T> {
        self.map_receivers_reporting(points, receivers, f, &mut |_| true)
            .expect("the progress callback never stops the work")
    }

    /// [`PointGrid::map_receivers`] in pieces of about [`RECEIVERS_PER_REPORT`] receivers
    /// (whole cells), telling `progress` the share done after each and stopping (`None`) when
    /// it returns false. The results are the same whatever the pieces.
    pub fn map_receivers_reporting<S: Default, T: Send>(
        &self,
        points: &[Vec3],
        receivers: &[Vec3],
        f: impl Fn(&mut S, usize, &NearPoints) -> T + Sync,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Option<Vec<T>> {
        let slots = self.slots(points);
        let keyed = by_cell(receivers, self.cell);
        let runs: Vec<&[(IVec3, u32)]> = keyed.chunk_by(|a, b| a.0 == b.0).collect();
        let mut out: Vec<(u32, T)> = Vec::with_capacity(receivers.len());
        let mut start = 0;
        while start < runs.len() {
            // Whole cells up to the piece's size.
            let mut end = start;
            let mut count = 0;
            while end < runs.len() && (count == 0 || count + runs[end].len() <= RECEIVERS_PER_REPORT) {
                count += runs[end].len();
                end += 1;
            }
            let piece: Vec<(u32, T)> = runs[start..end]
                .par_iter()
                .flat_map_iter(|run| {
                    let c = run[0].0;
                    let mut near = NearPoints::default();
                    for z in -1..=1 {
                        for y in -1..=1 {
                            for (a, b) in self.row(c.y + y, c.z + z, c.x - 1, c.x + 1) {
                                let (a, b) = (a as usize, b as usize);
                                near.indices.extend_from_slice(&self.order[a..b]);
                                near.x.extend_from_slice(&slots.x[a..b]);
                                near.y.extend_from_slice(&slots.y[a..b]);
                                near.z.extend_from_slice(&slots.z[a..b]);
                            }
                        }
                    }
                    let mut scratch = S::default();
                    run.iter()
                        .map(|&(_, i)| (i, f(&mut scratch, i as usize, &near)))
                        .collect::<Vec<_>>()
                })
                .collect();
            out.extend(piece);
            start = end;
            if !progress(out.len() as f32 / receivers.len().max(1) as f32) {
                return None;
            }
        }
        out.par_sort_unstable_by_key(|&(i, _)| i);
        Some(out.into_iter().map(|(_, t)| t).collect())
    }
}

/// Receivers per piece of [`PointGrid::map_receivers_reporting`]: at the finest scale of a
/// 5M-vertex mesh about a tenth of a second of frames on two threads, and enough cells for
/// every thread.
pub const RECEIVERS_PER_REPORT: usize = 1 << 16;

/// A grid that grows point by point: the kept matches of a greedy non-overlap selection.
/// Cells are twice the radius asked about, so the points within the radius of any point lie
/// in the 2 x 2 x 2 cells nearest it: eight lookups per question.
#[derive(Default)]
pub struct GrowingGrid {
    radius: f32,
    points: Vec<Vec3>,
    cells: CellMap<Vec<u32>>,
}

impl GrowingGrid {
    /// An empty grid for questions about distances below `radius` (> 0).
    pub fn new(radius: f32) -> Self {
        Self {
            radius,
            ..Self::default()
        }
    }

    fn cell_of(&self, p: Vec3) -> Vec3 {
        p / (2.0 * self.radius)
    }

    /// Adds a point.
    pub fn insert(&mut self, p: Vec3) {
        let k = self.cell_of(p).floor().as_ivec3();
        self.cells.entry(k).or_default().push(self.points.len() as u32);
        self.points.push(p);
    }

    /// Whether a point lies strictly closer than the grid's radius to `p`.
    pub fn any_closer(&self, p: Vec3) -> bool {
        let r2 = self.radius * self.radius;
        // The 2 x 2 x 2 block of cells around the corner nearest `p`: it holds the ball.
        let lo = (self.cell_of(p) - 0.5).floor().as_ivec3();
        for z in 0..2 {
            for y in 0..2 {
                for x in 0..2 {
                    if let Some(list) = self.cells.get(&(lo + IVec3::new(x, y, z)))
                        && list.iter().any(|&i| self.points[i as usize].distance_squared(p) < r2)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::Rng;

    #[test]
    fn cells_packed_into_integers_sort_as_their_tuples_compare() {
        let mut rng = Rng::new(17);
        // Negative and positive cells, duplicated points (equal distances: the index decides)
        // and voxels holding several points.
        let mut points: Vec<Vec3> = (0..3000)
            .map(|_| Vec3::new(rng.range(-3.0, 4.0), rng.range(-2.0, 2.0), rng.range(-0.5, 1.0)))
            .collect();
        points.extend_from_within(..300);
        let valid: Vec<bool> = (0..points.len()).map(|i| i % 5 != 0).collect();
        for spacing in [0.05, 0.3, 1.0] {
            let packed = by_voxel(&points, &valid, spacing);
            let compared = by_voxel_compared(voxel_keys(&points, &valid, spacing));
            assert_eq!(packed.len(), compared.len());
            assert!(
                packed.iter().zip(&compared).all(|(a, b)| a.1 == b.1),
                "spacing {spacing}"
            );
            let runs = |v: &[(u64, u32)]| v.chunk_by(|a, b| a.0 == b.0).map(<[_]>::len).collect::<Vec<_>>();
            assert_eq!(runs(&packed), runs(&compared), "spacing {spacing}");
            let cells: Vec<(IVec3, u32)> = points
                .iter()
                .enumerate()
                .map(|(i, &p)| ((p / spacing).floor().as_ivec3(), i as u32))
                .collect();
            for axes in [[2, 1, 0], [0, 1, 2]] {
                let mut expected = cells.clone();
                expected.sort_by_key(|&(k, i)| (k[axes[0]], k[axes[1]], k[axes[2]], i));
                assert_eq!(
                    sorted_by_cell(cells.clone(), axes),
                    expected,
                    "spacing {spacing}, axes {axes:?}"
                );
            }
        }
    }

    #[test]
    fn thinning_keeps_one_valid_vertex_per_voxel_nearest_its_centre() {
        let mut rng = Rng::new(9);
        let points: Vec<Vec3> = (0..2000)
            .map(|_| Vec3::new(rng.range(0.0, 4.0), rng.range(0.0, 4.0), rng.range(0.0, 1.0)))
            .collect();
        let valid: Vec<bool> = (0..points.len()).map(|i| i % 7 != 0).collect();
        let kept = thin(&points, &valid, 1.0);
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        assert!(kept.iter().all(|&i| valid[i as usize]));
        // Brute force: every voxel with a valid point has exactly its nearest-to-centre one.
        let mut best: HashMap<IVec3, (f32, u32)> = HashMap::new();
        for (i, p) in points.iter().enumerate().filter(|&(i, _)| valid[i]) {
            let c = p.floor();
            let d = p.distance_squared(c + 0.5);
            let e = best.entry(c.as_ivec3()).or_insert((d, i as u32));
            if d < e.0 {
                *e = (d, i as u32);
            }
        }
        let mut expected: Vec<u32> = best.values().map(|&(_, i)| i).collect();
        expected.sort_unstable();
        assert_eq!(kept, expected);
        assert_eq!(thin(&points, &valid, 0.0).len(), valid.iter().filter(|&&v| v).count());
        // With owners: the same kept list, and every valid point owned by its voxel's kept one.
        let (with_owners, owner) = thin_with_owners(&points, &valid, 1.0);
        assert_eq!(with_owners, kept);
        for (i, p) in points.iter().enumerate() {
            match owner[i] {
                u32::MAX => assert!(!valid[i]),
                k => assert_eq!(points[kept[k as usize] as usize].floor(), p.floor(), "point {i}"),
            }
        }
    }

    #[test]
    fn grid_queries_find_exactly_the_points_within_the_radius() {
        let mut rng = Rng::new(4);
        let points: Vec<Vec3> = (0..3000)
            .map(|_| Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)))
            .collect();
        let grid = PointGrid::new(&points, 0.7);
        let growing_radius = 0.7;
        let mut growing = GrowingGrid::new(growing_radius);
        for p in &points[..500] {
            growing.insert(*p);
        }
        for q in 0..50 {
            let p = Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0));
            let r = 0.2 + 0.02 * q as f32;
            let mut found = Vec::new();
            grid.for_each_within(&points, p, r, |i, _| found.push(i));
            found.sort_unstable();
            let expected: Vec<u32> = (0..points.len() as u32)
                .filter(|&i| points[i as usize].distance_squared(p) <= r * r)
                .collect();
            assert_eq!(found, expected);
            let g = growing_radius;
            let closer = points[..500].iter().any(|x| x.distance_squared(p) < g * g);
            assert_eq!(growing.any_closer(p), closer);
        }
        // Receivers grouped by cell see the same points in the same order as one query each.
        let receivers: Vec<Vec3> = (0..400)
            .map(|_| Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)))
            .collect();
        let grouped = grid.map_receivers(&points, &receivers, |_: &mut (), i, near| {
            let mut d2 = Vec::new();
            near.distances_squared(receivers[i], &mut d2);
            for (&j, &d) in near.indices.iter().zip(&d2) {
                assert_eq!(d, points[j as usize].distance_squared(receivers[i]), "the same float");
            }
            near.indices
                .iter()
                .zip(&d2)
                .filter(|&(_, &d)| d <= 0.7f32 * 0.7)
                .map(|(&j, _)| j)
                .collect::<Vec<u32>>()
        });
        for (i, p) in receivers.iter().enumerate() {
            let mut one = Vec::new();
            grid.for_each_within(&points, *p, 0.7, |j, _| one.push(j));
            assert_eq!(grouped[i], one, "receiver {i}");
        }
    }
}
