//! The engine on toy kinds: every validation error, and exactly which nodes re-run after
//! each kind of edit (salsa-style logs).

use std::any::Any;
use std::collections::BTreeMap;
use std::sync::Arc;

use crate::value::fingerprint_of;
use crate::*;

#[derive(Debug)]
struct Num(f64);

impl PortValue for Num {
    fn fingerprint(&self) -> Fingerprint {
        fingerprint_of(&self.0.to_bits())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

#[derive(Debug)]
struct Text(String);

impl PortValue for Text {
    fn fingerprint(&self) -> Fingerprint {
        fingerprint_of(&self.0)
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

fn num(v: &Value) -> f64 {
    downcast::<Num>(v).expect("a number").0
}

const NUM: &str = "Num";

/// A toy kind defined by closures.
struct Toy {
    id: &'static str,
    inputs: Vec<&'static str>,
    outputs: Vec<(&'static str, &'static str)>,
    params: Vec<ParamSpec>,
    f: fn(&[Value], &Params) -> Result<Vec<Value>, String>,
}

impl NodeKind for Toy {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: self.id,
            version: 1,
            doc: "a toy",
            inputs: self
                .inputs
                .iter()
                .map(|&n| PortSpec {
                    name: n,
                    ty: NUM,
                    doc: "",
                })
                .collect(),
            outputs: self
                .outputs
                .iter()
                .map(|&(n, ty)| PortSpec { name: n, ty, doc: "" })
                .collect(),
            params: self.params.clone(),
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params) -> Result<Vec<Value>, String> {
        (self.f)(inputs, params)
    }
}

fn float_param(name: &'static str, default: f64) -> ParamSpec {
    ParamSpec {
        name,
        kind: ParamKind::Float { min: -1e9, max: 1e9 },
        default: ParamValue::Float(default),
        doc: "",
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    let kinds = [
        Toy {
            id: "number",
            inputs: vec![],
            outputs: vec![("value", NUM)],
            params: vec![float_param("value", 0.0)],
            f: |_, p| Ok(vec![Arc::new(Num(p.float("value").unwrap()))]),
        },
        Toy {
            id: "add",
            inputs: vec!["a", "b"],
            outputs: vec![("sum", NUM)],
            params: vec![],
            f: |i, _| Ok(vec![Arc::new(Num(num(&i[0]) + num(&i[1])))]),
        },
        Toy {
            id: "clamp",
            inputs: vec!["x"],
            outputs: vec![("y", NUM)],
            params: vec![float_param("max", 10.0)],
            f: |i, p| Ok(vec![Arc::new(Num(num(&i[0]).min(p.float("max").unwrap())))]),
        },
        Toy {
            id: "split",
            inputs: vec!["x"],
            outputs: vec![("half", NUM), ("label", "Text")],
            params: vec![],
            f: |i, _| {
                Ok(vec![
                    Arc::new(Num(num(&i[0]) / 2.0)),
                    Arc::new(Text(format!("{}", num(&i[0])))),
                ])
            },
        },
        Toy {
            id: "fail",
            inputs: vec!["x"],
            outputs: vec![("y", NUM)],
            params: vec![],
            f: |_, _| Err("this node always fails".into()),
        },
    ];
    for k in kinds {
        r.register(Arc::new(k)).unwrap();
    }
    r
}

fn node(id: &str, kind: &str, params: &[(&str, ParamValue)], inputs: &[(&str, &str)]) -> NodeSpec {
    NodeSpec {
        id: id.into(),
        kind: kind.into(),
        params: params
            .iter()
            .map(|(k, v)| ((*k).to_owned(), v.clone()))
            .collect::<BTreeMap<_, _>>(),
        inputs: inputs
            .iter()
            .map(|(k, v)| ((*k).to_owned(), PortRef::parse(v)))
            .collect(),
    }
}

/// a = 3, b = 4, s = a + b, c = clamp(s), d = c + b
fn chain(a: f64, b: f64) -> GraphSpec {
    GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(a))], &[]),
            node("b", "number", &[("value", ParamValue::Float(b))], &[]),
            node("s", "add", &[], &[("a", "a"), ("b", "b")]),
            node("c", "clamp", &[], &[("x", "s")]),
            node("d", "add", &[], &[("a", "c"), ("b", "b.value")]),
        ],
    }
}

fn value_of(graph: &Graph, eval: &Evaluation, id: &str) -> f64 {
    num(&eval.outputs(graph.find(id).unwrap()).unwrap()[0])
}

#[test]
fn evaluates_and_reuses_exactly_what_did_not_change() {
    let reg = registry();
    let mut engine = Engine::new();
    let g = Graph::build(&chain(3.0, 4.0), &reg).unwrap();
    let e = engine.run(&g);
    assert!(e.ok());
    assert_eq!(value_of(&g, &e, "d"), 11.0);
    assert_eq!(e.with_status(Status::Computed), ["a", "b", "s", "c", "d"]);

    // Nothing changed: everything from the cache.
    let e = engine.run(&Graph::build(&chain(3.0, 4.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Cached).len(), 5);

    // The root a changed: a and what depends on it.
    let g = Graph::build(&chain(5.0, 4.0), &reg).unwrap();
    let e = engine.run(&g);
    assert_eq!(e.with_status(Status::Computed), ["a", "s", "c", "d"]);
    assert_eq!(e.with_status(Status::Cached), ["b"]);
    assert_eq!(value_of(&g, &e, "d"), 13.0);

    // s goes from 9 to 12 and 16: clamp gives 10 each time after the first, so c is cut off
    // and d comes from the cache.
    engine.run(&Graph::build(&chain(8.0, 4.0), &reg).unwrap());
    let e = engine.run(&Graph::build(&chain(12.0, 4.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Computed), ["a", "s"]);
    assert_eq!(e.with_status(Status::Cutoff), ["c"]);
    assert_eq!(e.with_status(Status::Cached), ["b", "d"]);

    // Back to an earlier value: all cached again (results are kept per key).
    let e = engine.run(&Graph::build(&chain(3.0, 4.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Cached).len(), 5);
}

#[test]
fn renaming_a_node_keeps_its_cached_result() {
    let reg = registry();
    let mut engine = Engine::new();
    engine.run(&Graph::build(&chain(3.0, 4.0), &reg).unwrap());
    let mut renamed = chain(3.0, 4.0);
    renamed.nodes[0].id = "first".into();
    renamed.nodes[2].inputs.insert("a".into(), PortRef::parse("first"));
    let e = engine.run(&Graph::build(&renamed, &reg).unwrap());
    assert_eq!(e.with_status(Status::Cached).len(), 5, "{:?}", e.log);
}

#[test]
fn a_failure_fails_its_dependants_only() {
    let reg = registry();
    let spec = GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(1.0))], &[]),
            node("f", "fail", &[], &[("x", "a")]),
            node("g", "clamp", &[], &[("x", "f")]),
            node("h", "clamp", &[], &[("x", "a")]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let e = Engine::new().run(&g);
    assert!(!e.ok());
    assert_eq!(e.with_status(Status::Failed), ["f", "g"]);
    let f = e.log.iter().find(|l| l.node == "f").unwrap();
    assert_eq!(f.error.as_deref(), Some("this node always fails"));
    let gl = e.log.iter().find(|l| l.node == "g").unwrap();
    assert!(gl.error.as_deref().unwrap().contains("`f` failed"));
    assert_eq!(value_of(&g, &e, "h"), 1.0);
}

#[test]
fn every_validation_error_names_the_node_and_suggests() {
    let reg = registry();
    let cases: Vec<(GraphSpec, &str)> = vec![
        (
            GraphSpec {
                nodes: vec![node("x", "numbr", &[], &[])],
            },
            "node `x`: unknown kind `numbr` (did you mean `number`?)",
        ),
        (
            GraphSpec {
                nodes: vec![node("x", "number", &[("valeu", ParamValue::Float(1.0))], &[])],
            },
            "node `x`: unknown parameter `valeu` (did you mean `value`?)",
        ),
        (
            GraphSpec {
                nodes: vec![node("x", "number", &[("value", ParamValue::Text("a".into()))], &[])],
            },
            "node `x`: parameter `value`: expected",
        ),
        (
            GraphSpec {
                nodes: vec![
                    node("a", "number", &[], &[]),
                    node("c", "clamp", &[], &[("x", "a"), ("y", "a")]),
                ],
            },
            "node `c`: no input port `y` on kind `clamp`",
        ),
        (
            GraphSpec {
                nodes: vec![node("c", "clamp", &[], &[])],
            },
            "node `c`: input `x` is not connected",
        ),
        (
            GraphSpec {
                nodes: vec![
                    node("alpha", "number", &[], &[]),
                    node("c", "clamp", &[], &[("x", "alpah")]),
                ],
            },
            "node `c`: input `x` refers to `alpah`, which is not a node (did you mean `alpha`?)",
        ),
        (
            GraphSpec {
                nodes: vec![
                    node("a", "number", &[], &[]),
                    node("s", "split", &[], &[("x", "a")]),
                    node("c", "clamp", &[], &[("x", "s.label")]),
                ],
            },
            "node `c`: input `x` takes Num but `s.label` gives Text",
        ),
        (
            GraphSpec {
                nodes: vec![
                    node("a", "number", &[], &[]),
                    node("s", "split", &[], &[("x", "a")]),
                    node("c", "clamp", &[], &[("x", "s")]),
                ],
            },
            "`s` has several outputs",
        ),
        (
            GraphSpec {
                nodes: vec![
                    node("p", "clamp", &[], &[("x", "q")]),
                    node("q", "clamp", &[], &[("x", "p")]),
                ],
            },
            "the graph has a cycle through node",
        ),
        (
            GraphSpec {
                nodes: vec![node("a", "number", &[], &[]), node("a", "number", &[], &[])],
            },
            "node `a` is defined twice",
        ),
    ];
    for (spec, want) in cases {
        let errors = Graph::build(&spec, &reg)
            .err()
            .unwrap_or_else(|| panic!("accepted a graph that should give `{want}`"));
        let text: Vec<String> = errors.iter().map(|e| e.to_string()).collect();
        assert!(text.iter().any(|t| t.contains(want)), "wanted `{want}`, got {text:?}");
    }
}

#[test]
fn independent_branches_and_thread_counts_give_the_same_results() {
    let reg = registry();
    let mut nodes = vec![node("root", "number", &[("value", ParamValue::Float(2.0))], &[])];
    for k in 0..50 {
        nodes.push(node(
            &format!("n{k}"),
            "number",
            &[("value", ParamValue::Float(k as f64))],
            &[],
        ));
        nodes.push(node(
            &format!("s{k}"),
            "add",
            &[],
            &[("a", "root"), ("b", &format!("n{k}"))],
        ));
    }
    let spec = GraphSpec { nodes };
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let g = Graph::build(&spec, &reg).unwrap();
                let e = Engine::new().run(&g);
                (0..50).map(|k| value_of(&g, &e, &format!("s{k}"))).collect::<Vec<_>>()
            })
    };
    assert_eq!(run(1), run(4));
    assert_eq!(run(1)[49], 51.0);
}
