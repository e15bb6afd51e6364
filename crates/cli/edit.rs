//! `sample edit [GRAPH]`: opens the visual editor (the `sample-editor` crate) on a graph file,
//! with the same cache options as `run`. A graph that cannot be read or parsed is reported
//! here, with `file:line:col`, before any window opens.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::cache::CacheArgs;

/// Options of `sample edit`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct EditArgs {
    /// The graph file (RON); a new one when it does not exist (written on the first save).
    #[arg(default_value = "graph.ron")]
    pub graph: PathBuf,
    /// Once evaluated and drawn, write the window to this PNG and close.
    #[arg(long, value_name = "PNG")]
    pub screenshot: Option<PathBuf>,
    /// Close after this many seconds (a smoke test).
    #[arg(long, value_name = "SECS")]
    pub exit_after: Option<f64>,
    /// Pan the canvas for this many frames once evaluated, print the frame rate, close.
    #[arg(long, value_name = "FRAMES")]
    pub measure_pan: Option<u32>,
    /// With --measure-pan: also orbit the 3D view every frame.
    #[arg(long, requires = "measure_pan")]
    pub measure_orbit: bool,
    #[command(flatten)]
    pub cache: CacheArgs,
}

pub(crate) fn edit(args: &EditArgs) -> ExitCode {
    if args.graph.exists()
        && let Err(e) = sample_graph_file::read(&args.graph)
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let options = sample_editor::Options {
        graph: args.graph.clone(),
        cache_dir: (!args.cache.no_cache).then(|| args.cache.dir_for(&args.graph)),
        verify: args.cache.verify(),
    };
    let run = sample_editor::Run {
        screenshot: args.screenshot.clone(),
        exit_after: args.exit_after.map(Duration::from_secs_f64),
        measure_pan: args.measure_pan,
        measure_orbit: args.measure_orbit,
    };
    match sample_editor::run(options, run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: sample edit: {e}");
            ExitCode::FAILURE
        }
    }
}
