//! Picking by position: the point of the surface nearest a given point, and the vertex of
//! that point's triangle nearest to it. This is how a user names a query vertex from a
//! coordinate read off a viewer (`sample info --pick X,Y,Z`). One query is one parallel pass
//! over the triangles; the nearest triangle is found the same way whatever the thread count
//! (ties go to the lower triangle index).

use glam::Vec3;
use rayon::prelude::*;

use crate::Mesh;

/// What a pick found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// The vertex: the corner of the nearest surface point's triangle nearest to that point.
    pub vertex: u32,
    /// The nearest point of the surface.
    pub surface_point: Vec3,
    /// The distance from the given point to the surface (mesh units).
    pub surface_distance: f32,
    /// The triangle the surface point lies on.
    pub triangle: u32,
}

/// The point of triangle `abc` nearest `p` (Ericson, *Real-Time Collision Detection*, 5.1.5).
pub fn closest_point_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

impl Mesh {
    /// The surface point nearest `p` and the nearest corner of its triangle; `None` for a
    /// mesh without triangles or a non-finite point.
    pub fn pick(&self, p: Vec3) -> Option<Pick> {
        if !p.is_finite() {
            return None;
        }
        let (triangle, surface_point, d2) = (0..self.triangle_count())
            .into_par_iter()
            .map(|f| {
                let [a, b, c] = self.triangle_positions(f);
                let q = closest_point_on_triangle(p, a, b, c);
                (f, q, q.distance_squared(p))
            })
            .min_by(|x, y| x.2.total_cmp(&y.2).then(x.0.cmp(&y.0)))?;
        let corners = self.triangles()[triangle];
        let vertex = corners
            .into_iter()
            .min_by(|&u, &v| {
                let du = self.positions()[u as usize].distance_squared(surface_point);
                let dv = self.positions()[v as usize].distance_squared(surface_point);
                du.total_cmp(&dv).then(u.cmp(&v))
            })
            .expect("a triangle has three corners");
        Some(Pick {
            vertex,
            surface_point,
            surface_distance: d2.sqrt(),
            triangle: triangle as u32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 4 grid of unit squares in the plane z = 0, vertex `i + 5 j` at (i, j, 0).
    fn grid() -> Mesh {
        let positions = (0..5)
            .flat_map(|j| (0..5).map(move |i| Vec3::new(i as f32, j as f32, 0.0)))
            .collect();
        let mut triangles = Vec::new();
        for j in 0..4u32 {
            for i in 0..4u32 {
                let v = i + 5 * j;
                triangles.push([v, v + 1, v + 6]);
                triangles.push([v, v + 6, v + 5]);
            }
        }
        Mesh::new(positions, triangles).unwrap()
    }

    #[test]
    fn a_point_above_the_surface_picks_the_vertex_under_it_and_its_height() {
        let m = grid();
        let p = m.pick(Vec3::new(2.1, 2.8, 0.5)).unwrap();
        assert_eq!(p.vertex, 2 + 5 * 3);
        assert!((p.surface_distance - 0.5).abs() < 1e-6, "{p:?}");
        assert!(p.surface_point.distance(Vec3::new(2.1, 2.8, 0.0)) < 1e-6);
    }

    #[test]
    fn a_point_beyond_the_border_picks_the_nearest_edge_point() {
        let m = grid();
        let p = m.pick(Vec3::new(6.0, 1.2, 0.0)).unwrap();
        assert!(p.surface_point.distance(Vec3::new(4.0, 1.2, 0.0)) < 1e-6, "{p:?}");
        assert!((p.surface_distance - 2.0).abs() < 1e-6);
        assert_eq!(p.vertex, 4 + 5);
        assert_eq!(m.pick(Vec3::new(f32::NAN, 0.0, 0.0)), None);
    }

    #[test]
    fn closest_points_match_a_dense_sampling_of_the_triangle() {
        let (a, b, c) = (
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.3, 0.1),
            Vec3::new(0.4, 1.7, -0.2),
        );
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32 * 6.0 - 3.0
        };
        for _ in 0..200 {
            let p = Vec3::new(next(), next(), next());
            let q = closest_point_on_triangle(p, a, b, c);
            let mut best = f32::INFINITY;
            for i in 0..=200 {
                for j in 0..=(200 - i) {
                    let (u, v) = (i as f32 / 200.0, j as f32 / 200.0);
                    best = best.min((a + (b - a) * u + (c - a) * v).distance(p));
                }
            }
            assert!(q.distance(p) <= best + 1e-5, "{p}: {} > {best}", q.distance(p));
            assert!(q.distance(p) >= best - 0.02, "{p}: the sampling's spacing bounds it");
        }
    }
}
