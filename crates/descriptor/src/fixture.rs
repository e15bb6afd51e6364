//! The planted fixture: copies of one shape at random rotations among distractor shapes, on
//! an irregular triangulation of a plane, with every copy's centre and rotation known. Tests
//! measure retrieval (R-precision) and alignment (alpha) on it; benchmarks scale it to any
//! vertex count. Deterministic for a seed.

use glam::{Vec2, Vec3};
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

impl Fixture {
    /// Generates a fixture: `keys` copies of [`Shape::Key`] and `distractors` of the other
    /// shapes (in turn), at random rotations and non-overlapping positions, on a plane of
    /// about `vertices` vertices with jittered, irregular triangles.
    pub fn generate(seed: u64, keys: usize, distractors: usize, vertices: usize) -> Self {
        let mut rng = Rng::new(seed);
        let count = keys + distractors;
        // A square big enough for the features with room between them.
        let side = (count as f32 * 20.0 * FEATURE_RADIUS * FEATURE_RADIUS).sqrt().max(6.0);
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
        let mut attempts = 0;
        while features.len() < count {
            attempts += 1;
            assert!(attempts < 100_000, "could not place {count} features");
            let v = (rng.next_u64() % plane.len() as u64) as usize;
            let c = plane[v];
            if c.min_element() < 1.5 || c.max_element() > side - 1.5 {
                continue;
            }
            if features.iter().any(|f| f.centre.distance(c) < 3.0 * FEATURE_RADIUS) {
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
        let height = |p: Vec2| {
            features
                .iter()
                .map(|f| {
                    let local = Vec2::from_angle(-f.angle).rotate(p - f.centre);
                    f.shape.height(local)
                })
                .sum::<f32>()
        };
        let positions: Vec<Vec3> = plane.iter().map(|&p| Vec3::new(p.x, p.y, height(p))).collect();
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
