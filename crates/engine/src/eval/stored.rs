//! Cached values brought back and fresh ones written: decoding a stored entry (in parallel for
//! what a batch of computations reads), recomputing one that turns out unusable from its own
//! inputs, and writing a fresh result to the store.

use std::collections::HashMap;
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;
use rayon::prelude::*;

use super::compute::{evaluate, input_values};
use super::{Book, Engine, Entry, Run, RunOptions, Slot, Status, Task};
use crate::codec::ByteWriter;
use crate::error::NodeError;
use crate::graph::Graph;
use crate::store::{Payload, Store, StoredOutput};
use crate::value::Fingerprint;

impl Engine {
    /// Evaluates a node's kind on its (loaded) inputs, here and now.
    pub(super) fn compute(
        &self,
        graph: &Graph,
        i: NodeIndex,
        slots: &HashMap<NodeIndex, Slot>,
        opts: &RunOptions,
    ) -> Result<Entry, NodeError> {
        evaluate(graph, i, input_values(graph, i, slots)?, opts)
    }

    /// Decodes a node's outputs from the store, checking they are what the entry recorded.
    pub(super) fn decode(
        &self,
        graph: &Graph,
        i: NodeIndex,
        key: Fingerprint,
        fps: &[Fingerprint],
    ) -> Result<Entry, String> {
        let store = self.store.as_ref().ok_or("no store")?;
        let node = graph.node(i);
        let mut outputs = Vec::with_capacity(fps.len());
        for (port, (spec, &fp)) in node.kind.outputs().iter().zip(fps).enumerate() {
            let decoder = graph
                .registry()
                .decoder(spec.ty)
                .ok_or_else(|| format!("no decoder for `{}`", spec.ty))?;
            let value = store
                .load(key, port, &mut |r| {
                    let value = decoder(r)?;
                    r.finish()?;
                    Ok(value)
                })
                .map_err(|e| format!("output `{}`: {e}", spec.name))?;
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
    pub(super) fn materialize(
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
    pub(super) fn prefetch(&mut self, graph: &Graph, tasks: &[Task], slots: &mut HashMap<NodeIndex, Slot>) {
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

    /// Loads what the tasks read: first every stored input in parallel (a feature space is
    /// several large values), then whatever is left one by one (an unusable entry is
    /// recomputed there). Returns the tasks whose inputs are all at hand.
    pub(super) fn load_inputs(&mut self, run: &mut Run<'_>, tasks: Vec<Task>, book: &mut Book) -> Vec<Task> {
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
}

/// Writes a fresh entry to the store when every output is persisted, each value streamed to
/// the store as it is encoded; the problem, if the write failed.
pub(super) fn persist(
    store: &dyn Store,
    graph: &Graph,
    i: NodeIndex,
    key: Fingerprint,
    entry: &Entry,
) -> Option<String> {
    let node = graph.node(i);
    for (spec, v) in node.kind.outputs().iter().zip(&entry.outputs) {
        graph.registry().decoder(spec.ty)?;
        if !v.persisted() {
            return None;
        }
    }
    let writers: Vec<_> = entry
        .outputs
        .iter()
        .map(|v| {
            move |sink: &mut dyn std::io::Write| {
                let mut w = ByteWriter::to(sink);
                v.encode_to(&mut w);
                w.flush()
            }
        })
        .collect();
    let outs: Vec<Payload<'_>> = node
        .kind
        .outputs()
        .iter()
        .zip(&entry.fingerprints)
        .zip(&writers)
        .map(|((spec, &fp), write)| Payload {
            output: StoredOutput {
                ty: spec.ty.to_owned(),
                fingerprint: fp,
            },
            write,
        })
        .collect();
    store
        .save(key, node.kind.id(), &outs)
        .err()
        .map(|e| format!("`{}`: could not write its cache entry: {e}", node.id))
}
