//! Fuzz target: arbitrary bytes as a graph file must parse and validate, or be refused with a
//! located error, never panic.
#![no_main]

use std::sync::OnceLock;

fn registry() -> &'static sample_engine::Registry {
    static R: OnceLock<sample_engine::Registry> = OnceLock::new();
    R.get_or_init(|| {
        let mut r = sample_engine::Registry::new();
        sample_nodes::register_all(&mut r).expect("each kind once");
        r
    })
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(file) = sample_graph_file::parse(std::path::Path::new("fuzz.ron"), text) else { return };
    if let Err(errors) = sample_engine::Graph::build(&file.spec, registry()) {
        for e in &errors {
            let located = file.locate(e);
            assert!(located.line >= 1 && located.column >= 1);
        }
    }
    // What the writer produces must parse back to the same graph.
    let again = sample_graph_file::parse(std::path::Path::new("fuzz.ron"), &sample_graph_file::write(&file.spec, &file.layout))
        .expect("the writer's output parses");
    assert_eq!(again.spec, file.spec);
});
