//! The `sample` command line: `info`, `run`, `watch`, `edit`, `check`, `nodes`, `cache`,
//! `bench`. Each subcommand lives in its own module; this file only parses arguments and
//! maps results to exit codes.

mod bench;
mod bench_cache;
mod bench_retrieval;
mod cache;
mod edit;
mod info;
mod progress;
mod run;
mod watch;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// SAMPLE: find every region of a mesh that looks like an exemplar, and replicate edits onto them.
#[derive(Parser)]
#[command(name = "sample", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Loads mesh files and prints format, size, bounding box and topology statistics.
    Info {
        /// Mesh files (OBJ, PLY, glTF/GLB, OFF, STL; `.gz` read transparently).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print a JSON array with one object per file instead of text.
        #[arg(long)]
        json: bool,
        /// Also name the vertex at a position: `X,Y,Z` in mesh units gives the surface point
        /// nearest it and that point's nearest vertex (what `similar.query` takes).
        #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
        pick: Option<String>,
    },
    /// Evaluates a graph file, printing one line per node (status, time).
    Run(run::RunArgs),
    /// Evaluates a graph, then again whenever it or a file it reads changes content.
    Watch(watch::WatchArgs),
    /// Opens the visual node editor on a graph, evaluated live, with a 3D view.
    Edit(edit::EditArgs),
    /// Inspects or empties a persistent cache.
    #[command(subcommand)]
    Cache(cache::CacheCommand),
    /// Validates a graph file without running it.
    Check {
        /// The graph file (RON).
        graph: PathBuf,
        /// Overrides, as for `run`.
        #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
        sets: Vec<String>,
    },
    /// Lists every node kind with its ports, parameters, defaults and docs.
    Nodes {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Times each stage of the feature space and a query, on a mesh or a generated fixture.
    Bench {
        /// A mesh file; without one, a planted fixture is generated.
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Vertices of the generated fixture.
        #[arg(long, default_value_t = 100_000)]
        vertices: usize,
        /// Worker threads, 1 to 256 (default: one per core).
        #[arg(long, value_parser = run::thread_count)]
        threads: Option<usize>,
        /// Matches to align in the query.
        #[arg(long, default_value_t = 60)]
        matches: usize,
        /// Measure the persistent cache: a cold run of a graph in a new process, then this
        /// many warm runs, each a new process with another `similar.threshold`.
        #[arg(long, value_name = "RUNS", num_args = 0..=1, default_missing_value = "20")]
        warm_run: Option<usize>,
        /// Measure `sample watch`: the time from a save of `similar.threshold` to the new
        /// matches file, over this many saves, with a warm cache.
        #[arg(long, value_name = "SAVES", num_args = 0..=1, default_missing_value = "50")]
        watch_latency: Option<usize>,
        /// Measure retrieval instead: the generated family and the real CAD parts (field
        /// R-precision, match precision and recall, the eps chosen).
        #[arg(long)]
        retrieval: bool,
        /// Vertices per feature disc in the retrieval family (the coarse cases keep 100).
        #[arg(long, default_value_t = 400.0)]
        per_feature: f32,
        /// The shared data folder the real parts are read from.
        #[arg(long, default_value = "../shared/data")]
        data: PathBuf,
        /// The paper's single scale instead of the automatic ladder: eps as a fraction of
        /// the diagonal, heightmaps at every vertex.
        #[arg(long)]
        radius: Option<f32>,
        /// Magnitudes only for the m = 0 moments in the retrieval benchmark (the paper),
        /// instead of their signed values.
        #[arg(long)]
        unsigned: bool,
        /// Cast every scale's heightmaps through the whole mesh, never through its level of
        /// detail (the reference the level of detail is measured against).
        #[arg(long)]
        exact: bool,
        /// Measure the fast path's accuracy instead: at every scale where the receivers are
        /// thinned, their frames and region descriptors against every vertex's; at every
        /// scale the level of detail simplifies, the region descriptors through it against
        /// the exact ones.
        #[arg(long)]
        lod_accuracy: bool,
        /// Subdivide the mesh (midpoints) this many times first, to make a dense mesh of a
        /// real one.
        #[arg(long, default_value_t = 0)]
        subdivide: usize,
        /// Also time the repeats stages after the query: the k nearest neighbours at every
        /// scale by the k-d tree and by the brute force, and the groups (`repeats`).
        #[arg(long)]
        repeats: bool,
        /// With --repeats, also time the k nearest neighbours by the brute force (checked
        /// equal to the tree's).
        #[arg(long)]
        brute_force: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Info { files, json, pick } => info::run(&files, json, pick.as_deref()),
        Command::Run(args) => run::run(&args),
        Command::Watch(args) => watch::watch(args),
        Command::Edit(args) => edit::edit(&args),
        Command::Cache(c) => cache::main(&c),
        Command::Check { graph, sets } => run::check(&graph, &sets),
        Command::Nodes { json } => run::nodes(json),
        Command::Bench {
            mesh,
            vertices,
            threads,
            matches,
            warm_run,
            watch_latency,
            retrieval,
            per_feature,
            data,
            radius,
            unsigned,
            exact,
            lod_accuracy,
            subdivide,
            repeats,
            brute_force,
        } => bench::main(bench::BenchArgs {
            mesh,
            vertices,
            threads,
            matches,
            warm_runs: warm_run,
            watch_saves: watch_latency,
            retrieval: retrieval.then_some((per_feature, data, !unsigned)),
            radius,
            exact,
            lod_accuracy,
            subdivide,
            repeats,
            brute_force,
        }),
    }
}
