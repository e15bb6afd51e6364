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
use sample_descriptor::scales::{Casting, LADDER, Level, Receivers, Sampling, View};
use sample_descriptor::{Overrides, run_auto_query};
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
    /// Measure retrieval instead: vertices per feature, the shared data folder, signed m = 0.
    pub retrieval: Option<(f32, PathBuf, bool)>,
    /// The paper's single scale (a fraction of the diagonal) instead of the ladder.
    pub radius: Option<f32>,
    /// Heightmaps through the whole mesh at every scale (no level of detail).
    pub exact: bool,
    /// Measure the level of detail's accuracy instead.
    pub lod_accuracy: bool,
    /// Midpoint subdivisions of the mesh first.
    pub subdivide: usize,
    /// Also time the k nearest neighbours and the groups.
    pub repeats: bool,
    /// With `repeats`, the brute force's neighbours too.
    pub brute_force: bool,
}

/// Prints a line, ignoring a closed pipe (`sample bench | head` must not panic).
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// The peak resident memory so far, in MiB (`VmHWM`).
fn peak_rss_mib() -> Option<f64> {
    status_mib("VmHWM:")
}

/// The resident memory now, in MiB (`VmRSS`).
fn rss_mib() -> Option<f64> {
    status_mib("VmRSS:")
}

/// A line of `/proc/self/status` in kB (`VmHWM:`, `VmRSS:`), in MiB; `None` off Linux.
fn status_mib(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Starts [`peak_rss_mib`] again from the resident memory now (Linux: `clear_refs` 5), so
/// that a later stage's peak is its own; false where that cannot be done.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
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

/// A stage's wall and CPU seconds, summed over the scales.
#[derive(Clone, Copy, Default)]
struct StageTime {
    wall: f64,
    cpu: f64,
}

/// A running stage: its start on the wall clock and on the process's CPU clock.
struct StageClock {
    wall: Instant,
    cpu: Option<f64>,
}

impl StageClock {
    fn start() -> StageClock {
        StageClock {
            wall: Instant::now(),
            cpu: cpu_secs(),
        }
    }

    /// Adds the time since the start to `total`; returns the wall seconds.
    fn stop(self, total: &mut StageTime) -> f64 {
        let wall = self.wall.elapsed().as_secs_f64();
        total.wall += wall;
        if let (Some(a), Some(b)) = (self.cpu, cpu_secs()) {
            total.cpu += b - a;
        }
        wall
    }
}

/// At every rung where the receivers are thinned, their frames' and region descriptors'
/// errors against every vertex ([`sample_descriptor::receivers::accuracy`]); where the level
/// of detail simplifies, its size and the region descriptors' errors against the exact path
/// ([`sample_descriptor::lod::accuracy`]).
fn lod_accuracy(mesh: &Mesh, label: &str) -> Result<()> {
    say!(
        "mesh: {label}: {} vertices, {} faces; error = |lod - exact|, relative to |exact| and to the median distance between two descriptors",
        mesh.vertex_count(),
        mesh.triangle_count()
    );
    let adjacency = mesh.vertex_faces();
    let bvh = TriangleBvh::build(mesh);
    for f in LADDER {
        let eps = f * mesh.diagonal();
        match sample_descriptor::receivers::accuracy(mesh, &adjacency, &bvh, eps, 16)? {
            None => say!("  eps {:.2}% diag: every vertex a receiver", 100.0 * f),
            Some(a) => say!(
                "  eps {:.2}% diag: receivers {} of {} vertices; normals off by median {:.3} p99 {:.3} max {:.3} degrees; descriptors relative error median {:.4} p99 {:.4}; against the median distance median {:.4} p99 {:.4} max {:.4} (the exact ones from a vertex to the next: {:.4} / {:.4} / {:.4})",
                100.0 * f,
                a.receivers.0,
                a.receivers.1,
                a.normal_degrees.0,
                a.normal_degrees.1,
                a.normal_degrees.2,
                a.relative.0,
                a.relative.1,
                a.against_spread.0,
                a.against_spread.1,
                a.against_spread.2,
                a.neighbour_change.0,
                a.neighbour_change.1,
                a.neighbour_change.2
            ),
        }
        let Some(lod) = sample_descriptor::lod::for_scale(mesh, eps, 16) else {
            say!(
                "  eps {:.2}% diag: cast exactly (the mesh is not finer than the cells)",
                100.0 * f
            );
            continue;
        };
        let level = Level::new(mesh, &adjacency, eps, Sampling::Thinned)?;
        let a = sample_descriptor::lod::accuracy(mesh, &bvh, &level, 16)?;
        say!(
            "  eps {:.2}% diag: level of detail {} vertices, {} faces; relative error median {:.4} p99 {:.4}; against the median distance median {:.4} p99 {:.4} max {:.4}",
            100.0 * f,
            lod.vertex_count(),
            lod.triangle_count(),
            a.relative.0,
            a.relative.1,
            a.against_spread.0,
            a.against_spread.1,
            a.against_spread.2
        );
    }
    Ok(())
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
    let mut mesh = mesh;
    for _ in 0..args.subdivide {
        mesh = mesh.subdivide_midpoint();
    }
    if args.lod_accuracy {
        return lod_accuracy(&mesh, &label);
    }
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
    let bvh = TriangleBvh::build(&mesh);
    timed("BVH build", t.elapsed().as_secs_f64(), cpu);
    // The default pipeline's ladder, or the paper's single scale at every vertex.
    let (ladder, sampling) = match args.radius {
        Some(f) => (vec![f * mesh.diagonal()], Sampling::Every),
        None => (LADDER.iter().map(|f| f * mesh.diagonal()).collect(), Sampling::Thinned),
    };
    let (t_all, cpu_all) = (Instant::now(), cpu_secs());
    let mut levels = Vec::new();
    let mut descriptors = Vec::new();
    // Each stage's (wall, cpu) seconds summed over the scales: frames, heightmaps, blur.
    let mut stages = [StageTime::default(); 3];
    for eps in ladder {
        let cpu = cpu_secs();
        let clock = StageClock::start();
        // The exact path: heightmaps through the whole mesh, frames and blur at every vertex.
        let receivers = if args.exact {
            Receivers::Every
        } else {
            Receivers::Thinned
        };
        let level = Level::with_receivers(&mesh, &adjacency, eps, sampling, receivers)?;
        let frames_secs = clock.stop(&mut stages[0]);
        let clock = StageClock::start();
        let casting = if args.exact { Casting::Exact } else { Casting::Lod };
        let m = level.moments_cast(&mesh, &bvh, 16, true, casting, &mut |_| true)?;
        let moments_secs = clock.stop(&mut stages[1]);
        let clock = StageClock::start();
        descriptors.push(level.blur_with(&mesh, &m, receivers, &mut |_| true)?);
        let blur_secs = clock.stop(&mut stages[2]);
        let cpu = match (cpu, cpu_secs()) {
            (Some(a), Some(b)) => format!("  (cpu {:.3} s)", b - a),
            _ => String::new(),
        };
        say!(
            "  eps {:.4} ({:.2}% diag), {:>7} sources: frames {:.3} s, heightmaps + Zernike {:.3} s, blur {:.3} s{cpu}",
            eps,
            100.0 * eps / mesh.diagonal(),
            level.source_count(),
            frames_secs,
            moments_secs,
            blur_secs
        );
        levels.push(level);
    }
    for (name, stage) in ["frames", "heightmaps + Zernike", "blur"].iter().zip(&stages) {
        say!(
            "  {:<28} {:>9.3} s   (cpu {:.3} s), every scale",
            name,
            stage.wall,
            stage.cpu
        );
    }
    timed("feature space (all scales)", t_all.elapsed().as_secs_f64(), cpu_all);
    if let (Some((s0, t0)), Some((s1, t1))) = (steal_start, steal_ticks()) {
        let share = 100.0 * (s1 - s0) as f64 / (t1 - t0).max(1) as f64;
        say!("  steal (machine, CPUs taken by the host) during the above: {share:.0}%");
    }
    // On the fixture, a key's centre (its matches are the other keys); else the first vertex
    // with a frame.
    let query_vertex = match key {
        Some(k) => k,
        None => (0..mesh.vertex_count())
            .find(|&v| levels[0].frames.is_valid(v))
            .context("no valid vertex")?,
    };
    // A level builds its query voxels on first use; later queries reuse them.
    let t = Instant::now();
    let views: Vec<View<'_>> = levels.iter().zip(&descriptors).map(|(l, d)| l.view(d)).collect();
    for view in &views {
        view.query_candidates(mesh.positions());
    }
    time("query voxels (once per level)", t.elapsed().as_secs_f64());
    // The scale choice alone (distances, ranking and jump at every level): median of 21.
    let mut runs = Vec::new();
    for _ in 0..21 {
        let t = Instant::now();
        let _ = sample_descriptor::scales::choose(mesh.positions(), &views, query_vertex);
        runs.push(t.elapsed().as_secs_f64());
    }
    runs.sort_by(f64::total_cmp);
    time("query: scale and count choice", runs[runs.len() / 2]);
    let overrides = Overrides {
        k: (args.matches > 0 && args.radius.is_some()).then_some(args.matches),
        ..Overrides::default()
    };
    // The median of 5 whole queries (choice, heightmaps around each match, alpha).
    let mut runs = Vec::new();
    let mut result = None;
    for _ in 0..5 {
        let t = Instant::now();
        result = Some(run_auto_query(
            &mesh,
            &bvh,
            &views,
            16,
            query_vertex,
            &overrides,
            1f32.to_radians(),
        )?);
        runs.push(t.elapsed().as_secs_f64());
    }
    let auto = result.expect("five runs");
    runs.sort_by(f64::total_cmp);
    time(
        &format!(
            "query with alpha ({} matches, eps {:.4})",
            auto.result.matches.len(),
            auto.eps
        ),
        runs[runs.len() / 2],
    );
    let frames = &levels[auto.level].frames;
    let selected = &auto.result.matches;
    let m_eps = auto.eps;
    let result = &auto.result;
    // Propagation (paper Table 2's last columns): exemplar, parameterization, transfer.
    let t = Instant::now();
    let propagated = propagate(&mesh, &adjacency, frames, query_vertex, m_eps, &result.matches);
    match propagated {
        Ok(n) => time(&format!("propagate UVs ({n} vertices)"), t.elapsed().as_secs_f64()),
        Err(e) => say!("  propagation skipped: {e}"),
    }
    say!(
        "  selected {} matches; peak memory {:.0} MiB",
        selected.len(),
        peak_rss_mib().unwrap_or(f64::NAN)
    );
    if args.repeats {
        repeats(&mesh, &bvh, &views, args.brute_force)?;
    }
    Ok(())
}

/// The repeats stages after the feature space: the k nearest neighbours at every scale by the
/// tree (and by the brute force, checked equal, with `brute_force`), then the groups.
fn repeats(mesh: &Mesh, bvh: &TriangleBvh, views: &[View<'_>], brute_force: bool) -> Result<()> {
    use sample_descriptor::knn::{DEFAULT_K, Index, knn};
    use sample_descriptor::scales::SEPARATION;
    let positions = mesh.positions();
    // The stages' own peak: resident memory starts from what the feature space holds.
    let before = rss_mib().unwrap_or(f64::NAN);
    let own_peak = reset_peak_rss();
    let (mut tree_total, mut brute_total) = (0.0, 0.0);
    for view in views {
        let sep = SEPARATION * view.eps;
        let t = Instant::now();
        let tree = knn(positions, view, DEFAULT_K, sep, Index::Tree, &|_| true)?;
        let tree_secs = t.elapsed().as_secs_f64();
        let brute = if brute_force {
            let t = Instant::now();
            let brute = knn(positions, view, DEFAULT_K, sep, Index::BruteForce, &|_| true)?;
            let secs = t.elapsed().as_secs_f64();
            anyhow::ensure!(tree == brute, "the tree and the brute force differ at eps {}", view.eps);
            brute_total += secs;
            format!(", brute force {secs:.3} s (equal)")
        } else {
            String::new()
        };
        say!(
            "  knn (k {DEFAULT_K}) eps {:.4}, {:>7} centres: tree {tree_secs:.3} s{brute}",
            view.eps,
            tree.centres.len()
        );
        tree_total += tree_secs;
    }
    let brute = if brute_force {
        format!(", brute force {brute_total:.3} s")
    } else {
        String::new()
    };
    say!("  knn, every scale: tree {tree_total:.3} s{brute}");
    let (t, cpu) = (Instant::now(), cpu_secs());
    let groups = sample_descriptor::repeats::find(mesh, bvh, views, 16, 1f32.to_radians(), &|_| true)?;
    let secs = t.elapsed().as_secs_f64();
    let sizes: Vec<usize> = groups.iter().map(|g| g.members.len()).collect();
    let cpu = match (cpu, cpu_secs()) {
        (Some(a), Some(b)) => format!(" (cpu {:.3} s)", b - a),
        _ => String::new(),
    };
    say!("  repeats {secs:.3} s{cpu}: groups of {sizes:?}");
    if own_peak {
        say!(
            "  peak memory during knn and repeats {:.0} MiB (resident before them {before:.0} MiB)",
            peak_rss_mib().unwrap_or(f64::NAN)
        );
    } else {
        say!("  peak memory {:.0} MiB", peak_rss_mib().unwrap_or(f64::NAN));
    }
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
        eprintln!("error: sample bench: cannot set {n} threads: {e}");
        return ExitCode::from(2);
    }
    let say = |line: String| say!("{line}");
    let result = match (args.warm_runs, args.watch_saves) {
        _ if args.retrieval.is_some() => {
            let (per_feature, data, signed) = args.retrieval.clone().expect("checked");
            crate::bench_retrieval::run(per_feature, &data, args.radius, signed, &say)
        }
        (Some(runs), _) => crate::bench_cache::warm_run(args.mesh.as_deref(), args.vertices, runs.max(1), &say),
        (None, Some(saves)) => {
            crate::bench_cache::watch_latency(args.mesh.as_deref(), args.vertices, saves.max(1), &say)
        }
        (None, None) => run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: sample bench: {e:#}");
            ExitCode::FAILURE
        }
    }
}
