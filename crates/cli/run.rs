//! `sample run`, `sample check` and `sample nodes`: graph files in, evaluation out.
//! Exit codes: 0 success, 1 evaluation failed, 2 invalid graph or usage.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use sample_engine::{Engine, Evaluation, Graph, Registry, RunOptions, Status};
use sample_graph_file::GraphFile;
use serde_json::json;

use crate::cache::CacheArgs;
use crate::progress::Bars;

pub(crate) use sample_nodes::registry;

/// A graph file's bytes, refused unless it is a regular file ([`sample_graph_file::read_bytes`]).
pub(crate) fn read_graph(path: &Path) -> Result<Vec<u8>, String> {
    sample_graph_file::read_bytes(path).map_err(|e| e.to_string())
}

/// Reads, overrides, resolves paths and validates; on failure prints `file:line:col: ...`.
pub(crate) fn load(path: &Path, sets: &[String], registry: &Registry) -> Result<(GraphFile, Graph), ExitCode> {
    let bytes = read_graph(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    prepare(path, bytes, sets, registry).map_err(|errors| {
        for e in errors {
            eprintln!("error: {e}");
        }
        ExitCode::from(2)
    })
}

pub(crate) use sample_graph_file::prepare;

pub(crate) fn check(path: &Path, sets: &[String]) -> ExitCode {
    match load(path, sets, &registry()) {
        Ok((file, _)) => {
            let _ = writeln!(
                std::io::stdout(),
                "{}: ok, {} nodes",
                path.display(),
                file.spec.nodes.len()
            );
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

/// Options shared by `run` and `watch`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct RunArgs {
    /// The graph file (RON).
    pub graph: PathBuf,
    /// Override a parameter: NODE.PARAM=VALUE, VALUE a RON literal (strings quoted).
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    pub sets: Vec<String>,
    /// Also write one JSON object per node and line (node, kind, status, secs).
    #[arg(long, value_name = "FILE")]
    pub log_json: Option<PathBuf>,
    /// Worker threads, 1 to 256 (default: one per core).
    #[arg(long, value_parser = thread_count)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub cache: CacheArgs,
}

/// The most worker threads `--threads` accepts: far more than any core count this runs on,
/// and few enough that a typo (`--threads 100000`) is refused instead of spending minutes
/// starting threads that only wait.
pub(crate) const MAX_THREADS: usize = 256;

/// Parses `--threads`: a whole number from 1 to [`MAX_THREADS`].
pub(crate) fn thread_count(s: &str) -> Result<usize, String> {
    let n: usize = s.trim().parse().map_err(|_| format!("`{s}` is not a whole number"))?;
    if !(1..=MAX_THREADS).contains(&n) {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        return Err(format!(
            "{n} is outside 1..={MAX_THREADS} (this machine has {cores} cores)"
        ));
    }
    Ok(n)
}

/// Sets the worker thread count once per process.
pub(crate) fn set_threads(threads: Option<usize>) -> Result<(), ExitCode> {
    if let Some(n) = threads
        && let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global()
    {
        eprintln!("error: cannot set {n} threads: {e}");
        return Err(ExitCode::from(2));
    }
    Ok(())
}

/// Removes what killed runs left beside the graph's outputs (stale temporary files).
pub(crate) fn sweep_output_folders(graph: &Graph) {
    let mut dirs: Vec<std::path::PathBuf> = graph
        .order()
        .iter()
        .flat_map(|&i| {
            let node = graph.node(i);
            node.kind.writes(&node.params)
        })
        .filter_map(|p| {
            p.parent()
                .map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d }.to_owned())
        })
        .collect();
    dirs.sort();
    dirs.dedup();
    for dir in dirs {
        sample_mesh_io::sweep_stale_temporaries(&dir);
    }
}

/// An engine on the graph's cache (or in memory with `--no-cache`).
pub(crate) fn engine(args: &RunArgs) -> Engine {
    match args.cache.open(&args.graph) {
        Some(store) => Engine::with_store(store),
        None => Engine::new(),
    }
}

/// The log as JSON lines: one object per node, keys `node`, `kind`, `status`, `secs`
/// (and `error`).
pub(crate) fn json_lines(evaluation: &Evaluation) -> String {
    let mut lines = String::new();
    for e in &evaluation.log {
        lines.push_str(
            &json!({"node": e.node, "kind": e.kind, "status": e.status.name(), "secs": e.secs, "error": e.error})
                .to_string(),
        );
        lines.push('\n');
    }
    lines
}

/// Writes the JSON log through a temporary file renamed into place.
pub(crate) fn write_log(path: &Path, evaluation: &Evaluation) -> Result<(), String> {
    sample_mesh_io::write_atomically(path, json_lines(evaluation).as_bytes()).map_err(|e| e.to_string())
}

pub(crate) fn run(args: &RunArgs) -> ExitCode {
    if let Err(code) = set_threads(args.threads) {
        return code;
    }
    let reg = registry();
    let (_, graph) = match load(&args.graph, &args.sets, &reg) {
        Ok(x) => x,
        Err(code) => return code,
    };
    sweep_output_folders(&graph);
    let mut engine = engine(args);
    let (bars, progress) = Bars::new(false);
    // Each node's line as soon as its node has settled; what needs its values after.
    let print = bars.printer();
    let graph_name = args.graph.display().to_string();
    let on_entry: sample_engine::EntrySink = Arc::new(move |e: &sample_engine::LogEntry| {
        let why = match (e.status, &e.error) {
            (Status::Skipped, Some(err)) => format!("  ({err})"),
            _ => String::new(),
        };
        print(&format!(
            "{:<9} {:<16} {:<15} {:>8.3} s{why}",
            e.status.name(),
            e.node,
            e.kind,
            e.secs
        ));
        if let (Status::Failed, Some(err)) = (e.status, &e.error) {
            eprintln!("error: {graph_name}: node `{}` failed: {err}", e.node);
        }
    });
    let opts = RunOptions {
        progress,
        verify: args.cache.verify(),
        on_entry: Some(on_entry),
        ..RunOptions::default()
    };
    let evaluation = engine.run_with(&graph, &opts);
    drop(bars);
    let mut out = std::io::stdout().lock();
    for e in &evaluation.log {
        if let Some(line) = matches_summary(&graph, &evaluation, &e.node) {
            let _ = writeln!(out, "{}: {line}", e.node);
        }
    }
    for w in &evaluation.warnings {
        eprintln!("warning: {w}");
    }
    if evaluation.decode_secs > 0.0 {
        eprintln!("read cached values in {:.3} s", evaluation.decode_secs);
    }
    if let Some(log) = &args.log_json
        && let Err(e) = write_log(log, &evaluation)
    {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    if evaluation.ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// For a node whose first output is a query's matches (when it was computed or read): the
/// scale the query used, its tau and the number of matches, as a line under its row.
pub(crate) fn matches_summary(graph: &Graph, evaluation: &Evaluation, node: &str) -> Option<String> {
    let values = evaluation.outputs(graph.find(node)?)?;
    let m = sample_engine::downcast::<sample_nodes::Matches>(values.first()?)?;
    let tau = if m.tau.is_finite() {
        format!("{:.4}", m.tau)
    } else {
        "none".to_owned()
    };
    let picked = m.query_point.map_or(String::new(), |p| {
        format!(
            "query point [{}, {}, {}] = vertex {} ({:.4} away), ",
            p.x,
            p.y,
            p.z,
            m.query,
            p.distance(m.query_position)
        )
    });
    Some(format!(
        "{picked}scale eps = {:.4} (mesh units), tau = {tau}, {} matches",
        m.eps,
        m.matches.len()
    ))
}

pub(crate) fn nodes(as_json: bool) -> ExitCode {
    let reg = registry();
    let mut out = std::io::stdout().lock();
    let mut all = Vec::new();
    for k in reg.kinds() {
        let ports = |ps: &[sample_engine::PortSpec]| {
            ps.iter()
                .map(|p| json!({"name": p.name, "type": p.ty, "doc": p.doc}))
                .collect::<Vec<_>>()
        };
        let params: Vec<_> = k
            .params()
            .iter()
            .map(|p| json!({"name": p.name, "kind": format!("{:?}", p.kind), "default": p.default.to_string(), "doc": p.doc}))
            .collect();
        if as_json {
            all.push(json!({"id": k.id(), "version": k.version(), "doc": k.doc(), "inputs": ports(k.inputs()), "outputs": ports(k.outputs()), "params": params}));
        } else {
            let _ = writeln!(out, "{} (v{}): {}", k.id(), k.version(), k.doc());
            for p in k.inputs() {
                let _ = writeln!(out, "  in   {}: {} — {}", p.name, p.ty, p.doc);
            }
            for p in k.outputs() {
                let _ = writeln!(out, "  out  {}: {} — {}", p.name, p.ty, p.doc);
            }
            for p in k.params() {
                let _ = writeln!(out, "  param {} = {} ({:?}) — {}", p.name, p.default, p.kind, p.doc);
            }
        }
    }
    if as_json {
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&all).unwrap_or_default());
    }
    ExitCode::SUCCESS
}
