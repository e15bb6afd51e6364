//! Evaluation: nodes in dependency order, independent ones in parallel (rayon), each result
//! cached under a key made of exactly what the node reads (kind id and version, parameter
//! values, input fingerprints). Because keys use the inputs' fingerprints rather than the
//! upstream keys, a node that recomputes to an equal output stops the recompute from
//! spreading (early cutoff): its dependants' keys are unchanged and hit the cache.

use std::collections::HashMap;
use std::hash::Hash;
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;
use rayon::prelude::*;

use crate::graph::Graph;
use crate::kind::ParamValue;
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
    /// Evaluation failed (or an input failed).
    Failed,
}

impl Status {
    /// The lower-case name used in logs (`computed`, `cached`, `cutoff`, `failed`).
    pub fn name(self) -> &'static str {
        match self {
            Status::Computed => "computed",
            Status::Cached => "cached",
            Status::Cutoff => "cutoff",
            Status::Failed => "failed",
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
}

/// Holds results between evaluations (in memory), keyed by what each node reads.
#[derive(Default)]
pub struct Engine {
    cache: HashMap<Fingerprint, Entry>,
    /// The output fingerprints each node id had last time, for cutoff.
    previous: HashMap<String, Vec<Fingerprint>>,
}

/// The outcome of one evaluation.
pub struct Evaluation {
    /// One entry per node, in evaluation order.
    pub log: Vec<LogEntry>,
    outputs: HashMap<NodeIndex, Vec<Value>>,
}

impl Evaluation {
    /// The outputs of a node that succeeded.
    pub fn outputs(&self, node: NodeIndex) -> Option<&[Value]> {
        self.outputs.get(&node).map(Vec::as_slice)
    }

    /// True when every node succeeded.
    pub fn ok(&self) -> bool {
        self.log.iter().all(|e| e.status != Status::Failed)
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
        ParamValue::Path(s) => (4u8, s).hash(h),
    }
}

/// What evaluating one node gave.
struct Outcome {
    node: NodeIndex,
    log: LogEntry,
    entry: Option<Entry>,
    key: Fingerprint,
    /// Computed now (to be cached), rather than found in the cache.
    fresh: bool,
}

impl Engine {
    /// One node: its key, then the cache or its kind's `eval`.
    fn evaluate(
        &self,
        graph: &Graph,
        i: NodeIndex,
        outputs: &HashMap<NodeIndex, Vec<Value>>,
        fingerprints: &HashMap<NodeIndex, Vec<Fingerprint>>,
    ) -> Outcome {
        let node = graph.node(i);
        let start = Instant::now();
        let log = |status, error| LogEntry {
            node: node.id.clone(),
            kind: node.kind.id().to_owned(),
            status,
            secs: start.elapsed().as_secs_f64(),
            error,
        };
        let mut key = FingerprintHasher::default();
        node.kind.id().hash(&mut key);
        node.kind.version().hash(&mut key);
        for (name, v) in &node.params.0 {
            name.hash(&mut key);
            hash_param(&mut key, v);
        }
        match node.kind.external_fingerprint(&node.params) {
            Ok(Some(f)) => f.hash(&mut key),
            Ok(None) => {}
            Err(e) => {
                let key = key.finish128();
                return Outcome {
                    node: i,
                    log: log(Status::Failed, Some(e)),
                    entry: None,
                    key,
                    fresh: false,
                };
            }
        }
        let mut inputs = Vec::with_capacity(node.inputs.len());
        for &(from, out) in &node.inputs {
            let (Some(o), Some(f)) = (outputs.get(&from), fingerprints.get(&from)) else {
                // An input that failed fails this node too, without evaluating it.
                let failed = &graph.node(from).id;
                let key = key.finish128();
                return Outcome {
                    node: i,
                    log: log(Status::Failed, Some(format!("input `{failed}` failed"))),
                    entry: None,
                    key,
                    fresh: false,
                };
            };
            inputs.push(o[out].clone());
            f[out].hash(&mut key);
        }
        let key = key.finish128();
        if let Some(hit) = self.cache.get(&key) {
            return Outcome {
                node: i,
                log: log(Status::Cached, None),
                entry: Some(hit.clone()),
                key,
                fresh: false,
            };
        }
        let declared = node.kind.outputs().len();
        match node.kind.eval(&inputs, &node.params) {
            Ok(out) if out.len() == declared => {
                let fps: Vec<Fingerprint> = out.iter().map(|v| v.fingerprint()).collect();
                let status = if self.previous.get(&node.id) == Some(&fps) {
                    Status::Cutoff
                } else {
                    Status::Computed
                };
                Outcome {
                    node: i,
                    log: log(status, None),
                    entry: Some(Entry {
                        outputs: out,
                        fingerprints: fps,
                    }),
                    key,
                    fresh: true,
                }
            }
            Ok(out) => Outcome {
                node: i,
                log: log(
                    Status::Failed,
                    Some(format!("returned {} outputs, declares {declared}", out.len())),
                ),
                entry: None,
                key,
                fresh: false,
            },
            Err(e) => Outcome {
                node: i,
                log: log(Status::Failed, Some(e)),
                entry: None,
                key,
                fresh: false,
            },
        }
    }

    /// An engine with an empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// Evaluates every node of the graph.
    pub fn run(&mut self, graph: &Graph) -> Evaluation {
        // Levels: a node's level is one more than its deepest input's; a level runs in parallel.
        let mut level: HashMap<NodeIndex, usize> = HashMap::new();
        let mut levels: Vec<Vec<NodeIndex>> = Vec::new();
        for &i in graph.order() {
            let l = graph
                .node(i)
                .inputs
                .iter()
                .map(|(from, _)| level[from] + 1)
                .max()
                .unwrap_or(0);
            level.insert(i, l);
            if levels.len() <= l {
                levels.resize(l + 1, Vec::new());
            }
            levels[l].push(i);
        }
        // Within a level, file order: logs read in the order the graph was written.
        for l in &mut levels {
            l.sort_unstable();
        }
        let mut outputs: HashMap<NodeIndex, Vec<Value>> = HashMap::new();
        let mut fingerprints: HashMap<NodeIndex, Vec<Fingerprint>> = HashMap::new();
        let mut log = Vec::new();
        for nodes in levels {
            let results: Vec<Outcome> = nodes
                .par_iter()
                .map(|&i| self.evaluate(graph, i, &outputs, &fingerprints))
                .collect();
            for o in results {
                if let Some(entry) = o.entry {
                    if o.fresh {
                        self.cache.insert(o.key, entry.clone());
                    }
                    self.previous.insert(o.log.node.clone(), entry.fingerprints.clone());
                    outputs.insert(o.node, entry.outputs);
                    fingerprints.insert(o.node, entry.fingerprints);
                }
                log.push(o.log);
            }
        }
        Evaluation { log, outputs }
    }
}
