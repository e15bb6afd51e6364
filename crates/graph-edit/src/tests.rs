//! The document model on the project's own example graph: unchanged files save as they were,
//! wires and parameters are checked by the engine's rules, undo and redo are exact, copy and
//! paste renames and rewires, and what is saved loads and validates.

use std::path::PathBuf;

use sample_engine::{Graph, ParamValue, Registry};

use super::*;

fn registry() -> Registry {
    let mut r = Registry::new();
    sample_nodes::register_all(&mut r).unwrap();
    r
}

fn similar() -> (Document, String) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../graphs/similar.ron");
    let text = std::fs::read_to_string(&path).unwrap();
    let file = sample_graph_file::parse(&path, &text).unwrap();
    (Document::from_file(file, registry()), text)
}

fn builds(doc: &Document) {
    let text = doc.text();
    let file = sample_graph_file::parse(doc.path(), &text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    Graph::build(&file.spec, &registry()).unwrap_or_else(|e| panic!("{e:?}\n{text}"));
}

#[test]
fn an_untouched_file_saves_byte_for_byte_and_undo_returns_to_it() {
    let (mut doc, text) = similar();
    assert!(!doc.is_modified());
    assert_eq!(doc.text(), text);
    doc.move_node("blur", (3.0, 4.0)).unwrap();
    doc.set_param("similar", "k", ParamValue::Int(5)).unwrap();
    assert!(doc.is_modified());
    assert_ne!(doc.text(), text);
    builds(&doc);
    let edited = doc.text();
    assert!(doc.undo() && doc.undo() && !doc.undo());
    assert_eq!(doc.text(), text, "undo restores the file's own text");
    assert!(doc.redo() && doc.redo() && !doc.redo());
    assert_eq!(doc.text(), edited);
    // The layout survives a round trip.
    let file = sample_graph_file::parse(doc.path(), &edited).unwrap();
    assert_eq!(file.layout.get("blur"), Some(&(3.0, 4.0)));
}

#[test]
fn wires_and_parameters_follow_the_engines_rules() {
    let (mut doc, _) = similar();
    let c = doc.add_node("colorize", (1.0, 1.0)).unwrap();
    assert_eq!(c, "colorize2");
    // A Mesh output into a Mesh input: accepted.
    doc.connect("similar.distances", &c, "mesh").unwrap();
    builds(&doc);
    // Matches into a Mesh input: refused with both types named.
    let err = doc.connect("similar.matches", &c, "mesh").unwrap_err();
    assert!(
        matches!(
            err,
            EditError::WrongType {
                takes: "Mesh",
                gives: "Matches",
                ..
            }
        ),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "`colorize2.mesh` takes Mesh but `similar.matches` gives Matches"
    );
    // A cycle: colorize2 now reads colorize, so colorize cannot read colorize2.
    doc.connect("colorize", &c, "mesh").unwrap();
    let err = doc.connect(&c, "colorize", "mesh").unwrap_err();
    assert!(matches!(err, EditError::Cycle { .. }), "{err:?}");
    assert!(err.to_string().contains("would make a cycle"), "{err}");
    // Parameters: range and type checked.
    let err = doc.set_param("similar", "k", ParamValue::Int(-1)).unwrap_err();
    assert_eq!(err.to_string(), "`similar.k`: -1 is less than 0, the least allowed");
    assert!(matches!(
        doc.set_param("similar", "kk", ParamValue::Int(1)),
        Err(EditError::NoParameter { .. })
    ));
    assert_eq!(
        doc.add_node("no_such_kind", (0.0, 0.0)),
        Err(EditError::UnknownKind("no_such_kind".into()))
    );
    builds(&doc);
}

#[test]
fn removing_copying_and_pasting_are_single_undo_steps() {
    let (mut doc, text) = similar();
    // Removing a node also removes the wires from it.
    doc.remove_node("blur").unwrap();
    assert!(doc.nodes().iter().all(|n| n.inputs.values().all(|r| r.node != "blur")));
    assert!(doc.undo());
    assert_eq!(doc.text(), text);
    // Copy two connected nodes and paste them: fresh ids, the wire between them follows,
    // the wire from outside is kept.
    let clip = doc.copy(&["zernike", "blur"]);
    let ids = doc.paste(&clip, (10.0, 0.0)).unwrap();
    assert_eq!(ids, ["zernike_copy", "blur_copy"]);
    let blur = doc.nodes().iter().find(|n| n.id == "blur_copy").unwrap();
    assert_eq!(blur.inputs["moments"].node, "zernike_copy");
    assert_eq!(blur.inputs["heightmaps"].node, "heightmap");
    assert_eq!(doc.position("blur_copy").0, doc.position("blur").0 + 10.0);
    builds(&doc);
    let again = doc.paste(&clip, (20.0, 0.0)).unwrap();
    assert_eq!(again, ["zernike_copy2", "blur_copy2"]);
    assert!(doc.undo() && doc.undo());
    assert_eq!(doc.text(), text);
}

#[test]
fn a_drag_is_one_undo_step_and_a_save_becomes_the_clean_state() {
    let (mut doc, text) = similar();
    for k in [5, 6, 7] {
        doc.set_param_continuing("similar", "k", ParamValue::Int(k)).unwrap();
    }
    assert_eq!(doc.node("similar").unwrap().params["k"], ParamValue::Int(7));
    assert!(doc.undo() && !doc.can_undo(), "three drag steps undo as one");
    assert_eq!(doc.text(), text);
    // Setting a parameter to its current value records nothing.
    doc.set_param("similar", "query", ParamValue::Int(3864)).unwrap();
    assert!(!doc.can_undo());
    // Disconnecting removes exactly one wire and undoes.
    doc.disconnect("colorize", "mesh").unwrap();
    assert!(doc.node("colorize").unwrap().inputs.is_empty());
    assert!(doc.disconnect("colorize", "mesh").is_err());
    let edited = doc.text();
    doc.mark_saved();
    assert!(!doc.is_modified());
    assert_eq!(doc.text(), edited);
    // Back past the save and forward again: clean again; a new edit below it: never clean.
    assert!(doc.undo() && doc.is_modified());
    assert!(doc.redo() && !doc.is_modified());
    assert!(doc.undo());
    doc.set_param("similar", "k", ParamValue::Int(3)).unwrap();
    assert!(doc.is_modified());
}

#[test]
fn unplaced_nodes_get_columns_by_depth_without_an_edit() {
    // similar.ron without its layout section.
    let (doc, _) = similar();
    let text = doc.text();
    let text = format!(
        "{}\n)\n",
        &text[..text.find("    // Node positions").expect("similar.ron has a layout")]
    );
    let file = sample_graph_file::parse(doc.path(), &text).unwrap();
    assert!(file.layout.is_empty());
    let mut doc = Document::from_file(file, registry());
    doc.place_unplaced();
    assert_eq!(doc.position("mesh").0, 0.0);
    assert!(doc.position("heightmap").0 > doc.position("mesh").0);
    assert!(doc.position("blur").0 > doc.position("zernike").0);
    assert!(doc.position("similar").0 > doc.position("blur").0);
    assert_ne!(
        doc.position("distances"),
        doc.position("matches"),
        "no two nodes on one spot"
    );
    assert!(!doc.is_modified());
    assert_eq!(doc.text(), text, "placing is not an edit");
}
