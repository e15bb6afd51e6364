//! The retrieval benchmark: a generated family of planted fixtures (feature radius 0.3 to 2
//! times the paper's eps, noise, holes, coarse sampling, distractors that include the copies'
//! negatives) and the scores of a query on them, with the definitions the project reports:
//!
//! - **field R-precision**: each planted feature scores the least per-vertex distance within
//!   0.3 feature radii of its centre; the features are ranked by score (the query's own left
//!   out); the share of true copies among the first (copies - 1);
//! - **match precision**: the share of reported matches within 0.5 feature radii of a copy's
//!   centre other than the query's;
//! - **recall**: the share of those copies with a match within 0.5 radii.
//!
//! For real parts (CAD exports, where each shape is its own unwelded patch) the copies are the
//! connected components congruent to the query's ([`congruent_components`]).
//!
//! `sample bench --retrieval` prints the table for the full-size family and the real parts;
//! the tests run the family at a smaller size.

use glam::Vec3;
use sample_mesh::Mesh;

use crate::bvh::TriangleBvh;
use crate::fixture::{FEATURE_RADIUS, Fixture, Layout, Shape};
use crate::scales::{LADDER, Level, Sampling, View};
use crate::zernike::Moments;
use crate::{AutoResult, DescriptorError, Overrides, run_auto_query};

/// The paper's eps as a fraction of the diagonal.
pub const PAPER_EPS: f32 = 0.025;

/// One generated case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case {
    /// A short name for the table.
    pub name: &'static str,
    /// The feature's radius in units of the paper's eps (2.5% of the diagonal).
    pub feature: f32,
    /// Noise along the normal, as a share of the feature's height.
    pub noise: f32,
    /// Share of the surface punched with holes.
    pub holes: f32,
    /// Vertices per feature disc (pi r²).
    pub per_feature: f32,
    /// The fixture's seed.
    pub seed: u64,
}

/// The generated family; `per_feature` is the sampling of the cases that are not coarse
/// (the coarse ones have about 100 vertices per feature whatever the size).
pub fn family(per_feature: f32) -> Vec<Case> {
    let case = |name, feature, noise, holes, per_feature, seed| Case {
        name,
        feature,
        noise,
        holes,
        per_feature,
        seed,
    };
    vec![
        case("r0.3", 0.3, 0.0, 0.0, per_feature, 101),
        case("r0.5", 0.5, 0.0, 0.0, per_feature, 102),
        case("r1.0", 1.0, 0.0, 0.0, per_feature, 103),
        case("r2.0", 2.0, 0.0, 0.0, per_feature, 104),
        case("r0.5 noise10", 0.5, 0.10, 0.0, per_feature, 105),
        case("r1.0 noise10", 1.0, 0.10, 0.0, per_feature, 106),
        case("r1.5 noise10", 1.5, 0.10, 0.0, per_feature, 107),
        case("r1.0 holes15", 1.0, 0.0, 0.15, per_feature, 108),
        case("r1.0 coarse", 1.0, 0.0, 0.0, 100.0, 109),
        case("r0.7 all", 0.7, 0.05, 0.15, 100.0, 110),
    ]
}

impl Case {
    /// The fixture's layout: features of radius 1 on a plane, and a box under it as deep as
    /// it takes for the bounding box's diagonal to make the feature `feature` paper-eps wide.
    pub fn layout(&self) -> Layout {
        let diagonal = FEATURE_RADIUS / (PAPER_EPS * self.feature);
        let side = (0.97 * diagonal / std::f32::consts::SQRT_2).min(20.0);
        let (keys, distractors) = if side >= 19.9 { (8, 12) } else { (6, 6) };
        let depth = (diagonal * diagonal - 2.0 * side * side).max(0.0).sqrt();
        let area = std::f32::consts::PI * FEATURE_RADIUS * FEATURE_RADIUS;
        Layout {
            seed: self.seed,
            keys,
            distractors,
            vertices: (self.per_feature * side * side / area) as usize,
            side: Some(side),
            spacing: 2.6,
            depth,
            noise: self.noise,
            holes: self.holes,
        }
    }
}

/// Retrieval scores of one query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scores {
    /// Field R-precision (see the module's definitions).
    pub field_r_precision: f32,
    /// Match precision.
    pub precision: f32,
    /// Match recall.
    pub recall: f32,
    /// How many matches were reported.
    pub matches: usize,
    /// How many copies there are besides the query.
    pub copies: usize,
}

/// The feature space of a mesh: its BVH and, per level, the frames and region descriptors.
pub struct FeatureSpace {
    /// The triangle BVH.
    pub bvh: TriangleBvh,
    /// The levels.
    pub levels: Vec<Level>,
    /// Each level's region descriptors, one per vertex.
    pub descriptors: Vec<Vec<Moments>>,
}

/// How a [`FeatureSpace`] is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// eps in mesh units for the single-scale path; `None`: the automatic ladder.
    pub eps: Option<f32>,
    /// Which vertices cast heightmaps.
    pub sampling: Sampling,
    /// Keep the sign of the m = 0 moments.
    pub signed_m0: bool,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            eps: None,
            sampling: Sampling::Thinned,
            signed_m0: true,
        }
    }
}

impl FeatureSpace {
    /// Every stage for every level, at resolution 16.
    pub fn build(mesh: &Mesh, config: &Config) -> Result<Self, DescriptorError> {
        let adjacency = mesh.vertex_faces();
        let bvh = TriangleBvh::build(mesh);
        let ladder: Vec<f32> = match config.eps {
            Some(e) => vec![e],
            None => LADDER.iter().map(|f| f * mesh.diagonal()).collect(),
        };
        let mut levels = Vec::new();
        let mut descriptors = Vec::new();
        for eps in ladder {
            let level = Level::new(mesh, &adjacency, eps, config.sampling)?;
            let moments = level.moments(mesh, &bvh, 16, config.signed_m0, &mut |_| true)?;
            descriptors.push(level.blur(mesh, &moments, &mut |_| true)?);
            levels.push(level);
        }
        Ok(Self {
            bvh,
            levels,
            descriptors,
        })
    }

    /// The levels as a query sees them.
    pub fn views(&self) -> Vec<View<'_>> {
        self.levels
            .iter()
            .zip(&self.descriptors)
            .map(|(l, d)| l.view(d))
            .collect()
    }

    /// An automatic query (nothing overridden), alpha at 1 degree.
    pub fn query(&self, mesh: &Mesh, vertex: usize) -> Result<AutoResult, DescriptorError> {
        run_auto_query(
            mesh,
            &self.bvh,
            &self.views(),
            16,
            vertex,
            &Overrides::default(),
            1f32.to_radians(),
        )
    }
}

/// The first key whose centre vertex has faces (holes may have taken the others'), the query.
pub fn query_feature(fixture: &Fixture) -> Option<usize> {
    let adjacency = fixture.mesh.vertex_faces();
    (0..fixture.features.len())
        .find(|&i| fixture.features[i].shape == Shape::Key && !adjacency.faces(fixture.centres[i]).is_empty())
}

/// Scores a query at feature `query` of a planted fixture, from its distance field and the
/// positions of its matches.
pub fn score_planted(fixture: &Fixture, query: usize, distances: &[f32], matches: &[Vec3]) -> Scores {
    let features = &fixture.features;
    let mut best = vec![f32::INFINITY; features.len()];
    for (v, p) in fixture.mesh.positions().iter().enumerate() {
        if let Some(f) = fixture.feature_at(*p, 0.3 * FEATURE_RADIUS)
            && distances[v] < best[f]
        {
            best[f] = distances[v];
        }
    }
    let is_copy = |f: usize| f != query && features[f].shape == Shape::Key;
    let copies = (0..features.len()).filter(|&f| is_copy(f)).count();
    let mut ranked: Vec<usize> = (0..features.len()).filter(|&f| f != query).collect();
    ranked.sort_by(|&a, &b| best[a].total_cmp(&best[b]).then(a.cmp(&b)));
    let top = ranked.iter().take(copies).filter(|&&f| is_copy(f)).count();
    let near_copy = |p: Vec3| fixture.feature_at(p, 0.5 * FEATURE_RADIUS).filter(|&f| is_copy(f));
    let good = matches.iter().filter(|&&p| near_copy(p).is_some()).count();
    let mut found: Vec<usize> = matches.iter().filter_map(|&p| near_copy(p)).collect();
    found.sort_unstable();
    found.dedup();
    Scores {
        field_r_precision: ratio(top, copies),
        precision: ratio(good, matches.len()),
        recall: ratio(found.len(), copies),
        matches: matches.len(),
        copies,
    }
}

/// How the groups of `repeats` found a planted fixture's keys.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupScores {
    /// Groups found.
    pub groups: usize,
    /// Members of the group holding the most keys.
    pub members: usize,
    /// The share of that group's members on a key (within its radius of the key's centre: a
    /// group's members lie at the spot of its seed, anywhere on the feature).
    pub precision: f32,
    /// The share of the keys with a member of that group on them.
    pub recall: f32,
    /// Whether some group has members on both keys and dents (the keys' negatives).
    pub mixed: bool,
}

/// Scores the groups found on a planted fixture (see [`GroupScores`]).
pub fn score_groups(fixture: &Fixture, groups: &[crate::repeats::Group]) -> GroupScores {
    let positions = fixture.mesh.positions();
    let on = |p: Vec3| {
        (0..fixture.features.len())
            .find(|&f| positions[fixture.centres[f]].distance(p) <= FEATURE_RADIUS)
            .map(|f| (f, fixture.features[f].shape))
    };
    let keys = fixture.features.iter().filter(|f| f.shape == Shape::Key).count();
    let mut best: Option<(usize, usize)> = None; // (keys found, group)
    let mut mixed = false;
    for (g, group) in groups.iter().enumerate() {
        let labels: Vec<Option<(usize, Shape)>> = group.members.iter().map(|m| on(m.position)).collect();
        let mut found: Vec<usize> = labels
            .iter()
            .flatten()
            .filter(|l| l.1 == Shape::Key)
            .map(|l| l.0)
            .collect();
        found.sort_unstable();
        found.dedup();
        mixed |= !found.is_empty() && labels.iter().flatten().any(|l| l.1 == Shape::Dent);
        if best.is_none_or(|(n, _)| found.len() > n) {
            best = Some((found.len(), g));
        }
    }
    let Some((found, g)) = best else {
        return GroupScores {
            groups: 0,
            members: 0,
            precision: 0.0,
            recall: 0.0,
            mixed,
        };
    };
    let members = &groups[g].members;
    let on_key = members
        .iter()
        .filter(|m| on(m.position).is_some_and(|l| l.1 == Shape::Key))
        .count();
    GroupScores {
        groups: groups.len(),
        members: members.len(),
        precision: ratio(on_key, members.len()),
        recall: ratio(found, keys),
        mixed,
    }
}

/// `a / b`, and 1 for 0 / 0 (nothing to find and nothing found is perfect).
fn ratio(a: usize, b: usize) -> f32 {
    if b == 0 { 1.0 } else { a as f32 / b as f32 }
}

/// The result of one generated case.
#[derive(Clone, Debug)]
pub struct CaseResult {
    /// The case.
    pub case: Case,
    /// Vertices of its mesh.
    pub vertices: usize,
    /// The scores.
    pub scores: Scores,
    /// eps chosen, as a multiple of the feature's radius.
    pub eps_over_feature: f32,
    /// eps chosen, as a fraction of the diagonal.
    pub eps_over_diagonal: f32,
    /// Every level the query looked at, finest first: what it would score if chosen.
    pub levels: Vec<LevelScores>,
}

/// What one level of the ladder would give a query if it were the one chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelScores {
    /// Its eps as a multiple of the feature's radius.
    pub eps_over_feature: f32,
    /// Its jump, if it has one.
    pub cut: Option<crate::query::Cut>,
    /// The scores of the matches before its jump.
    pub scores: Scores,
    /// Whether the query chose it.
    pub chosen: bool,
}

/// Builds one case, its feature space and its query, and scores it.
pub fn run_case(case: &Case, config: &Config) -> Result<CaseResult, DescriptorError> {
    let fixture = Fixture::from_layout(&case.layout());
    let mesh = &fixture.mesh;
    let space = FeatureSpace::build(mesh, config)?;
    let query = query_feature(&fixture).ok_or(DescriptorError::NoDescriptor(0))?;
    let result = space.query(mesh, fixture.centres[query])?;
    let positions: Vec<Vec3> = result.result.matches.iter().map(|m| m.position).collect();
    let centre = fixture.centres[query];
    let (choices, chosen) = crate::scales::choose(mesh.positions(), &space.views(), centre);
    let levels = choices
        .iter()
        .enumerate()
        .map(|(k, l)| {
            let count = l.cut.map_or(0, |c| c.count);
            let at: Vec<Vec3> = l.ranked[..count]
                .iter()
                .map(|&(v, _)| mesh.positions()[v as usize])
                .collect();
            LevelScores {
                eps_over_feature: l.eps / FEATURE_RADIUS,
                cut: l.cut,
                scores: score_planted(&fixture, query, &l.distances, &at),
                chosen: Some(k) == chosen,
            }
        })
        .collect();
    Ok(CaseResult {
        levels,
        case: *case,
        vertices: mesh.vertex_count(),
        scores: score_planted(&fixture, query, &result.result.distances, &positions),
        eps_over_feature: result.eps / FEATURE_RADIUS,
        eps_over_diagonal: result.eps / mesh.diagonal(),
    })
}

/// Connected components by shared vertices: a component index per vertex (vertices without
/// faces get their own), numbered in order of their lowest vertex.
pub fn components(mesh: &Mesh) -> Vec<u32> {
    let n = mesh.vertex_count();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn root(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in mesh.triangles() {
        for k in 1..3 {
            let (a, b) = (root(&mut parent, t[0]), root(&mut parent, t[k]));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut label = vec![u32::MAX; n];
    let mut next = 0;
    (0..n as u32)
        .map(|v| {
            let r = root(&mut parent, v) as usize;
            if label[r] == u32::MAX {
                label[r] = next;
                next += 1;
            }
            label[r]
        })
        .collect()
}

/// A component's shape summary: vertex and triangle counts, area, and the mean distance of
/// its vertices from their centroid, all of which rigid motions keep; with the centroid.
fn signature(mesh: &Mesh, members: &[u32], faces: &[usize]) -> (usize, usize, f32, f32, Vec3) {
    let p = mesh.positions();
    let count = members.len().max(1) as f32;
    let centroid = members.iter().map(|&v| p[v as usize]).sum::<Vec3>() / count;
    let area: f32 = faces.iter().map(|&f| mesh.face_area_normal(f).length() * 0.5).sum();
    let spread = members.iter().map(|&v| p[v as usize].distance(centroid)).sum::<f32>() / count;
    (members.len(), faces.len(), area, spread, centroid)
}

/// The ground truth of a CAD export: which connected components (unwelded patches) are
/// copies of the query vertex's, and on each the vertex at the query's spot.
pub struct PartTruth {
    /// Component of every vertex.
    labels: Vec<u32>,
    /// Per component: whether it is a copy (the query's excluded).
    copy: Vec<bool>,
    /// Per component: its vertex at the query's spot, where its vertex order is the query's.
    spot: Vec<Option<Vec3>>,
    /// Tolerance for "at the spot": a fifth of the query part's mean spread.
    tolerance: f32,
}

/// Scores of a query on a CAD export.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PartScores {
    /// Copies of the query's patch besides its own.
    pub copies: usize,
    /// Matches reported.
    pub matches: usize,
    /// Matches whose centre vertex lies on a copy (at its spot or elsewhere on it).
    pub on_copy: usize,
    /// Matches at a copy's spot.
    pub at_spot: usize,
    /// Copies with at least one match on them.
    pub copies_found: usize,
    /// Copies with a match at their spot.
    pub copies_at_spot: usize,
}

impl PartTruth {
    /// The copies of the query vertex's patch: the components whose vertex and triangle
    /// counts equal those of the query's and whose area and mean distance from their centroid
    /// agree within 0.1%. CAD exports write every instance of a shape with its vertices in
    /// the same order, so a copy's vertex at the query's spot is the one with the query's
    /// index within its patch; a copy where that vertex is not as far from its centroid as the
    /// query is from its own (another order) is not counted as a copy.
    pub fn new(mesh: &Mesh, query: usize) -> Self {
        let labels = components(mesh);
        let count = labels.iter().max().map_or(0, |&m| m as usize + 1);
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); count];
        for (v, &c) in labels.iter().enumerate() {
            members[c as usize].push(v as u32);
        }
        let mut faces: Vec<Vec<usize>> = vec![Vec::new(); count];
        for (f, t) in mesh.triangles().iter().enumerate() {
            faces[labels[t[0] as usize] as usize].push(f);
        }
        let signatures: Vec<_> = (0..count).map(|c| signature(mesh, &members[c], &faces[c])).collect();
        let q = labels[query] as usize;
        let sq = &signatures[q];
        let index = members[q]
            .iter()
            .position(|&v| v as usize == query)
            .expect("the query is in its part");
        let p = mesh.positions();
        let offset = p[query].distance(sq.4);
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-3 * a.abs().max(b.abs()).max(1e-6);
        let copy: Vec<bool> = signatures
            .iter()
            .enumerate()
            .map(|(c, s)| c != q && s.0 == sq.0 && s.1 == sq.1 && close(s.2, sq.2) && close(s.3, sq.3))
            .collect();
        let spot = (0..count)
            .map(|c| {
                let at = copy[c].then(|| p[members[c][index] as usize])?;
                close(at.distance(signatures[c].4), offset).then_some(at)
            })
            .collect();
        Self {
            labels,
            copy,
            spot,
            tolerance: 0.2 * sq.3,
        }
    }

    /// How many copies besides the query's part.
    pub fn copies(&self) -> usize {
        self.copy.iter().filter(|&&c| c).count()
    }

    /// Whether a vertex lies on a copy.
    pub fn on_copy(&self, v: u32) -> bool {
        self.copy[self.labels[v as usize] as usize]
    }

    /// Scores matches given by their centre vertices and positions: a match is at a copy's
    /// spot when it lies within the tolerance of it (copies whose vertex order differs from
    /// the query's have no known spot and count only as "on copy"); a copy is found when a
    /// match lies on it.
    pub fn score(&self, matches: &[(u32, Vec3)]) -> PartScores {
        let mut found = vec![false; self.copy.len()];
        let mut found_at = vec![false; self.copy.len()];
        let mut at = 0;
        let mut on_copy = 0;
        for &(v, p) in matches {
            let c = self.labels[v as usize] as usize;
            if self.copy[c] {
                on_copy += 1;
                found[c] = true;
            }
            if let Some(c) =
                (0..self.spot.len()).find(|&c| self.spot[c].is_some_and(|s| s.distance(p) <= self.tolerance))
            {
                at += 1;
                found_at[c] = true;
            }
        }
        PartScores {
            copies: self.copies(),
            matches: matches.len(),
            on_copy,
            at_spot: at,
            copies_found: found.iter().filter(|&&f| f).count(),
            copies_at_spot: found_at.iter().filter(|&&f| f).count(),
        }
    }
}

/// The ground truth of a two-row pin package (a DIP, a pin header): pins every `pitch` along
/// -y from y = 0, `per_row` in a row, the second row the first turned half a turn about the
/// vertical axis through `centre`. The query's spot on every other pin is the query moved by
/// the pitch, or turned with its row; with `mirrored`, also that spot mirrored across the
/// pin's centre line (along y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinRows {
    /// Pins per row.
    pub per_row: usize,
    /// Pin pitch along -y, mesh units.
    pub pitch: f32,
    /// The point (x, y) the second row is turned about.
    pub centre: glam::Vec2,
    /// The package is also its own mirror image across the rows' middle (y = `centre.y`), as
    /// KiCad's generated packages are: the pins of a row's far half are mirrored copies of
    /// the near half's, so the query's spot on a pin may be its mirror image on that pin.
    pub mirrored: bool,
}

impl PinRows {
    /// The spots of the other pins for a query point (the query's own excluded).
    pub fn spots(&self, q: Vec3) -> Vec<Vec3> {
        let turned = Vec3::new(2.0 * self.centre.x - q.x, 2.0 * self.centre.y - q.y, q.z);
        let index = |p: Vec3| (-p.y / self.pitch).round() as i64;
        let mut out = Vec::new();
        for (row, start) in [q, turned].into_iter().enumerate() {
            for k in 0..self.per_row as i64 {
                let p = start + Vec3::new(0.0, -(k - index(start)) as f32 * self.pitch, 0.0);
                if row == 0 && k == index(q) {
                    continue;
                }
                out.push(p);
            }
        }
        out
    }

    /// Scores matches by position: at a spot (or, `mirrored`, at its mirror image on the same
    /// pin) within a fifth of the pitch; on a pin when within
    /// half a pitch of a spot across the rows and on the same pin along them (its other side
    /// or end, say; the query's own pin counts as a pin, not as a copy). A pin is found when a
    /// match lies on it.
    pub fn score(&self, q: Vec3, matches: &[Vec3]) -> PartScores {
        let spots = self.spots(q);
        let mut found = vec![false; spots.len()];
        let (mut at, mut on) = (0, 0);
        let pin = |p: Vec3| (-p.y / self.pitch).round() as i64;
        let mut found_at = vec![false; spots.len()];
        // A spot mirrored across its pin's centre line (pin k is centred at y = -k pitch).
        let mirror = |s: Vec3| Vec3::new(s.x, -2.0 * pin(s) as f32 * self.pitch - s.y, s.z);
        let at_spot = |s: Vec3, m: Vec3| {
            s.distance(m) <= 0.2 * self.pitch || (self.mirrored && mirror(s).distance(m) <= 0.2 * self.pitch)
        };
        for m in matches {
            if let Some(k) = (0..spots.len()).find(|&k| at_spot(spots[k], *m)) {
                at += 1;
                found_at[k] = true;
            }
            let same_pin = |s: Vec3| pin(s) == pin(*m) && (s.x - m.x).abs() <= 0.5 * self.pitch;
            if let Some(k) = (0..spots.len()).find(|&k| same_pin(spots[k])) {
                on += 1;
                found[k] = true;
            } else if same_pin(q) {
                on += 1; // the query's own pin, on its other side
            }
        }
        PartScores {
            copies: spots.len(),
            matches: matches.len(),
            on_copy: on,
            at_spot: at,
            copies_found: found.iter().filter(|&&f| f).count(),
            copies_at_spot: found_at.iter().filter(|&&f| f).count(),
        }
    }
}

/// Where a real part's copies are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Truth {
    /// Two rows of pins (a DIP, a pin header).
    Rows(PinRows),
    /// Separate congruent patches (the BGA's balls, instanced pins).
    Patches,
}

impl Truth {
    /// Scores the matches of a query at vertex `query` of `mesh`.
    pub fn score(&self, mesh: &Mesh, query: usize, matches: &[crate::Match]) -> PartScores {
        match self {
            Truth::Rows(rows) => {
                let positions: Vec<Vec3> = matches.iter().map(|m| m.position).collect();
                rows.score(mesh.positions()[query], &positions)
            }
            Truth::Patches => {
                let found: Vec<(u32, Vec3)> = matches.iter().map(|m| (m.vertex, m.position)).collect();
                PartTruth::new(mesh, query).score(&found)
            }
        }
    }
}

/// A real part of the benchmark: its file (under the shared data folder, or the repository's
/// for `graphs/`), the point the query is picked nearest to (mesh units, so nothing is chosen
/// by looking at a result), and where its copies are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RealPart {
    /// The file.
    pub file: &'static str,
    /// The query's point.
    pub pick: Vec3,
    /// Its copies.
    pub truth: Truth,
}

impl RealPart {
    /// Where its file is: under `repo` (the repository's root) for `graphs/`, else under
    /// `data` (the shared data folder).
    pub fn path(&self, repo: &std::path::Path, data: &std::path::Path) -> std::path::PathBuf {
        if self.file.starts_with("graphs/") {
            repo.join(self.file)
        } else {
            data.join(self.file)
        }
    }
}

/// The DIP-40's pin rows (the bundled `graphs/meshes/dip40.obj` and KiCad's): 20 pins a row
/// at pitch 1 along -y, the second row turned about (3, -9.5), mirror-symmetric.
pub const DIP40_ROWS: PinRows = PinRows {
    per_row: 20,
    pitch: 1.0,
    centre: glam::Vec2::new(3.0, -9.5),
    mirrored: true,
};

/// The real parts with exact counts: the bundled DIP-40 (on a pin's side), KiCad's DIP-40 (a
/// pin's lower end), the 2 x 20 pin header (a pin's top), the BGA (a ball's pole) and
/// trimesh's six instanced pins (a pin's lower end).
pub fn real_parts() -> Vec<RealPart> {
    let rows = |x: f32| {
        Truth::Rows(PinRows {
            centre: glam::Vec2::new(x, -9.5),
            ..DIP40_ROWS
        })
    };
    let part = |file, pick: [f32; 3], truth| RealPart {
        file,
        pick: Vec3::from(pick),
        truth,
    };
    vec![
        part("graphs/meshes/dip40.obj", [-0.05, -2.3, 0.0], rows(3.0)),
        part("repeated/kicad_DIP-40_W15.24mm.obj", [0.0, -5.0, -1.3], rows(3.0)),
        part(
            "repeated/kicad_PinHeader_2x20_P2.54mm_Vertical.obj",
            [0.0, -3.0, 3.4],
            rows(0.5),
        ),
        part(
            "repeated/kicad_BGA-256_17.0x17.0mm_Layout16x16_P1.0mm_Ball0.5mm_Pad0.4mm_NSMD.obj",
            [-3.0, -3.0, 0.0],
            Truth::Patches,
        ),
        part("repeated/trimesh_pins.glb", [118.75, 103.94, 190.17], Truth::Patches),
    ]
}

/// The vertex nearest a point (ties: the lower index).
pub fn nearest_vertex(mesh: &Mesh, p: Vec3) -> Option<usize> {
    (0..mesh.vertex_count()).min_by(|&a, &b| {
        let (pa, pb) = (mesh.positions()[a], mesh.positions()[b]);
        pa.distance_squared(p)
            .total_cmp(&pb.distance_squared(p))
            .then(a.cmp(&b))
    })
}
