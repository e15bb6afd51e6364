//! Propagation against what it must do: patches are refused with the right reason, mean value
//! coordinates reproduce a similarity of a planar disc (linear precision) without flips, the
//! alpha convention round-trips, and on the planted fixture the exemplar's shape carried onto
//! each match lands on that match's own shape (and does not when alpha is wrong).

use glam::{Vec2, Vec3};
use sample_descriptor::fixture::Fixture;
use sample_descriptor::frames::compute_frames;
use sample_mesh::Mesh;

use crate::mvc::mean_value_uvs;
use crate::patch::{PatchError, disc_patch, patch};
use crate::transfer::{Frame, PlaneLocator, Source, Target, assign, interpolate};

/// A planar disc: rings of vertices around a centre, `rings` deep, `6 k` vertices on ring k.
fn planar_disc(rings: usize) -> Mesh {
    let mut positions = vec![Vec3::ZERO];
    let mut ring_start = vec![0usize];
    for k in 1..=rings {
        ring_start.push(positions.len());
        let n = 6 * k;
        for i in 0..n {
            let t = std::f32::consts::TAU * i as f32 / n as f32 + 0.1 * k as f32;
            positions.push(Vec3::new(t.cos(), t.sin(), 0.0) * k as f32 / rings as f32);
        }
    }
    // Triangulate between consecutive rings by walking both by angle.
    let mut triangles = Vec::new();
    let angle = |p: Vec3| p.y.atan2(p.x).rem_euclid(std::f32::consts::TAU);
    for k in 1..=rings {
        let inner: Vec<u32> = if k == 1 {
            vec![0]
        } else {
            (ring_start[k - 1]..ring_start[k]).map(|i| i as u32).collect()
        };
        let outer: Vec<u32> = (ring_start[k]..ring_start[k] + 6 * k).map(|i| i as u32).collect();
        if inner.len() == 1 {
            for i in 0..outer.len() {
                triangles.push([0, outer[i], outer[(i + 1) % outer.len()]]);
            }
            continue;
        }
        let sort = |ring: &[u32]| {
            let mut r = ring.to_vec();
            r.sort_by(|&a, &b| angle(positions[a as usize]).total_cmp(&angle(positions[b as usize])));
            r
        };
        let (inner, outer) = (sort(&inner), sort(&outer));
        let (mut i, mut o) = (0usize, 0usize);
        while i < inner.len() || o < outer.len() {
            let (ci, co) = (inner[i % inner.len()], outer[o % outer.len()]);
            let (ni, no) = (inner[(i + 1) % inner.len()], outer[(o + 1) % outer.len()]);
            let ai = if i < inner.len() {
                angle(positions[ni as usize])
                    + if i + 1 == inner.len() {
                        std::f32::consts::TAU
                    } else {
                        0.0
                    }
            } else {
                f32::INFINITY
            };
            let ao = if o < outer.len() {
                angle(positions[no as usize])
                    + if o + 1 == outer.len() {
                        std::f32::consts::TAU
                    } else {
                        0.0
                    }
            } else {
                f32::INFINITY
            };
            if ao <= ai {
                triangles.push([ci, co, no]);
                o += 1;
            } else {
                triangles.push([ci, co, ni]);
                i += 1;
            }
        }
    }
    // Orient every triangle counter-clockwise seen from +z.
    for t in &mut triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        if (b - a).cross(c - a).z < 0.0 {
            t.swap(1, 2);
        }
    }
    Mesh::new(positions, triangles).unwrap()
}

/// `planar_disc(6)` without the faces around a vertex of ring 3: a hole 0.5 from the centre.
fn holed_disc(mesh: &Mesh) -> Mesh {
    let hole_vertex = 1 + 6 + 12 + 4;
    let tris: Vec<[u32; 3]> = mesh
        .triangles()
        .iter()
        .copied()
        .filter(|t| !t.contains(&(hole_vertex as u32)))
        .collect();
    Mesh::new(mesh.positions().to_vec(), tris).unwrap()
}

#[test]
fn a_disc_patch_passes_and_holes_fins_and_closed_patches_are_named() {
    let mesh = planar_disc(6);
    let adj = mesh.vertex_faces();
    let p = patch(&mesh, &adj, 0, 2.0).unwrap();
    assert_eq!(p.vertices.len(), mesh.vertex_count());
    assert_eq!(p.check_disc().unwrap().len(), 36);
    // A smaller radius: fewer rings, still a disc.
    let small = patch(&mesh, &adj, 0, 0.34).unwrap();
    assert!(small.vertices.len() < mesh.vertex_count());
    small.check_disc().unwrap();
    // Smaller than the triangles: the message gives the edge length to reach.
    match patch(&mesh, &adj, 0, 0.01) {
        Err(e @ PatchError::Coarse { vertex: 0, reach, .. }) => {
            assert!(reach > 0.01, "{e}");
            assert!(
                patch(&mesh, &adj, 0, reach * 1.001).is_ok(),
                "{e}: at that radius there is a patch"
            );
            assert!(e.to_string().contains("`subdivide`"), "{e}");
            // A disc, as an exemplar needs, is cut at that reach instead: below it there is
            // no patch at all.
            let d = disc_patch(&mesh, &adj, 0, 0.01).unwrap();
            assert_eq!(d.radius, reach);
            assert!(d.patch.vertices.contains(&0) && !d.patch.triangles.is_empty(), "{d:?}");
        }
        other => panic!("{other:?}"),
    }

    // A hole: drop the triangles around a vertex of ring 3.
    let holed = holed_disc(&mesh);
    let p = patch(&holed, &holed.vertex_faces(), 0, 2.0).unwrap();
    assert_eq!(p.check_disc(), Err(PatchError::Holes(2)));

    // A fin: a third triangle on an interior edge.
    let mut positions = mesh.positions().to_vec();
    positions.push(Vec3::new(0.05, 0.05, 0.5));
    let mut tris = mesh.triangles().to_vec();
    let t0 = tris[0];
    tris.push([t0[0], t0[1], positions.len() as u32 - 1]);
    let finned = Mesh::new(positions, tris).unwrap();
    let p = patch(&finned, &finned.vertex_faces(), 0, 2.0).unwrap();
    assert_eq!(
        p.check_disc().map(|b| b.len()),
        Ok(36),
        "the fin is not entered through the edge it stands on"
    );
    assert!(!p.vertices.contains(&(finned.vertex_count() as u32 - 1)));
    // Every face twice (a scan's duplicate faces, one of each pair wound the other way).
    let mut doubled = mesh.triangles().to_vec();
    doubled.extend(mesh.triangles().iter().map(|t| [t[0], t[2], t[1]]));
    let doubled = Mesh::new(mesh.positions().to_vec(), doubled).unwrap();
    let p = patch(&doubled, &doubled.vertex_faces(), 0, 2.0).unwrap();
    assert_eq!(p.triangles.len(), mesh.triangle_count());
    assert_eq!(p.check_disc().map(|b| b.len()), Ok(36));
    // A fin that is also joined to the surface around its far side cannot be stepped around:
    // the message says what to do.
    let err = PatchError::NonManifoldEdge(1, 2).to_string();
    assert!(err.contains("`clean` node"), "{err}");

    // A closed surface swallowed whole: a tetrahedron.
    let tet = Mesh::new(
        vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z],
        vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
    )
    .unwrap();
    let p = patch(&tet, &tet.vertex_faces(), 0, 10.0).unwrap();
    assert_eq!(p.check_disc(), Err(PatchError::Closed));
    let err = PatchError::Holes(2).to_string();
    assert!(err.contains("hole"), "{err}");
}

#[test]
fn mean_value_coordinates_reproduce_a_similarity_of_a_planar_disc() {
    // The outer ring is a regular polygon: chord-length placement is a similarity of it, and
    // mean value coordinates reproduce affine maps, so every vertex maps by that similarity.
    let mesh = planar_disc(5);
    let adj = mesh.vertex_faces();
    let p = patch(&mesh, &adj, 0, 2.0).unwrap();
    let boundary = p.check_disc().unwrap();
    let positions: Vec<Vec3> = p.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
    let uv = mean_value_uvs(&positions, &p, &boundary, Vec3::X).unwrap();
    // The similarity from two boundary vertices.
    let (a, b) = (boundary[0] as usize, boundary[1] as usize);
    let (pa, pb) = (positions[a].truncate(), positions[b].truncate());
    let (ua, ub) = (uv[a], uv[b]);
    // z -> s z + t in complex numbers.
    let cdiv = |x: Vec2, y: Vec2| Vec2::new(x.x * y.x + x.y * y.y, x.y * y.x - x.x * y.y) / y.length_squared();
    let cmul = |x: Vec2, y: Vec2| Vec2::new(x.x * y.x - x.y * y.y, x.x * y.y + x.y * y.x);
    let s = cdiv(ub - ua, pb - pa);
    let t = ua - cmul(s, pa);
    let worst = positions
        .iter()
        .zip(&uv)
        .map(|(p, u)| (cmul(s, p.truncate()) + t).distance(*u))
        .fold(0f32, f32::max);
    assert!(worst < 2e-4, "largest deviation from the similarity: {worst}");
    // No flipped triangle, all inside the unit disc.
    for tri in &p.triangles {
        let [a, b, c] = tri.map(|v| uv[v as usize]);
        assert!((b - a).perp_dot(c - a) > 0.0, "flipped triangle {tri:?}");
    }
    assert!(uv.iter().all(|u| u.length() <= 1.0 + 1e-5));
}

fn frame(origin: Vec3, angle: f32) -> Frame {
    let (s, c) = angle.sin_cos();
    Frame {
        origin,
        tangent: Vec3::new(c, s, 0.0),
        bitangent: Vec3::new(-s, c, 0.0),
        normal: Vec3::Z,
    }
}

#[test]
fn the_alpha_convention_round_trips_points_and_vectors() {
    for (angle, mirrored) in [(0.3f32, false), (2.5, true), (-1.0, false), (4.0, true)] {
        let t = Target {
            centre: 0,
            frame: frame(Vec3::new(5.0, 1.0, 0.0), 0.7),
            angle,
            mirrored,
        };
        let x = Vec2::new(0.3, -0.2);
        // The target point for exemplar point x is R(angle) M x.
        let mx = if mirrored { Vec2::new(x.x, -x.y) } else { x };
        let p = Vec2::from_angle(angle).rotate(mx);
        assert!(t.to_exemplar_plane(p).distance(x) < 1e-6);
        // A local vector carried over is R M applied to its plane part, along the frame.
        let l = Vec3::new(0.3, -0.2, 0.7);
        let w = t.carry_vector(l);
        let back = t.frame.vector_to_local(w);
        assert!((Vec2::new(back.x, back.y) - p).length() < 1e-6);
        assert!((back.z - 0.7).abs() < 1e-6);
    }
}

#[test]
fn the_exemplars_shape_carried_onto_each_planted_copy_lands_on_its_own_shape() {
    let fixture = Fixture::generate(11, 6, 0, 30_000);
    let mesh = &fixture.mesh;
    let adj = mesh.vertex_faces();
    let frames = compute_frames(mesh, &adj);
    let radius = 0.9;
    let e = fixture.centre_vertex(0);
    let ex_frame = |v: usize| Frame {
        origin: mesh.positions()[v],
        tangent: frames.tangent[v],
        bitangent: frames.bitangent[v],
        normal: frames.normal[v],
    };
    let exemplar = ex_frame(e);
    let p = patch(mesh, &adj, e as u32, radius).unwrap();
    let positions: Vec<Vec3> = p.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
    let locator = PlaneLocator::new(&exemplar, &positions, &p);
    // The field: each exemplar vertex's height in its own frame.
    let heights: Vec<f32> = positions.iter().map(|&x| exemplar.to_local(x).z).collect();
    // Targets at the other copies, with alpha from the planted rotations: the copy's surface
    // at R(alpha) x (in its frame) is the exemplar's at x (in the exemplar's frame).
    let mut errors = Vec::new();
    for offset in [0.0f32, std::f32::consts::FRAC_PI_2] {
        let targets: Vec<Target> = (1..fixture.features.len())
            .map(|k| {
                let c = fixture.centre_vertex(k);
                let f = ex_frame(c);
                // Both frames' tangents are principal directions: the planted angles tell the
                // world rotation, the tangents the frame rotation.
                let world = fixture.features[k].angle - fixture.features[0].angle;
                let tangent_turn = |fr: &Frame| fr.tangent.y.atan2(fr.tangent.x);
                let alpha = world + tangent_turn(&exemplar) - tangent_turn(&f);
                Target {
                    centre: c as u32,
                    frame: f,
                    angle: alpha + offset,
                    mirrored: false,
                }
            })
            .collect();
        let assigned = assign(mesh, &adj, &locator, &targets, radius * 0.8);
        assert!(!assigned.is_empty());
        let mut total = 0f32;
        let mut nearest = 0;
        for a in &assigned {
            let t = &targets[a.target as usize];
            let own = t.frame.to_local(mesh.positions()[a.vertex as usize]).z;
            let carried = interpolate(&heights, 1, &a.source)[0];
            total += (own - carried).abs();
            nearest += usize::from(matches!(a.source, Source::Nearest(_)));
        }
        let mean = total / assigned.len() as f32;
        errors.push(mean);
        if offset == 0.0 {
            assert!(
                nearest * 20 < assigned.len(),
                "{nearest} of {} by nearest vertex",
                assigned.len()
            );
        }
    }
    println!(
        "mean height error: planted alpha {}, a quarter turn off {}",
        errors[0], errors[1]
    );
    // The right alpha: the carried heights match (key height 0.35); a quarter turn off: not.
    assert!(
        errors[0] < 0.01,
        "mean height error with the planted alpha: {}",
        errors[0]
    );
    assert!(errors[1] > 5.0 * errors[0], "a wrong alpha should not fit: {errors:?}");
}

/// The fixture with its feature space and a query from key 0, as the pipeline computes them.
struct Pipeline {
    fixture: Fixture,
    frames: sample_descriptor::frames::Frames,
    matches: Vec<sample_descriptor::Match>,
}

fn pipeline(keys: usize, vertices: usize) -> Pipeline {
    use sample_descriptor::bvh::TriangleBvh;
    use sample_descriptor::query::Selection;
    use sample_descriptor::{DescriptorParams, QueryParams, Radius, blur, moments, run_query};
    let fixture = Fixture::generate(13, keys, keys, vertices);
    let mesh = &fixture.mesh;
    let frames = compute_frames(mesh, &mesh.vertex_faces());
    let bvh = TriangleBvh::build(mesh);
    let eps = 1.0;
    let params = DescriptorParams {
        radius: Radius::Absolute(eps),
        ..DescriptorParams::default()
    };
    let m = moments(mesh, &frames, &bvh, &params).unwrap();
    let d = blur::region_blur(mesh.positions(), &m.values, &m.valid, eps);
    let q = QueryParams {
        vertex: fixture.centre_vertex(0),
        selection: Selection {
            threshold: None,
            k: Some(keys - 1),
            separation: 2.0 * eps,
        },
        angle_step: 1f32.to_radians(),
    };
    let matches = run_query(mesh, &frames, &bvh, &d, eps, 16, &q).unwrap().matches;
    Pipeline {
        fixture,
        frames,
        matches,
    }
}

impl Pipeline {
    fn frame(&self, v: usize) -> Frame {
        Frame {
            origin: self.fixture.mesh.positions()[v],
            tangent: self.frames.tangent[v],
            bitangent: self.frames.bitangent[v],
            normal: self.frames.normal[v],
        }
    }

    fn targets(&self) -> Vec<Target> {
        self.matches
            .iter()
            .map(|m| Target {
                centre: m.vertex,
                frame: self.frame(m.vertex as usize),
                angle: m.angle,
                mirrored: m.mirrored,
            })
            .collect()
    }

    /// The planted feature whose centre vertex a match is.
    fn feature_of(&self, vertex: u32) -> usize {
        let p = self.fixture.mesh.positions()[vertex as usize];
        self.fixture
            .feature_at(p, 0.3)
            .expect("a match lies on a planted feature")
    }
}

#[test]
fn propagated_uvs_agree_with_the_exemplars_at_the_true_positions_on_each_copy() {
    let pipe = pipeline(8, 40_000);
    let mesh = &pipe.fixture.mesh;
    let adj = mesh.vertex_faces();
    let e = pipe.fixture.centre_vertex(0);
    let exemplar = pipe.frame(e);
    let radius = 1.0;
    let p = patch(mesh, &adj, e as u32, radius).unwrap();
    let boundary = p.check_disc().unwrap();
    let positions: Vec<Vec3> = p.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
    let uv = mean_value_uvs(&positions, &p, &boundary, exemplar.tangent).unwrap();
    let uv_flat: Vec<f32> = uv.iter().flat_map(|u| u.to_array()).collect();
    let locator = PlaneLocator::new(&exemplar, &positions, &p);
    let targets = pipe.targets();
    assert_eq!(targets.len(), 7);
    let assigned = assign(mesh, &adj, &locator, &targets, radius);
    let f0 = pipe.fixture.features[0];
    // The oracle: the exemplar's UV map is linear on each projected triangle, so it moves a
    // point by at most L times the distance moved, L its steepest triangle's gain (computed
    // from the exemplar alone). A propagated UV can then differ from the true one by at most
    // L times the distance between where the match's pose carries the vertex on the exemplar
    // and where the planted rotation says it belongs (plus, for a vertex carried outside the
    // patch, the step to the nearest patch vertex whose UV it takes). Whatever exceeds that
    // is an error of the transfer itself, not of the pose.
    let plane: Vec<Vec2> = positions.iter().map(|&q| exemplar.to_local(q).truncate()).collect();
    let mut gain = 0f32;
    for t in &p.triangles {
        let [a, b, c] = t.map(|i| i as usize);
        let edges = glam::Mat2::from_cols(plane[b] - plane[a], plane[c] - plane[a]);
        if edges.determinant().abs() < 1e-9 {
            continue;
        }
        let j = glam::Mat2::from_cols(uv[b] - uv[a], uv[c] - uv[a]) * edges.inverse();
        // The spectral norm: the square root of the larger eigenvalue of J^T J.
        let m = j.transpose() * j;
        let (tr, det) = (m.x_axis.x + m.y_axis.y, m.determinant());
        gain = gain.max((0.5 * (tr + (tr * tr - 4.0 * det).max(0.0).sqrt())).sqrt());
    }
    // Per target: (largest error, sum, count).
    let mut per = vec![(0f32, 0f32, 0usize); targets.len()];
    let mut worst_excess = 0f32;
    let mut worst_pose = 0f32;
    let edge = mean_edge(mesh);
    for a in &assigned {
        let t = &targets[a.target as usize];
        let k = pipe.feature_of(t.centre);
        assert_eq!(pipe.fixture.features[k].shape, f0.shape, "a match on a distractor");
        // The true position on the exemplar: undo the copy's planted rotation about its centre.
        let fk = pipe.fixture.features[k];
        let y = mesh.positions()[a.vertex as usize].truncate() - fk.centre;
        let x = f0.centre + Vec2::from_angle(f0.angle - fk.angle).rotate(y);
        let l = exemplar.to_local(Vec3::new(x.x, x.y, 0.0));
        let truth = locator.locate(Vec2::new(l.x, l.y), 0.0);
        if !matches!(truth, Source::Triangle(..)) {
            continue; // outside the exemplar patch: no true UV to compare with
        }
        let got = Vec2::from_slice(&interpolate(&uv_flat, 2, &a.source));
        let want = Vec2::from_slice(&interpolate(&uv_flat, 2, &truth));
        let err = got.distance(want);
        // Where the match's pose carried the vertex (as `assign` does).
        let local = t.frame.to_local(mesh.positions()[a.vertex as usize]);
        let carried = t.to_exemplar_plane(local.truncate());
        let snap = match a.source {
            Source::Nearest(v) => carried.distance(plane[v as usize]),
            Source::Triangle(..) => 0.0,
        };
        let bound = gain * (carried.distance(Vec2::new(l.x, l.y)) + snap);
        // The pose itself, against what the method can resolve: alpha within two heightmap
        // cells at the rim (each of the two heightmaps is misregistered by up to one cell,
        // 2 eps / 16 of the circumference's eps, so 2 / 16 rad), and each of the two centres
        // within one mean edge of its planted centre.
        let pose_bound = y.length() * 2.0 * (2.0 / 16.0) + 2.0 * edge;
        worst_pose = worst_pose.max(carried.distance(Vec2::new(l.x, l.y)) / pose_bound);
        worst_excess = worst_excess.max(err - bound);
        let e = &mut per[a.target as usize];
        e.0 = e.0.max(err);
        e.1 += err;
        e.2 += 1;
    }
    let mut report = String::new();
    for (m, e) in pipe.matches.iter().zip(&per) {
        report.push_str(&format!(
            "\n  match {} (alpha {:.3}): max {:.4}, mean {:.4} over {}",
            m.vertex,
            m.angle,
            e.0,
            e.1 / e.2.max(1) as f32,
            e.2
        ));
    }
    let count: usize = per.iter().map(|e| e.2).sum();
    let worst = per.iter().map(|e| e.0).fold(0f32, f32::max);
    let mean = per.iter().map(|e| e.1).sum::<f32>() / count as f32;
    println!(
        "UV error on the unit disc over {count} target vertices: max {worst:.4}, mean {mean:.4}; \
         the UV map's gain {gain:.3}; the largest excess over the pose's bound {worst_excess:.2e}; \
         the pose's largest share of its resolution bound {worst_pose:.2}{report}"
    );
    assert!(count > 500);
    assert!(
        worst_excess <= 1e-3,
        "a propagated UV is {worst_excess} further from the truth than the match's pose explains"
    );
    assert!(
        worst_pose <= 1.0,
        "a match's pose moves a vertex {worst_pose} times what the heightmap's resolution explains"
    );
}

/// The mean length of the mesh's edges (each triangle's three, shared edges counted twice).
fn mean_edge(mesh: &Mesh) -> f32 {
    let p = mesh.positions();
    let sum: f32 = mesh
        .triangles()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| p[i as usize]);
            a.distance(b) + b.distance(c) + c.distance(a)
        })
        .sum();
    sum / (3 * mesh.triangle_count()) as f32
}

#[test]
fn a_propagated_gaussian_bump_reproduces_the_bump_planted_by_hand_on_each_copy() {
    use crate::edits::{Profile, procedural};
    let pipe = pipeline(8, 40_000);
    let mesh = &pipe.fixture.mesh;
    let adj = mesh.vertex_faces();
    let normals = mesh.area_weighted_normals(&adj);
    let e = pipe.fixture.centre_vertex(0);
    let exemplar = pipe.frame(e);
    let radius = 1.0;
    let p = patch(mesh, &adj, e as u32, radius).unwrap();
    let (bump_radius, height) = (0.6, 0.25);
    let field = procedural(&p, &normals, &exemplar, Profile::Gaussian, bump_radius, height);
    let positions: Vec<Vec3> = p.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
    let locator = PlaneLocator::new(&exemplar, &positions, &p);
    let targets = pipe.targets();
    let assigned = assign(mesh, &adj, &locator, &targets, radius * 0.9);
    // By hand: the same profile over each copy's own geodesic distances and normals.
    let mut per = Vec::new();
    for (k, t) in targets.iter().enumerate() {
        let mut worst = 0f32;
        let own = patch(mesh, &adj, t.centre, radius).unwrap();
        let by_hand = procedural(&own, &normals, &t.frame, Profile::Gaussian, bump_radius, height);
        for a in assigned.iter().filter(|a| a.target as usize == k) {
            let Some(i) = own.vertices.iter().position(|&v| v == a.vertex) else {
                continue;
            };
            let carried = t.carry_vector(Vec3::from_slice(&interpolate(&field, 3, &a.source)));
            let planted = t.frame.vector_from_local(Vec3::from_slice(&by_hand[3 * i..3 * i + 3]));
            worst = worst.max(carried.distance(planted));
        }
        per.push(worst);
    }
    println!("largest difference from the hand-planted bump (height {height}) per match: {per:?}");
    let mut sorted = per.clone();
    sorted.sort_by(f32::total_cmp);
    // Measured: 0.049-0.058 on six matches, 0.097 on the one re-centred off its true centre.
    assert!(sorted[sorted.len() / 2] < 0.3 * height, "{per:?}");
    assert!(sorted[sorted.len() - 1] < 0.5 * height, "{per:?}");
}

#[test]
fn a_disc_patch_fills_islands_the_ball_left_out_and_shrinks_past_holes() {
    let mesh = planar_disc(6);
    // A spike: a vertex of ring 2 lifted so far that it lies beyond the radius while every
    // vertex around it is within: the ball leaves a one-vertex hole the surface does not have.
    let spike = 1 + 6 + 3;
    let mut positions = mesh.positions().to_vec();
    positions[spike].z = 3.0;
    let spiked = Mesh::new(positions, mesh.triangles().to_vec()).unwrap();
    let adj = spiked.vertex_faces();
    assert!(matches!(
        patch(&spiked, &adj, 0, 2.0).unwrap().check_disc(),
        Err(PatchError::Holes(2))
    ));
    let d = disc_patch(&spiked, &adj, 0, 2.0).unwrap();
    assert_eq!(d.radius, 2.0);
    assert_eq!(d.filled, 6, "the spike's six faces");
    assert!(d.patch.vertices.contains(&(spike as u32)));
    assert_eq!(d.boundary.len(), 36);

    // A real hole (the faces around a vertex of ring 3 removed): the largest radius that
    // stays inside the hole's rim.
    let holed = holed_disc(&mesh);
    let adj = holed.vertex_faces();
    let d = disc_patch(&holed, &adj, 0, 2.0).unwrap();
    assert!(d.radius < 2.0, "{}", d.radius);
    d.patch.check_disc().unwrap();
    // The hole's vertex is 0.5 from the centre; along the edges its far rim is farther, so
    // a disc may reach past 0.5 on either side of the hole, but not around it.
    assert!(d.radius > 0.5 && d.radius < 1.0, "{}", d.radius);
    let above = patch(&holed, &adj, 0, d.radius / 0.85).unwrap().check_disc();
    assert!(above.is_err(), "one step above is not a disc: {above:?}");
}
