//! `sample info` over `../shared/data` (skipped with a notice where that folder is absent):
//! every valid mesh loads with the file's vertex count, every bad one is refused with a
//! message, nothing panics or hangs, and glTF files the Khronos validator calls invalid never
//! load silently; and the retrieval benchmark's real parts are retrieved without tuning.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::support::{info_json, run_sample, shared_data};

const MESH_EXTENSIONS: &[&str] = &["obj", "ply", "off", "stl", "gltf", "glb", "gz"];

fn mesh_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .extension()
                .is_some_and(|x| MESH_EXTENSIONS.contains(&x.to_string_lossy().to_ascii_lowercase().as_str()))
            {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// MANIFEST.tsv rows by path: (format, V, topology).
fn manifest(data: &Path) -> HashMap<String, (String, String, String)> {
    let text = std::fs::read_to_string(data.join("MANIFEST.tsv")).unwrap();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<&str> = l.split('\t').collect();
            (c.len() > 13).then(|| (c[0].to_owned(), (c[2].to_owned(), c[3].to_owned(), c[13].to_owned())))
        })
        .collect()
}

#[test]
fn every_valid_mesh_loads_with_the_files_vertex_count() {
    let Some(data) = shared_data("every_valid_mesh_loads_with_the_files_vertex_count") else {
        return;
    };
    let rows = manifest(&data);
    let files: Vec<PathBuf> = ["classic", "repeated", "formats"]
        .iter()
        .flat_map(|d| mesh_files(&data.join(d)))
        .collect();
    assert!(files.len() > 100, "found only {} files", files.len());
    let refs: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    let (json, _) = info_json(&refs);
    let mut failures = Vec::new();
    let mut checked_counts = 0;
    for (file, item) in files.iter().zip(json.as_array().unwrap()) {
        let rel = file.strip_prefix(&data).unwrap().to_string_lossy().replace('\\', "/");
        if rel.contains("draco") {
            let err = item["error"].as_str().unwrap_or("");
            if !err.contains("Draco") && !err.contains("draco") {
                failures.push(format!("{rel}: Draco file not refused clearly: {item}"));
            }
            continue;
        }
        let row = rows.get(&rel);
        if let Some(err) = item.get("error") {
            // A file the MANIFEST says holds no triangles is refused, saying so.
            let empty = row.is_some_and(|r| r.2.starts_with("no triangles"));
            if !(empty
                && err
                    .as_str()
                    .is_some_and(|e| e.contains("no triangles") || e.contains("no faces")))
            {
                failures.push(format!("{rel}: {err}"));
            }
            continue;
        }
        let Some((format, v, _)) = row else { continue };
        if ["OBJ", "OFF", "PLY"].iter().any(|f| format.starts_with(f)) {
            checked_counts += 1;
            if item["vertices"].as_u64().map(|n| n.to_string()).as_deref() != Some(v.as_str()) {
                failures.push(format!("{rel}: {} vertices, MANIFEST says {v}", item["vertices"]));
            }
        }
    }
    assert!(checked_counts > 80, "only {checked_counts} vertex counts checked");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn bad_inputs_never_panic_or_hang_and_every_refusal_says_why() {
    let Some(data) = shared_data("bad_inputs_never_panic_or_hang_and_every_refusal_says_why") else {
        return;
    };
    let files: Vec<PathBuf> = ["tricky", "badinputs"]
        .iter()
        .flat_map(|d| mesh_files(&data.join(d)))
        .filter(|p| !p.to_string_lossy().ends_with(".report.json"))
        .collect();
    assert!(files.len() > 300, "found only {} files", files.len());
    let mut failures = Vec::new();
    let mut refused = 0;
    for f in &files {
        let out = run_sample(&["info".as_ref(), f.as_os_str()], Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => {}
            Some(1) => {
                refused += 1;
                if !stderr.starts_with(&format!("error: {}", f.display()))
                    || stderr.trim().len() <= f.display().to_string().len() + 2
                {
                    failures.push(format!("{}: refusal without a message: {stderr}", f.display()));
                }
            }
            other => failures.push(format!("{}: exit {other:?}: {stderr}", f.display())),
        }
        if stderr.contains("panicked") {
            failures.push(format!("{}: panicked: {stderr}", f.display()));
        }
    }
    println!("{} bad inputs, {refused} refused", files.len());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn gltf_files_the_validator_rejects_never_load_silently() {
    let Some(data) = shared_data("gltf_files_the_validator_rejects_never_load_silently") else {
        return;
    };
    let base = data.join("badinputs/gltf-validator");
    let mut reports = Vec::new();
    let mut stack = vec![base];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(".report.json") {
                reports.push(p);
            }
        }
    }
    reports.sort();
    let mut invalid = Vec::new();
    for r in &reports {
        let report: serde_json::Value = serde_json::from_slice(&std::fs::read(r).unwrap()).unwrap();
        let model = PathBuf::from(r.to_string_lossy().trim_end_matches(".report.json"));
        if report["issues"]["numErrors"].as_u64().unwrap_or(0) > 0 && model.is_file() {
            invalid.push(model);
        }
    }
    assert!(invalid.len() > 100, "found only {} invalid glTF files", invalid.len());
    let mut silent = Vec::new();
    for model in &invalid {
        match sample_mesh_io::load(model) {
            Err(_) => {}
            Ok(loaded) if !loaded.warnings.is_empty() => {}
            Ok(loaded) => silent.push(format!("{} ({} vertices)", model.display(), loaded.mesh.vertex_count())),
        }
    }
    assert!(silent.is_empty(), "loaded without a word:\n{}", silent.join("\n"));
}

/// The retrieval benchmark's real parts (`sample bench --retrieval`) with the default
/// pipeline, nothing tuned: every other pin or ball found and no match off them; the pin rows
/// at the query's spot (or the mirror image the packages' symmetry makes the same), with one
/// match per DIP pin. The pin header's other end matches too (the issue allows it), so there
/// the count is 79 for 39 pins.
#[test]
fn the_real_parts_are_retrieved_without_tuning() {
    use sample_descriptor::retrieval::{Config, FeatureSpace, Truth, nearest_vertex, real_parts};
    let Some(data) = shared_data("the_real_parts_are_retrieved_without_tuning") else {
        return;
    };
    for part in real_parts() {
        let path = part.path(&crate::support::root(), &data);
        let mesh = sample_mesh_io::load(&path).unwrap().mesh;
        let query = nearest_vertex(&mesh, part.pick).unwrap();
        let space = FeatureSpace::build(&mesh, &Config::default()).unwrap();
        let result = space.query(&mesh, query).unwrap();
        let s = part.truth.score(&mesh, query, &result.result.matches);
        let name = part.file;
        assert_eq!(s.copies_found, s.copies, "{name}: every copy found: {s:?}");
        assert_eq!(s.on_copy, s.matches, "{name}: no match off the copies: {s:?}");
        if let Truth::Rows(_) = part.truth {
            assert_eq!(s.copies_at_spot, s.copies, "{name}: at the query's spot: {s:?}");
        }
        if name.contains("DIP-40") || name.contains("dip40") {
            assert_eq!(s.matches, s.copies, "{name}: one match per pin: {s:?}");
        }
    }
}

/// `repeats` on KiCad's BGA-256 (60 balls, separate patches), nothing picked: the largest
/// group holds one member on each of the 60 balls and nothing else. The 60th ball (next to
/// where the package's long fan triangles meet) is past the seed's jump and joins with the
/// group's completion; before groups were queried again from their medoid the group held 53,
/// before the completion 59.
#[test]
fn repeats_group_the_bga_balls_without_a_pick() {
    use sample_descriptor::retrieval::{Config, FeatureSpace, PartTruth};
    let Some(data) = shared_data("repeats_group_the_bga_balls_without_a_pick") else {
        return;
    };
    let path = data.join("repeated/kicad_BGA-256_17.0x17.0mm_Layout16x16_P1.0mm_Ball0.5mm_Pad0.4mm_NSMD.obj");
    let mesh = sample_mesh_io::load(&path).unwrap().mesh;
    let space = FeatureSpace::build(&mesh, &Config::default()).unwrap();
    let groups =
        sample_descriptor::repeats::find(&mesh, &space.bvh, &space.views(), 16, 1f32.to_radians(), &|_| true).unwrap();
    let largest = &groups[0];
    let truth = PartTruth::new(&mesh, largest.members[0].vertex as usize);
    let others: Vec<(u32, glam::Vec3)> = largest.members[1..].iter().map(|m| (m.vertex, m.position)).collect();
    let s = truth.score(&others);
    assert_eq!(s.copies, 59, "the other balls: {s:?}");
    assert_eq!(s.on_copy, s.matches, "every member on a ball: {s:?}");
    assert_eq!(s.copies_found, s.matches, "one member a ball: {s:?}");
    assert_eq!(s.copies_found, 59, "the 60 balls: {s:?}");
}

/// The groups `repeats` finds on the mesh at `path`, with the default feature space.
fn repeats_of(path: &Path) -> Vec<sample_descriptor::repeats::Group> {
    let mesh = sample_mesh_io::load(path).unwrap().mesh;
    let space = sample_descriptor::retrieval::FeatureSpace::build(&mesh, &Default::default()).unwrap();
    sample_descriptor::repeats::find(&mesh, &space.bvh, &space.views(), 16, 1f32.to_radians(), &|_| true).unwrap()
}

/// `repeats` on KiCad's 2 x 20 pin header, nothing picked: one group holds one member at
/// each end of every one of the 40 pins (80 members) and nothing else. At the finest scale
/// each pin end shows several alike spots (the corners of its chamfer), which made groups of
/// 202 and 118 spots over 37 and 29 pins before those groups were queried again as
/// instances (`repeats::as_instances`).
#[test]
fn repeats_group_the_pin_headers_pins_without_a_pick() {
    let Some(data) = shared_data("repeats_group_the_pin_headers_pins_without_a_pick") else {
        return;
    };
    let groups = repeats_of(&data.join("repeated/kicad_PinHeader_2x20_P2.54mm_Vertical.obj"));
    // The pins stand on a lattice of pitch 1 (0.1 inch): columns x = 0 and 1, rows y = 0 to
    // -19; a pin is 0.25 wide, its ends at z = -1.12 and 3.36.
    let pin_end = |p: glam::Vec3| -> Option<(i32, i32, bool)> {
        let (i, j) = (p.x.round(), p.y.round());
        let on_pin =
            (p.x - i).abs() <= 0.2 && (p.y - j).abs() <= 0.2 && (0.0..=1.0).contains(&i) && (-19.0..=0.0).contains(&j);
        let at_end = p.z < -1.0 || p.z > 3.2;
        (on_pin && at_end).then_some((i as i32, j as i32, p.z > 0.0))
    };
    let sizes: Vec<usize> = groups.iter().map(|g| g.members.len()).collect();
    let pins = groups
        .iter()
        .find(|g| g.members.iter().all(|m| pin_end(m.position).is_some()))
        .unwrap_or_else(|| panic!("no group of pin ends among groups of {sizes:?}"));
    let mut ends: Vec<(i32, i32, bool)> = pins.members.iter().filter_map(|m| pin_end(m.position)).collect();
    ends.sort();
    ends.dedup();
    assert_eq!(pins.members.len(), 80, "groups {sizes:?}");
    assert_eq!(
        ends.len(),
        80,
        "one member at each end of each of the 40 pins: {ends:?}"
    );
}

/// `graphs/repeats.ron` on the pin header runs to the end: the exemplar at the pins' member
/// nearest `pick.at` sits where the CAD part's triangles are longer than its radius (2 eps),
/// and its radius is raised to hold one (said in a warning) instead of failing the run, so
/// the UVs made there reach every member of the group.
#[test]
fn the_repeats_example_runs_through_on_a_part_coarser_than_its_exemplar() {
    let Some(data) = shared_data("the_repeats_example_runs_through_on_a_part_coarser_than_its_exemplar") else {
        return;
    };
    let (_dir, graphs) = crate::run::graphs_copy();
    let mesh = data.join("repeated/kicad_PinHeader_2x20_P2.54mm_Vertical.obj");
    let set = format!("mesh.path={:?}", mesh.to_string_lossy());
    let out = run_sample(
        &[
            "run".as_ref(),
            graphs.join("repeats.ron").as_os_str(),
            "--set".as_ref(),
            set.as_ref(),
        ],
        Duration::from_secs(300),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("the radius is raised to"), "{stderr}");
    let uv = sample_mesh_io::load(&graphs.join("out/repeats_uv.ply")).unwrap().mesh;
    let mut regions: Vec<u32> = uv.field("region").unwrap().iter().map(|&r| r as u32).collect();
    regions.sort_unstable();
    regions.dedup();
    // Outside (0), the exemplar (1) and each of the group's 79 other members (2..=80).
    assert_eq!(regions, (0..=80).collect::<Vec<u32>>());
}

/// `repeats` on a plate with four round holes (trimesh's `plate_holes.STL`, holes of radius
/// 6.44 mm): one group holds one member on the rim of each hole. A hole's centre has no
/// vertex, so its copies show as spots around the rim; the first pass of instances linked
/// them in arcs and left four a hole, and a second pass links them across the hole
/// (`repeats::INSTANCE_RELINK`).
#[test]
fn repeats_give_one_member_a_hole_on_a_plate_with_holes() {
    let Some(data) = shared_data("repeats_give_one_member_a_hole_on_a_plate_with_holes") else {
        return;
    };
    let groups = repeats_of(&data.join("repeated/trimesh_plate_holes.STL"));
    // The holes' centres on the top face (z = 12.7), from the rims' vertices.
    let holes = [(39.9, 47.77), (39.9, 257.03), (163.3, 47.77), (163.3, 257.03)];
    let hole_of = |p: glam::Vec3| {
        holes
            .iter()
            .position(|&(x, y)| glam::Vec2::new(p.x - x, p.y - y).length() < 6.44 + 2.0)
    };
    let sizes: Vec<usize> = groups.iter().map(|g| g.members.len()).collect();
    let on_holes: Vec<Vec<Option<usize>>> = groups
        .iter()
        .map(|g| g.members.iter().map(|m| hole_of(m.position)).collect())
        .collect();
    let mut found = on_holes
        .iter()
        .find(|h| h.iter().all(Option::is_some))
        .unwrap_or_else(|| panic!("no group on the holes alone among groups of {sizes:?}"))
        .clone();
    found.sort();
    assert_eq!(found, vec![Some(0), Some(1), Some(2), Some(3)], "groups {sizes:?}");
}

/// `repeats` on KiCad's extruded heatsink (11 parallel fins, vertices only at the profile's
/// corners on its two end faces): the largest group holds one member at each end of each
/// side of every fin's tip, 44 in all. The part has vertices only where its features are, so
/// at its four finest scales the plain rule's percentile is a fin corner's and every vertex
/// was plain: no group at all before the rule was left out where it tells nothing.
#[test]
fn repeats_group_the_fins_of_an_extruded_heatsink() {
    let Some(data) = shared_data("repeats_group_the_fins_of_an_extruded_heatsink") else {
        return;
    };
    let groups = repeats_of(&data.join("repeated/kicad_Heatsink_125x35x50mm_3xFixationM3.obj"));
    let sizes: Vec<usize> = groups.iter().map(|g| g.members.len()).collect();
    assert!(!groups.is_empty(), "no group");
    // Fin k's tip: x = -23.62 + 4.724 k (0.78 thick), y = 12.39; the ends at z = 0 and 13.78.
    let corner = |p: glam::Vec3| -> Option<(i32, bool, bool)> {
        let k = ((p.x + 23.62) / 4.724).round();
        let side = p.x - (-23.62 + 4.724 * k);
        let at_end = p.z.abs() < 0.3 || (p.z - 13.78).abs() < 0.3;
        ((0.0..=10.0).contains(&k) && (side.abs() - 0.39).abs() < 0.2 && (p.y - 12.39).abs() < 0.3 && at_end)
            .then_some((k as i32, side > 0.0, p.z > 6.0))
    };
    let mut corners: Vec<(i32, bool, bool)> = groups[0].members.iter().filter_map(|m| corner(m.position)).collect();
    corners.sort();
    corners.dedup();
    assert_eq!(groups[0].members.len(), 44, "groups {sizes:?}");
    assert_eq!(
        corners.len(),
        44,
        "one member at each tip corner of the 11 fins: {corners:?}"
    );
}
