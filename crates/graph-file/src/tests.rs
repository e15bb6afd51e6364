//! The file format's strictness and its error positions.

use std::path::Path;

use sample_engine::{GraphError, ParamValue};

use crate::{parse, parse_override, write};

const GOOD: &str = r#"(
    format: 1,
    nodes: {
        "a": (kind: "number", params: {"value": 3}),
        "b": (kind: "number", params: {"value": 0.5, "label": "x", "on": true, "at": [1, -2.5, 3e-1]}),
        "s": (
            kind: "add",
            inputs: {"a": "a", "b": "b.value"},
        ),
    },
    layout: {"a": (10.0, 20.5)},
)
"#;

fn p(text: &str) -> Result<crate::GraphFile, crate::FileError> {
    parse(Path::new("g.ron"), text)
}

#[test]
fn parses_nodes_params_inputs_and_layout() {
    let g = p(GOOD).unwrap();
    let ids: Vec<&str> = g.spec.nodes.iter().map(|n| n.id.as_str()).collect();
    assert_eq!(ids, ["a", "b", "s"], "file order");
    assert_eq!(g.spec.nodes[0].params["value"], ParamValue::Int(3));
    assert_eq!(g.spec.nodes[1].params["value"], ParamValue::Float(0.5));
    assert_eq!(g.spec.nodes[1].params["label"], ParamValue::Text("x".into()));
    assert_eq!(g.spec.nodes[1].params["on"], ParamValue::Bool(true));
    assert_eq!(g.spec.nodes[1].params["at"], ParamValue::Point([1.0, -2.5, 0.3]));
    assert_eq!(g.spec.nodes[2].inputs["b"].port.as_deref(), Some("value"));
    assert_eq!(g.layout["a"], (10.0, 20.5));
}

#[test]
fn write_then_parse_round_trips() {
    let g = p(GOOD).unwrap();
    let text = write(&g.spec, &g.layout);
    let again = p(&text).unwrap();
    assert_eq!(again.spec, g.spec);
    assert_eq!(again.layout, g.layout);
    assert_eq!(write(&again.spec, &again.layout), text, "stable");
}

#[test]
fn strictness_with_line_and_column() {
    let cases = [
        (
            GOOD.replace("format: 1", "format: 2"),
            "g.ron:2:5: format 2 is not supported",
        ),
        (GOOD.replace("kind: \"add\",", "kind: \"add\", colour: 1,"), "g.ron:7:"),
        (GOOD.replace("\"b\": (kind", "\"a\": (kind"), "duplicate key `a`"),
        (
            GOOD.replace("{\"value\": 0.5,", "{\"value\": 0.5, \"value\": 1,"),
            "duplicate key `value`",
        ),
        (GOOD.replace("inputs: {", "inputs: {{"), "g.ron:8:"),
        (GOOD.replace("\"value\": 3", "\"value\": [1, 2]"), "g.ron:4:"),
        (GOOD.replace("\"value\": 3", "\"value\": inf"), "not a finite number"),
    ];
    for (text, want) in cases {
        let e = p(&text).unwrap_err().to_string();
        assert!(e.contains(want), "wanted `{want}` in `{e}`");
    }
}

#[test]
fn a_bom_is_stripped() {
    assert!(p(&format!("\u{feff}{GOOD}")).is_ok());
}

#[test]
fn validation_errors_point_at_the_node_or_its_field() {
    let g = p(GOOD).unwrap();
    let e = g.locate(&GraphError::UnknownParam {
        node: "b".into(),
        param: "label".into(),
        suggestion: None,
    });
    assert_eq!((e.line, e.column), (5, 54), "{e}");
    let e = g.locate(&GraphError::MissingInput {
        node: "s".into(),
        port: "b".into(),
    });
    assert_eq!(e.line, 8, "{e}");
    assert!(e.to_string().starts_with("g.ron:8:"));
}

#[test]
fn overrides_are_ron_literals() {
    assert_eq!(
        parse_override("similar.threshold=0.2").unwrap(),
        ("similar".into(), "threshold".into(), ParamValue::Float(0.2))
    );
    assert_eq!(
        parse_override("mesh.path=\"a.obj\"").unwrap().2,
        ParamValue::Text("a.obj".into())
    );
    assert_eq!(parse_override("s.k=7").unwrap().2, ParamValue::Int(7));
    assert_eq!(
        parse_override("s.query=[0.5, 1, -2]").unwrap().2,
        ParamValue::Point([0.5, 1.0, -2.0])
    );
    for not_a_point in ["s.query=[1, 2]", "s.query=[1, 2, \"x\"]", "s.query=[1, 2, 3, 4]"] {
        let e = parse_override(not_a_point).unwrap_err().to_string();
        assert!(e.contains("three finite numbers [x, y, z]"), "{not_a_point}: {e}");
    }
    assert!(
        parse_override("s.path=a.obj")
            .unwrap_err()
            .to_string()
            .contains("text is quoted")
    );
    assert_eq!(
        parse_override("nodot=1"),
        Err(crate::OverrideError::Shape { arg: "nodot=1".into() })
    );
    // A value out of range names the parameter it was meant for.
    let e = parse_override("hm.radius=1e999").unwrap_err().to_string();
    assert!(
        e.contains("parameter `radius` of node `hm`") && e.contains("not a finite number"),
        "{e}"
    );
}
