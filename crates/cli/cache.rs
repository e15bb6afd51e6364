//! The persistent cache as the command line sees it: where it is (`.sample-cache/` beside the
//! graph file, `--cache-dir`, `--no-cache`), its size bound, verification, and
//! `sample cache stats | clear`.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use sample_cache::{DEFAULT_LIMIT, DiskCache};

/// Cache options shared by `run` and `watch`.
#[derive(clap::Args, Clone, Debug, Default)]
pub(crate) struct CacheArgs {
    /// The cache directory (default: `.sample-cache` beside the graph file).
    #[arg(long, value_name = "DIR", conflicts_with = "no_cache")]
    pub cache_dir: Option<PathBuf>,
    /// Keep results in memory only.
    #[arg(long)]
    pub no_cache: bool,
    /// Recompute every cache hit and fail on a mismatch (also on when SAMPLE_VERIFY_CACHE=1).
    #[arg(long)]
    pub verify_cache: bool,
    /// Size bound of the cache in MiB; least recently used entries are evicted beyond it.
    #[arg(long, value_name = "MIB", default_value_t = DEFAULT_LIMIT >> 20)]
    pub cache_limit: u64,
}

impl CacheArgs {
    /// Where the cache of a graph lives.
    pub fn dir_for(&self, graph: &Path) -> PathBuf {
        self.cache_dir.clone().unwrap_or_else(|| {
            graph
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."))
                .join(".sample-cache")
        })
    }

    /// Opens the cache; a cache that cannot be opened is a warning, and the run goes on in
    /// memory.
    pub fn open(&self, graph: &Path) -> Option<Arc<DiskCache>> {
        if self.no_cache {
            return None;
        }
        let dir = self.dir_for(graph);
        match DiskCache::open(&dir, self.cache_limit << 20) {
            Ok(c) => Some(Arc::new(c)),
            Err(e) => {
                eprintln!("warning: cache {}: {e}; running without it", dir.display());
                None
            }
        }
    }

    /// Whether hits are verified.
    pub fn verify(&self) -> bool {
        self.verify_cache || std::env::var("SAMPLE_VERIFY_CACHE").is_ok_and(|v| v == "1")
    }
}

/// `sample cache stats | clear`.
#[derive(clap::Subcommand)]
pub(crate) enum CacheCommand {
    /// Entries and bytes, per node kind.
    Stats(Where),
    /// Removes every entry.
    Clear(Where),
}

/// Which cache: a graph's (its `.sample-cache`), or a directory.
#[derive(clap::Args)]
pub(crate) struct Where {
    /// A graph file whose cache is meant (default: `.sample-cache` in the current directory).
    graph: Option<PathBuf>,
    /// The cache directory.
    #[arg(long, value_name = "DIR", conflicts_with = "graph")]
    cache_dir: Option<PathBuf>,
}

impl Where {
    fn dir(&self) -> PathBuf {
        match (&self.cache_dir, &self.graph) {
            (Some(d), _) => d.clone(),
            (None, Some(g)) => CacheArgs::default().dir_for(g),
            (None, None) => PathBuf::from(".sample-cache"),
        }
    }
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1 << 20) as f64)
}

pub(crate) fn main(command: &CacheCommand) -> ExitCode {
    let (CacheCommand::Stats(w) | CacheCommand::Clear(w)) = command;
    let dir = w.dir();
    if !dir.exists() {
        eprintln!("{}: no cache here", dir.display());
        return ExitCode::from(2);
    }
    let cache = match DiskCache::open(&dir, DEFAULT_LIMIT) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut out = std::io::stdout().lock();
    match command {
        CacheCommand::Stats(_) => {
            let s = cache.stats();
            let _ = writeln!(out, "{}: {} entries, {}", dir.display(), s.entries, mib(s.bytes));
            for (kind, (n, bytes)) in &s.by_kind {
                let _ = writeln!(out, "  {kind:<16} {n:>5} entries {:>12}", mib(*bytes));
            }
            if s.unreadable > 0 {
                let _ = writeln!(out, "  {} unreadable files (removed when next looked up)", s.unreadable);
            }
        }
        CacheCommand::Clear(_) => match cache.clear() {
            Ok(n) => {
                let _ = writeln!(out, "{}: removed {n} entries", dir.display());
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        },
    }
    ExitCode::SUCCESS
}
