//! The planted fixture: copies of one shape at random rotations among distractor shapes, on
//! an irregular triangulation of a plane, with every copy's centre and rotation known. Tests
//! measure retrieval (R-precision) and alignment (alpha) on it; benchmarks scale it to any
//! vertex count. Deterministic for a seed.

use glam::{Vec2, Vec3};
use rayon::prelude::*;
use sample_mesh::Mesh;

/// A small deterministic generator (SplitMix64), so fixtures need no dependency.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator for a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
}

/// What a planted feature is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// The shape the query looks for, a "key": a ring-shaped rise around a flat centre whose
    /// height varies with the angle as `1 + 0.6 cos t + 0.3 sin 2t`, which has neither a
    /// rotational nor a mirror symmetry. Flat at its centre, so the normal there is +z.
    Key,
    /// A single round bump of the same height.
    RoundBump,
    /// A dent as deep as the key is high.
    Dent,
    /// A straight ridge.
    Ridge,
}

/// One planted feature.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    /// Which shape.
    pub shape: Shape,
    /// Centre on the plane.
    pub centre: Vec2,
    /// Rotation about +z, radians.
    pub angle: f32,
}

/// The feature's size: every shape fits in a disc of this radius.
pub const FEATURE_RADIUS: f32 = 1.0;

fn bump(p: Vec2, c: Vec2, width: f32) -> f32 {
    (-(p - c).length_squared() / (width * width)).exp()
}

/// The key's height: `0.35 g(r) (1 + 0.6 cos t + 0.3 sin 2t)`, `g(r) = (r/w)³ e^(1 - (r/w)³)`,
/// which rises from a flat centre (cubic, so that even a coarse one-ring around the centre
/// vertex is level) to a ring at r = w.
fn key(p: Vec2) -> f32 {
    let w = 0.55;
    let s = (p.length() / w).powi(3);
    let t = p.y.atan2(p.x);
    0.35 * s * (1.0 - s).exp() * (1.0 + 0.6 * t.cos() + 0.3 * (2.0 * t).sin())
}

impl Shape {
    /// Height at `p` in the feature's own coordinates (centre at the origin, unrotated).
    pub fn height(self, p: Vec2) -> f32 {
        let falloff = |h: f32| if p.length() > FEATURE_RADIUS * 1.2 { 0.0 } else { h };
        falloff(match self {
            Shape::Key => key(p),
            Shape::RoundBump => 0.45 * bump(p, Vec2::ZERO, 0.45),
            Shape::Dent => -key(p),
            Shape::Ridge => 0.3 * (-(p.y * p.y) / 0.04).exp() * (1.0 - (p.x / 1.1).powi(2)).max(0.0),
        })
    }
}

/// A planted fixture.
#[derive(Clone, Debug)]
pub struct Fixture {
    /// The mesh: a jittered grid over the plane, lifted by the features.
    pub mesh: Mesh,
    /// Every planted feature.
    pub features: Vec<Feature>,
    /// The vertex at each feature's centre.
    pub centres: Vec<usize>,
}

/// How a fixture is laid out and degraded: [`Fixture::generate`] is the plain case, the
/// retrieval benchmark's family ([`crate::retrieval`]) sets the rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// Seed of every random choice.
    pub seed: u64,
    /// Copies of [`Shape::Key`].
    pub keys: usize,
    /// Distractors, in turn round bumps, dents (the keys' negatives) and ridges.
    pub distractors: usize,
    /// About this many vertices on the plane.
    pub vertices: usize,
    /// Side of the square plane; `None`: room for the features (20 radii² each).
    pub side: Option<f32>,
    /// Least distance between feature centres, in feature radii.
    pub spacing: f32,
    /// Depth of a box under the plane (its walls and bottom are two triangles per face), which
    /// sets the bounding box's diagonal; 0: the plane alone.
    pub depth: f32,
    /// Noise along the normal, uniform in +- this times [`FEATURE_HEIGHT`], on interior vertices.
    pub noise: f32,
    /// Share of the plane's area punched out as round holes of a quarter radius.
    pub holes: f32,
}

/// The nominal height of a feature (the key's ring), the unit of [`Layout::noise`].
pub const FEATURE_HEIGHT: f32 = 0.35;

impl Layout {
    /// The plain layout of [`Fixture::generate`].
    pub fn plain(seed: u64, keys: usize, distractors: usize, vertices: usize) -> Self {
        Self {
            seed,
            keys,
            distractors,
            vertices,
            side: None,
            spacing: 3.0,
            depth: 0.0,
            noise: 0.0,
            holes: 0.0,
        }
    }
}

impl Fixture {
    /// Generates a fixture: `keys` copies of [`Shape::Key`] and `distractors` of the other
    /// shapes (in turn), at random rotations and non-overlapping positions, on a plane of
    /// about `vertices` vertices with jittered, irregular triangles.
    pub fn generate(seed: u64, keys: usize, distractors: usize, vertices: usize) -> Self {
        Self::from_layout(&Layout::plain(seed, keys, distractors, vertices))
    }

    /// Generates a fixture for a [`Layout`]; the same layout gives the same mesh.
    pub fn from_layout(layout: &Layout) -> Self {
        let &Layout {
            seed,
            keys,
            distractors,
            vertices,
            ..
        } = layout;
        let mut rng = Rng::new(seed);
        let count = keys + distractors;
        // A square big enough for the features with room between them.
        let side = layout
            .side
            .unwrap_or_else(|| (count as f32 * 20.0 * FEATURE_RADIUS * FEATURE_RADIUS).sqrt().max(6.0));
        let n = (vertices as f32).sqrt().ceil().max(4.0) as usize;
        let h = side / (n - 1) as f32;
        let mut plane = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let border = i == 0 || j == 0 || i == n - 1 || j == n - 1;
                let jitter = if border {
                    Vec2::ZERO
                } else {
                    Vec2::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3)) * h
                };
                plane.push(Vec2::new(i as f32 * h, j as f32 * h) + jitter);
            }
        }
        // Feature centres sit exactly on vertices, so each feature has a true centre vertex.
        let mut features: Vec<Feature> = Vec::with_capacity(count);
        let mut centres: Vec<usize> = Vec::with_capacity(count);
        let others = [Shape::RoundBump, Shape::Dent, Shape::Ridge];
        let margin = 0.5 * layout.spacing * FEATURE_RADIUS;
        let mut attempts = 0;
        while features.len() < count {
            attempts += 1;
            assert!(attempts < 100_000, "could not place {count} features");
            let v = (rng.next_u64() % plane.len() as u64) as usize;
            let c = plane[v];
            if c.min_element() < margin || c.max_element() > side - margin {
                continue;
            }
            if features
                .iter()
                .any(|f| f.centre.distance(c) < layout.spacing * FEATURE_RADIUS)
            {
                continue;
            }
            let shape = if features.len() < keys {
                Shape::Key
            } else {
                others[(features.len() - keys) % 3]
            };
            features.push(Feature {
                shape,
                centre: c,
                angle: rng.range(0.0, std::f32::consts::TAU),
            });
            centres.push(v);
        }
        let near = FeatureGrid::new(&features, side);
        let height = |buffer: &mut Vec<usize>, p: Vec2| {
            near.near(p, buffer);
            buffer
                .iter()
                .map(|&k| {
                    let f = &features[k];
                    f.shape.height(Vec2::from_angle(-f.angle).rotate(p - f.centre))
                })
                .fold(0.0f32, |a, b| a + b)
        };
        let mut positions: Vec<Vec3> = plane
            .par_iter()
            .map_init(Vec::new, |buffer, &p| Vec3::new(p.x, p.y, height(buffer, p)))
            .collect();
        let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
                // Random diagonals make the triangulation irregular.
                if rng.next_u64() & 1 == 0 {
                    triangles.push([a, b, d]);
                    triangles.push([a, d, c]);
                } else {
                    triangles.push([a, b, c]);
                    triangles.push([b, d, c]);
                }
            }
        }
        if layout.noise > 0.0 {
            for (k, p) in positions.iter_mut().enumerate() {
                let (i, j) = (k % n, k / n);
                if i > 0 && j > 0 && i < n - 1 && j < n - 1 {
                    p.z += layout.noise * FEATURE_HEIGHT * rng.range(-1.0, 1.0);
                }
            }
        }
        if layout.holes > 0.0 {
            punch_holes(&mut rng, &positions, &mut triangles, side, layout.holes);
        }
        if layout.depth > 0.0 {
            add_box(&mut positions, &mut triangles, n, side, layout.depth);
        }
        let mesh = Mesh::new(positions, triangles).expect("a valid grid");
        Self {
            mesh,
            features,
            centres,
        }
    }

    /// The vertex at a feature's centre.
    pub fn centre_vertex(&self, feature: usize) -> usize {
        self.centres[feature]
    }

    /// The planted feature a point belongs to, if it lies within `radius` of one's centre.
    pub fn feature_at(&self, p: Vec3, radius: f32) -> Option<usize> {
        self.features
            .iter()
            .position(|f| f.centre.distance(p.truncate()) <= radius)
    }
}

/// The features bucketed in square cells of [`FeatureGrid::CELL`] feature radii over the
/// plane, so that a vertex's height sums only the features whose support (1.2 radii) can
/// reach it, not all of them: at 5M vertices and 120 features the sum over every feature was
/// most of the fixture's 36 s.
struct FeatureGrid {
    cells: usize,
    buckets: Vec<Vec<usize>>,
}

impl FeatureGrid {
    /// Side of a cell, in feature radii: more than a shape's support, with slack for the
    /// rounding of the rotation (a shape is zero beyond 1.2 radii of its own frame).
    const CELL: f32 = 1.25;

    fn new(features: &[Feature], side: f32) -> Self {
        let cells = ((side / (Self::CELL * FEATURE_RADIUS)).ceil() as usize).max(1);
        let mut buckets = vec![Vec::new(); cells * cells];
        for (k, f) in features.iter().enumerate() {
            let (i, j) = Self::cell_of(f.centre, cells);
            buckets[j * cells + i].push(k);
        }
        Self { cells, buckets }
    }

    fn cell_of(p: Vec2, cells: usize) -> (usize, usize) {
        let q = (p / (Self::CELL * FEATURE_RADIUS)).max(Vec2::ZERO);
        ((q.x as usize).min(cells - 1), (q.y as usize).min(cells - 1))
    }

    /// The features in the 3 x 3 cells around `p`, in increasing index, into `out`.
    fn near(&self, p: Vec2, out: &mut Vec<usize>) {
        let (i, j) = Self::cell_of(p, self.cells);
        out.clear();
        for y in j.saturating_sub(1)..=(j + 1).min(self.cells - 1) {
            for x in i.saturating_sub(1)..=(i + 1).min(self.cells - 1) {
                out.extend_from_slice(&self.buckets[y * self.cells + x]);
            }
        }
        out.sort_unstable();
    }
}

/// Removes the triangles whose centroid falls in random discs of a quarter feature radius
/// until `share` of the plane's area is gone (the discs may overlap features, the query's
/// included: that is the case being tested). Only interior triangles are removed, so the
/// plane's border stays whole for the box walls.
fn punch_holes(rng: &mut Rng, positions: &[Vec3], triangles: &mut Vec<[u32; 3]>, side: f32, share: f32) {
    let radius = 0.25 * FEATURE_RADIUS;
    let hole_area = std::f32::consts::PI * radius * radius;
    let count = (share * side * side / hole_area).ceil() as usize;
    let holes: Vec<Vec2> = (0..count)
        .map(|_| Vec2::new(rng.range(radius, side - radius), rng.range(radius, side - radius)))
        .collect();
    let cell = 2.0 * radius;
    let cells = (side / cell).ceil() as usize + 1;
    let mut buckets = vec![Vec::new(); cells * cells];
    for (k, h) in holes.iter().enumerate() {
        let (i, j) = ((h.x / cell) as usize, (h.y / cell) as usize);
        buckets[j.min(cells - 1) * cells + i.min(cells - 1)].push(k);
    }
    let in_hole = |p: Vec2| {
        let (i, j) = ((p.x / cell) as i64, (p.y / cell) as i64);
        (j - 1..=j + 1).any(|y| {
            (i - 1..=i + 1).any(|x| {
                (0..cells as i64).contains(&x)
                    && (0..cells as i64).contains(&y)
                    && buckets[y as usize * cells + x as usize]
                        .iter()
                        .any(|&k| holes[k].distance_squared(p) <= radius * radius)
            })
        })
    };
    triangles.retain(|t| {
        let c = t.iter().map(|&i| positions[i as usize].truncate()).sum::<Vec2>() / 3.0;
        !in_hole(c)
    });
}

/// Closes the plane into a box `depth` deep: four walls fanned from the plane's border (which
/// is straight and unjittered) to the bottom corners, and the bottom, all facing outwards.
fn add_box(positions: &mut Vec<Vec3>, triangles: &mut Vec<[u32; 3]>, n: usize, side: f32, depth: f32) {
    let base = positions.len() as u32;
    for (x, y) in [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)] {
        positions.push(Vec3::new(x, y, -depth));
    }
    let corner = |k: u32| base + k % 4;
    let idx = |i: usize, j: usize| (j * n + i) as u32;
    // The border walked counter-clockwise seen from +z, one run per side, with the bottom
    // corner under each run's start.
    let runs: [Vec<u32>; 4] = [
        (0..n).map(|i| idx(i, 0)).collect(),
        (0..n).map(|j| idx(n - 1, j)).collect(),
        (0..n).rev().map(|i| idx(i, n - 1)).collect(),
        (0..n).rev().map(|j| idx(0, j)).collect(),
    ];
    for (k, run) in runs.iter().enumerate() {
        let (start, end) = (corner(k as u32), corner(k as u32 + 1));
        for w in run.windows(2) {
            triangles.push([w[0], start, w[1]]);
        }
        triangles.push([run[n - 1], start, end]);
    }
    triangles.push([base, base + 3, base + 2]);
    triangles.push([base, base + 2, base + 1]);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertex's height sums only the features near it ([`FeatureGrid`]); it must equal the
    /// sum over every feature, packed as closely as the retrieval family packs them.
    #[test]
    fn heights_from_the_features_near_a_vertex_equal_the_sum_over_every_feature() {
        for layout in [
            Layout::plain(3, 12, 12, 20_000),
            Layout {
                spacing: 2.6,
                ..Layout::plain(5, 20, 20, 30_000)
            },
        ] {
            let f = Fixture::from_layout(&layout);
            let mut lifted = 0;
            for p in f.mesh.positions() {
                let all = f
                    .features
                    .iter()
                    .map(|g| {
                        g.shape
                            .height(Vec2::from_angle(-g.angle).rotate(p.truncate() - g.centre))
                    })
                    .fold(0.0f32, |a, b| a + b);
                assert_eq!(p.z, all, "at {p}");
                lifted += usize::from(all != 0.0);
            }
            assert!(
                lifted * 10 > f.mesh.vertex_count(),
                "the features lift {lifted} vertices"
            );
        }
    }
}
