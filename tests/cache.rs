//! The persistent cache end to end, one process per run as a user's shell would: which nodes
//! re-run after each kind of edit, corrupt entries recomputed with correct results, several
//! processes on one cache, `sample cache stats | clear`.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::run::graphs_copy;
use crate::support::run_sample;

/// Runs `sample run GRAPH ARGS...`; returns the exit code and each node's status.
fn run(graph: &Path, args: &[&str]) -> (Option<i32>, BTreeMap<String, String>, String) {
    let mut all: Vec<&OsStr> = vec!["run".as_ref(), graph.as_os_str()];
    all.extend(args.iter().map(OsStr::new));
    let out = run_sample(&all, Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let statuses = stdout
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let status = w.next()?.to_owned();
            Some((w.next()?.to_owned(), status))
        })
        .collect();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.code(), statuses, format!("{stdout}{stderr}"))
}

/// The nodes with a status, sorted.
fn with(statuses: &BTreeMap<String, String>, status: &str) -> Vec<String> {
    statuses
        .iter()
        .filter(|(_, s)| *s == status)
        .map(|(n, _)| n.clone())
        .collect()
}

const ALL: [&str; 9] = [
    "blur",
    "colorize",
    "distances",
    "heightmap",
    "matches",
    "mesh",
    "picture",
    "similar",
    "zernike",
];

fn outputs(graphs: &Path) -> (Vec<u8>, Vec<u8>) {
    (
        std::fs::read(graphs.join("out/similar_matches.json")).unwrap(),
        std::fs::read(graphs.join("out/similar_distances.ply")).unwrap(),
    )
}

/// A threshold that keeps the first `n` matches of the cold run, and `n`: the threshold sits
/// in the widest gap (by ratio) between two consecutive distances, so that no match sits near
/// it. (DIP-40's pins are exact copies: their distances are float noise, 1e-7, and a threshold
/// between two of those would select by rounding.)
fn threshold_at_the_widest_gap(graphs: &Path) -> (f64, usize) {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/similar_matches.json")).unwrap()).unwrap();
    let d: Vec<f64> = m["matches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["distance"].as_f64().unwrap())
        .collect();
    let n = (1..d.len())
        .max_by(|&a, &b| {
            let ratio = |n: usize| d[n] / d[n - 1].max(1e-12);
            ratio(a).total_cmp(&ratio(b))
        })
        .unwrap_or_else(|| panic!("too few matches: {d:?}"));
    assert!(d[n] > 10.0 * d[n - 1].max(1e-12), "no clear gap in {d:?}");
    ((d[n - 1].max(1e-12) * d[n]).sqrt(), n)
}

#[test]
fn each_kind_of_edit_recomputes_exactly_what_it_touched_in_a_new_process() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let (code, s, log) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "computed"), ALL);
    let cold = outputs(&graphs);

    // Nothing changed: everything cached, and verification agrees.
    let (code, s, log) = run(&graph, &["--verify-cache"]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "cached"), ALL, "{log}");

    // A parameter of `similar`: it and what depends on what changed (the matches file and the
    // picture that rings them). The distance field does not depend on the threshold, so
    // `colorize` and `distances` stay cached.
    let (tau, kept) = threshold_at_the_widest_gap(&graphs);
    let set = format!("similar.threshold={tau}");
    let (code, s, log) = run(&graph, &["--set", &set]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "computed"), ["matches", "picture", "similar"], "{log}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(graphs.join("out/similar_matches.json")).unwrap()).unwrap();
    assert_eq!(m["matches"].as_array().unwrap().len(), kept);

    // A leaf's parameter: only that leaf (and the picture, which still holds the threshold
    // run's rings).
    let (code, s, log) = run(&graph, &["--set", "matches.path=\"out/other.json\""]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "computed"), ["matches", "picture"], "{log}");
    assert_eq!(std::fs::read(graphs.join("out/other.json")).unwrap(), cold.0);

    // Back to the original threshold: its entries are hits, but the matches file now holds
    // the threshold run's result, so that one save is redone.
    let (code, s, log) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "computed"), ["matches"], "{log}");
    assert_eq!(outputs(&graphs), cold);

    // The graph file saved with identical content, then with a node renamed: all cached.
    let text = std::fs::read_to_string(&graph).unwrap();
    std::fs::write(&graph, &text).unwrap();
    let (_, s, log) = run(&graph, &[]);
    assert_eq!(with(&s, "cached").len(), 9, "{log}");
    let renamed = text
        .replace("\"blur\": (kind", "\"region\": (kind")
        .replace("\"descriptors\": \"blur\"", "\"descriptors\": \"region\"");
    std::fs::write(&graph, &renamed).unwrap();
    let (code, s, log) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "cached").len(), 9, "{log}");
    assert_eq!(outputs(&graphs), cold);

    // A deleted output file is written again although its node's key is unchanged.
    std::fs::remove_file(graphs.join("out/similar_distances.ply")).unwrap();
    let (_, s, log) = run(&graph, &[]);
    assert_eq!(with(&s, "computed"), ["distances"], "{log}");
    assert_eq!(outputs(&graphs), cold);

    // A cycle: refused with exit 2, the previous outputs untouched.
    let cyclic = renamed.replace("inputs: {\"mesh\": \"mesh\"}", "inputs: {\"mesh\": \"colorize\"}");
    assert_ne!(cyclic, renamed);
    std::fs::write(&graph, &cyclic).unwrap();
    let (code, _, log) = run(&graph, &[]);
    assert_eq!(code, Some(2), "{log}");
    assert!(log.contains("cycle"), "{log}");
    assert_eq!(outputs(&graphs), cold);
    std::fs::write(&graph, &text).unwrap();

    // The root: the mesh file's content changes (one vertex moved): everything recomputes.
    let mesh = graphs.join("meshes/dip40.obj");
    let obj = std::fs::read_to_string(&mesh).unwrap();
    // The query vertex, so that the matches change too (a vertex far from every match leaves
    // them as they were, and `matches` cut off).
    let first_v = obj
        .lines()
        .filter(|l| l.starts_with("v "))
        .nth(3864)
        .unwrap()
        .to_owned();
    let moved: Vec<String> = first_v
        .split_whitespace()
        .enumerate()
        .map(|(i, w)| {
            if i == 1 {
                format!("{}", w.parse::<f64>().unwrap() + 1e-3)
            } else {
                w.to_owned()
            }
        })
        .collect();
    std::fs::write(&mesh, obj.replacen(&first_v, &moved.join(" "), 1)).unwrap();
    let (code, s, log) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "computed"), ALL, "{log}");
    // The same content again, under a new modification time: by content, all cached.
    std::fs::write(&mesh, obj.replacen(&first_v, &moved.join(" "), 1)).unwrap();
    let (_, s, log) = run(&graph, &[]);
    assert_eq!(with(&s, "cached").len(), 9, "{log}");

    // A parameter next to the root: `heightmap` and everything below it re-run.
    let (code, s, log) = run(&graph, &["--set", "heightmap.radius=0.03"]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "cached"), ["mesh"], "{log}");

    // The root's parameter changed to a copy with the same content: `mesh` re-runs (its key
    // holds the path) to an equal result, so the feature space below it stays cached; only the
    // saves re-run, because their files hold the radius run's results.
    std::fs::copy(&mesh, graphs.join("meshes/dip40_copy.obj")).unwrap();
    let (code, s, log) = run(&graph, &["--set", "mesh.path=\"meshes/dip40_copy.obj\""]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(
        with(&s, "computed"),
        ["distances", "matches", "mesh", "picture"],
        "{log}"
    );
}

fn entry_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for shard in std::fs::read_dir(dir.join(format!("v{}/entries", sample_cache::FORMAT)))
        .unwrap()
        .flatten()
    {
        out.extend(std::fs::read_dir(shard.path()).unwrap().flatten().map(|e| e.path()));
    }
    out.sort();
    out
}

#[test]
fn corrupt_entries_are_recomputed_with_correct_results() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let cache = graphs.join(".sample-cache");
    let tau = {
        let (code, _, log) = run(&graph, &[]);
        assert_eq!(code, Some(0), "{log}");
        threshold_at_the_widest_gap(&graphs).0
    };
    let set = format!("similar.threshold={tau}");
    // The reference: the edited run without any cache.
    let (code, _, log) = run(&graph, &["--no-cache", "--set", &set]);
    assert_eq!(code, Some(0), "{log}");
    let reference = outputs(&graphs);
    let (code, _, _) = run(&graph, &[]);
    assert_eq!(code, Some(0));
    let pristine: Vec<(PathBuf, Vec<u8>)> = entry_files(&cache)
        .into_iter()
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect();
    assert_eq!(pristine.len(), 9);
    type Corruption = fn(&mut Vec<u8>);
    let corruptions: [(&str, Corruption); 4] = [
        ("truncated", |b| b.truncate(b.len() / 2)),
        ("flipped in the payload", |b| {
            let at = b.len() - 3;
            b[at] ^= 0xff
        }),
        ("flipped in the header", |b| b[20] ^= 0x01),
        ("another format version", |b| b[8] = b[8].wrapping_add(1)),
    ];
    for (what, corrupt) in corruptions {
        for (p, bytes) in &pristine {
            let mut b = bytes.clone();
            corrupt(&mut b);
            std::fs::write(p, b).unwrap();
        }
        // The edit makes `similar` read the upstream values, so corrupt payloads are read.
        let (code, statuses, log) = run(&graph, &["--set", &set]);
        assert_eq!(code, Some(0), "{what}: {log}");
        // A node whose entry was unusable says `computed`, not `cached`.
        let unusable: Vec<&str> = log
            .lines()
            .filter(|l| l.contains("cache entry unusable"))
            .filter_map(|l| l.split('`').nth(1))
            .collect();
        if what == "flipped in the payload" {
            assert!(!unusable.is_empty(), "{what}: no entry found unusable: {log}");
        }
        for node in unusable {
            assert_eq!(
                statuses.get(node).map(String::as_str),
                Some("computed"),
                "{what}: {node}: {log}"
            );
        }
        assert_eq!(
            outputs(&graphs),
            reference,
            "{what}: results differ from an uncached run"
        );
        // The cache is whole again: a verified re-run is all hits.
        let (code, s, log) = run(&graph, &["--set", &set, "--verify-cache"]);
        assert_eq!(code, Some(0), "{what}: {log}");
        assert_eq!(with(&s, "cached").len(), 9, "{what}: {log}");
        for (p, bytes) in &pristine {
            std::fs::write(p, bytes).unwrap();
        }
    }
}

#[test]
fn processes_sharing_a_cache_directory_do_not_corrupt_it() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let cache = graphs.join("shared-cache");
    let c = cache.to_str().unwrap().to_owned();
    std::thread::scope(|s| {
        let runs: Vec<_> = (0..3)
            .map(|k| {
                let (graph, c) = (&graph, &c);
                s.spawn(move || {
                    let path = format!("matches.path=\"out/m{k}.json\"");
                    run(graph, &["--cache-dir", c, "--set", &path])
                })
            })
            .collect();
        for r in runs {
            let (code, _, log) = r.join().unwrap();
            assert_eq!(code, Some(0), "{log}");
        }
    });
    let (code, s, log) = run(&graph, &["--cache-dir", &c, "--set", "matches.path=\"out/m0.json\""]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "cached").len(), 9, "{log}");
    let out = run_sample(
        &[
            "cache".as_ref(),
            "stats".as_ref(),
            "--cache-dir".as_ref(),
            cache.as_os_str(),
        ],
        Duration::from_secs(60),
    );
    let stats = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && !stats.contains("unreadable"), "{stats}");
    // One save_matches entry per path, the rest shared.
    assert!(stats.contains(": 11 entries"), "{stats}");
    let out = run_sample(
        &[
            "cache".as_ref(),
            "clear".as_ref(),
            "--cache-dir".as_ref(),
            cache.as_os_str(),
        ],
        Duration::from_secs(60),
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("removed 11 entries"));
    let (_, s, _) = run(&graph, &["--cache-dir", &c]);
    assert_eq!(with(&s, "computed").len(), 9);
}

#[test]
fn a_run_killed_at_any_moment_leaves_a_cache_that_reads_back_correctly() {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("big.ron");
    // Big entries (a 60k-vertex feature space), so kills land during writes as well as work.
    std::fs::write(
        &graph,
        r#"(
    format: 1,
    nodes: {
        "mesh": (kind: "fixture", params: {"vertices": 60000, "keys": 10, "distractors": 10}),
        "heightmap": (kind: "heightmap", params: {"radius": 1.0, "absolute": true}, inputs: {"mesh": "mesh"}),
        "zernike": (kind: "zernike", inputs: {"heightmaps": "heightmap"}),
        "blur": (kind: "region_blur", inputs: {"heightmaps": "heightmap", "moments": "zernike"}),
        "save": (kind: "save", params: {"path": "out/mesh.ply"}, inputs: {"mesh": "mesh"}),
    },
)"#,
    )
    .unwrap();
    let exe = env!("CARGO_BIN_EXE_sample");
    for delay_ms in [50u64, 150, 300, 500, 800, 1200] {
        let mut child = std::process::Command::new(exe)
            .arg("run")
            .arg(&graph)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL: no cleanup runs
        let _ = child.wait();
        let stats = run_sample(
            &["cache".as_ref(), "stats".as_ref(), graph.as_os_str()],
            Duration::from_secs(60),
        );
        let text = String::from_utf8_lossy(&stats.stdout);
        assert!(!text.contains("unreadable"), "after a kill at {delay_ms} ms: {text}");
    }
    // Whatever the kills left, a verified run agrees with its hits and succeeds.
    let (code, _, log) = run(&graph, &["--verify-cache"]);
    assert_eq!(code, Some(0), "{log}");
    let (code, s, log) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{log}");
    assert_eq!(with(&s, "cached").len(), 5, "{log}");
    let m = sample_mesh_io::load(&dir.path().join("out/mesh.ply")).unwrap();
    assert!(m.mesh.vertex_count() > 50_000);
}

/// Every spelling of the graph's path (relative with `..`, absolute, through a symbolic link to
/// its folder) reaches the same cache entries: the second and later runs are all hits and
/// write no new entry.
#[test]
fn the_cache_does_not_depend_on_how_a_path_is_spelled() {
    let (dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let (code, statuses, out) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{out}");
    assert!(with(&statuses, "cached").is_empty(), "{out}");
    let entries = entry_files(&graphs.join(".sample-cache")).len();
    #[cfg(unix)]
    std::os::unix::fs::symlink(&graphs, dir.path().join("linked")).unwrap();
    let mut spellings = vec![
        graphs.join("..").join("graphs").join(".").join("similar.ron"),
        graphs.canonicalize().unwrap().join("similar.ron"),
    ];
    if cfg!(unix) {
        spellings.push(dir.path().join("linked").join("similar.ron"));
    }
    for spelling in spellings {
        let (code, statuses, out) = run(&spelling, &[]);
        assert_eq!(code, Some(0), "{}: {out}", spelling.display());
        assert_eq!(with(&statuses, "cached"), ALL, "{}: {out}", spelling.display());
        assert_eq!(
            entry_files(&graphs.join(".sample-cache")).len(),
            entries,
            "{}: new entries",
            spelling.display()
        );
    }
}

/// What a killed run leaves (temporary files beside the outputs and in the cache) is removed
/// by the next run once stale, never while fresh (a live writer's); `cache clear` removes the
/// cache's temporary files whatever their age.
#[test]
fn stale_temporary_files_are_swept_by_the_next_run_and_by_cache_clear() {
    let (_dir, graphs) = graphs_copy();
    let graph = graphs.join("similar.ron");
    let (code, _, out) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{out}");
    let aged = |path: &Path, age: Duration| {
        std::fs::write(path, b"partial").unwrap();
        let f = std::fs::File::options().write(true).open(path).unwrap();
        f.set_modified(std::time::SystemTime::now() - age).unwrap();
    };
    let old_output = graphs.join("out/.sample-tmp-killed");
    let fresh_output = graphs.join("out/.sample-tmp-live");
    let old_entry = graphs.join(format!(".sample-cache/v{}/tmp/killed.tmp", sample_cache::FORMAT));
    let fresh_entry = graphs.join(format!(".sample-cache/v{}/tmp/live.tmp", sample_cache::FORMAT));
    let stale = sample_mesh_io::STALE_TEMPORARY * 2;
    aged(&old_output, stale);
    aged(&old_entry, stale);
    aged(&fresh_output, Duration::ZERO);
    aged(&fresh_entry, Duration::ZERO);
    let (code, _, out) = run(&graph, &[]);
    assert_eq!(code, Some(0), "{out}");
    assert!(!old_output.exists() && !old_entry.exists(), "stale files kept");
    assert!(
        fresh_output.exists() && fresh_entry.exists(),
        "a live writer's files removed"
    );
    let out = run_sample(
        &["cache".as_ref(), "clear".as_ref(), graph.as_os_str()],
        Duration::from_secs(60),
    );
    assert_eq!(out.status.code(), Some(0));
    assert!(!fresh_entry.exists(), "cache clear kept a temporary file");
}
