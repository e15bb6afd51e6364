//! `sample bench`: per-stage timings of the feature space and a query, on a mesh file or on
//! a generated planted fixture of any size, with a chosen thread count, and the process's
//! peak memory. Benchmarks measure; tests never assert on time.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use sample_descriptor::bvh::TriangleBvh;
use sample_descriptor::fixture::Fixture;
use sample_descriptor::frames::compute_frames;
use sample_descriptor::query::Selection;
use sample_descriptor::{DescriptorParams, QueryParams, blur, moments_timed, run_query};
use sample_mesh::Mesh;

/// What to measure on.
pub(crate) struct BenchArgs {
    pub mesh: Option<PathBuf>,
    pub vertices: usize,
    pub threads: Option<usize>,
    pub matches: usize,
    /// Measure the persistent cache instead: this many warm runs.
    pub warm_runs: Option<usize>,
    /// Measure `sample watch` instead: this many saves.
    pub watch_saves: Option<usize>,
}

/// Prints a line, ignoring a closed pipe (`sample bench | head` must not panic).
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn run(args: &BenchArgs) -> Result<()> {
    let (mesh, label): (Mesh, String) = match &args.mesh {
        Some(path) => (sample_mesh_io::load(path)?.mesh, path.display().to_string()),
        None => {
            let fixture = Fixture::generate(7, 60, 60, args.vertices);
            (
                fixture.mesh,
                format!("generated fixture ({} requested vertices)", args.vertices),
            )
        }
    };
    say!(
        "mesh: {label}: {} vertices, {} faces; threads: {}",
        mesh.vertex_count(),
        mesh.triangle_count(),
        rayon::current_num_threads()
    );
    let time = |name: &str, secs: f64| say!("  {name:<28} {:>9.3} s", secs);
    let t = Instant::now();
    let adjacency = mesh.vertex_faces();
    let frames = compute_frames(&mesh, &adjacency);
    time("frames (normals, curvature)", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let bvh = TriangleBvh::build(&mesh);
    time("BVH build", t.elapsed().as_secs_f64());
    let params = DescriptorParams::default();
    let (m, timings) = moments_timed(&mesh, &frames, &bvh, &params).context("moments")?;
    time("heightmaps", timings.heightmap_secs);
    time("Zernike moments", timings.zernike_secs);
    let t = Instant::now();
    let descriptors = blur::region_blur(mesh.positions(), &m.values, &m.valid, m.eps);
    time("region blur", t.elapsed().as_secs_f64());
    let query_vertex = (0..mesh.vertex_count())
        .find(|&v| frames.is_valid(v))
        .context("no valid vertex")?;
    let selection = Selection {
        threshold: None,
        k: Some(args.matches),
        separation: 2.0 * m.eps,
    };
    // A query is fast: report the median of 21 runs rather than one cold run.
    let mut runs = Vec::new();
    let mut selected = Vec::new();
    for _ in 0..21 {
        let t = Instant::now();
        let d = sample_descriptor::query::distances(&descriptors, query_vertex);
        selected = sample_descriptor::query::select(mesh.positions(), &d, query_vertex, &selection);
        runs.push(t.elapsed().as_secs_f64());
    }
    runs.sort_by(f64::total_cmp);
    time("query: distances + select", runs[runs.len() / 2]);
    if std::env::var_os("SAMPLE_BENCH_SPLIT").is_some() {
        let t = Instant::now();
        let d = sample_descriptor::query::distances(&descriptors, query_vertex);
        let a = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let s = sample_descriptor::query::select(mesh.positions(), &d, query_vertex, &selection);
        say!(
            "  split: distances {:.4} s, select {:.4} s ({})",
            a,
            t.elapsed().as_secs_f64(),
            s.len()
        );
    }
    let q = QueryParams {
        vertex: query_vertex,
        selection,
        angle_step: 1f32.to_radians(),
    };
    let t = Instant::now();
    let result = run_query(&mesh, &frames, &bvh, &descriptors, m.eps, params.resolution, &q)?;
    let whole = t.elapsed().as_secs_f64();
    time(&format!("query with alpha ({} matches)", result.matches.len()), whole);
    say!(
        "  selected {} matches; peak memory {:.0} MiB",
        selected.len(),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}

pub(crate) fn main(args: BenchArgs) -> ExitCode {
    if let Some(n) = args.threads
        && let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global()
    {
        eprintln!("sample bench: cannot set {n} threads: {e}");
        return ExitCode::from(2);
    }
    let say = |line: String| say!("{line}");
    let result = match (args.warm_runs, args.watch_saves) {
        (Some(runs), _) => crate::bench_cache::warm_run(args.mesh.as_deref(), args.vertices, runs.max(1), &say),
        (None, Some(saves)) => {
            crate::bench_cache::watch_latency(args.mesh.as_deref(), args.vertices, saves.max(1), &say)
        }
        (None, None) => run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sample bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}
