//! Loading speed: a generated 1M-triangle binary PLY (written once to a temporary folder) and
//! the largest meshes of `../shared/data` when that folder is present. Throughput is reported
//! in bytes of file per second.
//!
//! Run: `cargo bench -p sample-mesh-io --bench load`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use divan::counter::BytesCount;
use glam::Vec3;
use sample_mesh::Mesh;

fn main() {
    divan::main();
}

/// A 708x708 grid: 501,264 vertices and 1,000,000 triangles, with normals.
fn generated_ply() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let n = 708u32;
        let mut positions = Vec::with_capacity((n * n) as usize);
        for y in 0..n {
            for x in 0..n {
                let (fx, fy) = (x as f32 / n as f32, y as f32 / n as f32);
                positions.push(Vec3::new(fx, fy, (fx * 40.0).sin() * (fy * 30.0).cos() * 0.02));
            }
        }
        let mut triangles = Vec::new();
        'outer: for y in 0..n - 1 {
            for x in 0..n - 1 {
                let i = y * n + x;
                triangles.push([i, i + 1, i + n]);
                if triangles.len() == 1_000_000 {
                    break 'outer;
                }
                triangles.push([i + 1, i + n + 1, i + n]);
                if triangles.len() == 1_000_000 {
                    break 'outer;
                }
            }
        }
        let mut mesh = Mesh::new(positions, triangles).unwrap();
        let normals = mesh.area_weighted_normals(&mesh.vertex_faces());
        mesh.set_normals(Some(normals)).unwrap();
        let dir = std::env::temp_dir().join(format!("sample-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("grid_1m.ply");
        sample_mesh_io::save(&mesh, &path, &Default::default()).unwrap();
        path
    })
}

fn bench_file(bencher: divan::Bencher, path: &Path) {
    let len = std::fs::metadata(path).unwrap().len();
    bencher.counter(BytesCount::new(len)).bench(|| {
        sample_mesh_io::load(divan::black_box(path))
            .unwrap()
            .mesh
            .vertex_count()
    });
}

#[divan::bench(sample_count = 10)]
fn binary_ply_1m_triangles(bencher: divan::Bencher) {
    bench_file(bencher, generated_ply());
}

const SHARED: &[&str] = &[
    "formats/pmp_amo_binary.off",
    "classic/oded_skull.obj",
    "classic/alec_ogre.obj",
    "classic/libigl_armadillo.obj",
    "formats/alec_igea_tristrips.ply",
    "repeated/assimp_2CylinderEngine.glb",
];

#[divan::bench(args = SHARED, sample_count = 5)]
fn shared_data(bencher: divan::Bencher, rel: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if !path.is_file() {
        println!("skipping {rel}: ../shared/data is absent");
        bencher.bench(|| ());
        return;
    }
    bench_file(bencher, &path);
}
