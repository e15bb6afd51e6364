//! load(write(m)) == m for every format sample writes, on random meshes with every attribute.

use glam::{Vec2, Vec3};
use proptest::prelude::*;
use sample_mesh::Mesh;

use crate::{SaveOptions, load, save};

fn mesh_strategy() -> impl Strategy<Value = Mesh> {
    (3usize..40).prop_flat_map(|n| {
        let pos = prop::collection::vec(prop::array::uniform3(-1e4f32..1e4), n);
        let tris = prop::collection::vec(prop::array::uniform3(0..n as u32), 1..60);
        let normals = prop::option::of(prop::collection::vec(prop::array::uniform3(-1f32..1.0), n));
        let uvs = prop::option::of(prop::collection::vec(prop::array::uniform2(-2f32..2.0), n));
        // Colours on the 8-bit grid, which is what PLY stores.
        let colors = prop::option::of(prop::collection::vec(prop::array::uniform3(0u8..=255), n));
        let field = prop::option::of(prop::collection::vec(-1e6f32..1e6, n));
        (pos, tris, normals, uvs, colors, field).prop_map(|(p, t, nn, uv, c, f)| {
            let mut m = Mesh::new(p.into_iter().map(Vec3::from_array).collect(), t).unwrap();
            m.set_normals(nn.map(|v| v.into_iter().map(Vec3::from_array).collect()))
                .unwrap();
            m.set_uvs(uv.map(|v| v.into_iter().map(Vec2::from_array).collect()))
                .unwrap();
            m.set_colors(c.map(|v| {
                v.into_iter()
                    .map(|c| Vec3::from_array(c.map(|x| f32::from(x) / 255.0)))
                    .collect()
            }))
            .unwrap();
            if let Some(f) = f {
                m.set_field("distance", f).unwrap();
            }
            m
        })
    })
}

fn roundtrip(m: &Mesh, ext: &str) -> Mesh {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("m.{ext}"));
    save(m, &path, &SaveOptions::default()).unwrap();
    let loaded = load(&path).unwrap();
    // Nothing but the target is left in the folder: the temporary file was renamed.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    loaded.mesh
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn ply_roundtrip(m in mesh_strategy()) {
        prop_assert_eq!(roundtrip(&m, "ply"), m);
    }

    #[test]
    fn glb_roundtrip(m in mesh_strategy()) {
        prop_assert_eq!(roundtrip(&m, "glb"), m);
    }

    #[test]
    fn obj_roundtrip(m in mesh_strategy()) {
        // OBJ has no per-vertex fields: those are dropped with a warning.
        let mut expected = m.clone();
        expected.remove_field("distance");
        prop_assert_eq!(roundtrip(&m, "obj"), expected);
    }
}

#[test]
fn obj_with_texture_writes_mtl() {
    let dir = tempfile::tempdir().unwrap();
    let texture = dir.path().join("tex.png");
    std::fs::write(&texture, b"not really a png").unwrap();
    let mut m = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]).unwrap();
    m.set_uvs(Some(vec![Vec2::ZERO, Vec2::X, Vec2::Y])).unwrap();
    let path = dir.path().join("out.obj");
    save(
        &m,
        &path,
        &SaveOptions {
            texture: Some(texture.clone()),
        },
    )
    .unwrap();
    let mtl = std::fs::read_to_string(dir.path().join("out.mtl")).unwrap();
    assert!(mtl.contains("map_Kd tex.png"), "{mtl}");
    let loaded = load(&path).unwrap();
    assert_eq!(loaded.mesh, m);
    assert_eq!(loaded.texture.unwrap().file_name().unwrap(), "tex.png");
}

#[test]
fn save_refuses_unknown_extension_and_bad_field_names() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]).unwrap();
    assert!(save(&m, &dir.path().join("m.xyz"), &SaveOptions::default()).is_err());
    m.set_field("two words", vec![0.0; 3]).unwrap();
    let err = save(&m, &dir.path().join("m.ply"), &SaveOptions::default()).unwrap_err();
    assert!(err.to_string().contains("two words"));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// A grid of `n` x `n` vertices, two triangles per cell.
fn grid(n: u32) -> Mesh {
    let positions = (0..n * n)
        .map(|i| Vec3::new((i % n) as f32, (i / n) as f32, 0.0))
        .collect();
    let mut triangles = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let i = y * n + x;
            triangles.push([i, i + 1, i + n]);
            triangles.push([i + 1, i + n + 1, i + n]);
        }
    }
    Mesh::new(positions, triangles).unwrap()
}

/// A mesh of several MiB reports its progress as it is written, in every format: rising
/// fractions below 1 that get near the end (the OBJ's is an estimate).
#[test]
fn saving_a_large_mesh_reports_rising_progress() {
    let m = grid(400);
    let dir = tempfile::tempdir().unwrap();
    for ext in ["ply", "glb", "obj"] {
        let seen = std::cell::RefCell::new(Vec::new());
        let path = dir.path().join(format!("m.{ext}"));
        crate::save_with_progress(&m, &path, &SaveOptions::default(), &|f| seen.borrow_mut().push(f)).unwrap();
        let seen = seen.into_inner();
        assert!(seen.len() >= 3, "{ext}: {seen:?}");
        assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{ext}: {seen:?}");
        assert!(seen.iter().all(|&f| (0.0..1.0).contains(&f)), "{ext}: {seen:?}");
        assert!(*seen.last().unwrap() > 0.5, "{ext}: {seen:?}");
    }
}

/// Parsing a large OBJ reports rising fractions of its text as it goes.
#[test]
fn loading_a_large_obj_reports_rising_progress() {
    let m = grid(400);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.obj");
    save(&m, &path, &SaveOptions::default()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let seen = std::cell::RefCell::new(Vec::new());
    let loaded = crate::load_bytes_with_progress(&path, &bytes, &|f| seen.borrow_mut().push(f)).unwrap();
    assert_eq!(loaded.mesh, m);
    let seen = seen.into_inner();
    assert!(seen.len() >= 5, "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert!(seen.iter().all(|&f| (0.0..1.0).contains(&f)), "{seen:?}");
    assert!(*seen.last().unwrap() > 0.8, "{seen:?}");
}

#[test]
fn gzip_is_read_transparently() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.off.gz");
    let mut gz = flate2::write::GzEncoder::new(std::fs::File::create(&path).unwrap(), flate2::Compression::fast());
    gz.write_all(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").unwrap();
    gz.finish().unwrap();
    let loaded = load(&path).unwrap();
    assert_eq!(loaded.mesh.vertex_count(), 3);
    assert_eq!(loaded.format, crate::Format::Off);
}

/// Every input a fuzz target ever found (kept in `fuzz/regressions/<target>/`) still loads or
/// is refused without a panic.
#[test]
fn fuzz_regressions_replay() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions");
    for target in ["load_obj", "load_ply", "load_gltf", "load_off", "load_stl"] {
        let ext = target.trim_start_matches("load_");
        let dir = root.join(target);
        let mut replayed = 0;
        for input in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let bytes = std::fs::read(input.path()).unwrap();
            let name = std::path::PathBuf::from(format!("/nonexistent-fuzz-dir/input.{ext}"));
            let _ = crate::load_bytes(&name, &bytes);
            replayed += 1;
        }
        println!("{target}: replayed {replayed} fuzz regressions");
        // A folder moved or emptied would otherwise pass with nothing replayed.
        assert!(
            replayed >= 1,
            "no fuzz regressions for {target} under {}",
            dir.display()
        );
    }
}
