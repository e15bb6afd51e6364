//! Live evaluation off the UI thread: one worker thread owns the engine (on the graph's disk
//! cache, as `sample run` uses it) and evaluates the latest graph text it was sent. A newer
//! request cancels the evaluation in progress; only the newest of several queued requests
//! runs. Progress and results come back through shared state the UI reads every frame.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use sample_engine::{CancelToken, Engine, LogEntry, Registry, RunOptions, Value};

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct Request {
    /// The graph file's path (relative paths inside resolve against its folder).
    pub path: PathBuf,
    /// The graph's text (the editor's document, saved or not).
    pub text: String,
    /// Parameter overrides not in the document (a value being dragged), `NODE.PARAM=VALUE`.
    pub sets: Vec<String>,
}

/// The outcome of one evaluation.
#[derive(Clone)]
pub struct Outcome {
    /// Which request it answers.
    pub generation: u64,
    /// Per node, in evaluation order (empty when the graph was invalid).
    pub log: Vec<LogEntry>,
    /// Why the graph could not be evaluated at all (`file:line:col: ...`).
    pub errors: Vec<String>,
    /// Problems that did not fail a node.
    pub warnings: Vec<String>,
    /// Every node's outputs, by node id (nodes that failed have none).
    pub values: HashMap<String, Vec<Value>>,
    /// Wall time of the whole evaluation, seconds.
    pub secs: f64,
}

/// What the UI sees of the worker.
#[derive(Default)]
pub struct Shared {
    /// The generation being evaluated, if any.
    pub running: Option<u64>,
    /// Nodes of the running evaluation that started, with their progress (0..1) and start.
    pub progress: HashMap<String, (f32, Instant)>,
    /// The latest finished evaluation.
    pub outcome: Option<Arc<Outcome>>,
}

struct Job {
    generation: u64,
    request: Request,
    cancel: CancelToken,
}

/// The evaluation thread.
pub struct Worker {
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
    shared: Arc<Mutex<Shared>>,
    cancel: CancelToken,
    generation: u64,
}

impl Worker {
    /// Starts the thread. `cache_dir` `None` keeps results in memory only; `repaint` is called
    /// whenever there is something new to show.
    /// With `verify`, every cache hit is recomputed and compared (as `--verify-cache`).
    pub fn start(
        registry: Registry,
        cache_dir: Option<&Path>,
        verify: bool,
        repaint: Arc<dyn Fn() + Send + Sync>,
    ) -> Self {
        let mut warnings = Vec::new();
        let engine = match cache_dir {
            Some(dir) => match sample_cache::DiskCache::open(dir, sample_cache::DEFAULT_LIMIT) {
                Ok(store) => Engine::with_store(Arc::new(store)),
                Err(e) => {
                    warnings.push(format!("cache disabled: {e}"));
                    Engine::new()
                }
            },
            None => Engine::new(),
        };
        let shared = Arc::new(Mutex::new(Shared::default()));
        let (tx, rx) = channel();
        let thread = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("sample-evaluate".into())
                .spawn(move || serve(engine, registry, rx, shared, repaint, verify, warnings))
                .expect("the system can start a thread")
        };
        Self {
            jobs: Some(tx),
            thread: Some(thread),
            shared,
            cancel: CancelToken::default(),
            generation: 0,
        }
    }

    /// Asks for an evaluation, cancelling the one in progress; returns its generation.
    pub fn submit(&mut self, request: Request) -> u64 {
        self.cancel.cancel();
        self.cancel = CancelToken::default();
        self.generation += 1;
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(Job {
                generation: self.generation,
                request,
                cancel: self.cancel.clone(),
            });
        }
        self.generation
    }

    /// The generation of the latest request.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The state shared with the thread.
    pub fn shared(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether the latest request has its outcome.
    pub fn is_idle(&self) -> bool {
        let s = self.shared();
        s.running.is_none() && s.outcome.as_ref().is_some_and(|o| o.generation == self.generation)
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.cancel.cancel();
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(
    mut engine: Engine,
    registry: Registry,
    jobs: Receiver<Job>,
    shared: Arc<Mutex<Shared>>,
    repaint: Arc<dyn Fn() + Send + Sync>,
    verify: bool,
    mut first_warnings: Vec<String>,
) {
    while let Ok(mut job) = jobs.recv() {
        // Only the newest request matters.
        while let Ok(newer) = jobs.try_recv() {
            job = newer;
        }
        let start = Instant::now();
        {
            let mut s = lock_shared(&shared);
            s.running = Some(job.generation);
            s.progress.clear();
        }
        repaint();
        let r = &job.request;
        let mut next = None;
        let outcome = match sample_graph_file::prepare(&r.path, r.text.clone().into_bytes(), &r.sets, &registry) {
            Err(errors) => Outcome {
                generation: job.generation,
                log: Vec::new(),
                errors,
                warnings: std::mem::take(&mut first_warnings),
                values: HashMap::new(),
                secs: start.elapsed().as_secs_f64(),
            },
            Ok((_, graph)) => {
                let progress = {
                    let shared = shared.clone();
                    let repaint = repaint.clone();
                    Arc::new(move |node: &str, f: f32| {
                        let mut s = lock_shared(&shared);
                        let started = s.progress.get(node).map_or_else(Instant::now, |p| p.1);
                        s.progress.insert(node.to_owned(), (f, started));
                        drop(s);
                        repaint();
                    })
                };
                let opts = RunOptions {
                    cancel: job.cancel.clone(),
                    progress: Some(progress),
                    verify,
                    want: graph.order().iter().map(|&i| graph.node(i).id.clone()).collect(),
                    on_entry: None,
                };
                let evaluation = engine.run_with(&graph, &opts);
                let values = graph
                    .order()
                    .iter()
                    .filter_map(|&i| Some((graph.node(i).id.clone(), evaluation.outputs(i)?.to_vec())))
                    .collect();
                let mut warnings = std::mem::take(&mut first_warnings);
                warnings.extend(evaluation.warnings.iter().cloned());
                let outcome = Outcome {
                    generation: job.generation,
                    log: evaluation.log.clone(),
                    errors: Vec::new(),
                    warnings,
                    values,
                    secs: start.elapsed().as_secs_f64(),
                };
                next = Some((graph, evaluation));
                outcome
            }
        };
        {
            let mut s = lock_shared(&shared);
            s.running = None;
            // A cancelled evaluation is replaced by the next one; keep showing the last
            // complete picture unless this is the newest.
            let cancelled = job.cancel.is_cancelled();
            if !cancelled || s.outcome.is_none() {
                s.outcome = Some(Arc::new(outcome));
            }
        }
        repaint();
        // Shown, then what the next edit would build first (a query's scale choice, for the
        // tau preview) is built here, between evaluations; a new request cancels it.
        if let Some((graph, evaluation)) = next {
            evaluation.prepare(&graph, &job.cancel);
        }
    }
}

fn lock_shared(s: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    s.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}
