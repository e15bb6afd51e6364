//! Messages at the real cause, as a user reads them: every case in `tests/messages/` is a
//! graph (`NAME.ron`), optional extra arguments for `sample run` (`NAME.args`, one per line)
//! and the expected result (`NAME.expected`: `exit N`, then the whole of stderr). The run
//! happens in a temporary folder holding the graph and `meshes/dip40.obj`, so paths in the
//! messages read as the user typed them. `SAMPLE_BLESS=1` rewrites the expected files (read
//! every change before committing it).

use std::time::Duration;

use crate::support::{root, run_sample_in};

#[test]
fn every_broken_graph_and_argument_gets_its_message() {
    let cases = root().join("tests/messages");
    let mut names: Vec<String> = std::fs::read_dir(&cases)
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_suffix(".ron").map(str::to_owned))
        .collect();
    names.sort();
    assert!(names.len() >= 10, "{names:?}");
    let bless = std::env::var_os("SAMPLE_BLESS").is_some();
    let mut wrong = Vec::new();
    for name in &names {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("meshes")).unwrap();
        std::fs::copy(
            root().join("graphs/meshes/dip40.obj"),
            dir.path().join("meshes/dip40.obj"),
        )
        .unwrap();
        let graph = format!("{name}.ron");
        std::fs::copy(cases.join(&graph), dir.path().join(&graph)).unwrap();
        let extra = std::fs::read_to_string(cases.join(format!("{name}.args"))).unwrap_or_default();
        let mut args: Vec<&std::ffi::OsStr> = vec!["run".as_ref(), "--no-cache".as_ref(), graph.as_ref()];
        args.extend(extra.lines().map(std::ffi::OsStr::new));
        let out = run_sample_in(Some(dir.path()), &args, Duration::from_secs(120));
        let got = format!(
            "exit {}\n{}",
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stderr)
        );
        let expected_path = cases.join(format!("{name}.expected"));
        if bless {
            std::fs::write(&expected_path, &got).unwrap();
            continue;
        }
        let expected = std::fs::read_to_string(&expected_path).unwrap_or_default();
        if got != expected {
            wrong.push(format!("--- {name}: expected\n{expected}--- got\n{got}"));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
