//! `sample watch` end to end with a real watcher in a temporary folder: atomic saves, bursts,
//! identical saves, invalid then valid graphs, a mesh replaced or missing, an edit during a
//! long evaluation, Ctrl-C. Waits are generous and nothing asserts on speed.

use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::run::graphs_copy;

const PATIENCE: Duration = Duration::from_secs(120);

/// A running `sample watch` whose output lines are collected as they come.
struct Watcher {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Watcher {
    fn start(graph: &Path) -> Self {
        Self::spawn(Command::new(env!("CARGO_BIN_EXE_sample")).arg("watch").arg(graph))
    }

    /// A watcher that does not verify its cache hits, whatever the environment says (`.ci/run`
    /// verifies every hit, and a verified hit computes its node's memos as it goes).
    fn start_unverified(graph: &Path) -> Self {
        Self::spawn(
            Command::new(env!("CARGO_BIN_EXE_sample"))
                .arg("watch")
                .arg(graph)
                .env_remove("SAMPLE_VERIFY_CACHE"),
        )
    }

    fn spawn(command: &mut Command) -> Self {
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("sample watch starts");
        let lines = Arc::new(Mutex::new(Vec::new()));
        for stream in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let lines = lines.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    lines.lock().unwrap().push(line);
                }
            });
        }
        Self { child, lines }
    }

    fn text(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Waits until `done` holds for the output; panics with the output after `PATIENCE`.
    fn wait_for(&self, what: &str, done: impl Fn(&str) -> bool) {
        let start = Instant::now();
        while !done(&self.text()) {
            assert!(
                start.elapsed() < PATIENCE,
                "waited for {what}; output:\n{}",
                self.text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The number of evaluation blocks that ended (ok, failed or cancelled).
    fn ended(&self) -> usize {
        self.text()
            .lines()
            .filter(|l| {
                let l = l.trim_start();
                l.starts_with("ok in") || l.starts_with("failed in") || l.starts_with("cancelled after")
            })
            .count()
    }

    /// Waits for the next `n` blocks to end after `before` had.
    fn wait_blocks(&self, before: usize, n: usize, what: &str) {
        self.wait_for(what, |_| self.ended() >= before + n);
    }

    /// Ctrl-C: the watcher must exit 0.
    fn interrupt(mut self) -> String {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-INT", &pid]).status().unwrap();
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert!(status.success(), "exit {status:?}; output:\n{}", self.text());
                break;
            }
            assert!(start.elapsed() < PATIENCE, "did not stop on Ctrl-C:\n{}", self.text());
            std::thread::sleep(Duration::from_millis(20));
        }
        self.text()
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn matches_count(graphs: &Path) -> Option<usize> {
    let bytes = std::fs::read(graphs.join("out/similar_matches.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    Some(v["matches"].as_array()?.len())
}

/// Writes through a temporary file renamed over the target, as vim, VS Code and `sed -i` do.
fn atomic_save(path: &Path, text: &str) {
    let tmp = path.with_extension("ron.swp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

fn with_k(text: &str, k: usize) -> String {
    let with = text.replace(
        "params: {\"query\": 3864}",
        &format!("params: {{\"query\": 3864, \"k\": {k}}}"),
    );
    assert_ne!(with, text);
    with
}

fn no_temporary_files(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().contains("tmp")))
        .collect()
}

#[test]
fn saves_of_every_kind_reevaluate_only_what_changed() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let text = std::fs::read_to_string(&graph).unwrap();
    let w = Watcher::start(&graph);
    w.wait_blocks(0, 1, "the first evaluation");
    assert!(w.text().contains("evaluation 1 (start)"), "{}", w.text());
    // Every other pin, on one side or both (the count is chosen by the query).
    assert!(
        matches_count(&graphs).is_some_and(|n| n >= 39),
        "{:?}",
        matches_count(&graphs)
    );

    // An atomic save (temporary file renamed over the graph).
    let n = w.ended();
    atomic_save(&graph, &with_k(&text, 5));
    w.wait_blocks(n, 1, "the atomic save");
    assert_eq!(matches_count(&graphs), Some(5));
    assert!(w.text().contains("similar.ron changed"), "{}", w.text());
    let last_block = w.text().rsplit("evaluation ").next().unwrap().to_owned();
    assert!(last_block.contains("computed  similar"), "{last_block}");
    assert!(!last_block.contains("computed  zernike"), "{last_block}");

    // A burst of 20 in-place saves within about 100 ms: the result is the last content's.
    let n = w.ended();
    for k in 10..30 {
        std::fs::write(&graph, with_k(&text, if k == 29 { 3 } else { k })).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    w.wait_for("the burst's result", |_| {
        matches_count(&graphs) == Some(3) && w.ended() > n
    });
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(matches_count(&graphs), Some(3), "{}", w.text());

    // The same content saved again: nothing re-runs.
    let evaluations = w.ended();
    std::fs::write(&graph, with_k(&text, 3)).unwrap();
    w.wait_for("the identical save", |t| {
        t.contains("saved with no change: nothing to do")
    });
    assert_eq!(w.ended(), evaluations);

    // Invalid, then valid: the error has file:line:col, the outputs stay as they were.
    let before = std::fs::read(graphs.join("out/similar_matches.json")).unwrap();
    std::fs::write(
        &graph,
        with_k(&text, 7).replace("kind: \"zernike\"", "kind: \"zernik\""),
    )
    .unwrap();
    w.wait_for("the invalid graph's error", |t| t.contains("did you mean `zernike`"));
    let located = format!("{}:", graph.display());
    assert!(
        w.text().lines().any(|l| l.trim_start().starts_with(&located)),
        "{}",
        w.text()
    );
    std::fs::write(&graph, "(format: 1, nodes: {\"mesh\": (kind: \"load\"").unwrap();
    w.wait_for("the syntax error", |t| t.matches("the graph is invalid").count() >= 2);
    assert_eq!(std::fs::read(graphs.join("out/similar_matches.json")).unwrap(), before);
    let n = w.ended();
    std::fs::write(&graph, with_k(&text, 7)).unwrap();
    w.wait_blocks(n, 1, "the valid save");
    assert_eq!(matches_count(&graphs), Some(7));

    // The mesh replaced by another file (renamed over it): everything from `mesh` on re-runs.
    let mesh = graphs.join("meshes/dip40.obj");
    let obj = std::fs::read_to_string(&mesh).unwrap();
    let first_v = obj.lines().find(|l| l.starts_with("v ")).unwrap().to_owned();
    let moved = format!("{first_v}1");
    let n = w.ended();
    let tmp = graphs.join("meshes/dip40.obj.new");
    std::fs::write(&tmp, obj.replacen(&first_v, &moved, 1)).unwrap();
    std::fs::rename(&tmp, &mesh).unwrap();
    w.wait_blocks(n, 1, "the replaced mesh");
    let last_block = w.text().rsplit("evaluation ").next().unwrap().to_owned();
    assert!(last_block.contains("meshes/dip40.obj changed"), "{last_block}");
    assert!(last_block.contains("computed  mesh"), "{last_block}");

    // A missing input is reported like any failure; its return evaluates again.
    let n = w.ended();
    std::fs::remove_file(&mesh).unwrap();
    w.wait_blocks(n, 1, "the missing mesh");
    assert!(w.text().contains("dip40.obj: No such file"), "{}", w.text());
    let n = w.ended();
    std::fs::write(&mesh, &obj).unwrap();
    w.wait_blocks(n, 1, "the restored mesh");
    let last_block = w.text().rsplit("evaluation ").next().unwrap().to_owned();
    assert!(last_block.contains("ok in"), "{last_block}");

    w.interrupt();
    assert!(no_temporary_files(&graphs.join("out")).is_empty());
}

/// A watcher started on a warm cache reads the values other nodes take into memory in its
/// first evaluation, so the first edit after it recomputes only what the edit touches and
/// reads nothing from disk: with the cache folder removed after the start, `similar` still
/// recomputes from the heightmaps and descriptors in memory.
#[test]
fn a_watcher_on_a_warm_cache_holds_the_values_an_edit_needs() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let text = std::fs::read_to_string(&graph).unwrap();
    let cold = crate::support::run_sample(&["run".as_ref(), graph.as_os_str()], PATIENCE);
    assert!(cold.status.success(), "{}", String::from_utf8_lossy(&cold.stderr));
    let w = Watcher::start_unverified(&graph);
    w.wait_blocks(0, 1, "the first evaluation");
    assert!(!w.text().contains("computed  heightmap"), "{}", w.text());
    assert!(w.text().contains("prepared  1 cached nodes"), "{}", w.text());
    std::fs::remove_dir_all(graphs.join(".sample-cache")).unwrap();
    let n = w.ended();
    atomic_save(&graph, &with_k(&text, 5));
    w.wait_blocks(n, 1, "the edit");
    assert_eq!(matches_count(&graphs), Some(5));
    let last_block = w.text().rsplit("evaluation ").next().unwrap().to_owned();
    assert!(last_block.contains("computed  similar"), "{last_block}");
    // Re-run, they would show as `computed` or `cutoff` (recomputed, the same value).
    for upstream in ["mesh", "heightmap", "zernike", "blur"] {
        for status in ["computed  ", "cutoff    "] {
            assert!(!last_block.contains(&format!("{status}{upstream} ")), "{last_block}");
        }
    }
    assert!(!last_block.contains("could not write"), "{last_block}");
    w.interrupt();
}

/// A copy of `graphs/` whose `similar.ron` computes the heightmaps of the mesh subdivided twice
/// (16 times the vertices) on the finest grid, which makes `zernike` take many seconds (about 16
/// on this project's 2-core machine; the grid alone, 1.6 s, was too fast once the heightmaps got
/// quicker); returns the folder, `graphs/`, the graph and its original text.
fn slow_graph() -> (tempfile::TempDir, PathBuf, PathBuf, String) {
    let (dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let text = std::fs::read_to_string(&graph).unwrap();
    let slow = text.replace(
        "\"heightmap\": (kind: \"heightmap\", inputs: {\"mesh\": \"mesh\"}),",
        "\"heightmap\": (kind: \"heightmap\", params: {\"radius\": 0.025, \"resolution\": 128}, inputs: {\"mesh\": \"fine\"}),\n\
         \"fine\": (kind: \"subdivide\", params: {\"levels\": 2}, inputs: {\"mesh\": \"mesh\"}),",
    );
    assert_ne!(slow, text);
    std::fs::write(&graph, &slow).unwrap();
    (dir, graphs, graph, text)
}

#[test]
fn an_edit_during_a_long_evaluation_cancels_it_and_starts_over() {
    let (_dir, graphs, graph, text) = slow_graph();
    let w = Watcher::start(&graph);
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(
        w.ended(),
        0,
        "the slow evaluation ended too soon to test cancellation:\n{}",
        w.text()
    );
    atomic_save(&graph, &with_k(&text, 4));
    w.wait_for("the cancellation", |t| t.contains("cancelled after"));
    w.wait_for("the restarted evaluation", |t| t.contains("ok in"));
    assert_eq!(matches_count(&graphs), Some(4), "{}", w.text());
    let out = w.interrupt();
    assert!(
        out.contains("cancelled  zernike") || out.contains("cancelled zernike"),
        "{out}"
    );
}

#[test]
fn ctrl_c_during_an_evaluation_stops_cleanly() {
    let (_dir, graphs, graph, _) = slow_graph();
    let w = Watcher::start(&graph);
    std::thread::sleep(Duration::from_secs(1));
    w.interrupt();
    assert!(!graphs.join("out/similar_matches.json").exists());
    if graphs.join("out").exists() {
        assert!(no_temporary_files(&graphs.join("out")).is_empty());
    }
}
