//! `sample run`, `check` and `nodes` end to end: every example graph runs, a broken graph is
//! refused with `file:line:col` and exit 2, overrides and the JSON log work.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::support::{root, run_sample, run_sample_with};

/// A copy of `graphs/` in a temporary folder, so that runs write their outputs there.
pub fn graphs_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let dst = dir.path().join("graphs");
    copy_dir(&root().join("graphs"), &dst);
    (dir, dst)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.file_name().is_some_and(|n| n == "out" || n == ".sample-cache") {
            continue;
        }
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn every_example_graph_runs() {
    let (_dir, graphs) = graphs_copy();
    let mut count = 0;
    for e in std::fs::read_dir(&graphs).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "ron") {
            count += 1;
            let out = run_sample(&["run".as_ref(), p.as_os_str()], Duration::from_secs(300));
            assert!(
                out.status.success(),
                "{}: {}",
                p.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    assert!(count >= 1);
}

#[test]
fn similar_writes_its_outputs_and_takes_overrides() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let log = graphs.join("log.jsonl");
    let out = run_sample(
        &[
            "run".as_ref(),
            graph.as_os_str(),
            "--set".as_ref(),
            "similar.k=5".as_ref(),
            "--log-json".as_ref(),
            log.as_os_str(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for node in [
        "mesh",
        "heightmap",
        "zernike",
        "blur",
        "similar",
        "distances",
        "matches",
        "picture",
    ] {
        assert!(
            stdout.lines().any(|l| l.starts_with("computed") && l.contains(node)),
            "{node} in\n{stdout}"
        );
    }
    let matches: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/similar_matches.json")).unwrap()).unwrap();
    assert_eq!(matches["query"], 3864);
    let list = matches["matches"].as_array().unwrap();
    assert_eq!(list.len(), 5, "k = 5 from --set");
    for m in list {
        for key in ["vertex", "distance", "position", "angle", "mirrored"] {
            assert!(m.get(key).is_some(), "{key}");
        }
    }
    let d: Vec<f64> = list.iter().map(|m| m["distance"].as_f64().unwrap()).collect();
    assert!(d.windows(2).all(|w| w[0] <= w[1]), "sorted by distance: {d:?}");
    let ply = sample_mesh_io::load(&graphs.join("out/similar_distances.ply")).unwrap();
    assert_eq!(ply.mesh.vertex_count(), 5480);
    assert!(ply.mesh.field("distance").is_some() && ply.mesh.colors().is_some());
    // The picture rings the query in red.
    let picture = image::open(graphs.join("out/similar.png")).unwrap().to_rgb8();
    let red = picture.pixels().filter(|p| p.0 == [220, 20, 60]).count();
    assert!(red > 100, "{red} pixels of the query's ring");
    let log = std::fs::read_to_string(log).unwrap();
    assert_eq!(log.lines().count(), 9);
    for line in log.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        for key in ["node", "kind", "status", "secs"] {
            assert!(v.get(key).is_some(), "{key} in {line}");
        }
    }
}

/// A query given as a point `[x, y, z]` near the surface picks the vertex nearest it and
/// finds what that vertex's index finds; the JSON keeps the vertex, its position and the
/// point. (The DIP-40 is not welded: three vertices sit where vertex 3864 is, and the pick
/// takes one of them.)
#[test]
fn a_query_by_position_finds_what_its_vertex_finds() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let mesh = sample_mesh_io::load(&graphs.join("meshes/dip40.obj")).unwrap().mesh;
    let at = mesh.positions()[3864];
    // A little off the surface, along the normal, as a user reading a position would be.
    let normal = mesh.area_weighted_normals(&mesh.vertex_faces())[3864];
    let point = at + normal * (mesh.diagonal() * 1e-3);
    let matches = |set: &str| {
        let out = run_sample(
            &["run".as_ref(), graph.as_os_str(), "--set".as_ref(), set.as_ref()],
            Duration::from_secs(300),
        );
        assert!(out.status.success(), "{set}: {}", String::from_utf8_lossy(&out.stderr));
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(graphs.join("out/similar_matches.json")).unwrap()).unwrap();
        (json, String::from_utf8_lossy(&out.stdout).into_owned())
    };
    let (by_point, stdout) = matches(&format!("similar.query=[{}, {}, {}]", point.x, point.y, point.z));
    let picked = by_point["query"].as_u64().unwrap();
    assert!(
        mesh.positions()[picked as usize] == at,
        "vertex {picked} is not where 3864 is: {stdout}"
    );
    let (by_index, _) = matches(&format!("similar.query={picked}"));
    assert_eq!(by_point["matches"], by_index["matches"]);
    assert!(!by_point["matches"].as_array().unwrap().is_empty());
    assert!(by_index["query_point"].is_null());
    let given: Vec<f64> = by_point["query_point"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    assert_eq!(given, point.to_array().map(f64::from));
    let position: Vec<f64> = by_point["query_position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    assert_eq!(position, at.to_array().map(f64::from));
    assert!(stdout.contains(&format!("= vertex {picked}")), "{stdout}");
    // Not a point: refused before anything runs, naming what a point is.
    let out = run_sample(
        &[
            "run".as_ref(),
            graph.as_os_str(),
            "--set".as_ref(),
            "similar.query=[1, 2]".as_ref(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("three finite numbers [x, y, z]"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_broken_graph_is_refused_with_file_line_col_and_exit_2() {
    let (_dir, graphs) = graphs_copy();
    let text = std::fs::read_to_string(graphs.join("similar.ron")).unwrap();
    let cases = [
        (
            text.replace("kind: \"zernike\"", "kind: \"zernik\""),
            "did you mean `zernike`",
        ),
        (
            text.replace("params: {\"query\": 3864}", "params: {\"qurey\": 3864}"),
            "did you mean `query`",
        ),
        (
            text.replace("{\"mesh\": \"colorize\"}", "{\"mesh\": \"similar.matches\"}"),
            "takes Mesh but `similar.matches` gives Matches",
        ),
        (
            text.replace(
                "inputs: {\"heightmaps\": \"heightmap\"}),",
                "inputs: {\"heightmaps\": \"heightmap\"},",
            ),
            "or a `)` closing the group before it",
        ),
        (
            text.replace(
                "\"mesh\": (kind: \"load\", params: {\"path\": \"meshes/dip40.obj\"}),",
                "\"mesh\": (kind: \"load\", params: {\"path\": \"meshes/dip40.obj\"}, inputs: {\"x\": \"blur\"}),",
            ),
            "no input port `x`",
        ),
    ];
    for (i, (broken, want)) in cases.iter().enumerate() {
        let path = graphs.join(format!("broken{i}.ron"));
        std::fs::write(&path, broken).unwrap();
        let out = run_sample(&["check".as_ref(), path.as_os_str()], Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "case {i}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let prefix = format!("error: {}:", path.display());
        let located = stderr.lines().any(|l| {
            l.strip_prefix(&prefix)
                .and_then(|rest| rest.split(':').next())
                .is_some_and(|n| n.parse::<usize>().is_ok())
        });
        assert!(located, "case {i}: no file:line:col in {stderr}");
        assert!(stderr.contains(want), "case {i}: wanted `{want}` in {stderr}");
        let out = run_sample(&["run".as_ref(), path.as_os_str()], Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "run, case {i}");
    }
}

#[test]
fn a_failing_node_exits_1_and_says_why() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let out = run_sample(
        &[
            "run".as_ref(),
            graph.as_os_str(),
            "--set".as_ref(),
            "mesh.path=\"meshes/missing.obj\"".as_ref(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("missing.obj"), "{stderr}");
}

#[test]
fn nodes_lists_every_kind_with_ports_and_params() {
    let out = run_sample(&["nodes".as_ref(), "--json".as_ref()], Duration::from_secs(30));
    assert!(out.status.success());
    let kinds: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ids: Vec<&str> = kinds
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["id"].as_str().unwrap())
        .collect();
    for id in [
        "load",
        "heightmap",
        "zernike",
        "region_blur",
        "similar",
        "colorize",
        "save",
        "save_matches",
    ] {
        assert!(ids.contains(&id), "{id} missing from {ids:?}");
    }
    let similar = kinds.as_array().unwrap().iter().find(|k| k["id"] == "similar").unwrap();
    let params: Vec<&str> = similar["params"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(params.contains(&"threshold") && params.contains(&"k") && params.contains(&"query"));
}

/// The README's main job with nothing tuned: one match on each of the DIP-40's other 39
/// pins, at the query's spot (or its mirror image, which the package's symmetry makes the
/// same: see docs/retrieval.md), and none elsewhere.
#[test]
fn the_dip40_example_finds_the_other_pins_with_nothing_tuned() {
    let (_dir, graphs) = graphs_copy();
    let out = run_sample(
        &["run".as_ref(), graphs.join("similar.ron").as_os_str()],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scale eps = "), "run reports the scale:\n{stdout}");
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/similar_matches.json")).unwrap()).unwrap();
    assert!(
        doc["eps"].as_f64().is_some_and(|e| e > 0.0),
        "the scale used is reported"
    );
    assert!(doc["tau"].as_f64().is_some(), "the automatic tau is reported");
    let at = |v: &serde_json::Value| {
        let p: Vec<f32> = v
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        glam::Vec3::new(p[0], p[1], p[2])
    };
    let positions: Vec<glam::Vec3> = doc["matches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| at(&m["position"]))
        .collect();
    let rows = sample_descriptor::retrieval::DIP40_ROWS;
    let query = sample_mesh_io::load(&graphs.join("meshes/dip40.obj"))
        .unwrap()
        .mesh
        .positions()[3864];
    let s = rows.score(query, &positions);
    assert_eq!(s.copies, 39);
    assert_eq!(s.on_copy, s.matches, "every match on a pin: {s:?}");
    assert_eq!(s.copies_found, 39, "every other pin: {s:?}");
    assert_eq!(s.copies_at_spot, 39, "at the query's spot: {s:?}");
    assert_eq!(s.matches, 39, "one match per pin: {s:?}");
}

/// `--threads` beyond the documented bound is refused at once (it used to spend 48 s starting
/// 2000 threads on 2 cores, minutes for 100000).
#[test]
fn a_thread_count_beyond_the_bound_is_refused() {
    let graph = root().join("graphs/similar.ron");
    for (value, want) in [
        ("100000", "outside 1..=256"),
        ("0", "outside 1..=256"),
        ("two", "not a whole number"),
    ] {
        let out = run_sample(
            &["run".as_ref(), graph.as_os_str(), "--threads".as_ref(), value.as_ref()],
            Duration::from_secs(20),
        );
        assert_eq!(out.status.code(), Some(2), "--threads {value}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "--threads {value}: {stderr}");
    }
}

/// A graph whose `save` names its own input mesh (spelled another way) is refused by `check`
/// and by `run` before anything is written, and the mesh is left as it was.
#[test]
fn a_save_over_the_graphs_own_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("part.obj");
    std::fs::copy(root().join("graphs/meshes/dip40.obj"), &mesh).unwrap();
    let before = std::fs::read(&mesh).unwrap();
    let graph = dir.path().join("g.ron");
    std::fs::write(
        &graph,
        r#"(format: 1, nodes: {
    "mesh": (kind: "load", params: {"path": "part.obj"}),
    "out": (kind: "save", params: {"path": "./sub/../part.obj"}, inputs: {"mesh": "mesh"}),
})"#,
    )
    .unwrap();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    for command in ["check", "run"] {
        let out = run_sample(&[command.as_ref(), graph.as_os_str()], Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "{command}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("node `out` would write") && stderr.contains("node `mesh` reads"),
            "{command}: {stderr}"
        );
        assert!(
            stderr.starts_with(&format!("error: {}", graph.display())),
            "{command}: {stderr}"
        );
    }
    assert_eq!(std::fs::read(&mesh).unwrap(), before);
}

/// A `--set` value that is not a finite number names the parameter, on the command line.
#[test]
fn a_non_finite_override_names_its_parameter() {
    let graph = root().join("graphs/similar.ron");
    let out = run_sample(
        &[
            "check".as_ref(),
            graph.as_os_str(),
            "--set".as_ref(),
            "heightmap.radius=1e999".as_ref(),
        ],
        Duration::from_secs(20),
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("heightmap.radius") && stderr.contains("not a finite number"),
        "{stderr}"
    );
}

/// A value of the wrong kind or out of range is described in words, not as a Rust type.
#[test]
fn a_bad_parameter_value_is_described_in_words() {
    let graph = root().join("graphs/similar.ron");
    for (set, want) in [
        ("similar.k=3.5", "expected a whole number from 0 to 1000000, found 3.5"),
        ("similar.threshold=-1", "-1 is less than 0, the least allowed"),
    ] {
        let out = run_sample(
            &["check".as_ref(), graph.as_os_str(), "--set".as_ref(), set.as_ref()],
            Duration::from_secs(20),
        );
        assert_eq!(out.status.code(), Some(2), "{set}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(want), "{set}: {stderr}");
        assert!(
            !stderr.contains("Int {") && !stderr.contains("Float {"),
            "{set}: {stderr}"
        );
    }
}

/// Without a terminal (a log, CI), a long node still shows it is alive: progress lines, with
/// the fraction moving.
#[test]
fn progress_lines_when_stderr_is_not_a_terminal() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("texture_scales.ron");
    let out = run_sample_with(
        None,
        &[("SAMPLE_PROGRESS_EVERY", "0.1")],
        &[
            "run".as_ref(),
            graph.as_os_str(),
            "--no-cache".as_ref(),
            "--threads".as_ref(),
            "1".as_ref(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let percents: Vec<u32> = stderr
        .lines()
        .filter_map(|l| l.strip_prefix("progress: zernike "))
        .filter_map(|rest| rest.split('%').next()?.parse().ok())
        .collect();
    assert!(percents.len() >= 2, "{stderr}");
    assert!(
        percents.windows(2).all(|w| w[0] <= w[1]) && percents[0] < *percents.last().unwrap(),
        "{percents:?}"
    );
}

/// `repeats` on the bundled pinion (CGAL's spur gear, 10 teeth; its vertices all lie on its
/// two end faces), nothing picked: the largest group holds one member at each end of every
/// tooth (20 members), each on a tooth. Each tooth end shows two alike spots there, one per
/// flank (mirror images): before such groups were queried again as instances with fewer than
/// two spots an instance, the largest group was 37 of the 40 flank spots, and before groups of
/// instances were taken before the others, 19 tooth ends (a finer group of 4 flank spots took
/// one); the teeth's other spots (tip corners) make no group of their own.
#[test]
fn repeats_group_the_pinions_teeth_without_a_pick() {
    let mesh = sample_mesh_io::load(&root().join("graphs/meshes/pinion.off"))
        .unwrap()
        .mesh;
    let space = sample_descriptor::retrieval::FeatureSpace::build(&mesh, &Default::default()).unwrap();
    let groups =
        sample_descriptor::repeats::find(&mesh, &space.bvh, &space.views(), 16, 1f32.to_radians(), &|_| true).unwrap();
    // The gear's axis and centre, measured: every vertex lies 0.5 from the centre along the
    // axis, one way or the other. The teeth are 36 degrees apart, the first centred at 29.85
    // degrees from `across` (its tip corners at 28.0 and 31.7); the roots lie at radius 0.49.
    let axis = glam::Vec3::new(0.827_741_9, 0.314_050_2, -0.464_990_2).normalize();
    let centre = mesh.positions().iter().sum::<glam::Vec3>() / mesh.positions().len() as f32;
    assert!(
        mesh.positions()
            .iter()
            .all(|&p| ((p - centre).dot(axis).abs() - 0.5).abs() < 1e-4),
        "the axis"
    );
    let across = axis.cross(glam::Vec3::Z).normalize();
    let other = axis.cross(across);
    let tooth_end = |p: glam::Vec3| -> Option<(i32, bool)> {
        let d = p - centre;
        let (x, y) = (d.dot(across), d.dot(other));
        let turns = (y.atan2(x).to_degrees() - 29.85).rem_euclid(360.0) / 36.0;
        let tooth = turns.round() as i32 % 10;
        let on_tooth = x.hypot(y) > 0.55 && (turns - turns.round()).abs() * 36.0 < 12.0;
        on_tooth.then_some((tooth, d.dot(axis) > 0.0))
    };
    let sizes: Vec<usize> = groups.iter().map(|g| g.members.len()).collect();
    let largest = &groups[0];
    let mut ends: Vec<(i32, bool)> = largest.members.iter().filter_map(|m| tooth_end(m.position)).collect();
    assert_eq!(
        ends.len(),
        largest.members.len(),
        "every member on a tooth: groups {sizes:?}"
    );
    ends.sort();
    ends.dedup();
    assert_eq!(
        (largest.members.len(), ends.len()),
        (20, 20),
        "one member at each end of each of the 10 teeth: groups {sizes:?}, {ends:?}"
    );
    // Other spots of the same tooth ends (the tip corners: a group of 18 before) make no
    // group of their own.
    let r2 = largest.separation * largest.separation;
    for g in &groups[1..] {
        assert!(
            !g.members.iter().all(|m| largest
                .members
                .iter()
                .any(|n| n.position.distance_squared(m.position) <= r2)),
            "a group of {} spots of the teeth: groups {sizes:?}",
            g.members.len()
        );
    }
}

/// `graphs/repeats.ron` (nothing picked, nothing tuned) on the bundled DIP-40: the groups are
/// written largest first, with the fields the issue names; the largest holds one member on
/// each of the 40 pins and none off them; and the saved mesh's `group` field marks the first
/// group's members.
#[test]
fn the_repeats_example_groups_the_dip40_pins_without_a_pick() {
    let (_dir, graphs) = graphs_copy();
    let out = run_sample(
        &["run".as_ref(), graphs.join("repeats.ron").as_os_str()],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/repeats.json")).unwrap()).unwrap();
    assert!(doc["eps"].as_f64().is_some_and(|e| e > 0.0), "the scale is reported");
    let groups = doc["groups"].as_array().unwrap();
    assert!(!groups.is_empty());
    let sizes: Vec<usize> = groups.iter().map(|g| g["members"].as_array().unwrap().len()).collect();
    assert!(sizes.windows(2).all(|w| w[0] >= w[1]), "largest first: {sizes:?}");
    let rows = sample_descriptor::retrieval::DIP40_ROWS;
    let members = groups[0]["members"].as_array().unwrap();
    for key in ["vertex", "position", "angle", "mirrored", "distance"] {
        assert!(members.iter().all(|m| !m[key].is_null()), "every member has `{key}`");
    }
    let at = |m: &serde_json::Value| {
        let p: Vec<f32> = m["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        glam::Vec3::new(p[0], p[1], p[2])
    };
    let first = at(&members[0]);
    let s = rows.score(first, &members[1..].iter().map(at).collect::<Vec<_>>());
    assert_eq!(s.on_copy, s.matches, "every member on a pin: {s:?}");
    assert_eq!(s.copies_found, 39, "every other pin: {s:?}");
    assert_eq!(members.len(), 40, "one member a pin: {s:?}");
    let mesh = sample_mesh_io::load(&graphs.join("out/repeats_groups.ply"))
        .unwrap()
        .mesh;
    let field = mesh.field("group").expect("a `group` field");
    let v = members[0]["vertex"].as_u64().unwrap() as usize;
    assert_eq!(field[v], 1.0, "the first group's first member is marked 1");
    assert!(field.contains(&0.0), "vertices outside every group are 0");
    // The picture rings the members (in the marks' dark grey).
    let picture = image::open(graphs.join("out/repeats.png")).unwrap().to_rgb8();
    let rings = picture.pixels().filter(|p| p.0 == [20, 20, 20]).count();
    assert!(rings > 40 * 20, "{rings} pixels of the members' rings");
    // The UV map made on the member at `pick.at` is carried onto every other member: one
    // region per member, each on its own pin.
    let uv = sample_mesh_io::load(&graphs.join("out/repeats_uv.ply")).unwrap().mesh;
    let region = uv.field("region").expect("a `region` field");
    let uvs = uv.uvs().expect("UVs");
    let mut regions = vec![(glam::Vec3::ZERO, 0usize); members.len() + 1];
    for (v, &r) in region.iter().enumerate() {
        assert!(r >= 0.0 && (r as usize) <= members.len(), "region {r} at vertex {v}");
        if r > 0.0 {
            let c = &mut regions[r as usize];
            c.0 += uv.positions()[v];
            c.1 += 1;
            assert_ne!(uvs[v], glam::Vec2::ZERO, "vertex {v} of region {r} has a UV");
        }
    }
    assert!(
        regions[1..].iter().all(|c| c.1 > 0),
        "the exemplar and every other member get the map: {:?}",
        regions.iter().map(|c| c.1).collect::<Vec<_>>()
    );
    let centre = |c: &(glam::Vec3, usize)| c.0 / c.1 as f32;
    let others: Vec<glam::Vec3> = regions[2..].iter().map(centre).collect();
    let s = rows.score(centre(&regions[1]), &others);
    assert_eq!(
        (s.on_copy, s.copies_found),
        (39, 39),
        "one region on each other pin: {s:?}"
    );
    // The k nearest neighbours: at the first group's scale, those of the centre nearest its
    // first member are on other pins at the same spot (with reversed descriptors, 3 of 16
    // are); every list is nearest first and outside the separation.
    let knn: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/neighbours.json")).unwrap()).unwrap();
    let levels = knn["levels"].as_array().unwrap();
    assert_eq!(levels.len(), sample_descriptor::scales::LADDER.len());
    let eps = groups[0]["eps"].as_f64().unwrap();
    let level = levels
        .iter()
        .find(|l| (l["eps"].as_f64().unwrap() - eps).abs() < 1e-6 * eps)
        .expect("the first group's scale");
    let numbers =
        |x: &serde_json::Value| -> Vec<f64> { x.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    let centres = numbers(&level["centres"]);
    let k = level["k"].as_u64().unwrap() as usize;
    let separation = level["separation"].as_f64().unwrap() as f32;
    let p = |v: f64| mesh.positions()[v as usize];
    for (i, &c) in centres.iter().enumerate() {
        let near = numbers(&level["neighbours"][i]);
        let d = numbers(&level["distances"][i]);
        assert!(near.len() <= k && near.len() == d.len());
        assert!(d.windows(2).all(|w| w[0] <= w[1]), "centre {c}: nearest first");
        assert!(near.iter().all(|&n| p(n).distance(p(c)) >= separation), "centre {c}");
    }
    let (i, _) = centres
        .iter()
        .enumerate()
        .map(|(i, &c)| (i, p(c).distance(first)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let near: Vec<glam::Vec3> = numbers(&level["neighbours"][i]).into_iter().map(p).collect();
    let s = rows.score(p(centres[i]), &near);
    assert_eq!(
        (s.at_spot, s.matches),
        (k, k),
        "the neighbours of a pin are other pins at the same spot: {s:?}"
    );
    // Recomputed to verify the cache, the groups are the same as the ones stored (the
    // result is deterministic).
    let again = run_sample(
        &[
            "run".as_ref(),
            graphs.join("repeats.ron").as_os_str(),
            "--verify-cache".as_ref(),
        ],
        Duration::from_secs(300),
    );
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
}

/// `graphs/repeats.ron` on another mesh (the bundled pinion): `pick.group = 1` carries the
/// edit onto the largest group whatever the mesh, without the warning that its `at` (a point
/// on the DIP-40) is far from every member; `group = 0` takes the group of the member nearest
/// `at` and says how far it is; a group the mesh does not have fails the node with the count.
#[test]
fn the_repeats_example_edits_the_largest_group_of_any_mesh() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("repeats.ron");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            graph.to_str().unwrap(),
            "--set",
            "mesh.path=\"meshes/pinion.off\"",
        ];
        for e in extra {
            args.extend(["--set", e]);
        }
        let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
        run_sample(&args, Duration::from_secs(300))
    };
    let far = "the member nearest `at` is";
    let out = run(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains(far), "{stderr}");
    let groups: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/repeats.json")).unwrap()).unwrap();
    let largest = groups["groups"][0]["members"].as_array().unwrap().len();
    let uv = sample_mesh_io::load(&graphs.join("out/repeats_uv.ply")).unwrap().mesh;
    let mut regions: Vec<u32> = uv.field("region").unwrap().iter().map(|&r| r as u32).collect();
    regions.sort_unstable();
    regions.dedup();
    // Outside (0), the exemplar (1) and each of the largest group's other members.
    assert_eq!(regions, (0..=largest as u32).collect::<Vec<u32>>());
    // `render_groups` rings the members of its first `groups` groups only (the marks' dark
    // grey): the pinion's twelve by default, its twenty tooth ends with `groups = 1`.
    let rings = || {
        let picture = image::open(graphs.join("out/repeats.png")).unwrap().to_rgb8();
        picture.pixels().filter(|p| p.0 == [20, 20, 20]).count()
    };
    let every = rings();
    let out = run(&["picture.groups=1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let first = rings();
    assert!(
        first > 0 && first < every,
        "{first} pixels of group 1's rings, {every} of all"
    );

    let out = run(&["pick.group=0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains(far), "{stderr}");

    let out = run(&["pick.group=99"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let count = groups["groups"].as_array().unwrap().len();
    assert!(
        stderr.contains(&format!(
            "group 99 does not exist (`repeats` found {count} groups on this mesh)"
        )),
        "{stderr}"
    );
}
