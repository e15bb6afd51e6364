//! The cache measured as a user meets it, on a graph of the paper's pipeline over a mesh (a
//! file, or the generated fixture written to a temporary folder):
//! - `sample bench --warm-run`: the graph is run cold in a new process, then re-run in new
//!   processes, each with another `similar.threshold`; the wall time of each process and what
//!   its log says was computed are reported.
//! - `sample bench --watch-latency`: `sample watch` runs on the warm graph while its
//!   `similar.threshold` is saved again and again (atomically, as editors do); the time from
//!   each save to the new matches file is reported.

use std::io::BufRead as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use sample_descriptor::fixture::Fixture;

/// Runs `sample run` in a new process; returns the wall time, the nodes it computed and the
/// seconds it spent reading cached values.
fn run_process(graph: &Path, log: &Path, extra: &[String]) -> Result<(f64, Vec<String>, f64)> {
    let exe = std::env::current_exe().context("this program's path")?;
    let t = Instant::now();
    let out = Command::new(exe)
        .arg("run")
        .arg(graph)
        .arg("--log-json")
        .arg(log)
        .args(extra)
        .output()
        .context("starting `sample run`")?;
    let secs = t.elapsed().as_secs_f64();
    if !out.status.success() {
        bail!("sample run failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let mut computed = Vec::new();
    for line in std::fs::read_to_string(log)?.lines() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        if v["status"] == "computed" {
            computed.push(v["node"].as_str().unwrap_or("?").to_owned());
        }
    }
    let read = String::from_utf8_lossy(&out.stderr)
        .lines()
        .find_map(|l| {
            l.strip_prefix("read cached values in ")?
                .strip_suffix(" s")?
                .parse()
                .ok()
        })
        .unwrap_or(0.0);
    Ok((secs, computed, read))
}

/// A temporary folder with the mesh and the graph; the graph file's path and its text with
/// `THRESHOLD` where the threshold goes.
fn setup(mesh: Option<&Path>, vertices: usize) -> Result<(tempfile::TempDir, PathBuf, String)> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path();
    let (mesh_path, query) = match mesh {
        Some(p) => {
            let m = sample_mesh_io::load(p)?.mesh;
            (p.canonicalize()?, m.vertex_count() / 2)
        }
        None => {
            let f = Fixture::generate(7, 60, 60, vertices);
            let path = dir.join("fixture.ply");
            sample_mesh_io::save(&f.mesh, &path, &Default::default())?;
            (path, f.centre_vertex(0))
        }
    };
    let graph = dir.join("similar.ron");
    let text = format!(
        r#"(
    format: 1,
    nodes: {{
        "mesh": (kind: "load", params: {{"path": {mesh:?}}}),
        "heightmap": (kind: "heightmap", inputs: {{"mesh": "mesh"}}),
        "zernike": (kind: "zernike", inputs: {{"heightmaps": "heightmap"}}),
        "blur": (kind: "region_blur", inputs: {{"heightmaps": "heightmap", "moments": "zernike"}}),
        "similar": (kind: "similar", params: {{"query": {query}, "threshold": THRESHOLD, "k": 60}},
            inputs: {{"heightmaps": "heightmap", "descriptors": "blur"}}),
        "colorize": (kind: "colorize", inputs: {{"mesh": "similar.distances"}}),
        "distances": (kind: "save", params: {{"path": "out/distances.ply"}}, inputs: {{"mesh": "colorize"}}),
        "matches": (kind: "save_matches", params: {{"path": "out/matches.json"}}, inputs: {{"matches": "similar.matches"}}),
    }},
)"#,
        mesh = mesh_path.display().to_string()
    );
    std::fs::write(&graph, text.replace("THRESHOLD", "1e30"))?;
    Ok((tmp, graph, text))
}

/// Match distances of the cold run, best first.
fn match_distances(dir: &Path) -> Result<Vec<f64>> {
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("out/matches.json"))?)?;
    let d: Vec<f64> = json["matches"]
        .as_array()
        .context("matches")?
        .iter()
        .filter_map(|m| m["distance"].as_f64())
        .collect();
    if d.len() < 3 {
        bail!("the query found {} matches; need 3 to vary the threshold", d.len());
    }
    Ok(d)
}

/// `--warm-run`; prints as it goes.
pub(crate) fn warm_run(mesh: Option<&Path>, vertices: usize, runs: usize, say: &dyn Fn(String)) -> Result<()> {
    let (tmp, graph, _) = setup(mesh, vertices)?;
    let dir = tmp.path();
    let log = dir.join("log.jsonl");
    let (cold, computed, _) = run_process(&graph, &log, &[])?;
    say(format!(
        "cold run (new process, empty cache): {cold:.3} s, computed {}",
        computed.join(" ")
    ));
    // Thresholds between consecutive match distances: each run keeps a different number of
    // matches, so `similar` and `matches` recompute every time.
    let d = match_distances(dir)?;
    let mut times = Vec::new();
    let mut reads = Vec::new();
    let mut last = Vec::new();
    for i in 0..runs {
        let k = 1 + i % (d.len() - 1);
        let tau = (d[k - 1] + d[k]) / 2.0 + i as f64 * 1e-9;
        let (secs, computed, read) = run_process(&graph, &log, &["--set".into(), format!("similar.threshold={tau}")])?;
        times.push(secs);
        reads.push(read);
        last = computed;
    }
    times.sort_by(f64::total_cmp);
    reads.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    say(format!(
        "warm runs (new process each, --set similar.threshold): median {median:.3} s, max {:.3} s over {runs}; \
         {:.1}% of cold; reading the cached feature space {:.3} s (median); computed {}",
        times[times.len() - 1],
        100.0 * median / cold,
        reads[reads.len() / 2],
        last.join(" ")
    ));
    Ok(())
}

/// `--watch-latency`: `saves` atomic saves of the graph under a warm `sample watch`.
pub(crate) fn watch_latency(mesh: Option<&Path>, vertices: usize, saves: usize, say: &dyn Fn(String)) -> Result<()> {
    let (tmp, graph, text) = setup(mesh, vertices)?;
    let dir = tmp.path();
    let (cold, _, _) = run_process(&graph, &dir.join("log.jsonl"), &[])?;
    say(format!("cold run to fill the cache: {cold:.3} s"));
    let d = match_distances(dir)?;
    let exe = std::env::current_exe().context("this program's path")?;
    let mut child = Command::new(exe)
        .arg("watch")
        .arg(&graph)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("starting `sample watch`")?;
    // Count finished evaluations from the watcher's output.
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().context("piped stdout")?;
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if std::env::var_os("SAMPLE_BENCH_ECHO").is_some() {
                eprintln!("watch: {line}");
            }
            if line.trim_start().starts_with("ok in") || line.trim_start().starts_with("failed in") {
                let _ = tx.send(line);
            }
        }
    });
    let wait_evaluation = || {
        rx.recv_timeout(Duration::from_secs(600))
            .context("the watcher stopped answering")
    };
    wait_evaluation()?;
    let matches = dir.join("out/matches.json");
    let mut latencies = Vec::new();
    let result = (|| -> Result<()> {
        for i in 0..saves {
            // Alternate between keeping every match and about half of them (the threshold
            // applies before matches are re-centred, so it is not a cut of the reported
            // distances), with a new value each time.
            let tau = if i % 2 == 1 {
                1e30 - i as f64 * 1e20
            } else {
                d[d.len() / 2] + i as f64 * 1e-9
            };
            let before = std::fs::read(&matches)?;
            let tmp_graph = graph.with_extension("ron.swp");
            std::fs::write(&tmp_graph, text.replace("THRESHOLD", &format!("{tau}")))?;
            let t = Instant::now();
            std::fs::rename(&tmp_graph, &graph)?;
            loop {
                if std::fs::read(&matches).is_ok_and(|now| now != before) {
                    break;
                }
                if t.elapsed() > Duration::from_secs(60) {
                    bail!("save {i}: the matches file did not change within 60 s");
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            latencies.push(t.elapsed().as_secs_f64());
            wait_evaluation()?;
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(())
    })();
    let _ = child.kill();
    let _ = child.wait();
    result?;
    latencies.sort_by(f64::total_cmp);
    let at = |q: f64| latencies[((latencies.len() - 1) as f64 * q).round() as usize];
    say(format!(
        "save of similar.threshold -> new matches file, over {saves} saves: median {:.3} s, p90 {:.3} s, max {:.3} s",
        at(0.5),
        at(0.9),
        at(1.0)
    ));
    Ok(())
}
