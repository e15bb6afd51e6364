//! Progress for nodes that run longer than a second: bars (indicatif) when stderr is a
//! terminal; otherwise (a log file, CI) a line `progress: NODE 42% after 12 s` every few
//! seconds for each node still running. The engine reports 0 when a node starts and 1 when it
//! ends; long kinds report fractions in between.

use std::collections::HashMap;
use std::io::IsTerminal as _;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use sample_engine::ProgressSink;

/// A bar appears once a node has run this long.
const SHOW_AFTER: Duration = Duration::from_secs(1);

/// Without a terminal, a progress line for each long node this often (`SAMPLE_PROGRESS_EVERY`
/// seconds when set, for logs that want more or fewer).
fn line_every() -> Duration {
    std::env::var("SAMPLE_PROGRESS_EVERY")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .map_or(Duration::from_secs(5), Duration::from_secs_f64)
}

#[derive(Default)]
struct Running {
    started: HashMap<String, (Instant, f32)>,
    bars: HashMap<String, ProgressBar>,
}

/// Draws the bars while alive.
pub(crate) struct Bars {
    /// The bars' canvas on a terminal (lines printed through it do not tear the bars).
    multi: Option<MultiProgress>,
    state: Arc<Mutex<Running>>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    ticker: Option<std::thread::JoinHandle<()>>,
}

impl Bars {
    /// Bars on stderr when it is a terminal (and `quiet` is off); otherwise nothing.
    pub(crate) fn new(quiet: bool) -> (Self, Option<ProgressSink>) {
        let state = Arc::new(Mutex::new(Running::default()));
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        if quiet {
            return (
                Self {
                    multi: None,
                    state,
                    stop,
                    ticker: None,
                },
                None,
            );
        }
        let sink_state = state.clone();
        let sink: ProgressSink = Arc::new(move |node: &str, fraction: f32| {
            let mut s = sink_state.lock().unwrap_or_else(|e| e.into_inner());
            if fraction >= 1.0 {
                s.started.remove(node);
                if let Some(bar) = s.bars.remove(node) {
                    bar.finish_and_clear();
                }
            } else {
                let start = s.started.get(node).map_or_else(Instant::now, |x| x.0);
                s.started.insert(node.to_owned(), (start, fraction));
            }
        });
        if !std::io::stderr().is_terminal() {
            let (tick_state, tick_stop) = (state.clone(), stop.clone());
            let ticker = std::thread::spawn(move || lines(&tick_state, &tick_stop));
            return (
                Self {
                    multi: None,
                    state,
                    stop,
                    ticker: Some(ticker),
                },
                Some(sink),
            );
        }
        let multi = MultiProgress::new();
        let canvas = multi.clone();
        let style = ProgressStyle::with_template("{prefix:>16} [{bar:30}] {percent:>3}% {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        let (tick_state, tick_stop) = (state.clone(), stop.clone());
        let ticker = std::thread::spawn(move || {
            while !tick_stop.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let mut s = tick_state.lock().unwrap_or_else(|e| e.into_inner());
                let Running { started, bars } = &mut *s;
                for (node, (start, fraction)) in started.iter() {
                    if start.elapsed() < SHOW_AFTER {
                        continue;
                    }
                    let bar = bars.entry(node.clone()).or_insert_with(|| {
                        let b = multi.add(ProgressBar::new(1000).with_elapsed(start.elapsed()));
                        b.set_style(style.clone());
                        b.set_prefix(node.clone());
                        b
                    });
                    bar.set_position((fraction * 1000.0) as u64);
                }
            }
        });
        (
            Self {
                multi: Some(canvas),
                state,
                stop,
                ticker: Some(ticker),
            },
            Some(sink),
        )
    }

    /// Prints a line on stdout while the bars are drawn (above them on a terminal).
    pub(crate) fn printer(&self) -> Arc<dyn Fn(&str) + Send + Sync> {
        match &self.multi {
            Some(multi) => {
                let multi = multi.clone();
                Arc::new(move |line: &str| {
                    if multi.println(line).is_err() {
                        println!("{line}");
                    }
                })
            }
            None => Arc::new(|line: &str| {
                use std::io::Write as _;
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "{line}");
                let _ = out.flush();
            }),
        }
    }
}

/// Every [`line_every`], a line on stderr for each node running longer than that, in name
/// order, until `stop`.
fn lines(state: &Mutex<Running>, stop: &std::sync::atomic::AtomicBool) {
    let every = line_every();
    let mut last = Instant::now();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20).min(every));
        if last.elapsed() < every {
            continue;
        }
        last = Instant::now();
        let s = state.lock().unwrap_or_else(|e| e.into_inner());
        let mut running: Vec<(&String, &(Instant, f32))> = s
            .started
            .iter()
            .filter(|(_, (start, _))| start.elapsed() >= every)
            .collect();
        running.sort_by(|a, b| a.0.cmp(b.0));
        for (node, (start, fraction)) in running {
            eprintln!(
                "progress: {node} {:.0}% after {:.1} s",
                fraction * 100.0,
                start.elapsed().as_secs_f64()
            );
        }
    }
}

impl Drop for Bars {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.ticker.take() {
            let _ = t.join();
        }
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        for bar in s.bars.values() {
            bar.finish_and_clear();
        }
    }
}
