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

/// CPU seconds this process has used (user and system, all threads), from `/proc/self/stat`
/// (in USER_HZ ticks, 100 per second on Linux); `None` off Linux.
fn cpu_secs() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The machine's (steal, total) CPU ticks from `/proc/stat`: time a virtual machine's CPUs
/// were ready but ran someone else's work. Wall times measured while the share is high say
/// more about the host than about this program.
fn steal_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    let values: Vec<u64> = line.split_whitespace().skip(1).filter_map(|v| v.parse().ok()).collect();
    let steal = *values.get(7)?;
    // Guest time is already counted in user time.
    Some((steal, values.iter().take(8).sum()))
}

fn run(args: &BenchArgs) -> Result<()> {
    let (mesh, label, key): (Mesh, String, Option<usize>) = match &args.mesh {
        Some(path) => (sample_mesh_io::load(path)?.mesh, path.display().to_string(), None),
        None => {
            let fixture = Fixture::generate(7, 60, 60, args.vertices);
            let key = fixture.centre_vertex(0);
            (
                fixture.mesh,
                format!("generated fixture ({} requested vertices)", args.vertices),
                Some(key),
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
    // Wall time, then the CPU time of all threads since `cpu`.
    let timed = |name: &str, secs: f64, cpu: Option<f64>| match (cpu, cpu_secs()) {
        (Some(a), Some(b)) => say!("  {name:<28} {secs:>9.3} s   (cpu {:.3} s)", b - a),
        _ => time(name, secs),
    };
    let steal_start = steal_ticks();
    let (t, cpu) = (Instant::now(), cpu_secs());
    let adjacency = mesh.vertex_faces();
    let frames = compute_frames(&mesh, &adjacency);
    timed("frames (normals, curvature)", t.elapsed().as_secs_f64(), cpu);
    let (t, cpu) = (Instant::now(), cpu_secs());
    let bvh = TriangleBvh::build(&mesh);
    timed("BVH build", t.elapsed().as_secs_f64(), cpu);
    let params = DescriptorParams::default();
    let cpu = cpu_secs();
    let (m, timings) = moments_timed(&mesh, &frames, &bvh, &params).context("moments")?;
    time("heightmaps", timings.heightmap_secs);
    time("Zernike moments", timings.zernike_secs);
    timed(
        "heightmaps + Zernike",
        timings.heightmap_secs + timings.zernike_secs,
        cpu,
    );
    let (t, cpu) = (Instant::now(), cpu_secs());
    let descriptors = blur::region_blur(mesh.positions(), &m.values, &m.valid, m.eps);
    timed("region blur", t.elapsed().as_secs_f64(), cpu);
    if let (Some((s0, t0)), Some((s1, t1))) = (steal_start, steal_ticks()) {
        let share = 100.0 * (s1 - s0) as f64 / (t1 - t0).max(1) as f64;
        say!("  steal (machine, CPUs taken by the host) during the above: {share:.0}%");
    }
    // On the fixture, a key's centre (its matches are the other keys); else the first vertex
    // with a frame.
    let query_vertex = match key {
        Some(k) => k,
        None => (0..mesh.vertex_count())
            .find(|&v| frames.is_valid(v))
            .context("no valid vertex")?,
    };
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
    // The median of 5 whole queries (distances, selection, heightmaps around each match, alpha).
    let mut runs = Vec::new();
    let mut result = None;
    for _ in 0..5 {
        let t = Instant::now();
        result = Some(run_query(
            &mesh,
            &frames,
            &bvh,
            &descriptors,
            m.eps,
            params.resolution,
            &q,
        )?);
        runs.push(t.elapsed().as_secs_f64());
    }
    let result = result.expect("five runs");
    runs.sort_by(f64::total_cmp);
    time(
        &format!("query with alpha ({} matches)", result.matches.len()),
        runs[runs.len() / 2],
    );
    // Propagation (paper Table 2's last columns): exemplar, parameterization, transfer.
    let t = Instant::now();
    let propagated = propagate(&mesh, &adjacency, &frames, query_vertex, m.eps, &result.matches);
    match propagated {
        Ok(n) => time(&format!("propagate UVs ({n} vertices)"), t.elapsed().as_secs_f64()),
        Err(e) => say!("  propagation skipped: {e}"),
    }
    say!(
        "  selected {} matches; peak memory {:.0} MiB",
        selected.len(),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(())
}

/// The exemplar around the query, its mean value UVs, and their transfer onto every match
/// (what the `exemplar`, `parameterize` and `propagate` nodes do); returns the vertices reached.
fn propagate(
    mesh: &Mesh,
    adjacency: &sample_mesh::VertexFaces,
    frames: &sample_descriptor::frames::Frames,
    query: usize,
    eps: f32,
    matches: &[sample_descriptor::Match],
) -> Result<usize> {
    use sample_propagate::transfer::{Frame, PlaneLocator, Target, assign, interpolate};
    let frame = |v: usize| Frame {
        origin: mesh.positions()[v],
        tangent: frames.tangent[v],
        bitangent: frames.bitangent[v],
        normal: frames.normal[v],
    };
    let patch = sample_propagate::patch::patch(mesh, adjacency, query as u32, eps)?;
    let boundary = patch.check_disc()?;
    let positions: Vec<_> = patch.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
    let exemplar = frame(query);
    let uv = sample_propagate::mvc::mean_value_uvs(&positions, &patch, &boundary, exemplar.tangent)?;
    let flat: Vec<f32> = uv.iter().flat_map(|u| u.to_array()).collect();
    let locator = PlaneLocator::new(&exemplar, &positions, &patch);
    let targets: Vec<Target> = matches
        .iter()
        .map(|m| Target {
            centre: m.vertex,
            frame: frame(m.vertex as usize),
            angle: m.angle,
            mirrored: m.mirrored,
        })
        .collect();
    let assigned = assign(mesh, adjacency, &locator, &targets, eps);
    let mut uvs = vec![glam::Vec2::ZERO; mesh.vertex_count()];
    for a in &assigned {
        let v = interpolate(&flat, 2, &a.source);
        uvs[a.vertex as usize] = glam::Vec2::new(v[0], v[1]);
    }
    Ok(assigned.len())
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
