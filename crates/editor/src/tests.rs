//! The editor driven headless by egui_kittest, as a user drives it: real clicks, drags and
//! keys on the real widgets, with the real worker evaluating a small planted surface in a
//! temporary folder. Each test waits for the evaluation it caused.

use std::path::Path;
use std::time::{Duration, Instant};

use egui::{Modifiers, Pos2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use sample_engine::{ParamValue, downcast};
use sample_nodes::Groups;

use super::*;
use crate::canvas::{NodeStatus, Side};

const GRAPH: &str = r#"(
    format: 1,
    nodes: {
        "surface": (kind: "fixture", params: {"vertices": 3000, "keys": 3, "distractors": 2}),
        "heightmap": (kind: "heightmap", inputs: {"mesh": "surface"}),
        "zernike": (kind: "zernike", inputs: {"heightmaps": "heightmap"}),
        "blur": (kind: "region_blur", inputs: {"heightmaps": "heightmap", "moments": "zernike"}),
        "similar": (
            kind: "similar",
            params: {"query": 10, "k": 5},
            inputs: {"heightmaps": "heightmap", "descriptors": "blur"},
        ),
    },
    layout: {
        "surface": (0.0, 0.0),
        "heightmap": (0.0, 150.0),
        "zernike": (300.0, 0.0),
        "blur": (300.0, 150.0),
        "similar": (600.0, 0.0),
    },
)
"#;

fn harness(dir: &Path) -> Harness<'static, Editor> {
    let graph = dir.join("graph.ron");
    if !graph.exists() {
        std::fs::write(&graph, GRAPH).unwrap();
    }
    let options = Options {
        graph,
        cache_dir: Some(dir.join(".sample-cache")),
        verify: false,
    };
    let editor = Editor::open(&options, &egui::Context::default()).unwrap();
    Harness::builder()
        .with_size(egui::vec2(2400.0, 1000.0))
        .build_ui_state(|ui, editor: &mut Editor| editor.ui(ui), editor)
}

/// Steps frames until the latest edit is evaluated (and the 3D view has its picture).
fn settle(h: &mut Harness<'_, Editor>) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(120) {
        h.step();
        if h.state().is_idle() && h.state().view_settled() {
            // egui-snarl lays a node out from its size in the frame before: a status that
            // changed in the last frame moves the pins once more.
            h.step();
            h.step();
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("the evaluation did not finish: {:?}", h.state().status);
}

fn status(h: &Harness<'_, Editor>, node: &str) -> NodeStatus {
    h.state().status.get(node).cloned().unwrap_or(NodeStatus::Pending)
}

/// A pin's centre on the screen.
fn pin(h: &Harness<'_, Editor>, node: &str, port: &str, side: Side) -> Pos2 {
    let rects = h.state().pins.lock().unwrap();
    let r = rects
        .get(&(node.to_owned(), port.to_owned(), side))
        .unwrap_or_else(|| panic!("no pin {node}.{port} drawn"));
    h.state().transform() * r.center()
}

/// Where a widget on the canvas is on the screen (the canvas is zoomed and panned; the
/// accessibility tree gives its rectangles before that).
fn on_canvas(h: &Harness<'_, Editor>, r: egui::Rect) -> egui::Rect {
    h.state().transform() * r
}

/// Clicks a point (press and release without moving).
fn click_at(h: &mut Harness<'_, Editor>, at: Pos2) {
    h.hover_at(at);
    h.step();
    h.drag_at(at);
    h.step();
    h.drop_at(at);
    h.step();
    h.step();
}

fn drag(h: &mut Harness<'_, Editor>, from: Pos2, to: Pos2) {
    h.hover_at(from);
    h.step();
    h.drag_at(from);
    h.step();
    for k in 1..=8 {
        h.hover_at(from + (to - from) * (k as f32 / 8.0));
        h.step();
    }
    h.drop_at(to);
    h.step();
    h.step();
}

fn add_from_menu(h: &mut Harness<'_, Editor>, search: &str, kind: &str) {
    h.get_by_label("Add node").click();
    h.step();
    h.step();
    h.event(egui::Event::Text(search.to_owned()));
    h.step();
    h.step();
    h.get_by_label(kind).click();
    h.step();
    h.step();
}

#[test]
fn a_node_is_added_from_the_searchable_menu_wired_and_a_wrong_wire_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    assert!(
        matches!(status(&h, "similar"), NodeStatus::Done("computed", _)),
        "{:?}",
        status(&h, "similar")
    );

    add_from_menu(&mut h, "colori", "colorize");
    let added: Vec<_> = h
        .state()
        .doc
        .nodes()
        .iter()
        .filter(|n| n.kind == "colorize")
        .map(|n| n.id.clone())
        .collect();
    assert_eq!(added, ["colorize"], "the search found the kind and the click added it");
    settle(&mut h);
    // The new node covers no other one, so every pin stays where a drag reaches it.
    let drawn = &h.state().node_rects;
    let placed = drawn["colorize"];
    for (id, r) in drawn.iter().filter(|(id, _)| *id != "colorize") {
        assert!(!r.intersects(placed), "colorize at {placed:?} covers {id} at {r:?}");
    }

    // A wire the engine accepts: similar's distance mesh into colorize's mesh.
    let from = pin(&h, "similar", "distances", Side::Output);
    let to = pin(&h, "colorize", "mesh", Side::Input);
    drag(&mut h, from, to);
    let wired = h.state().doc.node("colorize").unwrap().inputs.get("mesh").cloned();
    assert_eq!(
        wired.map(|r| (r.node, r.port)),
        Some(("similar".into(), Some("distances".into())))
    );
    settle(&mut h);
    assert!(
        matches!(status(&h, "colorize"), NodeStatus::Done("computed", _)),
        "{:?}",
        status(&h, "colorize")
    );

    // A wire the engine refuses: matches into a Mesh input. Nothing changes; the reason shows.
    let before = h.state().doc.text();
    let from = pin(&h, "similar", "matches", Side::Output);
    let to = pin(&h, "colorize", "mesh", Side::Input);
    drag(&mut h, from, to);
    assert_eq!(
        h.state().doc.text(),
        before,
        "the refused wire left the document as it was"
    );
    let message = h.state().message.clone().unwrap_or_default();
    assert!(
        message.contains("takes Mesh") && message.contains("gives Matches"),
        "{message}"
    );
    h.get_by_label_contains("gives Matches");

    // Undo (Ctrl+Z) takes the wire back, then the node; redo (Ctrl+Shift+Z) restores the node.
    h.key_press_modifiers(Modifiers::COMMAND, egui::Key::Z);
    h.step();
    assert!(h.state().doc.node("colorize").unwrap().inputs.is_empty());
    h.key_press_modifiers(Modifiers::COMMAND, egui::Key::Z);
    h.step();
    assert!(h.state().doc.node("colorize").is_none());
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, egui::Key::Z);
    h.step();
    assert!(h.state().doc.node("colorize").is_some());
}

#[test]
fn a_parameter_edit_recomputes_only_what_depends_on_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    // The `k` field of the similar node: click it, type, Enter.
    let field = on_canvas(&h, h.get_by_value("5").rect()).center();
    click_at(&mut h, field);
    h.key_press_modifiers(Modifiers::COMMAND, egui::Key::A);
    h.event(egui::Event::Text("2".into()));
    h.step();
    h.key_press(egui::Key::Enter);
    h.step();
    h.step();
    assert_eq!(h.state().doc.node("similar").unwrap().params["k"], ParamValue::Int(2));
    settle(&mut h);
    assert!(
        matches!(status(&h, "similar"), NodeStatus::Done("computed", _)),
        "{:?}",
        status(&h, "similar")
    );
    for unchanged in ["surface", "heightmap", "zernike", "blur"] {
        assert!(
            matches!(status(&h, unchanged), NodeStatus::Done("cached", _)),
            "{unchanged}: {:?}",
            status(&h, unchanged)
        );
    }
    let matches = h.state().outcome().unwrap().values["similar"][0].clone();
    let matches = sample_engine::downcast::<sample_nodes::Matches>(&matches).unwrap();
    assert!(matches.matches.len() <= 2);
}

#[test]
fn clicking_the_mesh_picks_the_query_vertex() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    let view = h.get_by_label_contains("drag: orbit").rect();
    // The picture sits just above its caption; its middle shows the surface.
    let at = Pos2::new(view.center().x, view.top() - 150.0);
    click_at(&mut h, at);
    let query = h.state().doc.node("similar").unwrap().params["query"].clone();
    assert_ne!(query, ParamValue::Int(10), "{:?}", h.state().message);
    settle(&mut h);
    assert!(matches!(status(&h, "similar"), NodeStatus::Done("computed", _)));
    assert!(matches!(status(&h, "heightmap"), NodeStatus::Done("cached", _)));
    assert!(
        h.state()
            .message
            .clone()
            .unwrap_or_default()
            .starts_with("query = vertex")
    );
}

#[test]
fn saving_writes_the_graph_with_its_layout_and_an_untouched_file_keeps_its_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("graph.ron");
    // A hand-written file with comments and no layout for one node.
    let hand = GRAPH.replace("    format: 1,", "    // written by hand\n    format: 1,");
    std::fs::write(&path, &hand).unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    h.get_by_label("Save").click();
    h.step();
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        hand,
        "saved unchanged: the same bytes"
    );

    add_from_menu(&mut h, "colorize", "colorize");
    h.get_by_label("Save").click();
    h.step();
    let saved = std::fs::read_to_string(&path).unwrap();
    assert_eq!(saved, h.state().doc.text());
    let file = sample_graph_file::parse(&path, &saved).unwrap();
    let ids: Vec<&str> = file.spec.nodes.iter().map(|n| n.id.as_str()).collect();
    assert_eq!(
        ids,
        ["surface", "heightmap", "zernike", "blur", "similar", "colorize"],
        "ids are stable"
    );
    assert_eq!(file.layout.get("similar"), Some(&(600.0, 0.0)), "positions are kept");
    assert!(file.layout.contains_key("colorize"));
    // What the editor saved, `sample run` loads.
    let registry = sample_nodes::registry();
    let checked = sample_graph_file::prepare(&path, saved.into_bytes(), &[], &registry);
    // colorize has no input yet: the one problem is that input.
    let errors = checked.err().unwrap_or_default();
    assert!(errors.len() == 1 && errors[0].contains("colorize"), "{errors:?}");
    assert!(!h.state().doc.is_modified());
}

#[test]
fn copy_and_paste_duplicate_the_selected_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    // Select the blur node by clicking its header, copy, paste.
    let header = on_canvas(&h, h.get_by_label("blur").rect());
    click_at(&mut h, header.center());
    h.event(egui::Event::Copy);
    h.step();
    h.event(egui::Event::Paste(String::new()));
    h.step();
    h.step();
    let copy = h
        .state()
        .doc
        .node("blur_copy")
        .cloned()
        .expect("pasted under a fresh id");
    assert_eq!(copy.inputs["moments"].node, "zernike");
    settle(&mut h);
    assert!(
        matches!(status(&h, "blur_copy"), NodeStatus::Done("cached", _)),
        "same inputs, same key: {:?}",
        status(&h, "blur_copy")
    );
}

#[test]
fn an_edit_during_an_evaluation_cancels_it_and_the_newest_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("graph.ron");
    let mut worker = worker::Worker::start(sample_nodes::registry(), None, false, std::sync::Arc::new(|| {}));
    // Long: the heightmaps of a 300k-vertex surface take seconds on any machine. The edit
    // comes once they have started, whatever the machine's speed.
    let long = GRAPH.replace(r#""vertices": 3000"#, r#""vertices": 300000"#);
    worker.submit(worker::Request {
        path: path.clone(),
        text: long,
        sets: Vec::new(),
    });
    let waiting = Instant::now();
    while !worker.shared().progress.contains_key("zernike") {
        assert!(
            waiting.elapsed() < Duration::from_secs(120),
            "the long evaluation never reached its heightmaps"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let second = worker.submit(worker::Request {
        path,
        text: GRAPH.to_owned(),
        sets: Vec::new(),
    });
    let start = Instant::now();
    let mut first_cancelled = false;
    while !worker.is_idle() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the newest request never finished"
        );
        if let Some(o) = &worker.shared().outcome
            && o.generation == 1
        {
            first_cancelled = o.log.iter().any(|e| e.status == sample_engine::Status::Cancelled);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = worker.shared().outcome.clone().unwrap();
    assert_eq!(o.generation, second);
    assert!(
        o.log.iter().all(|e| e.status == sample_engine::Status::Computed),
        "{:?}",
        o.log
    );
    assert!(first_cancelled, "the long evaluation ran to its end");
}

/// The graph above with a `repeats` node beside `similar`.
fn with_repeats() -> String {
    GRAPH.replacen(
        r#"        "similar": ("#,
        r#"        "repeats": (kind: "repeats", inputs: {"heightmaps": "heightmap", "descriptors": "blur"}),
        "similar": ("#,
        1,
    )
}

#[test]
fn the_groups_of_repeats_are_listed_and_one_becomes_the_query() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("graph.ron"), with_repeats()).unwrap();
    let mut h = harness(dir.path());
    settle(&mut h);
    let groups = h
        .state()
        .value("repeats", 0)
        .and_then(|v| downcast::<Groups>(v))
        .expect("repeats evaluated")
        .groups
        .clone();
    assert!(!groups.is_empty(), "the planted keys make a group");
    h.get_by_label_contains(&format!("group 1: {} members", groups[0].members.len()));
    // Viewed by itself: the 3D view shows the `repeats` mesh with the group's members marked,
    // the first as the query; clicked again, the view goes back to the query's matches.
    h.get_by_label("view group 1").click();
    h.step();
    let marks = h.state().viewed_group_marks().expect("group 1 viewed");
    assert_eq!(marks.query, Some(groups[0].members[0].vertex));
    let others: Vec<u32> = groups[0].members[1..].iter().map(|m| m.vertex).collect();
    assert_eq!(marks.matches, others);
    assert_eq!(
        h.state().viewed_source().map(|(n, k)| (n.as_str(), *k)),
        Some(("repeats", 1))
    );
    h.step();
    h.get_by_label("view group 1").click();
    h.step();
    assert!(
        h.state().viewed_group_marks().is_none(),
        "clicked again, no group is viewed"
    );
    h.get_by_label("view group 1").click();
    h.step();
    h.get_by_label("query from group 1").click();
    h.step();
    assert!(h.state().viewed_group.is_none(), "a new query shows its own matches");
    let first = groups[0].members[0].vertex;
    assert_eq!(
        h.state().doc.node("similar").unwrap().params["query"],
        ParamValue::Int(i64::from(first)),
        "{:?}",
        h.state().message
    );
    settle(&mut h);
    assert!(matches!(status(&h, "similar"), NodeStatus::Done("computed", _)));
    assert!(matches!(status(&h, "repeats"), NodeStatus::Done("cached", _)));
}
