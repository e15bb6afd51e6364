//! The graph-file fuzz target's regressions (`fuzz/regressions/graph_file/`), replayed on
//! every test run as the target runs them: parse, validate against the real catalogue, locate
//! every error in the file, and write back to text that parses to the same graph. The mesh
//! loaders' regressions are replayed by the mesh-io unit tests.

use std::path::Path;

use sample_engine::{Graph, Registry};

/// One input as the fuzz target treats it; panics (a failed test) where the target would.
fn replay(registry: &Registry, data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(file) = sample_graph_file::parse(Path::new("fuzz.ron"), text) else {
        return;
    };
    if let Err(errors) = Graph::build(&file.spec, registry) {
        for e in &errors {
            let located = file.locate(e);
            assert!(located.line >= 1 && located.column >= 1, "{e} located at {located}");
        }
    }
    let written = sample_graph_file::write(&file.spec, &file.layout);
    let again = sample_graph_file::parse(Path::new("fuzz.ron"), &written).expect("the writer's output parses");
    assert_eq!(again.spec, file.spec);
}

#[test]
fn graph_file_fuzz_regressions_replay() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/graph_file");
    let mut inputs: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .collect();
    inputs.sort();
    // An emptied or moved folder would otherwise pass with nothing replayed.
    assert!(!inputs.is_empty(), "no graph_file regressions in {}", dir.display());
    let mut registry = Registry::new();
    sample_nodes::register_all(&mut registry).unwrap();
    for path in inputs {
        println!("replaying {}", path.display());
        replay(&registry, &std::fs::read(&path).unwrap());
    }
}
