//! Between evaluations: the nodes whose results came from the cache prepare what their next
//! evaluation would build first ([`crate::NodeKind::prepare`]), so that a long-lived caller
//! (`sample watch`, the editor) answers the first edit after a start as fast as the later ones.

use std::panic::AssertUnwindSafe;

use super::{Evaluation, Status};
use crate::context::{CancelToken, Context};
use crate::graph::Graph;

impl Evaluation {
    /// Prepares the next evaluation of every node of `graph` (the graph this evaluation ran)
    /// that was found in the cache and whose input values this evaluation holds, one node
    /// after another on the calling thread, which must not be inside an evaluation (a kind may
    /// use the rayon pool). Stops once `cancel` is set. A kind's failure or panic is ignored:
    /// preparing never changes a result, and the next evaluation meets the problem itself.
    /// Returns how many nodes built something.
    pub fn prepare(&self, graph: &Graph, cancel: &CancelToken) -> usize {
        let mut prepared = 0;
        for entry in self.log.iter().filter(|e| e.status == Status::Cached) {
            if cancel.is_cancelled() {
                break;
            }
            let Some(i) = graph.find(&entry.node) else { continue };
            let node = graph.node(i);
            let inputs: Option<Vec<_>> = node
                .inputs
                .iter()
                .map(|&(from, out)| self.outputs.get(&from).map(|values| values[out].clone()))
                .collect();
            let Some(inputs) = inputs else { continue };
            let ctx = Context::new(&node.id, cancel, None);
            let done = std::panic::catch_unwind(AssertUnwindSafe(|| node.kind.prepare(&inputs, &node.params, &ctx)));
            prepared += usize::from(matches!(done, Ok(Ok(true))));
        }
        prepared
    }
}
