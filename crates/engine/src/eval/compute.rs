//! Running a node: its input values taken from the slots, its kind evaluated on them (a
//! panic caught and made the node's failure), its outputs fingerprinted. Used by the
//! scheduler for every computation and by [`super::stored`] to recompute an unusable entry.

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;

use petgraph::stable_graph::NodeIndex;

use super::{Entry, RunOptions, Slot};
use crate::context::Context;
use crate::error::NodeError;
use crate::graph::Graph;
use crate::value::Value;

/// The values a node reads, from its inputs' slots (loaded before it is handed to the pool).
pub(super) fn input_values(
    graph: &Graph,
    i: NodeIndex,
    slots: &HashMap<NodeIndex, Slot>,
) -> Result<Vec<Value>, NodeError> {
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
pub(super) fn evaluate(graph: &Graph, i: NodeIndex, inputs: Vec<Value>, opts: &RunOptions) -> Result<Entry, NodeError> {
    let node = graph.node(i);
    if opts.cancel.is_cancelled() {
        return Err(NodeError::Cancelled);
    }
    let ctx = Context::new(&node.id, &opts.cancel, opts.progress.as_ref()).verifying(opts.verify);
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
