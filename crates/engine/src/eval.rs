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

use std::collections::{HashMap, HashSet};
use std::hash::Hash;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;
use rayon::prelude::*;

use crate::context::{CancelToken, Context, ProgressSink};
use crate::error::NodeError;
use crate::graph::Graph;
use crate::kind::ParamValue;
use crate::store::{Store, StoredOutput};
use crate::value::{Fingerprint, FingerprintHasher, Value};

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

    /// A node's cache key: kind id and version, parameters, what it reads outside the graph,
    /// and its inputs' fingerprints.
    fn key(&self, graph: &Graph, i: NodeIndex, slots: &HashMap<NodeIndex, Slot>) -> Result<Fingerprint, NodeError> {
        let node = graph.node(i);
        let mut key = FingerprintHasher::default();
        node.kind.id().hash(&mut key);
        node.kind.version().hash(&mut key);
        for (name, v) in &node.params.0 {
            name.hash(&mut key);
            hash_param(&mut key, v);
        }
        if let Some(f) = node.kind.external_fingerprint(&node.params)? {
            f.hash(&mut key);
        }
        for &(from, out) in &node.inputs {
            let Some(slot) = slots.get(&from) else {
                // An input that failed fails this node too, without evaluating it.
                return Err(format!("input `{}` failed", graph.node(from).id).into());
            };
            slot.fingerprints[out].hash(&mut key);
        }
        Ok(key.finish128())
    }

    /// Looks a key up in memory, then in the store (whose entry must match the kind's
    /// declared output types).
    fn find(&self, graph: &Graph, i: NodeIndex, key: Fingerprint) -> Found {
        if let Some(e) = self.memory.get(&key) {
            return Found::Memory(key, e.clone());
        }
        let Some(store) = &self.store else {
            return Found::Miss(key);
        };
        let declared = graph.node(i).kind.outputs();
        match store.lookup(key) {
            Some(outs) if outs.len() == declared.len() && outs.iter().zip(declared).all(|(o, d)| o.ty == d.ty) => {
                Found::Disk(key, outs.into_iter().map(|o| o.fingerprint).collect())
            }
            _ => Found::Miss(key),
        }
    }

    /// Evaluates a node's kind on its (loaded) inputs, here and now.
    fn compute(
        &self,
        graph: &Graph,
        i: NodeIndex,
        slots: &HashMap<NodeIndex, Slot>,
        opts: &RunOptions,
    ) -> Result<Entry, NodeError> {
        evaluate(graph, i, input_values(graph, i, slots)?, opts)
    }

    /// Decodes a node's outputs from the store, checking they are what the entry recorded.
    fn decode(&self, graph: &Graph, i: NodeIndex, key: Fingerprint, fps: &[Fingerprint]) -> Result<Entry, String> {
        let store = self.store.as_ref().ok_or("no store")?;
        let node = graph.node(i);
        let mut outputs = Vec::with_capacity(fps.len());
        for (port, (spec, &fp)) in node.kind.outputs().iter().zip(fps).enumerate() {
            let bytes = store.load(key, port).map_err(|e| e.to_string())?;
            let decoder = graph
                .registry()
                .decoder(spec.ty)
                .ok_or_else(|| format!("no decoder for `{}`", spec.ty))?;
            let value = decoder(&bytes).map_err(|e| format!("output `{}`: {e}", spec.name))?;
            if value.fingerprint() != fp {
                return Err(format!("output `{}` decodes to a different value", spec.name));
            }
            outputs.push(value);
        }
        Ok(Entry {
            outputs,
            fingerprints: fps.to_vec(),
            notes: Vec::new(),
        })
    }

    /// Makes a node's values available: from memory, by decoding its stored entry, or, when
    /// that entry is unusable, by recomputing it from its own (recursively loaded) inputs.
    fn materialize(
        &mut self,
        graph: &Graph,
        i: NodeIndex,
        slots: &mut HashMap<NodeIndex, Slot>,
        opts: &RunOptions,
        warnings: &mut Vec<String>,
    ) -> Result<(), NodeError> {
        let slot = slots
            .get(&i)
            .ok_or_else(|| NodeError::from(format!("input `{}` failed", graph.node(i).id)))?;
        if slot.values.is_some() {
            return Ok(());
        }
        let (key, fps) = (slot.key, slot.fingerprints.clone());
        let decoded = match self.memory.get(&key) {
            Some(e) => Ok(e.clone()),
            None => {
                let t = Instant::now();
                let decoded = self.decode(graph, i, key, &fps);
                self.decode_secs += t.elapsed().as_secs_f64();
                decoded
            }
        };
        let entry = match decoded {
            Ok(e) => e,
            Err(why) => {
                let id = &graph.node(i).id;
                warnings.push(format!("`{id}`: cache entry unusable ({why}); recomputed"));
                if let Some(store) = &self.store {
                    store.forget(key);
                }
                for (from, _) in graph.node(i).inputs.clone() {
                    self.materialize(graph, from, slots, opts, warnings)?;
                }
                let t = Instant::now();
                let e = self.compute(graph, i, slots, opts)?;
                self.recomputed.push((i, t.elapsed().as_secs_f64()));
                if e.fingerprints != fps {
                    return Err(format!(
                        "`{id}` recomputed to a result other than the one its cache entry records: \
                             its kind is not deterministic or changed without a version bump (a bug)"
                    )
                    .into());
                }
                if let Some(store) = &self.store {
                    warnings.extend(persist(&**store, graph, i, key, &e));
                }
                e
            }
        };
        self.memory.insert(key, entry.clone());
        slots.get_mut(&i).expect("checked above").values = Some(entry.outputs);
        Ok(())
    }

    /// Decodes, in parallel, the stored values the tasks' inputs need; failures are left for
    /// [`Self::materialize`] to recompute.
    fn prefetch(&mut self, graph: &Graph, tasks: &[Task], slots: &mut HashMap<NodeIndex, Slot>) {
        let mut wanted: Vec<(NodeIndex, Fingerprint, Vec<Fingerprint>)> = Vec::new();
        for t in tasks {
            for &(from, _) in &graph.node(t.node).inputs {
                if let Some(slot) = slots.get(&from)
                    && slot.values.is_none()
                    && !self.memory.contains_key(&slot.key)
                    && !wanted.iter().any(|w| w.0 == from)
                {
                    wanted.push((from, slot.key, slot.fingerprints.clone()));
                }
            }
        }
        if wanted.is_empty() {
            return;
        }
        let t = Instant::now();
        let decoded: Vec<(NodeIndex, Fingerprint, Result<Entry, String>)> = wanted
            .par_iter()
            .map(|(i, key, fps)| (*i, *key, self.decode(graph, *i, *key, fps)))
            .collect();
        self.decode_secs += t.elapsed().as_secs_f64();
        for (i, key, entry) in decoded {
            if let Ok(e) = entry {
                if let Some(slot) = slots.get_mut(&i) {
                    slot.values = Some(e.outputs.clone());
                }
                self.memory.insert(key, e);
            }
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
    /// that ran it takes the evaluation's lock, settles the node and starts the dependants it
    /// released. No thread waits for another's work, so this holds with any number of threads
    /// (one included), and a slow branch does not hold up an independent one.
    pub fn run_with(&mut self, graph: &Graph, opts: &RunOptions) -> Evaluation {
        self.decode_secs = 0.0;
        self.recomputed.clear();
        let state = Mutex::new(Scheduler {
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
        rayon::in_place_scope(|scope| advance(&state, scope, None));
        let Scheduler { run, plan, .. } = state.into_inner().unwrap_or_else(|e| e.into_inner());
        self.finish(run, &plan)
    }

    /// Each node's key, and where it leads (in parallel): failures are logged, misses become
    /// tasks, and what memory or the store holds is returned as hits.
    fn look_up(&self, run: &Run<'_>, nodes: &[NodeIndex], book: &mut Book) -> (Vec<Task>, Vec<Hit>) {
        let found: Vec<(NodeIndex, Instant, f64, Found)> = nodes
            .par_iter()
            .map(|&i| {
                let start = Instant::now();
                let failed_input = run
                    .graph
                    .node(i)
                    .inputs
                    .iter()
                    .find(|(from, _)| !run.slots.contains_key(from));
                let found = match failed_input {
                    Some(&(from, _)) => {
                        // Up to the node that failed: the one cause worth naming.
                        let mut root = from;
                        while let Some(&(up, _)) = run
                            .graph
                            .node(root)
                            .inputs
                            .iter()
                            .find(|(f, _)| !run.slots.contains_key(f))
                        {
                            root = up;
                        }
                        let (input, cause) = (&run.graph.node(from).id, &run.graph.node(root).id);
                        Found::Skipped(if root == from {
                            format!("input `{input}` failed")
                        } else {
                            format!("input `{input}` was skipped: `{cause}` failed")
                        })
                    }
                    None => match self.key(run.graph, i, &run.slots) {
                        Ok(key) => self.find(run.graph, i, key),
                        Err(e) => Found::Failed(e.to_string()),
                    },
                };
                (i, start, start.elapsed().as_secs_f64(), found)
            })
            .collect();
        let (mut tasks, mut hits) = (Vec::new(), Vec::new());
        for (i, start, secs, found) in found {
            book.starts.insert(i, start);
            book.own.insert(i, secs);
            match found {
                Found::Failed(e) => book.log(run, i, Status::Failed, Some(e)),
                Found::Skipped(e) => book.log(run, i, Status::Skipped, Some(e)),
                Found::Miss(key) => tasks.push(Task {
                    node: i,
                    key,
                    expected: None,
                }),
                Found::Memory(key, e) => hits.push(Hit {
                    node: i,
                    key,
                    fingerprints: e.fingerprints,
                    values: Some(e.outputs),
                }),
                Found::Disk(key, fingerprints) => hits.push(Hit {
                    node: i,
                    key,
                    fingerprints,
                    values: None,
                }),
            }
        }
        (tasks, hits)
    }

    /// Takes the hits: each gets its slot; a kind with effects outside the process has its
    /// result loaded and checked, and one that no longer holds is recomputed; wanted values
    /// are decoded; under verify every hit is recomputed and compared. Returns the hits to
    /// compute.
    fn accept_hits(&mut self, run: &mut Run<'_>, hits: Vec<Hit>, book: &mut Book) -> Vec<Task> {
        let graph = run.graph;
        let mut tasks = Vec::new();
        for hit in hits {
            let Hit {
                node: i,
                key,
                fingerprints,
                values,
            } = hit;
            run.used.insert(key);
            run.slots.insert(
                i,
                Slot {
                    key,
                    fingerprints: fingerprints.clone(),
                    values,
                },
            );
            let valid = !graph.node(i).kind.has_effects()
                || (self
                    .materialize(graph, i, &mut run.slots, run.opts, &mut run.warnings)
                    .is_ok()
                    && run.slots[&i].values.iter().flatten().all(|v| v.still_valid()));
            if valid
                && run.opts.want.contains(&graph.node(i).id)
                && let Err(e) = self.materialize(graph, i, &mut run.slots, run.opts, &mut run.warnings)
            {
                run.slots.remove(&i);
                book.log(run, i, Status::Failed, Some(e.to_string()));
                continue;
            }
            if !valid {
                run.slots.remove(&i);
                tasks.push(Task {
                    node: i,
                    key,
                    expected: None,
                });
            } else if run.opts.verify {
                tasks.push(Task {
                    node: i,
                    key,
                    expected: Some(fingerprints),
                });
            } else {
                book.log(run, i, Status::Cached, None);
            }
        }
        tasks
    }

    /// Loads what the tasks read: first every stored input in parallel (a feature space is
    /// several large values), then whatever is left one by one (an unusable entry is
    /// recomputed there). Returns the tasks whose inputs are all at hand.
    fn load_inputs(&mut self, run: &mut Run<'_>, tasks: Vec<Task>, book: &mut Book) -> Vec<Task> {
        let graph = run.graph;
        self.prefetch(graph, &tasks, &mut run.slots);
        let mut ready = Vec::new();
        for t in tasks {
            let inputs = graph.node(t.node).inputs.clone();
            let loaded = inputs
                .iter()
                .try_for_each(|&(from, _)| self.materialize(graph, from, &mut run.slots, run.opts, &mut run.warnings));
            match loaded {
                Ok(()) => ready.push(t),
                Err(e) => {
                    run.slots.remove(&t.node);
                    book.log(run, t.node, Status::Failed, Some(e.to_string()));
                }
            }
        }
        ready
    }

    /// Logs what a computation gave: a failure or a cancel; under verify, a match with the
    /// cached result or the bug it reveals; otherwise a fresh result (or an early cutoff when it
    /// equals the last one), kept in memory (the worker that computed it writes it to the store).
    fn record_result(&mut self, run: &mut Run<'_>, t: Task, r: Result<Entry, NodeError>, secs: f64, book: &mut Book) {
        let i = t.node;
        *book.own.entry(i).or_default() += secs;
        let id = &run.graph.node(i).id;
        match (r, t.expected) {
            (Err(e), _) => {
                run.slots.remove(&i);
                let status = if e == NodeError::Cancelled && run.opts.cancel.is_cancelled() {
                    Status::Cancelled
                } else {
                    Status::Failed
                };
                book.log(run, i, status, (status == Status::Failed).then(|| e.to_string()));
            }
            (Ok(e), Some(expected)) => {
                if e.fingerprints == expected {
                    book.log(run, i, Status::Cached, None);
                    let slot = run.slots.get_mut(&i).expect("a hit has a slot");
                    slot.values.get_or_insert(e.outputs.clone());
                    self.memory.entry(t.key).or_insert(e);
                } else {
                    run.slots.remove(&i);
                    let msg = format!(
                        "cache verification failed: `{id}` recomputed to a result other than its cached \
                         one (its kind is not deterministic or changed without a version bump: a bug)"
                    );
                    book.log(run, i, Status::Failed, Some(msg));
                }
            }
            (Ok(e), None) => {
                let status = if self.previous.get(id) == Some(&e.fingerprints) {
                    Status::Cutoff
                } else {
                    Status::Computed
                };
                book.log(run, i, status, None);
                run.notes.extend(e.notes.iter().map(|n| (i, format!("`{id}`: {n}"))));
                run.used.insert(t.key);
                run.slots.insert(
                    i,
                    Slot {
                        key: t.key,
                        fingerprints: e.fingerprints.clone(),
                        values: Some(e.outputs.clone()),
                    },
                );
                self.memory.insert(t.key, e);
            }
        }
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

/// Which nodes may start: each node's count of inputs not yet settled, its dependants, and
/// its rank in the graph's order (by level, a node's level being one more than its deepest
/// input's; file order within a level), which the log is sorted by.
struct Plan {
    rank: HashMap<NodeIndex, usize>,
    waiting: HashMap<NodeIndex, usize>,
    dependants: HashMap<NodeIndex, Vec<NodeIndex>>,
    ready: Vec<NodeIndex>,
}

impl Plan {
    fn new(graph: &Graph) -> Self {
        let mut level: HashMap<NodeIndex, usize> = HashMap::new();
        let mut waiting = HashMap::new();
        let mut dependants: HashMap<NodeIndex, Vec<NodeIndex>> = HashMap::new();
        for &i in graph.order() {
            let mut inputs: Vec<NodeIndex> = graph.node(i).inputs.iter().map(|&(from, _)| from).collect();
            inputs.sort_unstable();
            inputs.dedup();
            level.insert(i, inputs.iter().map(|from| level[from] + 1).max().unwrap_or(0));
            for &from in &inputs {
                dependants.entry(from).or_default().push(i);
            }
            waiting.insert(i, inputs.len());
        }
        let mut order: Vec<NodeIndex> = graph.order().to_vec();
        order.sort_unstable_by_key(|i| (level[i], *i));
        let rank = order.iter().enumerate().map(|(r, &i)| (i, r)).collect();
        let ready = order.into_iter().filter(|i| waiting[i] == 0).collect();
        Self {
            rank,
            waiting,
            dependants,
            ready,
        }
    }

    /// The nodes whose inputs have all settled and that have not been taken, in rank order.
    fn take_ready(&mut self) -> Vec<NodeIndex> {
        let mut ready = std::mem::take(&mut self.ready);
        ready.sort_unstable_by_key(|i| self.rank[i]);
        ready
    }

    /// Marks a node settled: the dependants it was the last input of become ready.
    fn settled(&mut self, i: NodeIndex) {
        for d in self.dependants.remove(&i).unwrap_or_default() {
            let left = self.waiting.get_mut(&d).expect("every node has a count");
            *left -= 1;
            if *left == 0 {
                self.ready.push(d);
            }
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

/// A node whose key memory or the store holds.
struct Hit {
    node: NodeIndex,
    key: Fingerprint,
    fingerprints: Vec<Fingerprint>,
    /// The values when memory has them; a disk hit is decoded only when something needs it.
    values: Option<Vec<Value>>,
}

/// A computation the pool has finished.
struct Done {
    task: Task,
    result: Result<Entry, NodeError>,
    secs: f64,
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

/// The values a node reads, from its inputs' slots (loaded before it is handed to the pool).
fn input_values(graph: &Graph, i: NodeIndex, slots: &HashMap<NodeIndex, Slot>) -> Result<Vec<Value>, NodeError> {
    graph
        .node(i)
        .inputs
        .iter()
        .map(|&(from, out)| {
            slots
                .get(&from)
                .and_then(|s| s.values.as_ref())
                .map(|values| values[out].clone())
                .ok_or_else(|| format!("input `{}` was not loaded", graph.node(from).id).into())
        })
        .collect()
}

/// Evaluates a node's kind on its input values. A kind that panics (a bug) fails its node
/// with the panic's message instead of taking the run down.
fn evaluate(graph: &Graph, i: NodeIndex, inputs: Vec<Value>, opts: &RunOptions) -> Result<Entry, NodeError> {
    let node = graph.node(i);
    if opts.cancel.is_cancelled() {
        return Err(NodeError::Cancelled);
    }
    let ctx = Context::new(&node.id, &opts.cancel, opts.progress.as_ref());
    let declared = node.kind.outputs().len();
    // 0 when a node starts and 1 when it ends, whether or not the kind reports more.
    ctx.progress(0.0);
    let outputs = std::panic::catch_unwind(AssertUnwindSafe(|| node.kind.eval(&inputs, &node.params, &ctx)));
    ctx.progress(1.0);
    let outputs = outputs.map_err(|panic| {
        let why = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".to_owned());
        NodeError::Failed(format!("panicked ({why}): a bug in kind `{}`", node.kind.id()))
    })??;
    if outputs.len() != declared {
        return Err(format!("returned {} outputs, declares {declared}", outputs.len()).into());
    }
    let fingerprints = outputs.iter().map(|v| v.fingerprint()).collect();
    Ok(Entry {
        outputs,
        fingerprints,
        notes: ctx.take_notes(),
    })
}

/// Writes a fresh entry to the store when every output can be encoded; the problem, if the
/// write failed.
fn persist(store: &dyn Store, graph: &Graph, i: NodeIndex, key: Fingerprint, entry: &Entry) -> Option<String> {
    let node = graph.node(i);
    let mut outs = Vec::with_capacity(entry.outputs.len());
    for ((spec, v), &fp) in node.kind.outputs().iter().zip(&entry.outputs).zip(&entry.fingerprints) {
        graph.registry().decoder(spec.ty)?;
        let bytes = v.encode()?;
        outs.push((
            StoredOutput {
                ty: spec.ty.to_owned(),
                fingerprint: fp,
            },
            bytes,
        ));
    }
    store
        .save(key, node.kind.id(), &outs)
        .err()
        .map(|e| format!("`{}`: could not write its cache entry: {e}", node.id))
}

/// One evaluation behind its lock: the engine, which nodes may start, and what has settled.
struct Scheduler<'e, 'a> {
    engine: &'e mut Engine,
    plan: Plan,
    book: Book,
    run: Run<'a>,
}

/// Settles a finished computation (when given one), then starts every node that is ready:
/// cache lookups and hits here, under the lock; computations on the pool, each of which calls
/// this again when it is done and then writes its fresh result to the store.
fn advance<'s>(state: &'s Mutex<Scheduler<'_, '_>>, scope: &rayon::Scope<'s>, done: Option<Done>) {
    let mut guard = state.lock().unwrap_or_else(|e| e.into_inner());
    let Scheduler {
        engine,
        plan,
        book,
        run,
    } = &mut *guard;
    let (graph, opts) = (run.graph, run.opts);
    if let Some(Done { task, result, secs }) = done {
        let i = task.node;
        engine.record_result(run, task, result, secs, book);
        if let Some(entry) = book.entries.remove(&i) {
            run.settle(plan, i, entry);
        }
    }
    loop {
        let batch = plan.take_ready();
        if batch.is_empty() {
            return;
        }
        if opts.cancel.is_cancelled() {
            for &i in &batch {
                book.entries.insert(i, run.entry(i, 0.0, Status::Cancelled, None));
            }
        } else {
            let (mut tasks, hits) = engine.look_up(run, &batch, book);
            tasks.extend(engine.accept_hits(run, hits, book));
            for task in engine.load_inputs(run, tasks, book) {
                let inputs = input_values(graph, task.node, &run.slots);
                let store = engine.store.clone();
                scope.spawn(move |scope| {
                    let start = Instant::now();
                    let result = inputs.and_then(|inputs| evaluate(graph, task.node, inputs, opts));
                    let secs = start.elapsed().as_secs_f64();
                    // A fresh result goes to the store once its dependants have started.
                    let fresh = match (&result, &task.expected, store) {
                        (Ok(entry), None, Some(store)) => Some((entry.clone(), store)),
                        _ => None,
                    };
                    let (node, key) = (task.node, task.key);
                    advance(state, scope, Some(Done { task, result, secs }));
                    if let Some((entry, store)) = fresh
                        && let Some(why) = persist(&*store, graph, node, key, &entry)
                    {
                        let mut guard = state.lock().unwrap_or_else(|e| e.into_inner());
                        guard.run.notes.push((node, why));
                    }
                });
            }
        }
        for i in batch {
            if let Some(entry) = book.entries.remove(&i) {
                run.settle(plan, i, entry);
            }
        }
    }
}
