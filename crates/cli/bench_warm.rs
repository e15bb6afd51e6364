//! `sample bench --warm-run`: the persistent cache measured as a user meets it. A graph of the
//! paper's pipeline on a mesh (a file, or the generated fixture written to a temporary folder)
//! is run cold in a new process, then re-run in new processes, each with another
//! `similar.threshold`; the wall time of each process and what its log says was computed are
//! reported.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use sample_descriptor::fixture::Fixture;

/// Runs `sample run` in a new process; returns the wall time and the nodes it computed.
fn run_process(graph: &Path, log: &Path, extra: &[String]) -> Result<(f64, Vec<String>)> {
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
    Ok((secs, computed))
}

/// The measurement; prints as it goes.
pub(crate) fn warm_run(mesh: Option<&Path>, vertices: usize, runs: usize, say: &dyn Fn(String)) -> Result<()> {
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
    std::fs::write(
        &graph,
        format!(
            r#"(
    format: 1,
    nodes: {{
        "mesh": (kind: "load", params: {{"path": {mesh:?}}}),
        "heightmap": (kind: "heightmap", inputs: {{"mesh": "mesh"}}),
        "zernike": (kind: "zernike", inputs: {{"heightmaps": "heightmap"}}),
        "blur": (kind: "region_blur", inputs: {{"heightmaps": "heightmap", "moments": "zernike"}}),
        "similar": (kind: "similar", params: {{"query": {query}, "threshold": 1e30, "k": 60}},
            inputs: {{"heightmaps": "heightmap", "descriptors": "blur"}}),
        "colorize": (kind: "colorize", inputs: {{"mesh": "similar.distances"}}),
        "distances": (kind: "save", params: {{"path": "out/distances.ply"}}, inputs: {{"mesh": "colorize"}}),
        "matches": (kind: "save_matches", params: {{"path": "out/matches.json"}}, inputs: {{"matches": "similar.matches"}}),
    }},
)"#,
            mesh = mesh_path.display().to_string()
        ),
    )?;
    let log = dir.join("log.jsonl");
    let (cold, computed) = run_process(&graph, &log, &[])?;
    say(format!(
        "cold run (new process, empty cache): {cold:.3} s, computed {}",
        computed.join(" ")
    ));
    // Thresholds between consecutive match distances: each run keeps a different number of
    // matches, so `similar` and `matches` recompute every time.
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
    let mut times = Vec::new();
    let mut last = Vec::new();
    for i in 0..runs {
        let k = 1 + i % (d.len() - 1);
        let tau = (d[k - 1] + d[k]) / 2.0 + i as f64 * 1e-9;
        let (secs, computed) = run_process(&graph, &log, &["--set".into(), format!("similar.threshold={tau}")])?;
        times.push(secs);
        last = computed;
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    say(format!(
        "warm runs (new process each, --set similar.threshold): median {median:.3} s, max {:.3} s over {runs}; \
         {:.1}% of cold; computed {}",
        times[times.len() - 1],
        100.0 * median / cold,
        last.join(" ")
    ));
    Ok(())
}
