//! Similarity queries (paper sections 4.2 and 4.3): the Euclidean distance in feature space
//! from a query vertex to every vertex, matches in order of distance (below a threshold tau
//! and/or among the k best), never overlapping the query's region or one another, and for
//! each match the rotation angle alpha about the normal that best aligns its heightmap with
//! the query's, found by brute force over discrete rotations, with or without a mirror.
//!
//! The convention for alpha: the match's surface at local coordinates `R(alpha) M x` looks like
//! the query's at `x`, where `M` is the mirror `(u, v) -> (u, -v)` when `mirrored` and the
//! identity otherwise. Propagation maps an exemplar point `x` to `R(alpha) M x` in the match's
//! frame.

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use crate::heightmap::Grid;
use crate::sampling::{GrowingGrid, PointGrid};
use crate::zernike::{MOMENTS, Moments};

/// Lanes of [`squared_distances`].
pub(crate) const LANES: usize = 8;

/// The squared distances from `one` to each of `many`: eight independent sums in flight
/// instead of one chain of 25 dependent additions, each still taken in moment order, so each
/// is the same float as [`squared_distance`]'s (`(a - b)²` and `(b - a)²` are equal floats).
#[inline]
pub(crate) fn squared_distances(one: &Moments, many: [&Moments; LANES]) -> [f32; LANES] {
    let mut s = [0f32; LANES];
    for k in 0..MOMENTS {
        for j in 0..LANES {
            let d = many[j][k] - one[k];
            s[j] += d * d;
        }
    }
    s
}

/// The squared distances from `one` to each of [`LANES`] descriptors given moment by moment
/// (`many[k][j]`: moment `k` of the `j`-th): the floats [`squared_distances`] gives, each
/// summed in moment order, with no gather (a row of the eight is one vector).
#[inline]
pub(crate) fn squared_distances_by_moment(one: &Moments, many: &[[f32; LANES]; MOMENTS]) -> [f32; LANES] {
    let mut s = [0f32; LANES];
    for k in 0..MOMENTS {
        for j in 0..LANES {
            let d = many[k][j] - one[k];
            s[j] += d * d;
        }
    }
    s
}

/// The squared distance between two descriptors, summed in moment order.
#[inline]
pub(crate) fn squared_distance(a: &Moments, b: &Moments) -> f32 {
    let mut s = 0f32;
    for k in 0..MOMENTS {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

/// A distance from its square; NaN (a vertex without a descriptor) is +infinity.
pub(crate) fn finish(s: f32) -> f32 {
    if s.is_nan() { f32::INFINITY } else { s.sqrt() }
}

/// Euclidean distance in feature space from descriptor `q` to every descriptor. Vertices
/// without a descriptor (NaN) are at +infinity.
pub fn distances(descriptors: &[Moments], q: usize) -> Vec<f32> {
    let zq = descriptors[q];
    let mut out = vec![0f32; descriptors.len()];
    out.par_chunks_mut(1024)
        .zip(descriptors.par_chunks(1024))
        .for_each(|(out, zs)| {
            let mut blocks = out.chunks_exact_mut(LANES).zip(zs.chunks_exact(LANES));
            for (o, z) in &mut blocks {
                let s = squared_distances(&zq, std::array::from_fn(|j| &z[j]));
                for j in 0..LANES {
                    o[j] = finish(s[j]);
                }
            }
            let done = out.len() / LANES * LANES;
            for (o, z) in out[done..].iter_mut().zip(&zs[done..]) {
                *o = finish(squared_distance(z, &zq));
            }
        });
    out
}

/// [`distances`] at the vertices `at` alone, in the order of `at`.
pub fn distances_at(descriptors: &[Moments], q: usize, at: &[u32]) -> Vec<f32> {
    let zq = descriptors[q];
    let mut out = Vec::with_capacity(at.len());
    let mut blocks = at.chunks_exact(LANES);
    for vs in &mut blocks {
        let s = squared_distances(&zq, std::array::from_fn(|j| &descriptors[vs[j] as usize]));
        out.extend(s.map(finish));
    }
    out.extend(
        blocks
            .remainder()
            .iter()
            .map(|&v| finish(squared_distance(&descriptors[v as usize], &zq))),
    );
    out
}

/// [`distances_at`] of the descriptor `zq` to `many`, laid out in a row (the same arithmetic,
/// so the same distances to the bit).
pub fn distances_to(zq: &Moments, many: &[Moments]) -> Vec<f32> {
    let mut out = Vec::with_capacity(many.len());
    let mut blocks = many.chunks_exact(LANES);
    for zs in &mut blocks {
        let s = squared_distances(zq, std::array::from_fn(|j| &zs[j]));
        out.extend(s.map(finish));
    }
    out.extend(blocks.remainder().iter().map(|z| finish(squared_distance(z, zq))));
    out
}

/// Which vertices count as matches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    /// Keep matches with distance strictly below tau.
    pub threshold: Option<f32>,
    /// Keep at most this many matches.
    pub k: Option<usize>,
    /// Minimum Euclidean distance between the query and any match, and between matches.
    pub separation: f32,
}

/// Matches in order of distance (ties by vertex index), each farther than `separation` from
/// the query and from every match kept before it. With neither a threshold nor k, every
/// non-overlapping vertex is a match. `grid`, the vertices `positions` bucketed in cells of
/// at least a third of the separation, makes the overlap test a flag per point of the grid
/// (each kept match marks the points of its disc, along the grid's runs of cells:
/// [`PointGrid::mark_within`]); without one, kept matches go into a grid of their
/// own that each candidate looks around in. Both give the same matches.
pub fn select(
    positions: &[Vec3],
    distances: &[f32],
    query: usize,
    sel: &Selection,
    grid: Option<&PointGrid>,
) -> Vec<(u32, f32)> {
    let at = distances.iter().enumerate().map(|(i, &d)| (d, i as u32));
    select_from(positions, at, query, sel, grid)
}

/// [`select`] among some vertices alone: `at` gives each one's distance, in ascending vertex
/// order, and `grid` (if any) buckets those vertices.
pub fn select_from(
    positions: &[Vec3],
    at: impl Iterator<Item = (f32, u32)>,
    query: usize,
    sel: &Selection,
    grid: Option<&PointGrid>,
) -> Vec<(u32, f32)> {
    let tau = sel.threshold.unwrap_or(f32::INFINITY);
    // Sequential: a filter over 100k floats is faster than waking the pool for it.
    let mut candidates: Vec<(f32, u32)> = Vec::with_capacity(at.size_hint().1.unwrap_or(0));
    candidates.extend(at.filter(|&(d, i)| i as usize != query && d < tau && d.is_finite()));
    sort_by_distance(&mut candidates);
    let limit = sel.k.unwrap_or(usize::MAX);
    let sep = sel.separation;
    let sep2 = sep * sep;
    let q = positions[query];
    let mut kept: Vec<(u32, f32)> = Vec::new();
    if sep.is_nan() || sep <= 0.0 {
        kept.extend(candidates.iter().take(limit).map(|&(d, i)| (i, d)));
        return kept;
    }
    // A disc looks at (2 sep / cell + 1)^3 cells: with coarser cells than a third of the
    // separation that is cheaper than the per-candidate test only when few are kept.
    if let Some(grid) = grid.filter(|g| g.cell() * 3.0 >= sep) {
        // The same strict test as below, written from the kept side: `(a - b)^2` and
        // `(b - a)^2` are the same float. The flags are kept by the grid's slots, so a
        // disc's marks are written along runs of cells; a candidate the grid does not hold
        // is never marked.
        let slots = grid.slots(positions);
        let mut blocked = vec![false; slots.len()];
        grid.mark_within(slots, q, sep, &mut blocked);
        for &(d, i) in &candidates {
            if kept.len() >= limit {
                break;
            }
            if slots.of(i).is_some_and(|s| blocked[s]) {
                continue;
            }
            grid.mark_within(slots, positions[i as usize], sep, &mut blocked);
            kept.push((i, d));
        }
        return kept;
    }
    // The kept matches in a grid: one candidate's overlap test looks at the 8 cells around
    // it, not at every match kept so far.
    let mut taken = GrowingGrid::new(sep);
    for &(d, i) in &candidates {
        if kept.len() >= limit {
            break;
        }
        let p = positions[i as usize];
        if p.distance_squared(q) < sep2 || taken.any_closer(p) {
            continue;
        }
        taken.insert(p);
        kept.push((i, d));
    }
    kept
}

/// Where the sorted distances of a query's non-overlapping matches jump: the automatic
/// number of matches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cut {
    /// How many of the matches lie before the jump.
    pub count: usize,
    /// A threshold inside the jump (its midpoint): the matches kept are those closer.
    pub tau: f32,
    /// How clearly the jump stands out: the log-ratio across it (see [`gap_cut`]).
    pub score: f32,
}

/// The floor added to distances before their ratios are taken, as a share of the median
/// distance among the matches looked at: two near-zero distances (identical copies at float
/// noise) are not a jump, however large their ratio.
pub const GAP_FLOOR: f32 = 0.05;

/// Copies are at most one in this many of the regions ranked: a jump that splits the ranked
/// regions nearer the middle separates two kinds of surface (the plane from its border),
/// not copies from the rest, and with few regions a large ratio comes easily by chance.
pub const MAX_SHARE: usize = 4;

/// The cut of ascending distances `sorted` (the first is the best match) after the `k` that
/// maximises `ln((d[k] + f) / (d[k - 1] + f))` over `k <= len / MAX_SHARE` ([`MAX_SHARE`]),
/// `f` = [`GAP_FLOOR`] times the median: the largest relative jump, with distances that are
/// all tiny compared with the typical one treated as equal. `None` with fewer than two
/// distances.
pub fn gap_cut(sorted: &[f32]) -> Option<Cut> {
    gap_cut_within(sorted, MAX_SHARE)
}

/// [`gap_cut`] with copies at most one in `share` of the regions ranked.
pub fn gap_cut_within(sorted: &[f32], share: usize) -> Option<Cut> {
    if sorted.len() < 2 {
        return None;
    }
    let floor = GAP_FLOOR * sorted[sorted.len() / 2].max(f32::MIN_POSITIVE);
    let mut best: Option<Cut> = None;
    for k in 1..=(sorted.len() / share.max(1)).max(1) {
        let score = ((sorted[k] + floor) / (sorted[k - 1] + floor)).ln();
        if best.is_none_or(|b| score > b.score) {
            best = Some(Cut {
                count: k,
                tau: 0.5 * (sorted[k - 1] + sorted[k]),
                score,
            });
        }
    }
    best
}

/// Sorts distances with their vertices, given in vertex order, by (distance, vertex) as
/// `f32::total_cmp` orders the distances: radsort's stable radix sort on the distances (which
/// orders floats as `total_cmp` does; stability keeps vertex order among equal distances). On a
/// real scan the non-overlap rule looks at thousands of candidates before it has 60 matches,
/// so sorting them all in linear time beats repeated partial selections. Measured against the
/// hand-written three-pass radix sort it replaced: 1.6 ms for both at 100k, 20-23 ms against
/// 24 ms at 1M (docs/performance.md).
fn sort_by_distance(items: &mut [(f32, u32)]) {
    debug_assert!(items.windows(2).all(|w| w[0].1 < w[1].1));
    radsort::sort_by_key(items, |&(d, _)| d);
}

/// How a match's heightmap best aligns with the query's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alignment {
    /// Rotation about the normal, radians in `[0, 2 pi)`.
    pub angle: f32,
    /// Whether the mirror image aligns better.
    pub mirrored: bool,
    /// Mean squared height difference over the disc at the best rotation (eps units).
    pub residual: f32,
}

/// A mirrored alignment must beat the direct one by this factor to be reported: a shape with
/// a mirror symmetry aligns equally well both ways, and then the direct reading is kept.
const MIRROR_MARGIN: f32 = 0.95;

/// One disc cell's bilinear sample of a rotated heightmap: the four corner indices and the
/// weights, precomputed so that an alignment over many candidates and matches does the
/// rotation and index arithmetic once per angle, not once per sample.
#[derive(Clone, Copy, Debug)]
struct Tap {
    cell: u32,
    corners: [u32; 4],
    tx: f32,
    ty: f32,
}

/// The taps of every disc cell for the match's heightmap re-sampled at `R(angle) M x`.
fn taps(grid: &Grid, cells: &[(usize, Vec2)], angle: f32, mirror: bool) -> Vec<Tap> {
    let (s, c) = angle.sin_cos();
    let r = grid.resolution();
    let w = grid.cell_width();
    cells
        .iter()
        .map(|&(k, x)| {
            let x = if mirror { Vec2::new(x.x, -x.y) } else { x };
            let p = Vec2::new(c * x.x - s * x.y, s * x.x + c * x.y);
            // As `sample_bilinear`, with the same arithmetic so results are identical.
            let fx = ((p.x + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
            let fy = ((p.y + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
            let (x0, y0) = (fx as usize, fy as usize);
            let (x1, y1) = ((x0 + 1).min(r - 1), (y0 + 1).min(r - 1));
            Tap {
                cell: k as u32,
                corners: [y0 * r + x0, y0 * r + x1, y1 * r + x0, y1 * r + x1].map(|i| i as u32),
                tx: fx - x0 as f32,
                ty: fy - y0 as f32,
            }
        })
        .collect()
}

/// Taps between two checks of the bound in [`tapped_error_below`].
const BOUND_CHECK: usize = 16;

/// Mean squared height difference over the disc cells between the query and the match's
/// heightmap re-sampled through `taps`, or infinity as soon as it is known to be at least
/// `bound`. The squares are non-negative, so a partial sum never exceeds the whole (rounding
/// included): a search that keeps only errors below its best so far decides exactly as it
/// would without the bound, and skips the remaining taps of an angle already worse than it.
fn tapped_error_below(taps: &[Tap], query: &[f32], matched: &[f32], bound: f32) -> f32 {
    let n = taps.len() as f32;
    let mut e = 0f32;
    for chunk in taps.chunks(BOUND_CHECK) {
        for t in chunk {
            let at = |i: u32| matched[i as usize];
            let top = at(t.corners[0]) * (1.0 - t.tx) + at(t.corners[1]) * t.tx;
            let bottom = at(t.corners[2]) * (1.0 - t.tx) + at(t.corners[3]) * t.tx;
            let d = query[t.cell as usize] - (top * (1.0 - t.ty) + bottom * t.ty);
            e += d * d;
        }
        if e / n >= bound {
            return f32::INFINITY;
        }
    }
    e / n
}

fn disc_cells(grid: &Grid) -> Vec<(usize, Vec2)> {
    (0..grid.cells())
        .filter(|&k| grid.in_disc(k))
        .map(|k| (k, grid.centre(k)))
        .collect()
}

/// The angle `start + i * step`, in `[0, 2 pi)`.
fn nth_angle(start: f32, step: f32, i: usize) -> f32 {
    let a = (start + i as f32 * step).rem_euclid(std::f32::consts::TAU);
    if a >= std::f32::consts::TAU - 1e-4 {
        0.0 // a hair below a full turn is no turn
    } else {
        a
    }
}

/// The best of `count` angles `start + i * step`, for one mirror choice; ties keep the first.
fn best_angle(
    grid: &Grid,
    cells: &[(usize, Vec2)],
    query: &[f32],
    matched: &[f32],
    (start, step, count): (f32, f32, usize),
    mirror: bool,
) -> (f32, f32) {
    let mut best = (f32::INFINITY, 0.0);
    for i in 0..count {
        let a = nth_angle(start, step, i);
        let e = tapped_error_below(&taps(grid, cells, a, mirror), query, matched, best.0);
        if e < best.0 {
            best = (e, a);
        }
    }
    best
}

/// Brute-force alignment over rotations in steps of `step` radians: for each rotation (and
/// its mirror) the match's heightmap is re-sampled bilinearly on the rotated grid and compared
/// with the query's over the disc cells. Ties keep the smaller angle.
pub fn align(grid: &Grid, query: &[f32], matched: &[f32], step: f32) -> Alignment {
    assert!(step > 0.0, "rotation step must be positive");
    let steps = ((std::f32::consts::TAU / step).round() as usize).max(1);
    let step = std::f32::consts::TAU / steps as f32;
    let cells = disc_cells(grid);
    let (direct, a_direct) = best_angle(grid, &cells, query, matched, (0.0, step, steps), false);
    let (mirror, a_mirror) = best_angle(grid, &cells, query, matched, (0.0, step, steps), true);
    choose(direct, a_direct, mirror, a_mirror)
}

/// The direct or the mirrored alignment; the mirror wins only by [`MIRROR_MARGIN`].
fn choose(direct: f32, a_direct: f32, mirror: f32, a_mirror: f32) -> Alignment {
    if mirror < MIRROR_MARGIN * direct {
        Alignment {
            angle: a_mirror,
            mirrored: true,
            residual: mirror,
        }
    } else {
        Alignment {
            angle: a_direct,
            mirrored: false,
            residual: direct,
        }
    }
}

/// Coarse angle step of the centre search in [`align_refined`].
const COARSE_STEP: f32 = 10.0 * std::f32::consts::PI / 180.0;

/// Aligns candidate centres against one query, with the coarse rotations' taps built once
/// and shared by every candidate of every match.
pub struct Aligner {
    grid: Grid,
    cells: Vec<(usize, Vec2)>,
    /// Coarse angles with their direct and mirrored taps.
    coarse: Vec<(f32, Vec<Tap>, Vec<Tap>)>,
}

impl Aligner {
    /// The coarse tables for a grid.
    pub fn new(grid: &Grid) -> Self {
        let cells = disc_cells(grid);
        let steps = (std::f32::consts::TAU / COARSE_STEP).round() as usize;
        let coarse = (0..steps)
            .map(|i| {
                let a = nth_angle(0.0, COARSE_STEP, i);
                (a, taps(grid, &cells, a, false), taps(grid, &cells, a, true))
            })
            .collect();
        Self {
            grid: grid.clone(),
            cells,
            coarse,
        }
    }

    /// Aligns the best of several candidate centres: each candidate's heightmap is aligned at
    /// coarse steps, the one with the smallest residual wins (ties: the earlier candidate),
    /// and its angle is refined in `step`s within one coarse step either side. Returns the
    /// winner's index in `candidates` with its alignment.
    pub fn refined(&self, query: &[f32], candidates: &[&[f32]], step: f32) -> Option<(usize, Alignment)> {
        assert!(step > 0.0, "rotation step must be positive");
        let mut best: Option<(usize, Alignment)> = None;
        for (i, hm) in candidates.iter().enumerate() {
            let pick = |mirror: bool| {
                let mut best = (f32::INFINITY, 0.0);
                for (a, direct, mirrored) in &self.coarse {
                    let t = if mirror { mirrored } else { direct };
                    let e = tapped_error_below(t, query, hm, best.0);
                    if e < best.0 {
                        best = (e, *a);
                    }
                }
                best
            };
            let ((direct, a_direct), (mirror, a_mirror)) = (pick(false), pick(true));
            let a = choose(direct, a_direct, mirror, a_mirror);
            if best.is_none_or(|(_, b)| a.residual < b.residual) {
                best = Some((i, a));
            }
        }
        let (i, coarse) = best?;
        let fine_steps = (2.0 * COARSE_STEP / step).round() as usize + 1;
        let (residual, angle) = best_angle(
            &self.grid,
            &self.cells,
            query,
            candidates[i],
            (coarse.angle - COARSE_STEP, step, fine_steps),
            coarse.mirrored,
        );
        Some((
            i,
            Alignment {
                angle,
                mirrored: coarse.mirrored,
                residual,
            },
        ))
    }
}

/// [`Aligner::refined`] with tables built for this one call.
pub fn align_refined(grid: &Grid, query: &[f32], candidates: &[&[f32]], step: f32) -> Option<(usize, Alignment)> {
    Aligner::new(grid).refined(query, candidates, step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selection_respects_threshold_k_and_separation() {
        let positions: Vec<Vec3> = (0..6).map(|i| Vec3::new(i as f32, 0.0, 0.0)).collect();
        let d = vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let all = Selection {
            threshold: None,
            k: None,
            separation: 0.5,
        };
        assert_eq!(select(&positions, &d, 0, &all, None).len(), 5);
        let tau = Selection {
            threshold: Some(0.35),
            ..all
        };
        assert_eq!(
            select(&positions, &d, 0, &tau, None)
                .iter()
                .map(|m| m.0)
                .collect::<Vec<_>>(),
            [1, 2, 3]
        );
        let k2 = Selection { k: Some(2), ..all };
        assert_eq!(
            select(&positions, &d, 0, &k2, None)
                .iter()
                .map(|m| m.0)
                .collect::<Vec<_>>(),
            [1, 2]
        );
        // Separation 1.5: vertex 1 overlaps the query, 3 overlaps 2, 4 is kept after 2.
        let sep = Selection { separation: 1.5, ..all };
        assert_eq!(
            select(&positions, &d, 0, &sep, None)
                .iter()
                .map(|m| m.0)
                .collect::<Vec<_>>(),
            [2, 4]
        );
    }

    #[test]
    fn marking_vertices_selects_what_testing_candidates_selects() {
        let mut rng = crate::fixture::Rng::new(21);
        let positions: Vec<Vec3> = (0..4000)
            .map(|_| Vec3::new(rng.range(0.0, 10.0), rng.range(0.0, 10.0), rng.range(0.0, 0.5)))
            .collect();
        // Coarse distances: many ties, broken by index in both paths.
        let d: Vec<f32> = (0..positions.len()).map(|_| (rng.range(0.0, 50.0)).floor()).collect();
        let grid = PointGrid::new(&positions, 0.6);
        for (separation, k) in [
            (0.6, None),
            (0.3, None),
            (1.7, Some(40)),
            (0.2, Some(3000)),
            (0.0, Some(10)),
        ] {
            let sel = Selection {
                threshold: Some(45.0),
                k,
                separation,
            };
            let by_candidate = select(&positions, &d, 7, &sel, None);
            assert!(
                by_candidate.len() > 3,
                "separation {separation}: {} kept",
                by_candidate.len()
            );
            assert_eq!(
                select(&positions, &d, 7, &sel, Some(&grid)),
                by_candidate,
                "separation {separation}"
            );
        }
    }

    #[test]
    fn align_recovers_a_rotation_and_a_mirror() {
        let grid = Grid::new(32);
        // An asymmetric pattern: a bump off-centre plus a ridge.
        let f =
            |p: Vec2| (-((p - Vec2::new(0.4, 0.1)).length_squared()) * 8.0).exp() + 0.3 * (p.x + 0.5 * p.y).max(0.0);
        let q: Vec<f32> = (0..grid.cells()).map(|k| f(grid.centre(k))).collect();
        let alpha = 1.1f32;
        // The match's surface at R(alpha) x equals the query's at x: m(y) = f(R(-alpha) y).
        let rot = |p: Vec2, a: f32| Vec2::new(a.cos() * p.x - a.sin() * p.y, a.sin() * p.x + a.cos() * p.y);
        let m: Vec<f32> = (0..grid.cells()).map(|k| f(rot(grid.centre(k), -alpha))).collect();
        let a = align(&grid, &q, &m, 1f32.to_radians());
        assert!(!a.mirrored);
        assert!((a.angle - alpha).abs() < 2f32.to_radians(), "{a:?}");
        // Mirrored: m(y) = f(M R(-alpha) y) means m(R(alpha) M x) = f(x).
        let mm: Vec<f32> = (0..grid.cells())
            .map(|k| {
                let y = rot(grid.centre(k), -alpha);
                f(Vec2::new(y.x, -y.y))
            })
            .collect();
        let a = align(&grid, &q, &mm, 1f32.to_radians());
        assert!(a.mirrored, "{a:?}");
        assert!((a.angle - alpha).abs() < 2f32.to_radians(), "{a:?}");
    }

    #[test]
    fn the_bounded_search_decides_as_the_exhaustive_one() {
        let grid = Grid::new(16);
        let cells = disc_cells(&grid);
        let mut rng = crate::fixture::Rng::new(3);
        let mut next = || rng.unit();
        // Smooth random surfaces, and near copies of the query among them (close residuals,
        // where a wrong bound would show).
        let surface = |c: [f32; 6]| -> Vec<f32> {
            (0..grid.cells())
                .map(|k| {
                    let p = grid.centre(k);
                    c[0] * p.x + c[1] * p.y + c[2] * p.x * p.y + c[3] * (c[4] * p.x + c[5]).sin()
                })
                .collect()
        };
        let aligner = Aligner::new(&grid);
        for round in 0..20 {
            let query = surface(std::array::from_fn(|_| next() * 2.0 - 1.0));
            let candidates: Vec<Vec<f32>> = (0..6)
                .map(|c| {
                    if (c + round) % 3 == 0 {
                        query.iter().map(|h| h + 0.01 * next()).collect()
                    } else {
                        surface(std::array::from_fn(|_| next() * 2.0 - 1.0))
                    }
                })
                .collect();
            let refs: Vec<&[f32]> = candidates.iter().map(Vec::as_slice).collect();
            // The exhaustive reference: every tap of every angle.
            let exhaustive = |taps: &[Tap], hm: &[f32]| tapped_error_below(taps, &query, hm, f32::INFINITY);
            let mut best: Option<(usize, Alignment)> = None;
            for (i, hm) in refs.iter().enumerate() {
                let pick = |mirror: bool| {
                    let all: Vec<(f32, f32)> = aligner
                        .coarse
                        .iter()
                        .map(|(a, d, m)| (exhaustive(if mirror { m } else { d }, hm), *a))
                        .collect();
                    all.into_iter()
                        .fold((f32::INFINITY, 0.0), |b, x| if x.0 < b.0 { x } else { b })
                };
                let ((d, ad), (m, am)) = (pick(false), pick(true));
                let a = choose(d, ad, m, am);
                if best.is_none_or(|(_, b)| a.residual < b.residual) {
                    best = Some((i, a));
                }
            }
            let (i, coarse) = best.unwrap();
            let step = 1f32.to_radians();
            let fine = (0..(2.0 * COARSE_STEP / step).round() as usize + 1)
                .map(|k| {
                    let a = nth_angle(coarse.angle - COARSE_STEP, step, k);
                    (exhaustive(&taps(&grid, &cells, a, coarse.mirrored), refs[i]), a)
                })
                .fold((f32::INFINITY, 0.0), |b, x| if x.0 < b.0 { x } else { b });
            let expected = (
                i,
                Alignment {
                    angle: fine.1,
                    mirrored: coarse.mirrored,
                    residual: fine.0,
                },
            );
            assert_eq!(aligner.refined(&query, &refs, step), Some(expected), "round {round}");
        }
    }

    #[test]
    fn the_radix_sort_orders_as_total_cmp_then_vertex() {
        let mut rng = crate::fixture::Rng::new(5);
        // Ties (few distinct values), both signs, zeros of both signs, infinities, subnormals.
        let pool = [
            0.0,
            -0.0,
            1e-40,
            -1e-40,
            0.5,
            -0.5,
            3.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e30,
        ];
        for n in [0usize, 1, 2, 7, 2048, 5000] {
            let mut items: Vec<(f32, u32)> = (0..n as u32)
                .map(|i| {
                    let d = if rng.unit() < 0.5 {
                        pool[(rng.next_u64() % pool.len() as u64) as usize]
                    } else {
                        rng.range(-4.0, 4.0)
                    };
                    (d, i)
                })
                .collect();
            let mut expected = items.clone();
            expected.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            sort_by_distance(&mut items);
            let bits = |v: &[(f32, u32)]| v.iter().map(|&(d, i)| (d.to_bits(), i)).collect::<Vec<_>>();
            assert_eq!(bits(&items), bits(&expected), "n = {n}");
        }
    }
}
