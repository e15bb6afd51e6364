//! The `sample` command line: `sample info` today; `run`, `check`, `watch`, `edit` and the
//! rest arrive with the engine. Each subcommand lives in its own module; this file only
//! parses arguments and maps results to exit codes.

mod bench;
mod info;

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
    },
    /// Times each stage of the feature space and a query, on a mesh or a generated fixture.
    Bench {
        /// A mesh file; without one, a planted fixture is generated.
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Vertices of the generated fixture.
        #[arg(long, default_value_t = 100_000)]
        vertices: usize,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Matches to align in the query.
        #[arg(long, default_value_t = 60)]
        matches: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Info { files, json } => info::run(&files, json),
        Command::Bench {
            mesh,
            vertices,
            threads,
            matches,
        } => bench::main(bench::BenchArgs {
            mesh,
            vertices,
            threads,
            matches,
        }),
    }
}
