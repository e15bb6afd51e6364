//! Transfer (paper section 4.3): every vertex of a match's region gets local coordinates in the
//! match's frame (normal and principal directions, turned by alpha, mirrored when flagged);
//! the same local position on the exemplar, found on the exemplar patch projected to its
//! tangent plane, gives barycentric weights to interpolate any exemplar field from. Where the
//! point falls outside the projected patch the nearest exemplar vertex is used, and counted.
//! A vertex in several regions takes the match whose centre is closest (ties: the earlier).

use std::collections::HashMap;

use glam::{Vec2, Vec3};
use rayon::prelude::*;
use sample_mesh::{Mesh, VertexFaces};

use crate::patch::{Patch, geodesic_ball};

/// An orthonormal frame at a point: `tangent x bitangent = normal`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Where.
    pub origin: Vec3,
    /// First tangent axis (u).
    pub tangent: Vec3,
    /// Second tangent axis (v).
    pub bitangent: Vec3,
    /// The normal (w).
    pub normal: Vec3,
}

impl Frame {
    /// A point's local `(u, v, w)` coordinates, in mesh units.
    pub fn to_local(&self, p: Vec3) -> Vec3 {
        let d = p - self.origin;
        Vec3::new(d.dot(self.tangent), d.dot(self.bitangent), d.dot(self.normal))
    }

    /// A vector's local components.
    pub fn vector_to_local(&self, d: Vec3) -> Vec3 {
        Vec3::new(d.dot(self.tangent), d.dot(self.bitangent), d.dot(self.normal))
    }

    /// A vector from local components.
    pub fn vector_from_local(&self, l: Vec3) -> Vec3 {
        l.x * self.tangent + l.y * self.bitangent + l.z * self.normal
    }
}

/// Where a region is and how it is turned relative to the exemplar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// The region's centre vertex.
    pub centre: u32,
    /// Its frame (the centre's normal and principal directions).
    pub frame: Frame,
    /// Rotation about the normal (the query module's convention: the target at
    /// `R(angle) M x` looks like the exemplar at `x`).
    pub angle: f32,
    /// Whether `M` mirrors `(u, v) -> (u, -v)`.
    pub mirrored: bool,
}

impl Target {
    /// Plane coordinates on the exemplar of a point at plane coordinates `p` in this target:
    /// `x = M R(-angle) p` (M is its own inverse).
    pub fn to_exemplar_plane(&self, p: Vec2) -> Vec2 {
        let (s, c) = (-self.angle).sin_cos();
        let r = Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y);
        if self.mirrored { Vec2::new(r.x, -r.y) } else { r }
    }

    /// An exemplar-local vector carried onto this target, in world coordinates: its plane part
    /// through `R(angle) M`, its normal part along the target's normal.
    pub fn carry_vector(&self, local: Vec3) -> Vec3 {
        let p = if self.mirrored {
            Vec2::new(local.x, -local.y)
        } else {
            Vec2::new(local.x, local.y)
        };
        let (s, c) = self.angle.sin_cos();
        let r = Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y);
        self.frame.vector_from_local(Vec3::new(r.x, r.y, local.z))
    }
}

/// Where on the exemplar a target vertex's value comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// Inside a projected exemplar triangle (patch-local corner indices and weights).
    Triangle([u32; 3], Vec3),
    /// Outside the projected patch: the nearest exemplar vertex (patch-local).
    Nearest(u32),
}

/// One target vertex's source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Assignment {
    /// The mesh vertex.
    pub vertex: u32,
    /// Which target (index into the targets given).
    pub target: u32,
    /// Where its value comes from.
    pub source: Source,
}

/// The exemplar patch projected onto its tangent plane, with a grid of triangle bins for point
/// location.
pub struct PlaneLocator {
    points: Vec<Vec2>,
    heights: Vec<f32>,
    triangles: Vec<[u32; 3]>,
    cell: f32,
    bins: HashMap<(i32, i32), Vec<u32>>,
}

impl PlaneLocator {
    /// Projects the patch (positions of its vertices, patch-local) into the frame's plane.
    pub fn new(frame: &Frame, positions: &[Vec3], patch: &Patch) -> Self {
        let local: Vec<Vec3> = positions.iter().map(|&p| frame.to_local(p)).collect();
        let points: Vec<Vec2> = local.iter().map(|l| Vec2::new(l.x, l.y)).collect();
        let heights = local.iter().map(|l| l.z).collect();
        let mean_edge = {
            let (mut s, mut n) = (0f32, 0usize);
            for t in &patch.triangles {
                for k in 0..3 {
                    s += points[t[k] as usize].distance(points[t[(k + 1) % 3] as usize]);
                    n += 1;
                }
            }
            if n == 0 { 1.0 } else { (s / n as f32).max(1e-12) }
        };
        let cell = 2.0 * mean_edge;
        let mut bins: HashMap<(i32, i32), Vec<u32>> = HashMap::new();
        for (i, t) in patch.triangles.iter().enumerate() {
            let c = t.map(|v| points[v as usize]);
            let lo = c[0].min(c[1]).min(c[2]);
            let hi = c[0].max(c[1]).max(c[2]);
            let (x0, y0) = ((lo.x / cell).floor() as i32, (lo.y / cell).floor() as i32);
            let (x1, y1) = ((hi.x / cell).floor() as i32, (hi.y / cell).floor() as i32);
            for x in x0..=x1 {
                for y in y0..=y1 {
                    bins.entry((x, y)).or_default().push(i as u32);
                }
            }
        }
        Self {
            points,
            heights,
            triangles: patch.triangles.clone(),
            cell,
            bins,
        }
    }

    /// The source of a point at plane coordinates `p` and height `h`: the containing
    /// projected triangle (where the patch folds over itself, the one whose interpolated
    /// height is closest to `h`), or the nearest vertex.
    pub fn locate(&self, p: Vec2, h: f32) -> Source {
        let key = ((p.x / self.cell).floor() as i32, (p.y / self.cell).floor() as i32);
        let mut best: Option<(f32, Source)> = None;
        for &t in self.bins.get(&key).into_iter().flatten() {
            let tri = self.triangles[t as usize];
            let [a, b, c] = tri.map(|v| self.points[v as usize]);
            let Some(w) = barycentric(p, a, b, c) else { continue };
            let height = w.x * self.heights[tri[0] as usize]
                + w.y * self.heights[tri[1] as usize]
                + w.z * self.heights[tri[2] as usize];
            let gap = (height - h).abs();
            if best.as_ref().is_none_or(|(g, _)| gap < *g) {
                best = Some((gap, Source::Triangle(tri, w)));
            }
        }
        match best {
            Some((_, s)) => s,
            None => {
                let nearest = (0..self.points.len())
                    .min_by(|&i, &j| {
                        let (di, dj) = (self.points[i].distance_squared(p), self.points[j].distance_squared(p));
                        di.total_cmp(&dj).then(i.cmp(&j))
                    })
                    .unwrap_or(0);
                Source::Nearest(nearest as u32)
            }
        }
    }
}

/// Barycentric weights of `p` in triangle `abc`, when inside (with a small tolerance).
fn barycentric(p: Vec2, a: Vec2, b: Vec2, c: Vec2) -> Option<Vec3> {
    let (v0, v1, v2) = (b - a, c - a, p - a);
    let den = v0.perp_dot(v1);
    if den.abs() < f32::MIN_POSITIVE * 16.0 {
        return None;
    }
    let v = v2.perp_dot(v1) / den;
    let w = v0.perp_dot(v2) / den;
    let u = 1.0 - v - w;
    const TOL: f32 = -1e-5;
    (u >= TOL && v >= TOL && w >= TOL).then_some(Vec3::new(u, v, w))
}

/// For every vertex within geodesic `radius` of some target's centre, its source on the
/// exemplar; a vertex in several regions goes to the target whose centre is closest.
pub fn assign(
    mesh: &Mesh,
    adjacency: &VertexFaces,
    locator: &PlaneLocator,
    targets: &[Target],
    radius: f32,
) -> Vec<Assignment> {
    let positions = mesh.positions();
    let per_target: Vec<Vec<Assignment>> = targets
        .par_iter()
        .enumerate()
        .map(|(k, t)| {
            geodesic_ball(mesh, adjacency, t.centre, radius)
                .into_keys()
                .map(|v| {
                    let l = t.frame.to_local(positions[v as usize]);
                    let q = t.to_exemplar_plane(Vec2::new(l.x, l.y));
                    Assignment {
                        vertex: v,
                        target: k as u32,
                        source: locator.locate(q, l.z),
                    }
                })
                .collect()
        })
        .collect();
    let mut best: HashMap<u32, (f32, Assignment)> = HashMap::new();
    for a in per_target.into_iter().flatten() {
        let d = positions[a.vertex as usize].distance_squared(targets[a.target as usize].frame.origin);
        let keep = best
            .get(&a.vertex)
            .is_none_or(|(bd, b)| d < *bd || (d == *bd && a.target < b.target));
        if keep {
            best.insert(a.vertex, (d, a));
        }
    }
    let mut out: Vec<Assignment> = best.into_values().map(|(_, a)| a).collect();
    out.sort_unstable_by_key(|a| a.vertex);
    out
}

/// Interpolates a per-exemplar-vertex field (`dim` values each) at a source.
pub fn interpolate(values: &[f32], dim: usize, source: &Source) -> Vec<f32> {
    match *source {
        Source::Nearest(v) => values[v as usize * dim..(v as usize + 1) * dim].to_vec(),
        Source::Triangle(t, w) => (0..dim)
            .map(|d| {
                w.x * values[t[0] as usize * dim + d]
                    + w.y * values[t[1] as usize * dim + d]
                    + w.z * values[t[2] as usize * dim + d]
            })
            .collect(),
    }
}
