//! Evaluation: each node as soon as its inputs are ready, independent ones in parallel
//! (rayon), so a slow branch never holds up another; each result
//! cached under a key made of exactly what the node reads (kind id and version, parameter
//! values, input fingerprints). Because keys use the inputs' fingerprints rather than the
//! upstream keys, a node that recomputes to an equal output stops the recompute from
//! spreading (early cutoff): its dependants' keys are unchanged and hit the cache.
//!
//! Results live in memory for the next evaluation and, with a [`Store`], on disk for the next
//! process. A hit on disk yields only the output fingerprints; a value is decoded when a node
//! that must compute reads it (so a warm run that changes a leaf never decodes the upstream
//! feature space it does not need). An entry that fails to decode is dropped and recomputed
//! from its own inputs. In verify mode every hit is recomputed and compared.
//!
//! The rooms: [`lookup`] turns a node into its key and finds it in memory or the store;
//! [`stored`] brings cached values back (decoding, or recomputing an unusable entry) and writes
//! fresh ones; [`compute`] runs a kind on its input values; [`schedule`] starts each node when
//! its inputs have settled and records what it gave. This file holds the types and the evaluation's beginning and end.

mod compute;
mod lookup;
mod prepare;
mod schedule;
mod stored;

use std::collections::{HashMap, HashSet};
use std::hash::Hash;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;

use crate::context::{CancelToken, ProgressSink};
use crate::graph::Graph;
use crate::kind::ParamValue;
use crate::store::Store;
use crate::value::{Fingerprint, FingerprintHasher, Value};

use schedule::{Plan, Scheduler, Shared, advance};

/// What happened to a node in one evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Evaluated, with a result different from last time (or the first time).
    Computed,
    /// Its key was in the cache: not evaluated.
    Cached,
    /// Evaluated, and the result equals the previous one: dependants are not recomputed.
    Cutoff,
    /// Evaluation failed.
    Failed,
    /// Not evaluated because an input failed (the error names it): one cause, one failure.
    Skipped,
    /// Not finished: the evaluation was cancelled.
    Cancelled,
}

impl Status {
    /// The lower-case name used in logs (`computed`, `cached`, `cutoff`, `failed`,
    /// `skipped`, `cancelled`).
    pub fn name(self) -> &'static str {
        match self {
            Status::Computed => "computed",
            Status::Cached => "cached",
            Status::Cutoff => "cutoff",
            Status::Failed => "failed",
            Status::Skipped => "skipped",
            Status::Cancelled => "cancelled",
        }
    }
}

/// One line of the execution log.
#[derive(Clone, Debug, PartialEq)]
pub struct LogEntry {
    /// The node's id.
    pub node: String,
    /// Its kind's id.
    pub kind: String,
    /// What happened.
    pub status: Status,
    /// Wall time spent on it, seconds.
    pub secs: f64,
    /// The failure message, for `Failed`.
    pub error: Option<String>,
}

#[derive(Clone)]
struct Entry {
    outputs: Vec<Value>,
    fingerprints: Vec<Fingerprint>,
    /// What the node noted for the user while it was computed ([`Context::note`]).
    notes: Vec<String>,
}

/// How one evaluation runs.
#[derive(Clone, Default)]
pub struct RunOptions {
    /// Cancels the evaluation: running nodes stop at their next check, the rest are skipped.
    pub cancel: CancelToken,
    /// Receives progress from long nodes.
    pub progress: Option<ProgressSink>,
    /// Recompute every cache hit and compare fingerprints: a mismatch fails the node with a
    /// bug report (a kind whose results changed without a version bump, or nondeterminism).
    pub verify: bool,
    /// Node ids whose values the caller reads from [`Evaluation::outputs`]: decoded from the
    /// store on a hit (other hits are only decoded when a node that computes needs them).
    pub want: Vec<String>,
    /// Called with each log entry as soon as its node has settled (in the order nodes settle,
    /// which depends on timing; [`Evaluation::log`] is in the graph's order), for output that
    /// shows the run as it goes.
    pub on_entry: Option<EntrySink>,
}

/// Receives log entries as nodes settle ([`RunOptions::on_entry`]).
pub type EntrySink = Arc<dyn Fn(&LogEntry) + Send + Sync>;

/// Holds results between evaluations: in memory (the entries the last evaluation used) and,
/// optionally, in a persistent [`Store`].
#[derive(Default)]
pub struct Engine {
    memory: HashMap<Fingerprint, Entry>,
    /// The output fingerprints each node id had last time, for cutoff.
    previous: HashMap<String, Vec<Fingerprint>>,
    store: Option<Arc<dyn Store>>,
    /// Seconds spent reading and decoding values from the store in the current evaluation.
    decode_secs: f64,
    /// Nodes logged as cached whose entry turned out unusable when their values were needed,
    /// and the seconds their recomputation took: their log lines are corrected at the end.
    recomputed: Vec<(NodeIndex, f64)>,
}

/// The outcome of one evaluation.
pub struct Evaluation {
    /// One entry per node, in the graph's order: by level (a node's level is one more than its
    /// deepest input's), file order within a level, whatever order the nodes finished in.
    pub log: Vec<LogEntry>,
    /// Problems that did not fail a node (an unusable cache entry, a failed cache write).
    pub warnings: Vec<String>,
    /// Seconds spent reading and decoding cached values from the persistent store (included
    /// in the times of the nodes that read them).
    pub decode_secs: f64,
    outputs: HashMap<NodeIndex, Vec<Value>>,
    fingerprints: HashMap<NodeIndex, Vec<Fingerprint>>,
}

impl Evaluation {
    /// The outputs of a node that succeeded and whose values were needed (a node found in
    /// the persistent cache whose outputs nobody read has fingerprints only).
    pub fn outputs(&self, node: NodeIndex) -> Option<&[Value]> {
        self.outputs.get(&node).map(Vec::as_slice)
    }

    /// The output fingerprints of a node that succeeded (loaded or not).
    pub fn fingerprints(&self, node: NodeIndex) -> Option<&[Fingerprint]> {
        self.fingerprints.get(&node).map(Vec::as_slice)
    }

    /// True when every node succeeded.
    pub fn ok(&self) -> bool {
        self.log
            .iter()
            .all(|e| !matches!(e.status, Status::Failed | Status::Skipped | Status::Cancelled))
    }

    /// The ids of nodes with a status, in evaluation order.
    pub fn with_status(&self, status: Status) -> Vec<&str> {
        self.log
            .iter()
            .filter(|e| e.status == status)
            .map(|e| e.node.as_str())
            .collect()
    }
}

fn hash_param(h: &mut FingerprintHasher, v: &ParamValue) {
    match v {
        ParamValue::Bool(b) => (0u8, b).hash(h),
        ParamValue::Int(i) => (1u8, i).hash(h),
        ParamValue::Float(x) => (2u8, x.to_bits()).hash(h),
        ParamValue::Text(s) => (3u8, s).hash(h),
        ParamValue::Path(s) => (4u8, crate::paths::canonical(Path::new(s))).hash(h),
        ParamValue::Point(p) => (5u8, p.map(f64::to_bits)).hash(h),
    }
}

/// A node that succeeded: its key, output fingerprints, and values once loaded.
struct Slot {
    key: Fingerprint,
    fingerprints: Vec<Fingerprint>,
    values: Option<Vec<Value>>,
}

/// Where a node's key led.
enum Found {
    Failed(String),
    Skipped(String),
    Memory(Fingerprint, Entry),
    Disk(Fingerprint, Vec<Fingerprint>),
    Miss(Fingerprint),
}

/// A node to evaluate: its key, and the fingerprints a verified hit must reproduce.
struct Task {
    node: NodeIndex,
    key: Fingerprint,
    expected: Option<Vec<Fingerprint>>,
}

impl Engine {
    /// An engine with an empty cache, in memory only.
    pub fn new() -> Self {
        Self::default()
    }

    /// An engine that also keeps results in a persistent store.
    pub fn with_store(store: Arc<dyn Store>) -> Self {
        Self {
            store: Some(store),
            ..Self::default()
        }
    }

    /// Evaluates every node of the graph.
    pub fn run(&mut self, graph: &Graph) -> Evaluation {
        self.run_with(graph, &RunOptions::default())
    }

    /// Evaluates every node of the graph with options.
    ///
    /// A node starts as soon as its own inputs have settled, not when a whole level has: each
    /// computation runs on the pool with its input values, and when it finishes, the thread
    /// that ran it settles the node and starts the dependants it released, or, when another
    /// thread is already doing that, leaves the result to it. No thread waits for another's
    /// work, so this holds with any number of threads (one included), and a slow branch does
    /// not hold up an independent one.
    pub fn run_with(&mut self, graph: &Graph, opts: &RunOptions) -> Evaluation {
        self.decode_secs = 0.0;
        self.recomputed.clear();
        if let Some(store) = &self.store {
            store.begin_evaluation();
        }
        let shared = Shared::new(Scheduler {
            engine: &mut *self,
            plan: Plan::new(graph),
            book: Book::default(),
            run: Run {
                graph,
                opts,
                slots: HashMap::new(),
                log: Vec::new(),
                warnings: Vec::new(),
                notes: Vec::new(),
                used: HashSet::new(),
            },
        });
        rayon::in_place_scope(|scope| advance(&shared, scope, None));
        let (Scheduler { mut run, plan, .. }, failed_writes) = shared.into_inner();
        run.notes.extend(failed_writes);
        let mut evaluation = self.finish(run, &plan);
        if let Some(note) = self.store.as_ref().and_then(|s| s.end_evaluation()) {
            evaluation.warnings.push(note);
        }
        evaluation
    }

    /// The evaluation: recomputed hits relabelled, fingerprints remembered for early cutoff,
    /// memory trimmed to what this evaluation used when a store keeps the rest.
    fn finish(&mut self, run: Run<'_>, plan: &Plan) -> Evaluation {
        let Run {
            graph,
            slots,
            mut log,
            mut warnings,
            mut notes,
            used,
            opts,
        } = run;
        // A cached node recomputed because its entry was unusable says so, with its time (and
        // a caller shown the `cached` line as it settled gets the corrected one).
        for (i, secs) in std::mem::take(&mut self.recomputed) {
            if let Some((_, e)) = log.iter_mut().find(|(n, e)| *n == i && e.status == Status::Cached) {
                e.status = Status::Computed;
                e.secs += secs;
                if let Some(sink) = &opts.on_entry {
                    sink(e);
                }
            }
        }
        // Nodes settle in the order their work finished; the log and the nodes' notes read in
        // the graph's order, the same whatever the timing.
        log.sort_by_key(|(i, _)| plan.rank[i]);
        notes.sort_by_key(|(i, _)| plan.rank[i]);
        warnings.extend(notes.into_iter().map(|(_, n)| n));
        let log = log.into_iter().map(|(_, e)| e).collect();
        for (&i, slot) in &slots {
            self.previous
                .insert(graph.node(i).id.clone(), slot.fingerprints.clone());
        }
        // With a store, memory keeps only what this evaluation used (older results remain on
        // disk); without one, memory is the only cache and keeps everything.
        if self.store.is_some() {
            self.memory.retain(|k, _| used.contains(k));
        }
        let fingerprints = slots.iter().map(|(&i, s)| (i, s.fingerprints.clone())).collect();
        let outputs = slots
            .into_iter()
            .filter_map(|(i, s)| s.values.map(|v| (i, v)))
            .collect();
        Evaluation {
            log,
            warnings,
            decode_secs: self.decode_secs,
            outputs,
            fingerprints,
        }
    }
}

/// One evaluation's state as its nodes settle.
struct Run<'a> {
    graph: &'a Graph,
    opts: &'a RunOptions,
    slots: HashMap<NodeIndex, Slot>,
    /// Entries in the order their nodes settled.
    log: Vec<(NodeIndex, LogEntry)>,
    warnings: Vec<String>,
    /// What nodes noted for the user, and failed cache writes, by node.
    notes: Vec<(NodeIndex, String)>,
    /// The keys this evaluation read or wrote: what memory keeps when a store holds the rest.
    used: HashSet<Fingerprint>,
}

impl Run<'_> {
    fn entry(&self, i: NodeIndex, secs: f64, status: Status, error: Option<String>) -> LogEntry {
        let node = self.graph.node(i);
        LogEntry {
            node: node.id.clone(),
            kind: node.kind.id().to_owned(),
            status,
            secs,
            error,
        }
    }

    /// A node's entry is final: the caller sees it now, and its dependants may start.
    fn settle(&mut self, plan: &mut Plan, i: NodeIndex, entry: LogEntry) {
        if let Some(sink) = &self.opts.on_entry {
            sink(&entry);
        }
        self.log.push((i, entry));
        plan.settled(i);
    }
}

/// Log lines of nodes not yet settled, when each node started and the time spent on its own
/// work (its key, with any file it reads, and its evaluation), which is what its log line
/// reports: not the time it waited for a thread.
#[derive(Default)]
struct Book {
    entries: HashMap<NodeIndex, LogEntry>,
    starts: HashMap<NodeIndex, Instant>,
    own: HashMap<NodeIndex, f64>,
}

impl Book {
    fn log(&mut self, run: &Run<'_>, i: NodeIndex, status: Status, error: Option<String>) {
        // (A hit's decoding is reported for the whole run, as `decode_secs`.)
        let secs = match self.own.get(&i) {
            Some(&own) => own,
            None => self.starts[&i].elapsed().as_secs_f64(),
        };
        let entry = run.entry(i, secs, status, error);
        self.entries.insert(i, entry);
    }
}
