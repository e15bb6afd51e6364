//! The project's own malformed files, one per class of bad input, written to a temporary folder
//! so that they run on a fresh clone: each is refused with the file, the place and the problem,
//! quickly and without a panic.

use std::path::Path;
use std::time::Duration;

use base64::Engine as _;

use crate::support::run_sample;

/// (file name, content, what the message must contain besides the path)
fn cases() -> Vec<(&'static str, Vec<u8>, Vec<&'static str>)> {
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let floats = |v: &[f32]| v.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>();
    let tri = floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let gltf = |extra_json: &str, data: &[u8], accessor: &str| {
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
            "buffers":[{{"byteLength":{len},"uri":"data:application/octet-stream;base64,{data}"}}],
            "bufferViews":[{{"buffer":0,"byteLength":{len}}}],
            "accessors":[{accessor}]{extra_json}}}"#,
            len = data.len(),
            data = b64(data),
        )
        .into_bytes()
    };
    let pos_accessor = r#"{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}"#;
    let mut binary_ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    binary_ply.extend(floats(&[0.0, 0.0, 0.0, 1.0, f32::NAN, 0.0, 0.0, 1.0, 0.0]));
    binary_ply.extend([3u8, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
    let mut truncated_stl = vec![0u8; 80];
    truncated_stl.extend(1000u32.to_le_bytes());
    truncated_stl.extend([0u8; 50]);
    let mut glb_long = b"glTF".to_vec();
    glb_long.extend(2u32.to_le_bytes());
    glb_long.extend(4_000_000_000u32.to_le_bytes());
    glb_long.extend(16u32.to_le_bytes());
    glb_long.extend(b"JSON{}              ");

    vec![
        ("two_vertex_face.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n".to_vec(), vec!["line 4", "at least 3 vertices"]),
        ("one_vertex_face.obj", b"v 0 0 0\nf 1\n".to_vec(), vec!["line 2", "at least 3 vertices"]),
        ("index_out_of_range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n".to_vec(), vec!["line 4", "out of range"]),
        ("index_zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n".to_vec(), vec!["line 4", "index 0"]),
        ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), vec!["vertex 1", "non-finite"]),
        ("inf.obj", b"v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), vec!["vertex 1", "non-finite"]),
        ("points.obj", b"v 0 0 0\nv 1 0 0\np 1 2\n".to_vec(), vec!["point cloud"]),
        ("huge.ply", b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n".to_vec(), vec!["element vertex", "claims"]),
        ("nan.ply", binary_ply, vec!["vertex 1", "non-finite"]),
        ("ply_face_range.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n".to_vec(), vec!["face 0", "out of range"]),
        ("ply_points.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n".to_vec(), vec!["point cloud"]),
        ("ply_truncated.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0".to_vec(), vec!["element vertex", "claims"]),
        ("ply_no_end.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n".to_vec(), vec!["header", "end_header"]),
        ("huge.off", b"OFF\n353535235358 6 0\n0 0 0\n".to_vec(), vec!["line 2", "claims 353535235358 vertices"]),
        ("off_range.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n".to_vec(), vec!["face 0", "out of range"]),
        ("off_claims.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n".to_vec(), vec!["line 2", "claims 3 vertices"]),
        ("off_short.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n# a comment long enough to pass the size bound\n".to_vec(), vec!["vertex 2", "the file ends"]),
        ("truncated.stl", truncated_stl, vec!["header", "claims 1000 triangles"]),
        ("two_corner.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\nendsolid\n".to_vec(), vec!["line 6", "3 vertices"]),
        ("overrun.gltf", gltf("", &tri[..24], pos_accessor), vec!["accessors[0]", "needs 36 bytes"]),
        ("indices_range.gltf", {
            let mut data = tri.clone();
            data.extend([0u16, 1, 9].iter().flat_map(|i| i.to_le_bytes()));
            format!(
                r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
                "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
                "buffers":[{{"byteLength":42,"uri":"data:application/octet-stream;base64,{}"}}],
                "bufferViews":[{{"buffer":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
                "accessors":[{pos_accessor},{{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#,
                b64(&data)
            )
            .into_bytes()
        }, vec!["face 0", "vertex index 9 out of range"]),
        ("wrong_type.gltf", gltf("", &tri, r#"{"bufferView":0,"componentType":5123,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}"#), vec!["accessors[0]", "componentType"]),
        ("nan.gltf", gltf("", &floats(&[0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]), pos_accessor), vec!["vertex 1", "non-finite"]),
        (
            "zero_scale.gltf",
            String::from_utf8(gltf("", &tri, pos_accessor))
                .unwrap()
                .replace(r#""nodes":[{"mesh":0}]"#, r#""nodes":[{"mesh":0,"scale":[1,0,1]}]"#)
                .into_bytes(),
            vec!["nodes[0]", "`scale` [1.0, 0.0, 1.0]", "collapse"],
        ),
        ("outside.gltf", br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":4,"uri":"../../../../etc/passwd"}]}"#.to_vec(), vec!["buffers[0]", "leaves the model's folder"]),
        ("absolute.gltf", br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":4,"uri":"/etc/passwd"}]}"#.to_vec(), vec!["buffers[0]", "absolute"]),
        ("loop.gltf", br#"{"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"children":[1]},{"children":[0]}]}"#.to_vec(), vec!["nodes[0]", "loop"]),
        ("draco.gltf", br#"{"asset":{"version":"2.0"},"extensionsUsed":["KHR_draco_mesh_compression"],"extensionsRequired":["KHR_draco_mesh_compression"]}"#.to_vec(), vec!["not supported", "KHR_draco_mesh_compression"]),
        ("long.glb", glb_long, vec!["GLB header", "declares 4000000000 bytes"]),
        ("syntax.gltf", b"{\"asset\": {\"version\": \"2.0\"},\n  \"nodes\": [ }".to_vec(), vec!["JSON line 2"]),
        ("empty.obj", Vec::new(), vec!["no triangles"]),
        ("whitespace.obj", b" \n\t\n  \r\n".to_vec(), vec!["no triangles"]),
        ("comments.obj", b"# only\n# comments\n".to_vec(), vec!["no triangles"]),
        ("objects.obj", b"o first\ng part\no second\n".to_vec(), vec!["no triangles"]),
        (
            "no_faces.obj",
            b"o part\nv 0 0 0\nv 1 0 0\nv 0 1 0\no other\nv 0 0 1\n".to_vec(),
            vec!["4 vertices and no faces"],
        ),
        ("empty.ply", Vec::new(), vec!["header"]),
        (
            "version.ply",
            b"ply\nformat ascii 9.9\nelement vertex 0\nend_header\n".to_vec(),
            vec!["header line 2", "format version `9.9`"],
        ),
        (
            "twice.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float x\nend_header\n0 0 0\n"
                .to_vec(),
            vec!["header line 6", "property `x` is declared twice"],
        ),
        ("empty.stl", Vec::new(), vec!["header"]),
        ("empty.off", Vec::new(), vec!["empty file"]),
        ("empty.glb", Vec::new(), vec!["JSON"]),
    ]
}

#[test]
fn every_malformed_file_is_refused_with_file_place_and_problem() {
    let dir = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for (name, content, want) in cases() {
        let path = dir.path().join(name);
        std::fs::write(&path, &content).unwrap();
        match sample_mesh_io::load(&path) {
            Ok(_) => failures.push(format!("{name}: loaded")),
            Err(e) => {
                let msg = e.to_string();
                if !msg.starts_with(&path.display().to_string()) {
                    failures.push(format!("{name}: message does not start with the path: {msg}"));
                }
                for w in &want {
                    if !msg.contains(w) {
                        failures.push(format!("{name}: `{w}` missing from: {msg}"));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn mtllib_outside_the_folder_is_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("escape.obj");
    std::fs::write(
        &path,
        "mtllib ../../../../etc/passwd\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let loaded = sample_mesh_io::load(&path).unwrap();
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| w.contains("refusing") && w.contains("passwd")),
        "{:?}",
        loaded.warnings
    );
    assert!(loaded.texture.is_none());
}

#[test]
fn the_binary_exits_1_with_a_line_per_refusal() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![std::ffi::OsString::from("info")];
    let mut refused = Vec::new();
    for (name, content, _) in cases() {
        let path = dir.path().join(name);
        std::fs::write(&path, &content).unwrap();
        args.push(path.clone().into_os_string());
        refused.push(path);
    }
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = run_sample(&args, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    for path in refused {
        let p = path.display().to_string();
        assert!(
            stderr.lines().any(|l| l.starts_with(&format!("error: {p}"))),
            "no line for {}",
            Path::new(&p).display()
        );
    }
}

/// A FIFO would block a read forever and `/dev/zero` never ends it: both are refused before a
/// byte is read, as a mesh (`info`), through a symbolic link, and as a graph's mesh (`run`).
#[cfg(unix)]
#[test]
fn special_files_are_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.obj");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    let zero = dir.path().join("zero.obj");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let mut files = vec![zero.clone()];
    if made.is_ok_and(|s| s.success()) {
        // As the graph file itself, too.
        let out = run_sample(&["check".as_ref(), fifo.as_os_str()], Duration::from_secs(20));
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("not a regular file"));
        // As the graph `sample edit` opens (in a thread: a regression would block, not fail).
        let (tx, rx) = std::sync::mpsc::channel();
        let graph = fifo.clone();
        std::thread::spawn(move || {
            let _ = tx.send(sample_graph_file::read(&graph).map(|_| ()).map_err(|e| e.to_string()));
        });
        let read = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("reading a FIFO graph returned");
        assert!(read.is_err_and(|e| e.contains("not a regular file")));
        // As an OBJ's material library: the mesh loads, the library is refused with a warning.
        let obj = dir.path().join("with_pipe.obj");
        std::fs::write(&obj, "mtllib pipe.obj\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let out = run_sample(&["info".as_ref(), obj.as_os_str()], Duration::from_secs(20));
        assert_eq!(out.status.code(), Some(0));
        assert!(String::from_utf8_lossy(&out.stderr).contains("not a regular file"));
        files.push(fifo);
    } else {
        println!("notice: mkfifo is unavailable: only /dev/zero is tried");
    }
    for file in &files {
        let out = run_sample(&["info".as_ref(), file.as_os_str()], Duration::from_secs(20));
        assert_eq!(out.status.code(), Some(1), "{}", file.display());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&file.display().to_string()) && stderr.contains("not a regular file"),
            "{stderr}"
        );
        let graph = dir.path().join("g.ron");
        std::fs::write(
            &graph,
            format!(
                "(format: 1, nodes: {{\"mesh\": (kind: \"load\", params: {{\"path\": {:?}}})}})",
                file.display().to_string()
            ),
        )
        .unwrap();
        let out = run_sample(
            &["run".as_ref(), graph.as_os_str(), "--no-cache".as_ref()],
            Duration::from_secs(20),
        );
        assert_ne!(out.status.code(), Some(0));
        let all = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(all.contains("not a regular file"), "{all}");
    }
}

/// What loads but is suspect says so: stored normals of zero length, and a triangle strip
/// too short to make a triangle (beside a primitive that does).
#[test]
fn zero_normals_and_empty_strips_are_warned() {
    let floats = |v: &[f32]| v.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>();
    let mut data = floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    data.extend(floats(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]));
    data.extend([0u8, 0, 0, 0]);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0,"NORMAL":1}}}},
                                  {{"attributes":{{"POSITION":0}},"indices":2,"mode":5}}]}}],
        "buffers":[{{"byteLength":{len},"uri":"data:application/octet-stream;base64,{b64}"}}],
        "bufferViews":[{{"buffer":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":36}},
                       {{"buffer":0,"byteOffset":72,"byteLength":4}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
                     {{"bufferView":1,"componentType":5126,"count":3,"type":"VEC3"}},
                     {{"bufferView":2,"componentType":5125,"count":1,"type":"SCALAR"}}]}}"#,
        len = data.len(),
        b64 = base64::engine::general_purpose::STANDARD.encode(&data),
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("suspect.gltf");
    std::fs::write(&path, json).unwrap();
    let loaded = sample_mesh_io::load(&path).unwrap();
    assert_eq!(loaded.mesh.triangle_count(), 1);
    let warned = |what: &str| loaded.warnings.iter().any(|w| w.contains(what));
    assert!(
        warned("primitives[0]: 1 of 3 NORMAL values have zero length"),
        "{:?}",
        loaded.warnings
    );
    assert!(
        warned("primitives[1]: a TriangleStrip of 1 indices makes no triangle"),
        "{:?}",
        loaded.warnings
    );
}
