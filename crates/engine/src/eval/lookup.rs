//! A node's cache key (kind, version, parameters, what it reads outside the graph, its inputs'
//! fingerprints) and where it leads: a failure, a skip (an input failed), a hit in memory or
//! the store, or a miss to compute.

use std::collections::HashMap;
use std::hash::Hash;
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;
use rayon::prelude::*;

use super::{Book, Engine, Found, Run, Slot, Status, Task, hash_param};
use crate::error::NodeError;
use crate::graph::Graph;
use crate::value::{Fingerprint, FingerprintHasher, Value};

impl Engine {
    /// A node's cache key: kind id and version, parameters, what it reads outside the graph,
    /// and its inputs' fingerprints.
    pub(super) fn key(
        &self,
        graph: &Graph,
        i: NodeIndex,
        slots: &HashMap<NodeIndex, Slot>,
    ) -> Result<Fingerprint, NodeError> {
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
    pub(super) fn find(&self, graph: &Graph, i: NodeIndex, key: Fingerprint) -> Found {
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

    /// Each node's key, and where it leads (in parallel): failures are logged, misses become
    /// tasks, and what memory or the store holds is returned as hits.
    pub(super) fn look_up(&self, run: &Run<'_>, nodes: &[NodeIndex], book: &mut Book) -> (Vec<Task>, Vec<Hit>) {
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
    pub(super) fn accept_hits(&mut self, run: &mut Run<'_>, hits: Vec<Hit>, book: &mut Book) -> Vec<Task> {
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
}

/// A node whose key memory or the store holds.
pub(super) struct Hit {
    pub(super) node: NodeIndex,
    pub(super) key: Fingerprint,
    pub(super) fingerprints: Vec<Fingerprint>,
    /// The values when memory has them; a disk hit is decoded only when something needs it.
    pub(super) values: Option<Vec<Value>>,
}
