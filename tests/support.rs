//! Helpers shared by the end-to-end tests: running the binary with a time limit, and finding
//! `../shared/data` (tests that need it skip with a notice when it is absent).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The project's root folder.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/data`, or `None` after printing why the calling test is skipped.
pub fn shared_data(test: &str) -> Option<PathBuf> {
    let dir = root().join("../shared/data");
    if dir.join("MANIFEST.tsv").is_file() {
        Some(dir)
    } else {
        println!("skipping {test}: {} is absent", dir.display());
        None
    }
}

/// Runs `sample` with `args`, killing it (and failing) after `limit`.
pub fn run_sample(args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    run_sample_in(None, args, limit)
}

/// [`run_sample`] in a working folder (`None`: this process's).
pub fn run_sample_in(dir: Option<&Path>, args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    run_sample_with(dir, &[], args, limit)
}

/// [`run_sample_in`] with environment variables set.
pub fn run_sample_with(dir: Option<&Path>, env: &[(&str, &str)], args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_sample"));
    if let Some(dir) = dir {
        command.current_dir(dir);
    }
    command.envs(env.iter().copied());
    let mut child = command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sample starts");
    // Drain both pipes while waiting, or a large output fills the pipe and blocks the child.
    let drain = |mut r: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = r.read_to_end(&mut buf);
            buf
        })
    };
    let stdout = drain(Box::new(child.stdout.take().expect("piped stdout")));
    let stderr = drain(Box::new(child.stderr.take().expect("piped stderr")));
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("sample {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    Output {
        status,
        stdout: stdout.join().expect("stdout reader"),
        stderr: stderr.join().expect("stderr reader"),
    }
}

/// `sample info --json FILES...`, parsed.
pub fn info_json(files: &[&Path]) -> (serde_json::Value, Output) {
    let mut args: Vec<&std::ffi::OsStr> = vec!["info".as_ref(), "--json".as_ref()];
    args.extend(files.iter().map(|f| f.as_os_str()));
    let out = run_sample(&args, Duration::from_secs(120));
    let json = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "info --json printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    (json, out)
}
