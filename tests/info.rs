//! `sample info` on the bundled meshes: text and JSON output, keys, exit codes.

use std::path::Path;
use std::time::Duration;

use crate::support::{info_json, root, run_sample};

#[test]
fn json_has_the_documented_keys() {
    let dip = root().join("graphs/meshes/dip40.obj");
    let pinion = root().join("graphs/meshes/pinion.off");
    let (json, out) = info_json(&[&dip, &pinion]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let items = json.as_array().expect("an array");
    assert_eq!(items.len(), 2);
    for key in [
        "path",
        "format",
        "vertices",
        "faces",
        "components",
        "boundary_edges",
        "nonmanifold_edges",
        "degenerate_faces",
        "bbox",
        "diagonal",
    ] {
        assert!(items[0].get(key).is_some(), "missing key {key}");
    }
    assert_eq!(items[0]["format"], "OBJ");
    assert_eq!(items[0]["vertices"], 5480);
    assert_eq!(items[0]["faces"], 4096);
    assert_eq!(items[1]["format"], "OFF");
    assert_eq!(items[1]["vertices"], 650);
    assert_eq!(items[1]["faces"], 1300);
    assert_eq!(items[1]["boundary_edges"], 0);
    assert_eq!(items[1]["components"], 1);
    let bbox = &items[1]["bbox"];
    assert!((bbox[1][0].as_f64().unwrap() - 0.831738).abs() < 1e-5);
    let diag = items[1]["diagonal"].as_f64().unwrap();
    assert!((diag - 2.963_247).abs() < 1e-4, "{diag}");
}

#[test]
fn a_failing_file_gives_an_error_object_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    let good = root().join("graphs/meshes/pinion.off");
    let (json, out) = info_json(&[&good, &bad]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(json[0]["vertices"], 650);
    let err = json[1]["error"].as_str().expect("an error string");
    assert!(
        err.contains("bad.off") && err.contains("face 0") && err.contains("out of range"),
        "{err}"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with(&format!("error: {}", bad.display()))),
        "{stderr}"
    );
}

#[test]
fn text_output_names_every_statistic() {
    let pinion = root().join("graphs/meshes/pinion.off");
    let out = run_sample(&["info".as_ref(), pinion.as_os_str()], Duration::from_secs(60));
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in [
        "OFF",
        "650",
        "1300",
        "components",
        "boundary edges",
        "non-manifold",
        "degenerate",
        "diagonal",
        "isolated vertices",
        "duplicate positions",
        "duplicate faces",
        "inconsistent edges",
        "non-manifold vertices",
    ] {
        assert!(text.contains(word), "missing {word} in\n{text}");
    }
}

#[test]
fn missing_file_and_usage_errors() {
    let out = run_sample(
        &["info".as_ref(), Path::new("no/such/file.ply").as_os_str()],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.ply"));
    let out = run_sample(&["info".as_ref()], Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
}

/// An exact duplicate face, a face wound the other way and two sheets touching at one vertex
/// each have a count in `info` (and the first two a warning): none of them looks clean.
#[test]
fn duplicate_faces_flipped_winding_and_bowties_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("messy.obj");
    // A square of two triangles, the second wound the wrong way; face 1 again; and a
    // triangle touching the square at vertex 4 only.
    std::fs::write(
        &mesh,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 2 1 0\nv 1 2 0\nf 1 2 3\nf 2 3 4\nf 1 2 3\nf 4 5 6\n",
    )
    .unwrap();
    let (json, out) = info_json(&[&mesh]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let item = &json[0];
    assert_eq!(item["duplicate_faces"], 1, "{item}");
    assert!(item["inconsistent_edges"].as_u64().unwrap() >= 1, "{item}");
    assert_eq!(item["nonmanifold_vertices"], 1, "{item}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("duplicate faces") && stderr.contains("wound"),
        "{stderr}"
    );
    // Every problem counted is warned, with what to do where a node does it.
    assert!(
        stderr.contains("warning: 1 non-manifold vertices (sheets touching at a point); a `clean` node splits them"),
        "{stderr}"
    );
    assert!(
        stderr.contains("warning: 1 duplicate faces") && stderr.contains("a `clean` node removes them"),
        "{stderr}"
    );
}

/// `sample info [--json] --pick POINT FILE`.
fn info_pick(json: bool, point: &str, file: &Path) -> std::process::Output {
    let mut args: Vec<&std::ffi::OsStr> = vec!["info".as_ref()];
    if json {
        args.push("--json".as_ref());
    }
    args.extend(["--pick".as_ref(), point.as_ref(), file.as_os_str()]);
    run_sample(&args, Duration::from_secs(60))
}

#[test]
fn pick_names_the_vertex_nearest_a_position() {
    let dir = tempfile::tempdir().unwrap();
    let square = dir.path().join("square.obj");
    std::fs::write(&square, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n").unwrap();
    let out = info_pick(true, "0.9,0.2,0.5", &square);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pick = &json[0]["pick"];
    assert_eq!(
        pick["vertex"], 1,
        "the corner (1, 0, 0) is nearest the point under (0.9, 0.2): {pick}"
    );
    assert!(
        (pick["surface_distance"].as_f64().unwrap() - 0.5).abs() < 1e-6,
        "{pick}"
    );
    // Negative coordinates are not taken for options; a malformed point is a usage error.
    let out = info_pick(false, "-2,0.5,0", &square);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("pick                  vertex 0 at"));
    assert!(pick["coincident_vertices"].as_array().unwrap().is_empty(), "{pick}");
    // An unwelded corner: the pick names the other vertices at its position.
    let split = dir.path().join("split.obj");
    std::fs::write(
        &split,
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 1 5 4\n",
    )
    .unwrap();
    let out = info_pick(false, "1.1,1.1,0", &split);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("pick                  vertex 2 at [1, 1, 0]")
            && stdout.contains("also at this position (the mesh is not welded there): vertices 4"),
        "{stdout}"
    );
    let out = info_pick(false, "1,2", &square);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected three finite numbers X,Y,Z"));
}
