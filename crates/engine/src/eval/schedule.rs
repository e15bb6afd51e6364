//! Scheduling: a node starts when its own inputs have settled. The thread that finishes a
//! computation records the result, settles the node and starts what it released, unless
//! another thread is doing that already, which then takes the result too; so no thread waits
//! for another's work, and none waits for a lock it holds.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use petgraph::stable_graph::NodeIndex;

use super::compute::{evaluate, input_values};
use super::stored::persist;
use super::{Book, Engine, Entry, Run, Slot, Status, Task};
use crate::error::NodeError;
use crate::graph::Graph;

impl Engine {
    /// Logs what a computation gave: a failure or a cancel; under verify, a match with the
    /// cached result or the bug it reveals; otherwise a fresh result (or an early cutoff when it
    /// equals the last one), kept in memory (the worker that computed it writes it to the store).
    pub(super) fn record_result(
        &mut self,
        run: &mut Run<'_>,
        t: Task,
        r: Result<Entry, NodeError>,
        secs: f64,
        book: &mut Book,
    ) {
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
}

/// Which nodes may start: each node's count of inputs not yet settled, its dependants, and
/// its rank in the graph's order (by level, a node's level being one more than its deepest
/// input's; file order within a level), which the log is sorted by.
pub(super) struct Plan {
    pub(super) rank: HashMap<NodeIndex, usize>,
    pub(super) waiting: HashMap<NodeIndex, usize>,
    pub(super) dependants: HashMap<NodeIndex, Vec<NodeIndex>>,
    pub(super) ready: Vec<NodeIndex>,
}

impl Plan {
    pub(super) fn new(graph: &Graph) -> Self {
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
    pub(super) fn take_ready(&mut self) -> Vec<NodeIndex> {
        let mut ready = std::mem::take(&mut self.ready);
        ready.sort_unstable_by_key(|i| self.rank[i]);
        ready
    }

    /// Marks a node settled: the dependants it was the last input of become ready.
    pub(super) fn settled(&mut self, i: NodeIndex) {
        for d in self.dependants.remove(&i).unwrap_or_default() {
            let left = self.waiting.get_mut(&d).expect("every node has a count");
            *left -= 1;
            if *left == 0 {
                self.ready.push(d);
            }
        }
    }
}

/// A computation the pool has finished.
pub(super) struct Done {
    task: Task,
    result: Result<Entry, NodeError>,
    secs: f64,
}

/// One evaluation's state, driven by one thread at a time ([`Shared`]): the engine, which
/// nodes may start, and what has settled.
pub(super) struct Scheduler<'e, 'a> {
    pub(super) engine: &'e mut Engine,
    pub(super) plan: Plan,
    pub(super) book: Book,
    pub(super) run: Run<'a>,
}

/// An evaluation shared by the threads that run its nodes. Only one thread at a time drives
/// it (records what finished, settles, looks up and starts what is ready); a thread that
/// finishes a computation while another drives leaves its result in `finished` and goes on.
/// No thread ever waits for the state's lock while holding it: a driver that waits inside a
/// parallel step (a lookup's `par_iter`) may run another node's job on its own thread, and
/// that job's completion only queues (a lock it would take again would never be released).
pub(super) struct Shared<'e, 'a> {
    state: Mutex<Scheduler<'e, 'a>>,
    finished: Mutex<Vec<Done>>,
    driving: AtomicBool,
    /// Failed cache writes, by node (written after a node's dependants have started).
    written: Mutex<Vec<(NodeIndex, String)>>,
}

impl<'e, 'a> Shared<'e, 'a> {
    pub(super) fn new(state: Scheduler<'e, 'a>) -> Self {
        Self {
            state: Mutex::new(state),
            finished: Mutex::new(Vec::new()),
            driving: AtomicBool::new(false),
            written: Mutex::new(Vec::new()),
        }
    }

    /// The state once every node has settled, and the failed cache writes.
    pub(super) fn into_inner(self) -> (Scheduler<'e, 'a>, Vec<(NodeIndex, String)>) {
        (
            self.state.into_inner().unwrap_or_else(|e| e.into_inner()),
            self.written.into_inner().unwrap_or_else(|e| e.into_inner()),
        )
    }
}

/// Hands in a finished computation (when given one); then, unless another thread is driving,
/// drives: records every finished computation, settles it, and starts every node that is
/// ready (cache lookups and hits here; computations on the pool, each of which calls this
/// again when it is done and then writes its fresh result to the store).
pub(super) fn advance<'s>(shared: &'s Shared<'_, '_>, scope: &rayon::Scope<'s>, done: Option<Done>) {
    if let Some(done) = done {
        shared.finished.lock().unwrap_or_else(|e| e.into_inner()).push(done);
    }
    loop {
        if shared
            .driving
            .compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst)
            .is_err()
        {
            return; // the driver will take what was queued
        }
        drive(shared, scope);
        shared.driving.store(false, Ordering::SeqCst);
        // Something queued after the driver's last look, while it was letting go, is taken
        // here (its thread found the driver still busy).
        if shared.finished.lock().unwrap_or_else(|e| e.into_inner()).is_empty() {
            return;
        }
    }
}

/// One drive: until nothing has finished and nothing is ready.
fn drive<'s>(shared: &'s Shared<'_, '_>, scope: &rayon::Scope<'s>) {
    let mut guard = shared.state.lock().unwrap_or_else(|e| e.into_inner());
    let Scheduler {
        engine,
        plan,
        book,
        run,
    } = &mut *guard;
    let (graph, opts) = (run.graph, run.opts);
    loop {
        let finished = std::mem::take(&mut *shared.finished.lock().unwrap_or_else(|e| e.into_inner()));
        for Done { task, result, secs } in finished {
            let i = task.node;
            engine.record_result(run, task, result, secs, book);
            if let Some(entry) = book.entries.remove(&i) {
                run.settle(plan, i, entry);
            }
        }
        let batch = plan.take_ready();
        if batch.is_empty() {
            if shared.finished.lock().unwrap_or_else(|e| e.into_inner()).is_empty() {
                return;
            }
            continue;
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
                    advance(shared, scope, Some(Done { task, result, secs }));
                    if let Some((entry, store)) = fresh
                        && let Some(why) = persist(&*store, graph, node, key, &entry)
                    {
                        shared
                            .written
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .push((node, why));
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
