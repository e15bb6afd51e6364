//! Heightmaps (paper section 3.1): per vertex, a `resolution` x `resolution` grid over the
//! square `[-eps, eps]^2` of the tangent plane, axes along the frame's tangents; per cell one
//! ray along +normal and one along -normal from the cell centre, closest hit kept, signed
//! (positive along the normal). Hits farther than 1.5 eps and misses both read 1.5 eps.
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

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use crate::bvh::TriangleBvh;
use crate::frames::Frames;

/// The height of a cell without a hit (or with its closest hit beyond), in units of eps.
pub const MISS: f32 = 1.5;

/// The sampling grid in eps units: cell centres and which of them lie inside the unit disc.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    resolution: usize,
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
        Self { resolution, centres, in_disc }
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
        let d = p - self.origin;
        Vec3::new(d.dot(self.tangent), d.dot(self.bitangent), d.dot(self.normal)) / self.eps
    }

    /// The world-space bounds of the box `[-eps, eps]^2 x [-1.5 eps, 1.5 eps]`.
    fn query_box(&self) -> (Vec3, Vec3) {
        let ext = (self.tangent.abs() + self.bitangent.abs()) * self.eps + self.normal.abs() * (MISS * self.eps);
        (self.origin - ext, self.origin + ext)
    }
}

/// Keeps the closest of two heights; equal magnitudes prefer the positive one, so the result
/// does not depend on the order triangles are visited in.
#[inline]
fn closer(h: f32, current: f32) -> bool {
    h.abs() < current.abs() || (h.abs() == current.abs() && h > current)
}

/// Writes the heights a triangle (corners in local eps units) gives the cells it covers.
#[inline]
fn rasterize(grid: &Grid, local: [Vec3; 3], disc_only: bool, out: &mut [f32]) {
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
    let r = grid.resolution;
    let w = grid.cell_width();
    let first = |x: f32| (((x + 1.0) / w - 0.5).ceil().max(0.0)) as usize;
    let last = |x: f32| ((x + 1.0) / w - 0.5).floor().min((r - 1) as f32);
    let (i0, j0) = (first(lo.x), first(lo.y));
    let (i1, j1) = (last(hi.x), last(hi.y));
    if i1 < 0.0 || j1 < 0.0 {
        return;
    }
    let (i1, j1) = (i1 as usize, j1 as usize);
    for j in j0..=j1 {
        for i in i0..=i1 {
            let k = j * r + i;
            if disc_only && !grid.in_disc[k] {
                continue;
            }
            let x = grid.centres[k];
            let wa = (b2 - x).perp_dot(c2 - x);
            let wb = (c2 - x).perp_dot(a2 - x);
            let wc = (a2 - x).perp_dot(b2 - x);
            let inside = if area2 > 0.0 {
                wa >= 0.0 && wb >= 0.0 && wc >= 0.0
            } else {
                wa <= 0.0 && wb <= 0.0 && wc <= 0.0
            };
            if !inside {
                continue;
            }
            let sum = wa + wb + wc;
            if sum == 0.0 {
                continue;
            }
            let h = (wa * a.z + wb * b.z + wc * c.z) / sum;
            if h.abs() <= MISS && closer(h, out[k]) {
                out[k] = h;
            }
        }
    }
}

/// One vertex's heightmap into `out` (`grid.cells()` values), through the BVH. With
/// `disc_only`, cells outside the disc are left at [`MISS`] (the descriptor ignores them).
pub fn heightmap(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, disc_only: bool, out: &mut [f32]) {
    out.fill(MISS);
    let (min, max) = frame.query_box();
    bvh.for_each_overlapping(min, max, |t| {
        let c = bvh.corners(t);
        rasterize(grid, c.map(|p| frame.to_local(p)), disc_only, out);
    });
}

/// The same heightmap from every triangle, without the BVH: the reference the BVH path must
/// equal exactly.
pub fn heightmap_all_triangles(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, disc_only: bool, out: &mut [f32]) {
    out.fill(MISS);
    for t in 0..bvh.len() {
        let c = bvh.corners(t);
        rasterize(grid, c.map(|p| frame.to_local(p)), disc_only, out);
    }
}

/// The heightmap by casting the two rays of every cell against every triangle (Möller–Trumbore
/// in world space): the definition, for tests.
pub fn heightmap_ray_cast(bvh: &TriangleBvh, grid: &Grid, frame: &LocalFrame, out: &mut [f32]) {
    out.fill(MISS);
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
}

/// Heightmaps of a range of vertices, `grid.cells()` values each, in parallel. Vertices
/// without a frame read [`MISS`] everywhere.
pub fn heightmaps(
    bvh: &TriangleBvh,
    grid: &Grid,
    frames: &Frames,
    positions: &[Vec3],
    eps: f32,
    vertices: Range<usize>,
    disc_only: bool,
) -> Vec<f32> {
    let cells = grid.cells();
    let mut out = vec![MISS; vertices.len() * cells];
    out.par_chunks_mut(cells).enumerate().for_each(|(i, hm)| {
        if let Some(frame) = LocalFrame::of_vertex(frames, positions, vertices.start + i, eps) {
            heightmap(bvh, grid, &frame, disc_only, hm);
        }
    });
    out
}

/// Samples a heightmap at a point in eps units by bilinear interpolation between cell
/// centres (clamped at the border).
pub fn sample_bilinear(grid: &Grid, hm: &[f32], p: Vec2) -> f32 {
    let r = grid.resolution;
    let w = grid.cell_width();
    let fx = ((p.x + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
    let fy = ((p.y + 1.0) / w - 0.5).clamp(0.0, (r - 1) as f32);
    let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(r - 1), (y0 + 1).min(r - 1));
    let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
    let at = |x: usize, y: usize| hm[y * r + x];
    let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    top * (1.0 - ty) + bottom * ty
}
