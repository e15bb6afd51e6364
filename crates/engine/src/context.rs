//! What a running node can ask of the engine: whether it should stop (cooperative
//! cancellation, checked by long nodes between chunks of work), where to report progress, and
//! where to leave a note for the user (what a cleaning node changed, say).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::NodeError;

/// A flag shared between whoever starts an evaluation and the nodes it runs. Cancelling is
/// sticky: make a new token for the next evaluation.
#[derive(Clone, Debug, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    /// A token not cancelled.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks every node using this token to stop as soon as it can.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether [`cancel`](Self::cancel) was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Receives progress: (node id, fraction done in 0..=1).
pub type ProgressSink = Arc<dyn Fn(&str, f32) + Send + Sync>;

/// Handed to [`crate::NodeKind::eval`].
pub struct Context<'a> {
    node: &'a str,
    cancel: &'a CancelToken,
    progress: Option<&'a ProgressSink>,
    notes: Mutex<Vec<String>>,
    verifying: bool,
}

impl<'a> Context<'a> {
    /// A context for one node.
    pub fn new(node: &'a str, cancel: &'a CancelToken, progress: Option<&'a ProgressSink>) -> Self {
        Self {
            node,
            cancel,
            progress,
            notes: Mutex::new(Vec::new()),
            verifying: false,
        }
    }

    /// The context of a verifying evaluation ([`crate::RunOptions::verify`]).
    pub fn verifying(mut self, verifying: bool) -> Self {
        self.verifying = verifying;
        self
    }

    /// True in a verifying evaluation: the node must compute its result afresh, without the
    /// memos a kind keeps between evaluations (else a cache hit would be checked against
    /// what the same process remembered, not against a new computation).
    pub fn is_verifying(&self) -> bool {
        self.verifying
    }

    /// The id of the node evaluated.
    pub fn node(&self) -> &str {
        self.node
    }

    /// Leaves a note for the user: the run reports it as a warning naming the node when the
    /// node is computed (not when its result comes from the cache).
    pub fn note(&self, text: impl Into<String>) {
        self.notes.lock().unwrap_or_else(|e| e.into_inner()).push(text.into());
    }

    /// The notes left so far, in order.
    pub fn take_notes(&self) -> Vec<String> {
        std::mem::take(&mut *self.notes.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Whether the node should stop now.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    /// `Err(NodeError::Cancelled)` when the node should stop: `ctx.check()?` between chunks
    /// of work.
    pub fn check(&self) -> Result<(), NodeError> {
        if self.is_cancelled() {
            Err(NodeError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// Reports the fraction of the node's work done.
    pub fn progress(&self, fraction: f32) {
        if let Some(p) = self.progress {
            p(self.node, fraction.clamp(0.0, 1.0));
        }
    }
}

/// A context that is never cancelled and reports nowhere (for calling kinds directly).
pub fn detached<R>(f: impl FnOnce(&Context<'_>) -> R) -> R {
    let token = CancelToken::new();
    f(&Context::new("", &token, None))
}
