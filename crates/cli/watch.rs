//! `sample watch GRAPH`: evaluates, then re-evaluates whenever the graph file or a file it
//! reads changes content.
//!
//! How it stays robust to the ways editors save:
//! - It watches the *parent directories* of the graph and of every file the graph reads, not
//!   the files: an atomic save (write a temporary file, rename it over) replaces the inode a
//!   file watch would follow, and a backup-then-write or delete-then-create save removes it.
//! - Events are debounced (notify-debouncer-full): a burst of saves gives one evaluation.
//!   Files are read only after the burst settles, never from a snapshot taken at event time.
//! - Changes are decided by content hash: a save that changes nothing re-runs nothing. A
//!   `need_rescan` event (the kernel queue overflowed) re-hashes every watched file.
//! - Evaluations run on a worker thread; a change that arrives meanwhile cancels it (long nodes
//!   check the token between chunks) and the next evaluation starts with the newest content.
//! - An invalid graph or an unreadable input is reported with `file:line:col` and the last good
//!   outputs stay untouched (outputs are only ever replaced by atomic renames).
//! - Ctrl-C (or SIGTERM) cancels a running evaluation, waits for it to stop, and exits 0.
//! - Every value another node takes is read from the cache on a hit and kept in memory, so
//!   the first edit after a start on a warm cache reads nothing from disk.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use notify::RecursiveMode;
use notify_debouncer_full::{DebounceEventResult, new_debouncer};
use sample_engine::{CancelToken, Engine, Evaluation, Fingerprint, Graph, RunOptions, Status, fingerprint_of};
use serde_json::json;

use crate::run::{RunArgs, engine, prepare, read_graph, registry, set_threads};

/// `sample watch` options: those of `run`, and how to report.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct WatchArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Print only errors (the `--log-json` file still gets every evaluation).
    #[arg(long, short)]
    pub quiet: bool,
    /// Quiet time, in milliseconds, after which a burst of file events is handled.
    #[arg(long, value_name = "MS", default_value_t = 50)]
    pub debounce: u64,
}

enum Message {
    Files(DebounceEventResult),
    Finished(Box<Finished>),
    Interrupt,
}

/// An evaluation's end: the engine back, what it gave, its seconds, and the nodes prepared
/// for the next one after it with their seconds.
struct Finished {
    engine: Engine,
    evaluation: Evaluation,
    secs: f64,
    prepared: (usize, f64),
}

/// What the last look at a watched file found.
type Content = Option<Fingerprint>;

fn content(path: &Path) -> Content {
    sample_nodes::file_fingerprint(path).ok()
}

struct Watch {
    args: WatchArgs,
    graph_path: PathBuf,
    /// Every file watched, with the content last seen.
    files: BTreeMap<PathBuf, Content>,
    /// Folders under watch.
    dirs: BTreeSet<PathBuf>,
    evaluation: u64,
    log: Option<std::fs::File>,
}

impl Watch {
    fn say(&self, text: &str) {
        if !self.args.quiet {
            let _ = writeln!(std::io::stdout().lock(), "{text}");
        }
    }

    fn shout(&self, text: &str) {
        let _ = writeln!(std::io::stderr().lock(), "{text}");
    }

    fn name(&self, path: &Path) -> String {
        let base = self.graph_path.parent().unwrap_or(Path::new(""));
        path.strip_prefix(base).unwrap_or(path).display().to_string()
    }

    /// Starts watching a file's folder (once) and records its content.
    fn track<W: notify::Watcher, C: notify_debouncer_full::FileIdCache>(
        &mut self,
        file: PathBuf,
        debouncer: &mut notify_debouncer_full::Debouncer<W, C>,
    ) {
        if let Some(dir) = file.parent()
            && !self.dirs.contains(dir)
        {
            match debouncer.watch(dir, RecursiveMode::NonRecursive) {
                Ok(()) => {
                    self.dirs.insert(dir.to_owned());
                }
                Err(e) => self.shout(&format!("warning: cannot watch {}: {e}", dir.display())),
            }
        }
        let c = content(&file);
        self.files.insert(file, c);
    }

    /// Re-hashes the given files (or all); returns those whose content changed.
    fn changed(&mut self, paths: Option<&BTreeSet<PathBuf>>) -> Vec<PathBuf> {
        let mut out = Vec::new();
        for (path, seen) in &mut self.files {
            if paths.is_some_and(|p| !p.contains(path)) {
                continue;
            }
            let now = content(path);
            if now != *seen {
                *seen = now;
                out.push(path.clone());
            }
        }
        out
    }

    fn report(&mut self, trigger: &str, evaluation: &Evaluation, secs: f64, (prepared, prepare_secs): (usize, f64)) {
        let mut block = format!("evaluation {} ({trigger})", self.evaluation);
        let mut cached = 0;
        for e in &evaluation.log {
            match e.status {
                Status::Cached => cached += 1,
                _ => block.push_str(&format!(
                    "\n  {:<9} {} ({}) {:.3} s",
                    e.status.name(),
                    e.node,
                    e.kind,
                    e.secs
                )),
            }
        }
        if cached > 0 {
            block.push_str(&format!("\n  cached    {cached} nodes"));
        }
        if prepared > 0 {
            block.push_str(&format!(
                "\n  prepared  {prepared} cached nodes for the next edit, {prepare_secs:.3} s"
            ));
        }
        let cancelled = evaluation.log.iter().any(|e| e.status == Status::Cancelled);
        let verdict = if cancelled {
            format!("cancelled after {secs:.3} s: starting over with the newest content")
        } else if evaluation.ok() {
            format!("ok in {secs:.3} s")
        } else {
            format!("failed in {secs:.3} s; outputs of the failed nodes are left as they were")
        };
        block.push_str(&format!("\n  {verdict}"));
        self.say(&block);
        for e in &evaluation.log {
            if let (Status::Failed, Some(err)) = (e.status, &e.error) {
                self.shout(&format!(
                    "error: {}: node `{}` failed: {err}",
                    self.graph_path.display(),
                    e.node
                ));
            }
        }
        for w in &evaluation.warnings {
            self.shout(&format!("warning: {w}"));
        }
        if let Some(log) = &mut self.log {
            let mut lines = String::new();
            for e in &evaluation.log {
                lines.push_str(
                    &json!({"evaluation": self.evaluation, "trigger": trigger, "node": e.node, "kind": e.kind,
                            "status": e.status.name(), "secs": e.secs, "error": e.error})
                    .to_string(),
                );
                lines.push('\n');
            }
            let _ = log.write_all(lines.as_bytes()).and_then(|()| log.flush());
        }
    }
}

pub(crate) fn watch(args: WatchArgs) -> ExitCode {
    if let Err(code) = set_threads(args.run.threads) {
        return code;
    }
    let graph_path = sample_engine::paths::canonical_folder(&args.run.graph);
    let log = match &args.run.log_json {
        None => None,
        Some(p) => match std::fs::OpenOptions::new().create(true).append(true).open(p) {
            Ok(f) => Some(f),
            Err(e) => {
                eprintln!("error: {}: {e}", p.display());
                return ExitCode::from(2);
            }
        },
    };
    let (tx, rx) = mpsc::channel::<Message>();
    let files_tx = tx.clone();
    let mut debouncer = match new_debouncer(Duration::from_millis(args.debounce.max(1)), None, move |r| {
        let _ = files_tx.send(Message::Files(r));
    }) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: sample watch: cannot watch files: {e}");
            return ExitCode::FAILURE;
        }
    };
    let interrupt_tx = tx.clone();
    if let Err(e) = ctrlc::set_handler(move || {
        let _ = interrupt_tx.send(Message::Interrupt);
    }) {
        eprintln!("error: sample watch: cannot handle Ctrl-C: {e}");
    }
    let registry = registry();
    let mut engine_slot: Option<Engine> = Some(engine(&args.run));
    let mut w = Watch {
        args,
        graph_path: graph_path.clone(),
        files: BTreeMap::new(),
        dirs: BTreeSet::new(),
        evaluation: 0,
        log,
    };
    w.track(graph_path.clone(), &mut debouncer);
    let mut pending: Option<String> = Some("start".into());
    let mut running: Option<(CancelToken, String)> = None;
    let mut stopping = false;
    loop {
        // Start an evaluation when one is due and none is running.
        if running.is_none()
            && !stopping
            && let Some(trigger) = pending.take()
        {
            let outcome = match read_graph(&graph_path) {
                Err(e) => Err(vec![e]),
                Ok(bytes) => {
                    w.files.insert(graph_path.clone(), Some(fingerprint_of(&bytes[..])));
                    prepare(&graph_path, bytes, &w.args.run.sets, &registry)
                }
            };
            match outcome {
                Err(errors) => {
                    w.say(&format!("{trigger}: the graph is invalid; outputs left as they were"));
                    for e in errors {
                        w.shout(&format!("  {e}"));
                    }
                }
                Ok((_, graph)) => {
                    for file in reads(&graph) {
                        w.track(sample_engine::paths::canonical_folder(&file), &mut debouncer);
                    }
                    w.evaluation += 1;
                    let mut engine = engine_slot.take().expect("no evaluation is running");
                    let opts = RunOptions {
                        verify: w.args.run.cache.verify(),
                        want: intermediates(&graph),
                        ..RunOptions::default()
                    };
                    running = Some((opts.cancel.clone(), trigger));
                    let done = tx.clone();
                    std::thread::spawn(move || {
                        let t = Instant::now();
                        let evaluation = engine.run_with(&graph, &opts);
                        let secs = t.elapsed().as_secs_f64();
                        // What the next edit would build first is built now, before the
                        // watcher takes another change (never beside an evaluation: a node's
                        // preparation may use the pool and wait on an index being built).
                        let t = Instant::now();
                        let count = evaluation.prepare(&graph, &opts.cancel);
                        let prepared = (count, t.elapsed().as_secs_f64());
                        let finished = Finished {
                            engine,
                            evaluation,
                            secs,
                            prepared,
                        };
                        let _ = done.send(Message::Finished(Box::new(finished)));
                    });
                }
            }
        }
        if stopping && running.is_none() {
            return ExitCode::SUCCESS;
        }
        let Ok(message) = rx.recv() else {
            return ExitCode::FAILURE;
        };
        match message {
            Message::Interrupt => {
                stopping = true;
                if let Some((token, _)) = &running {
                    token.cancel();
                }
            }
            Message::Finished(done) => {
                let Finished {
                    engine,
                    evaluation,
                    secs,
                    prepared,
                } = *done;
                engine_slot = Some(engine);
                let (_, trigger) = running.take().expect("an evaluation was running");
                if !stopping {
                    w.report(&trigger, &evaluation, secs, prepared);
                }
            }
            Message::Files(Err(errors)) => {
                for e in errors {
                    w.shout(&format!("warning: watching files: {e}"));
                }
            }
            Message::Files(Ok(events)) => {
                let rescan = events.iter().any(|e| e.need_rescan());
                let touched: BTreeSet<PathBuf> = events.iter().flat_map(|e| e.paths.iter().cloned()).collect();
                let changed = if rescan {
                    w.changed(None)
                } else {
                    w.changed(Some(&touched))
                };
                if changed.is_empty() {
                    let saved: Vec<String> = touched
                        .iter()
                        .filter(|p| w.files.contains_key(*p))
                        .map(|p| w.name(p))
                        .collect();
                    if !saved.is_empty() && running.is_none() && pending.is_none() {
                        w.say(&format!("{} saved with no change: nothing to do", saved.join(", ")));
                    }
                    continue;
                }
                let names: Vec<String> = changed.iter().map(|p| w.name(p)).collect();
                let trigger = format!("{} changed", names.join(", "));
                // A newer change supersedes a pending one and cancels a running one.
                pending = Some(match pending.take() {
                    Some(p) if p != "start" => format!("{p}; {trigger}"),
                    _ => trigger,
                });
                if let Some((token, _)) = &running {
                    token.cancel();
                }
            }
        }
    }
}

/// Every file the graph's nodes read.
fn reads(graph: &Graph) -> Vec<PathBuf> {
    graph
        .order()
        .iter()
        .flat_map(|&i| {
            let n = graph.node(i);
            n.kind.reads(&n.params)
        })
        .collect()
}

/// The nodes whose values another node takes: read from the cache on a hit, so that they stay
/// in memory for the next evaluation. Without them a watcher started on a warm cache holds no
/// values, and the first edit after it starts reads the feature space from disk.
fn intermediates(graph: &Graph) -> Vec<String> {
    graph
        .order()
        .iter()
        .filter(|&&i| graph.dependants(i).next().is_some())
        .map(|&i| graph.node(i).id.clone())
        .collect()
}
