//! Heightmaps (paper section 3.1): per vertex, a `resolution` x `resolution` grid over the
//! square `[-eps, eps]^2` of the tangent plane, axes along the frame's tangents; per cell one
//! ray along +normal and one along -normal from the cell centre, closest hit kept, signed
//! (positive along the normal). Hits farther than 1.5 eps and misses both read -1.5 eps
//! ([`MISS_HEIGHT`]: against the normal, as the authors' code has it).
//! Heights are stored divided by eps, so they are dimensionless.
//!
//! All rays of a vertex are parallel, so the heightmap is an orthographic z-buffer of the
//! triangles near the vertex: the BVH gives the triangles whose bounds overlap the box
//! `[-eps, eps]^2 x [-1.5 eps, 1.5 eps]` in the local frame (nothing outside it can give a
//! height that counts), each is projected to the tangent plane, and the cells whose centres
//! it covers get the height interpolated on it. That is the same ray-triangle test as casting
//! the two rays, done once per triangle instead of once per cell and triangle. Only
//! ray-triangle geometry is used: holes, non-manifold edges and unwelded patches need no
//! special case.

use std::ops::Range;

use glam::{BVec4A, Mat3A, Vec2, Vec3, Vec3A, Vec4};
use rayon::prelude::*;

use crate::bvh::TriangleBvh;
use crate::frames::Frames;

/// How far from the plane a hit still counts, in units of eps (the paper's "infinity").
pub const MISS: f32 = 1.5;

/// The height of a cell without a hit (or with its closest hit beyond [`MISS`]): 1.5 eps
/// *against* the normal, as if the surface fell away there. This is the side the authors'
/// code puts it on (zsig: the hit point is the cell centre minus `t` times the normal, and a
/// miss is `t = 1.5 eps`); a miss along the normal reads as a wall rising around a feature
/// that ends at a hole or a border.
pub const MISS_HEIGHT: f32 = -MISS;

/// The sampling grid in eps units: cell centres and which of them lie inside the unit disc.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    resolution: usize,
    inv_cell_width: f32,
    centres: Vec<Vec2>,
    in_disc: Vec<bool>,
}

impl Grid {
    /// A `resolution` x `resolution` grid over `[-1, 1]^2`, row-major (rows along the bitangent).
    pub fn new(resolution: usize) -> Self {
        assert!(resolution >= 2, "a heightmap needs at least 2x2 cells");
        let w = 2.0 / resolution as f32;
        let mut centres = Vec::with_capacity(resolution * resolution);
        for j in 0..resolution {
            for i in 0..resolution {
                centres.push(Vec2::new(-1.0 + (i as f32 + 0.5) * w, -1.0 + (j as f32 + 0.5) * w));
            }
        }
        let in_disc = centres.iter().map(|c| c.length_squared() <= 1.0).collect();
        Self {
            resolution,
            inv_cell_width: resolution as f32 / 2.0,
            centres,
            in_disc,
        }
    }

    /// Cells per side.
    pub fn resolution(&self) -> usize {
        self.resolution
    }

    /// Cells in all.
    pub fn cells(&self) -> usize {
        self.resolution * self.resolution
    }

    /// Cell centre `k` in eps units.
    pub fn centre(&self, k: usize) -> Vec2 {
        self.centres[k]
    }

    /// Whether cell `k`'s centre lies inside the disc of radius eps (only those are used).
    pub fn in_disc(&self, k: usize) -> bool {
        self.in_disc[k]
    }

    /// Side of a cell in eps units.
    pub fn cell_width(&self) -> f32 {
        2.0 / self.resolution as f32
    }
}

/// A vertex's frame in world space, with the scale eps.
#[derive(Clone, Copy, Debug)]
pub struct LocalFrame {
    /// Where the tangent plane touches the surface.
    pub origin: Vec3,
    /// First tangent axis (grid `u`).
    pub tangent: Vec3,
    /// Second tangent axis (grid `v`).
    pub bitangent: Vec3,
    /// Normal (height axis).
    pub normal: Vec3,
    /// Half the side of the grid's square, the disc's radius.
    pub eps: f32,
}

impl LocalFrame {
    /// The frame of vertex `v`, or `None` where the vertex has none.
    pub fn of_vertex(frames: &Frames, positions: &[Vec3], v: usize, eps: f32) -> Option<Self> {
        frames.is_valid(v).then(|| LocalFrame {
            origin: positions[v],
            tangent: frames.tangent[v],
            bitangent: frames.bitangent[v],
            normal: frames.normal[v],
            eps,
        })
    }

    /// A point in local `(u, v, h)` coordinates, in eps units.
    #[inline]
    pub fn to_local(&self, p: Vec3) -> Vec3 {
        Vec3::from(self.projector().apply(Vec3A::from(p)))
    }

    /// The world-to-local map as one SIMD matrix, for the hot loop.
    fn projector(&self) -> Projector {
        let inv = 1.0 / self.eps;
        Projector {
            rows: Mat3A::from_cols(
                Vec3A::from(self.tangent * inv),
                Vec3A::from(self.bitangent * inv),
                Vec3A::from(self.normal * inv),
            )
            .transpose(),
            origin: Vec3A::from(self.origin),
        }
    }

    /// The world-space bounds of what can give a height that counts: with `disc_only` the
    /// cylinder of radius eps and half-height 1.5 eps, else the box `[-eps, eps]^2 x
    /// [-1.5 eps, 1.5 eps]`. A disc of radius r with normal n spans `r sqrt(1 - n_i^2)` along
    /// axis i.
    pub(crate) fn query_box(&self, disc_only: bool) -> (Vec3, Vec3) {
        let across = if disc_only {
            (Vec3::ONE - self.normal * self.normal).max(Vec3::ZERO).map(f32::sqrt) * self.eps
        } else {
            (self.tangent.abs() + self.bitangent.abs()) * self.eps
        };
        // A hair of slack so that rounding never loses a triangle touching the boundary.
        let ext = (across + self.normal.abs() * (MISS * self.eps)) * (1.0 + 1e-5);
        (self.origin - ext, self.origin + ext)
    }
}

/// World to local eps units: `rows * (p - origin)`.
struct Projector {
    rows: Mat3A,
    origin: Vec3A,
}

impl Projector {
    #[inline(always)]
    fn apply(&self, p: Vec3A) -> Vec3A {
        self.rows * (p - self.origin)
    }
}

/// `floor` for values well inside the i32 range. `f32::floor` is a libm call on baseline
/// x86-64 (no SSE4.1), which in this loop costs more than the geometry.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    t - i32::from((t as f32) > x)
}

#[inline(always)]
fn ceil_i32(x: f32) -> i32 {
    let t = x as i32;
    t + i32::from((t as f32) < x)
}

/// Keeps the closest of two heights; equal magnitudes prefer the positive one, so the result
/// does not depend on the order triangles are visited in.
#[inline]
fn closer(h: f32, current: f32) -> bool {
    h.abs() < current.abs() || (h.abs() == current.abs() && h > current)
}

/// [`closer`] on four lanes.
#[inline(always)]
fn closer_four(h: Vec4, current: Vec4) -> BVec4A {
    h.abs().cmplt(current.abs()) | (h.abs().cmpeq(current.abs()) & h.cmpgt(current))
}

/// Writes the heights a triangle (corners in local eps units) gives the cells it covers.
#[inline]
fn rasterize(grid: &Grid, local: [Vec3A; 3], disc_only: bool, out: &mut [f32]) {
    let [a, b, c] = local;
    let (a2, b2, c2) = (a.truncate(), b.truncate(), c.truncate());
    let area2 = (b2 - a2).perp_dot(c2 - a2);
    if area2 == 0.0 {
        return; // seen edge-on: parallel rays cannot hit it
    }
    if a.z.min(b.z).min(c.z) > MISS || a.z.max(b.z).max(c.z) < -MISS {
        return;
    }
    let lo = a2.min(b2).min(c2);
    let hi = a2.max(b2).max(c2);
    if hi.x < -1.0 || hi.y < -1.0 || lo.x > 1.0 || lo.y > 1.0 {
        return;
    }
    let r = grid.resolution as i32;
    let inv_w = grid.inv_cell_width;
    // Cells whose centres lie in [lo, hi]: centre i is at -1 + (i + 0.5) w.
    let first = |x: f32| ceil_i32((x + 1.0) * inv_w - 0.5).max(0);
    let last = |x: f32| floor_i32((x + 1.0) * inv_w - 0.5).min(r - 1);
    let (i0, j0) = (first(lo.x), first(lo.y));
    let (i1, j1) = (last(hi.x), last(hi.y));
    if i1 < i0 || j1 < j0 {
        return;
    }
    // Four cells of a row at a time, without a branch per cell: each cell's edge functions
    // and height are `cell_hits`', the same arithmetic in the same order as one cell alone,
    // and a cell is kept where it is closer, so the heights are the same bit for bit.
    let corners = [a, b, c].map(|p| (Vec4::splat(p.x), Vec4::splat(p.y), Vec4::splat(p.z)));
    let area2 = Vec4::splat(area2);
    let (one, half, w) = (Vec4::ONE, Vec4::splat(0.5), Vec4::splat(grid.cell_width()));
    let (first, last) = (Vec4::splat(i0 as f32), Vec4::splat(i1 as f32));
    let (i0, i1, r) = (i0 as usize, i1 as usize, r as usize);
    for j in j0 as usize..=j1 as usize {
        let cy = Vec4::splat(-1.0 + (j as f32 + 0.5) * grid.cell_width());
        let row = &mut out[j * r..(j + 1) * r];
        for start in (i0..=i1).step_by(4) {
            // The row's last four cells where fewer are left: a cell seen twice by one
            // triangle keeps its height (the same height is not closer).
            let base = start.min(r.saturating_sub(4));
            let n = (r - base).min(4);
            let ci = Vec4::splat(base as f32) + Vec4::new(0.0, 1.0, 2.0, 3.0);
            let (hit, h) = cell_hits(corners, area2, -one + (ci + half) * w, cy, disc_only);
            let cells = &mut row[base..base + n];
            let current = match <&[f32; 4]>::try_from(&*cells) {
                Ok(four) => Vec4::from_array(*four),
                Err(_) => Vec4::from_array(std::array::from_fn(|l| cells.get(l).copied().unwrap_or(MISS_HEIGHT))),
            };
            let closer = closer_four(h, current);
            let keep = hit & closer & ci.cmpge(first) & ci.cmple(last);
            let kept = Vec4::select(keep, h, current).to_array();
            match <&mut [f32; 4]>::try_from(&mut *cells) {
                Ok(four) => *four = kept,
                Err(_) => cells.copy_from_slice(&kept[..n]),
            }
        }
    }
}

/// One vertex's heightmap into `out` (`grid.cells()` values), through the BVH. With
/// `disc_only`, cells outside the disc are left at [`MISS_HEIGHT`] (the descriptor ignores them).
pub fn heightmap(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, disc_only: bool, out: &mut [f32]) {
    out.fill(MISS_HEIGHT);
    let (min, max) = frame.query_box(disc_only);
    let project = frame.projector();
    bvh.for_each_overlapping(min, max, |t| {
        let c = bvh.corners_simd(t);
        rasterize(grid, c.map(|p| project.apply(p)), disc_only, out);
    });
    fill_small_holes(grid, out);
}

/// The same heightmap from every triangle, without the BVH: the reference the BVH path must
/// equal exactly.
pub fn heightmap_all_triangles(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, disc_only: bool, out: &mut [f32]) {
    out.fill(MISS_HEIGHT);
    let project = frame.projector();
    for t in 0..bvh.len() {
        let c = bvh.corners_simd(t);
        rasterize(grid, c.map(|p| project.apply(p)), disc_only, out);
    }
    fill_small_holes(grid, out);
}

/// The heightmap by casting the two rays of every cell against every triangle (Möller–Trumbore
/// in world space): the definition, for tests.
pub fn heightmap_ray_cast(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, out: &mut [f32]) {
    out.fill(MISS_HEIGHT);
    for (k, cell) in out.iter_mut().enumerate() {
        let c = grid.centre(k) * frame.eps;
        let origin = frame.origin + frame.tangent * c.x + frame.bitangent * c.y;
        for t in 0..bvh.len() {
            if let Some(h) = crate::bvh::intersect_ray(origin, frame.normal, bvh.corners(t)) {
                let h = h / frame.eps;
                if h.abs() <= MISS && closer(h, *cell) {
                    *cell = h;
                }
            }
        }
    }
    fill_small_holes(grid, out);
}

/// Groups of missed cells up to this share of the disc are holes in the data, not in the
/// shape (see [`fill_small_holes`]): a hole up to half eps in radius. A drilled hole is
/// larger than that at the scale that matches it (its rim is part of the feature), and at
/// coarser scales it is a detail of the plate around it. Measured on the retrieval
/// benchmark's holed cases (`docs/retrieval.md`): without the fill, field R-precision 0.57-0.71
/// at fixed eps; filling up to 1/5 of the disc 0.86-1.0; everything 1.0.
pub const SMALL_HOLE_SHARE: f32 = 0.25;

/// Fills the small holes of a heightmap: a connected group of missed disc cells that holds at
/// most [`SMALL_HOLE_SHARE`] of the disc's cells is a gap in the data (a miss reads 1.5 eps
/// away, far more than any height on a feature, so a few missing triangles would outweigh the
/// shape). Its cells get heights from the hits around them, ring by ring inwards (each the
/// mean of its already known 4-neighbours). Larger groups (where the surface ends, a drilled
/// hole, a window: features of their own) keep [`MISS_HEIGHT`].
pub fn fill_small_holes(grid: &Grid, hm: &mut [f32]) {
    let r = grid.resolution;
    let missed = |hm: &[f32], k: usize| grid.in_disc[k] && hm[k] == MISS_HEIGHT;
    if !(0..hm.len()).any(|k| missed(hm, k)) {
        return;
    }
    let disc_cells = grid.in_disc.iter().filter(|&&d| d).count();
    let max_cells = (SMALL_HOLE_SHARE * disc_cells as f32) as usize;
    let neighbours = |k: usize| {
        let (i, j) = (k % r, k / r);
        [
            (i > 0).then(|| k - 1),
            (i + 1 < r).then(|| k + 1),
            (j > 0).then(|| k - r),
            (j + 1 < r).then(|| k + r),
        ]
    };
    let mut seen = vec![false; hm.len()];
    let mut group = Vec::new();
    let mut stack = Vec::new();
    for start in 0..hm.len() {
        if seen[start] || !missed(hm, start) {
            continue;
        }
        group.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(k) = stack.pop() {
            group.push(k);
            for n in neighbours(k).into_iter().flatten() {
                if grid.in_disc[n] && !seen[n] && hm[n] == MISS_HEIGHT {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        if group.len() > max_cells {
            continue;
        }
        group.sort_unstable();
        let mut pending = group.clone();
        while !pending.is_empty() {
            let known = |hm: &[f32], n: usize| grid.in_disc[n] && hm[n] != MISS_HEIGHT;
            let ring: Vec<(usize, f32)> = pending
                .iter()
                .filter_map(|&k| {
                    let (sum, count) = neighbours(k)
                        .into_iter()
                        .flatten()
                        .filter(|&n| known(hm, n))
                        .fold((0f32, 0u32), |(s, c), n| (s + hm[n], c + 1));
                    (count > 0).then(|| (k, sum / count as f32))
                })
                .collect();
            if ring.is_empty() {
                break; // a group with no hit around it: nothing to fill from
            }
            for &(k, h) in &ring {
                hm[k] = h;
            }
            pending.retain(|k| !ring.iter().any(|&(f, _)| f == *k));
        }
    }
}

/// Vertices per batch in [`heightmaps`]: neighbours in space share one BVH query.
const BATCH: usize = 32;

/// Heightmaps of a range of vertices, `grid.cells()` values each, in parallel. Vertices
/// without a frame read [`MISS_HEIGHT`] everywhere.
///
/// Neighbouring vertices need nearly the same triangles, so the range is ordered along a
/// Morton curve and cut into batches of [`BATCH`]: each batch asks the BVH once for the
/// triangles under the union of its vertices' query boxes and copies them into a compact local
/// list, coordinates by axis, which each vertex rasterizes four triangles at a time, skipping
/// the runs of [`BLOCK`] triangles whose bounding box misses its own query box. A triangle
/// outside a vertex's own box writes nothing in its heightmap (it lies beyond the square or
/// beyond 1.5 eps of the plane), so the result is the same, to the bit, as [`heightmap`]
/// gives the vertex alone (tested at several scales and cell sizes).
///
/// Measured on the dense 100k-vertex fixture and on a 90k-vertex scan (one thread, alternating
/// runs): without the blocks, batches of 8 vertices were best (the union of larger batches'
/// boxes held too many triangles for each vertex to look at); with them, batches of 32 took
/// 12-14% less time than 8 on the fixture and 7-21% less on the scan, 64 and 128 the same as
/// 32 within the noise, and 32 keeps the parallel pieces small.
pub fn heightmaps(
    bvh: &TriangleBvh,
    grid: &Grid,
    frames: &Frames,
    positions: &[Vec3],
    eps: f32,
    vertices: Range<usize>,
    disc_only: bool,
) -> Vec<f32> {
    let list: Vec<usize> = vertices.collect();
    heightmaps_of(bvh, grid, frames, positions, eps, &list, disc_only)
}

/// [`heightmaps`] of the listed vertices (in any order, repeats allowed), in the list's order.
pub fn heightmaps_of(
    bvh: &TriangleBvh,
    grid: &Grid,
    frames: &Frames,
    positions: &[Vec3],
    eps: f32,
    vertices: &[usize],
    disc_only: bool,
) -> Vec<f32> {
    let cells = grid.cells();
    let frames_of: Vec<Option<LocalFrame>> = vertices
        .par_iter()
        .map(|&v| LocalFrame::of_vertex(frames, positions, v, eps))
        .collect();
    let points: Vec<Vec3> = vertices.iter().map(|&v| positions[v]).collect();
    let order = morton_order(&points);
    let batches: Vec<(&[u32], Vec<f32>)> = order
        .par_chunks(BATCH)
        .map_init(BatchTriangles::default, |local, batch| {
            let union = batch
                .iter()
                .filter_map(|&i| frames_of[i as usize].map(|f| f.query_box(disc_only)))
                .fold(None, |acc: Option<(Vec3, Vec3)>, (lo, hi)| {
                    Some(acc.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))))
                });
            local.clear();
            if let Some((lo, hi)) = union {
                bvh.for_each_overlapping(lo, hi, |t| local.push(bvh.corners_simd(t)));
            }
            local.finish();
            let mut maps = vec![MISS_HEIGHT; batch.len() * cells];
            for (&i, hm) in batch.iter().zip(maps.chunks_exact_mut(cells)) {
                if let Some(frame) = frames_of[i as usize] {
                    local.rasterize(grid, &frame, disc_only, hm);
                    fill_small_holes(grid, hm);
                }
            }
            (batch, maps)
        })
        .collect();
    let mut out = vec![MISS_HEIGHT; vertices.len() * cells];
    for (batch, maps) in batches {
        for (&i, hm) in batch.iter().zip(maps.chunks_exact(cells)) {
            out[i as usize * cells..(i as usize + 1) * cells].copy_from_slice(hm);
        }
    }
    out
}

/// The triangles a batch of vertices may need, one coordinate array per corner and axis.
#[derive(Default)]
struct BatchTriangles {
    /// Triangles held (the arrays are padded beyond).
    len: usize,
    /// `soa[3 * k + axis][t]`: corner `k`'s coordinate `axis` of triangle `t`, padded with NaN
    /// to a multiple of 4 triangles (NaN fails every test).
    soa: [Vec<f32>; 9],
    /// The bounding box of each run of [`BLOCK`] triangles (in the BVH's order, so runs are
    /// compact): a vertex skips the runs outside its own query box.
    blocks: Vec<(Vec3A, Vec3A)>,
}

/// Triangles per block of [`BatchTriangles`]: a multiple of 4.
const BLOCK: usize = 16;

impl BatchTriangles {
    fn clear(&mut self) {
        self.len = 0;
        self.soa.iter_mut().for_each(Vec::clear);
        self.blocks.clear();
    }

    fn push(&mut self, corners: [Vec3A; 3]) {
        let (lo, hi) = (
            corners[0].min(corners[1]).min(corners[2]),
            corners[0].max(corners[1]).max(corners[2]),
        );
        if self.len.is_multiple_of(BLOCK) {
            self.blocks.push((lo, hi));
        } else {
            let last = self.blocks.last_mut().expect("a block per BLOCK triangles");
            *last = (last.0.min(lo), last.1.max(hi));
        }
        self.len += 1;
        for (k, c) in corners.iter().enumerate() {
            for axis in 0..3 {
                self.soa[3 * k + axis].push(c[axis]);
            }
        }
    }

    /// Pads the arrays to whole groups of four.
    fn finish(&mut self) {
        let padded = self.len.next_multiple_of(4);
        self.soa.iter_mut().for_each(|a| a.resize(padded, f32::NAN));
    }

    /// [`rasterize`] of every triangle near the vertex, four at a time: the same arithmetic in
    /// the same order on four lanes, so the heights are the same bit for bit. On a dense mesh
    /// most triangles are smaller than a cell and cover no cell centre or one; those are
    /// settled four triangles at a time without a branch per triangle. A triangle whose
    /// bounding rectangle holds up to 2 x 2 cell centres is settled on four lanes, one per
    /// cell; only larger ones go through [`rasterize`] (four cells of a row at a time) with
    /// their projected corners.
    fn rasterize(&self, grid: &Grid, frame: &LocalFrame, disc_only: bool, out: &mut [f32]) {
        let inv = 1.0 / frame.eps;
        let (t, b, n) = (frame.tangent * inv, frame.bitangent * inv, frame.normal * inv);
        let (tx, ty, tz) = (Vec4::splat(t.x), Vec4::splat(t.y), Vec4::splat(t.z));
        let (bx, by, bz) = (Vec4::splat(b.x), Vec4::splat(b.y), Vec4::splat(b.z));
        let (nx, ny, nz) = (Vec4::splat(n.x), Vec4::splat(n.y), Vec4::splat(n.z));
        let (ox, oy, oz) = (
            Vec4::splat(frame.origin.x),
            Vec4::splat(frame.origin.y),
            Vec4::splat(frame.origin.z),
        );
        let r = grid.resolution;
        let inv_w = Vec4::splat(grid.inv_cell_width);
        let w = Vec4::splat(grid.cell_width());
        let (one, half, miss) = (Vec4::ONE, Vec4::splat(0.5), Vec4::splat(MISS));
        let last = Vec4::splat((r - 1) as f32);
        let rows = [[tx, ty, tz], [bx, by, bz], [nx, ny, nz]];
        let origin = [ox, oy, oz];
        let (box_lo, box_hi) = frame.query_box(disc_only);
        let (box_lo, box_hi) = (Vec3A::from(box_lo), Vec3A::from(box_hi));
        let near = self
            .blocks
            .iter()
            .enumerate()
            .filter(|(_, (lo, hi))| lo.cmple(box_hi).all() && hi.cmpge(box_lo).all());
        let groups = near.flat_map(|(b, _)| (b * BLOCK..((b + 1) * BLOCK).min(self.len)).step_by(4));
        for group in groups {
            // The tangent-plane corners first: most groups have no cell centre in any of their
            // four projected bounding rectangles and need no height.
            let da = offsets_four(&self.soa[0..3], group, &origin);
            let db = offsets_four(&self.soa[3..6], group, &origin);
            let dc = offsets_four(&self.soa[6..9], group, &origin);
            let (ua, va) = (dot_four(&rows[0], &da), dot_four(&rows[1], &da));
            let (ub, vb) = (dot_four(&rows[0], &db), dot_four(&rows[1], &db));
            let (uc, vc) = (dot_four(&rows[0], &dc), dot_four(&rows[1], &dc));
            // The cells whose centres lie in the projected bounding rectangle.
            let i0 = (((ua.min(ub).min(uc) + one) * inv_w - half).ceil()).max(Vec4::ZERO);
            let i1 = (((ua.max(ub).max(uc) + one) * inv_w - half).floor()).min(last);
            let j0 = (((va.min(vb).min(vc) + one) * inv_w - half).ceil()).max(Vec4::ZERO);
            let j1 = (((va.max(vb).max(vc) + one) * inv_w - half).floor()).min(last);
            let covers = i0.cmple(i1) & j0.cmple(j1);
            if !covers.any() {
                continue;
            }
            let (ha, hb, hc) = (
                dot_four(&rows[2], &da),
                dot_four(&rows[2], &db),
                dot_four(&rows[2], &dc),
            );
            let area2 = (ub - ua) * (vc - va) - (vb - va) * (uc - ua);
            // Seen edge-on, or wholly above or below the slab: nothing (NaN padding fails here).
            let live = area2.cmpne(Vec4::ZERO) & ha.min(hb).min(hc).cmple(miss) & ha.max(hb).max(hc).cmpge(-miss);
            let some = live & covers;
            if !some.any() {
                continue;
            }
            let single = some & i0.cmpeq(i1) & j0.cmpeq(j1);
            // One candidate cell: its centre as `Grid::new` places it, then the edge functions.
            let corners = [(ua, va, ha), (ub, vb, hb), (uc, vc, hc)];
            let (cx, cy) = (-one + (i0 + half) * w, -one + (j0 + half) * w);
            let (hit, h) = cell_hits(corners, area2, cx, cy, disc_only);
            write_hits(out, r, (hit & single).bitmask(), h, i0, j0);
            let mut wide = some.bitmask() & !single.bitmask();
            if wide != 0 {
                let lanes = corners.map(|(u, v, h)| [u, v, h].map(|x| x.to_array()));
                let (area2, i0, i1, j0, j1) = (
                    area2.to_array(),
                    i0.to_array(),
                    i1.to_array(),
                    j0.to_array(),
                    j1.to_array(),
                );
                while wide != 0 {
                    let l = wide.trailing_zeros() as usize;
                    wide &= wide - 1;
                    if i1[l] - i0[l] <= 1.0 && j1[l] - j0[l] <= 1.0 {
                        // At most 2 x 2 cells: one lane each, the triangle on all four.
                        let ci = Vec4::splat(i0[l]) + Vec4::new(0.0, 1.0, 0.0, 1.0);
                        let cj = Vec4::splat(j0[l]) + Vec4::new(0.0, 0.0, 1.0, 1.0);
                        let within = ci.cmple(Vec4::splat(i1[l])) & cj.cmple(Vec4::splat(j1[l]));
                        let tri = lanes.map(|[u, v, h]| (Vec4::splat(u[l]), Vec4::splat(v[l]), Vec4::splat(h[l])));
                        let (cx, cy) = (-one + (ci + half) * w, -one + (cj + half) * w);
                        let (hit, h) = cell_hits(tri, Vec4::splat(area2[l]), cx, cy, disc_only);
                        write_square(out, r, hit & within, h, i0[l] as usize, j0[l] as usize);
                    } else {
                        let local = lanes.map(|[u, v, h]| Vec3A::new(u[l], v[l], h[l]));
                        rasterize(grid, local, disc_only, out);
                    }
                }
            }
        }
    }
}

/// Which of four (triangle, cell centre) lanes hit, and their heights: the scalar
/// [`rasterize`]'s inside test and interpolation, with the same arithmetic in the same order.
#[inline(always)]
fn cell_hits(corners: [(Vec4, Vec4, Vec4); 3], area2: Vec4, cx: Vec4, cy: Vec4, disc_only: bool) -> (BVec4A, Vec4) {
    let [(ua, va, ha), (ub, vb, hb), (uc, vc, hc)] = corners;
    let wa = (ub - cx) * (vc - cy) - (vb - cy) * (uc - cx);
    let wb = (uc - cx) * (va - cy) - (vc - cy) * (ua - cx);
    let wc = (ua - cx) * (vb - cy) - (va - cy) * (ub - cx);
    let zero = Vec4::ZERO;
    let positive = wa.cmpge(zero) & wb.cmpge(zero) & wc.cmpge(zero);
    let negative = wa.cmple(zero) & wb.cmple(zero) & wc.cmple(zero);
    let up = area2.cmpgt(zero);
    let inside = (up & positive) | (!up & negative);
    let sum = wa + wb + wc;
    let h = (wa * ha + wb * hb + wc * hc) / sum;
    let mut hit = inside & sum.cmpne(zero) & h.abs().cmple(Vec4::splat(MISS));
    if disc_only {
        hit &= (cx * cx + cy * cy).cmple(Vec4::ONE);
    }
    (hit, h)
}

/// Keeps the heights of the lanes in `mask` where they are closer than what cell (i, j)
/// holds.
#[inline(always)]
fn write_hits(out: &mut [f32], r: usize, mut mask: u32, h: Vec4, i: Vec4, j: Vec4) {
    if mask == 0 {
        return;
    }
    let (h, i, j) = (h.to_array(), i.to_array(), j.to_array());
    while mask != 0 {
        let l = mask.trailing_zeros() as usize;
        let k = j[l] as usize * r + i[l] as usize;
        if closer(h[l], out[k]) {
            out[k] = h[l];
        }
        mask &= mask - 1;
    }
}

/// Keeps the heights of the lanes in `keep` where they are closer than what their cells
/// hold: lanes 0 to 3 are cells (i, j), (i + 1, j), (i, j + 1) and (i + 1, j + 1), and lane
/// 0 is in the grid. Without a branch per cell: a lane outside the grid reads and writes back
/// cell (i, j), before lane 0 writes it.
#[inline(always)]
fn write_square(out: &mut [f32], r: usize, keep: BVec4A, h: Vec4, i: usize, j: usize) {
    let k = j * r + i;
    let (right, down) = (i + 1 < r, j + 1 < r);
    let cells = [
        k,
        if right { k + 1 } else { k },
        if down { k + r } else { k },
        if right && down { k + r + 1 } else { k },
    ];
    let current = Vec4::from_array(cells.map(|c| out[c]));
    let closer = closer_four(h, current);
    let kept = Vec4::select(keep & closer, h, current).to_array();
    for l in (0..4).rev() {
        out[cells[l]] = kept[l];
    }
}

/// One corner of four triangles starting at `group` (`xyz`: that corner's coordinate arrays),
/// relative to the frame's origin.
#[inline(always)]
fn offsets_four(xyz: &[Vec<f32>], group: usize, origin: &[Vec4; 3]) -> [Vec4; 3] {
    let load = |a: &[f32]| Vec4::from_slice(&a[group..group + 4]);
    [
        load(&xyz[0]) - origin[0],
        load(&xyz[1]) - origin[1],
        load(&xyz[2]) - origin[2],
    ]
}

/// One local coordinate (u, v or h, by `row`) of four offsets, computed as
/// [`LocalFrame::projector`] does, to the bit: `(row.x * dx + row.y * dy) + row.z * dz`.
#[inline(always)]
fn dot_four(row: &[Vec4; 3], d: &[Vec4; 3]) -> Vec4 {
    row[0] * d[0] + row[1] * d[1] + row[2] * d[2]
}

/// Indices of `points` sorted along a Morton (Z-order) curve over their bounding cube (the
/// box's largest side on every axis); ties by index. Scaled per axis, a flat part's thin axis
/// would interleave its bits at full weight and spread a batch of neighbours over twice the
/// triangles: on the 1M-vertex fixture (49 x 49 x 1.2) the feature space took 23.6-25.3 s
/// against 26.4-26.6 s so (docs/large-meshes.md).
fn morton_order(points: &[Vec3]) -> Vec<u32> {
    let (lo, hi) = points.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(a, b), &p| (a.min(p), b.max(p)),
    );
    let scale = Vec3::splat((hi - lo).max_element().max(f32::MIN_POSITIVE));
    let spread = |mut x: u64| {
        x &= 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        (x | x << 2) & 0x1249_2492_4924_9249
    };
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            let q = ((p - lo) / scale * 2_097_151.0).as_uvec3();
            (
                spread(q.x.into()) | spread(q.y.into()) << 1 | spread(q.z.into()) << 2,
                i as u32,
            )
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Samples a heightmap at a point in eps units by bilinear interpolation between cell
/// centres (clamped at the border).
pub fn sample_bilinear(grid: &Grid, hm: &[f32], p: Vec2) -> f32 {
    let r = grid.resolution;
    let w = grid.cell_width();
    let fx = ((p.x + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
    let fy = ((p.y + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
    // Non-negative after the clamp: truncation is floor.
    let (x0, y0) = (fx as usize, fy as usize);
    let (x1, y1) = ((x0 + 1).min(r - 1), (y0 + 1).min(r - 1));
    let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
    let at = |x: usize, y: usize| hm[y * r + x];
    let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    top * (1.0 - ty) + bottom * ty
}
