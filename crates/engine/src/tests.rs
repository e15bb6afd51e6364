//! The engine on toy kinds: every validation error, and exactly which nodes re-run after
//! each kind of edit (salsa-style logs).

use std::any::Any;
use std::collections::BTreeMap;
use std::sync::Arc;

use crate::codec::ByteWriter;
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
    fn persisted(&self) -> bool {
        true
    }
    fn encode_to(&self, w: &mut ByteWriter<'_>) {
        w.u64(self.0.to_bits());
    }
}

fn decode_num(r: &mut codec::ByteReader<'_>) -> Result<Value, CodecError> {
    Ok(Arc::new(Num(f64::from_bits(r.u64()?))))
}

/// [`decode_num`] of a stored entry's bytes, all of them.
fn decode_bytes(bytes: &[u8]) -> Result<Value, CodecError> {
    let mut r = codec::ByteReader::new(bytes);
    let v = decode_num(&mut r)?;
    r.finish()?;
    Ok(v)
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
    f: fn(&[Value], &Params) -> Result<Vec<Value>, NodeError>,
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
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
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
    r.register_decoder(NUM, decode_num).unwrap();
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
    assert_eq!(e.with_status(Status::Failed), ["f"], "one cause, one failure");
    assert_eq!(e.with_status(Status::Skipped), ["g"]);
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

/// Stored entries by key.
type Entries = BTreeMap<Fingerprint, Vec<(StoredOutput, Vec<u8>)>>;

/// A store in memory that counts loads and can be made to return corrupt bytes.
#[derive(Default)]
struct MapStore {
    entries: std::sync::Mutex<Entries>,
    /// The kind each entry was saved for.
    kinds: std::sync::Mutex<BTreeMap<Fingerprint, String>>,
    loads: std::sync::atomic::AtomicUsize,
}

impl Store for MapStore {
    fn lookup(&self, key: Fingerprint) -> Option<Vec<StoredOutput>> {
        let e = self.entries.lock().unwrap();
        e.get(&key).map(|outs| outs.iter().map(|(o, _)| o.clone()).collect())
    }
    fn load(&self, key: Fingerprint, output: usize, decode: &mut store::Decode<'_>) -> Result<Value, StoreError> {
        self.loads.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let bytes = {
            let e = self.entries.lock().unwrap();
            e.get(&key).map(|outs| outs[output].1.clone()).ok_or("gone")?
        };
        Ok(decode(&mut codec::ByteReader::new(&bytes))?)
    }
    fn save(&self, key: Fingerprint, kind: &str, outputs: &[Payload<'_>]) -> Result<(), StoreError> {
        let mut saved = Vec::new();
        for p in outputs {
            saved.push((p.output.clone(), p.bytes()?));
        }
        self.kinds.lock().unwrap().insert(key, kind.to_owned());
        self.entries.lock().unwrap().insert(key, saved);
        Ok(())
    }
    fn forget(&self, key: Fingerprint) {
        self.entries.lock().unwrap().remove(&key);
    }
}

impl MapStore {
    fn loads(&self) -> usize {
        self.loads.swap(0, std::sync::atomic::Ordering::SeqCst)
    }
}

fn chain_with_max(a: f64, max: f64) -> GraphSpec {
    let mut g = chain(a, 4.0);
    g.nodes[3].params.insert("max".into(), ParamValue::Float(max));
    g
}

#[test]
fn a_new_engine_on_a_store_decodes_only_what_must_compute() {
    let reg = registry();
    let store = Arc::new(MapStore::default());
    let e = Engine::with_store(store.clone()).run(&Graph::build(&chain_with_max(3.0, 10.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Computed).len(), 5);
    assert_eq!(store.loads(), 0);

    // A new process: every node a hit, nothing decoded.
    let e = Engine::with_store(store.clone()).run(&Graph::build(&chain_with_max(3.0, 10.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Cached).len(), 5);
    assert_eq!(store.loads(), 0, "hits downstream of hits are never decoded");

    // A parameter of c: c needs s (decoded), d needs c (fresh) and b (decoded); a is not read.
    let g = Graph::build(&chain_with_max(3.0, 5.0), &reg).unwrap();
    let e = Engine::with_store(store.clone()).run(&g);
    assert_eq!(e.with_status(Status::Computed), ["c", "d"]);
    assert_eq!(e.with_status(Status::Cached), ["a", "b", "s"]);
    assert_eq!(store.loads(), 2);
    assert_eq!(value_of(&g, &e, "d"), 9.0);
}

#[test]
fn wanted_hits_are_decoded_for_the_caller_and_others_are_not() {
    let reg = registry();
    let store = Arc::new(MapStore::default());
    let g = Graph::build(&chain_with_max(3.0, 10.0), &reg).unwrap();
    Engine::with_store(store.clone()).run(&g);
    let opts = RunOptions {
        want: vec!["s".into()],
        ..RunOptions::default()
    };
    let e = Engine::with_store(store.clone()).run_with(&g, &opts);
    assert_eq!(e.with_status(Status::Cached).len(), 5);
    assert_eq!(store.loads(), 1, "only the wanted node is decoded");
    assert_eq!(value_of(&g, &e, "s"), 7.0);
    assert!(e.outputs(g.find("d").unwrap()).is_none());
}

#[test]
fn a_corrupt_entry_is_dropped_and_recomputed_correctly() {
    let reg = registry();
    let store = Arc::new(MapStore::default());
    let g = Graph::build(&chain_with_max(3.0, 10.0), &reg).unwrap();
    Engine::with_store(store.clone()).run(&g);
    // Corrupt s's value in two ways: wrong length (decoder error) and a flipped bit (the value
    // decodes but to another fingerprint).
    type Corruption = fn(&mut Vec<u8>);
    let cases: [(Corruption, f64); 2] = [(|b| b.truncate(3), 5.0), (|b| b[0] ^= 1, 6.0)];
    for (corrupt, max) in cases {
        let s_key = {
            // `c` (a clamp) holds 7 too: pick `s` by its kind, not by which comes first.
            let kinds = store.kinds.lock().unwrap();
            let mut entries = store.entries.lock().unwrap();
            let (key, outs) = entries
                .iter_mut()
                .find(|(key, outs)| kinds[*key] == "add" && decode_bytes(&outs[0].1).is_ok_and(|v| num(&v) == 7.0))
                .expect("s = 7 is stored");
            corrupt(&mut outs[0].1);
            *key
        };
        let g2 = Graph::build(&chain_with_max(3.0, max), &reg).unwrap();
        let e = Engine::with_store(store.clone()).run(&g2);
        assert!(e.ok(), "{:?}", e.log);
        assert_eq!(value_of(&g2, &e, "d"), max + 4.0);
        assert!(
            e.warnings.iter().any(|w| w.contains("`s`: cache entry unusable")),
            "{:?}",
            e.warnings
        );
        // Its log line says it was computed, not cached.
        let s_line = e.log.iter().find(|l| l.node == "s").expect("s is logged");
        assert_eq!(s_line.status, Status::Computed, "{:?}", e.log);
        // The entry was rewritten with the right value.
        let entries = store.entries.lock().unwrap();
        assert_eq!(num(&decode_bytes(&entries[&s_key][0].1).unwrap()), 7.0);
        drop(entries);
        // Start the next case from the first graph's entries again.
        Engine::with_store(store.clone()).run(&g);
    }
}

static DRIFT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

#[test]
fn verify_mode_reports_a_kind_whose_results_change_without_a_version_bump() {
    let mut reg = registry();
    reg.register(Arc::new(Toy {
        id: "drifting",
        inputs: vec![],
        outputs: vec![("value", NUM)],
        params: vec![],
        f: |_, _| {
            let n = DRIFT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            Ok(vec![Arc::new(Num(n as f64))])
        },
    }))
    .unwrap();
    let spec = GraphSpec {
        nodes: vec![
            node("x", "drifting", &[], &[]),
            node("a", "number", &[("value", ParamValue::Float(2.0))], &[]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let store = Arc::new(MapStore::default());
    Engine::with_store(store.clone()).run(&g);
    // Without verification the stale hit passes silently...
    let e = Engine::with_store(store.clone()).run(&g);
    assert!(e.ok());
    // ...with it, it is a bug report; the honest node verifies as cached.
    let verify = RunOptions {
        verify: true,
        ..RunOptions::default()
    };
    let e = Engine::with_store(store.clone()).run_with(&g, &verify);
    assert_eq!(e.with_status(Status::Cached), ["a"]);
    assert_eq!(e.with_status(Status::Failed), ["x"]);
    let msg = e.log.iter().find(|l| l.node == "x").unwrap().error.clone().unwrap();
    assert!(msg.contains("cache verification failed"), "{msg}");
}

/// Spins, checking for cancellation, until cancelled.
struct Spin;

impl NodeKind for Spin {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "spin",
            version: 1,
            doc: "runs until cancelled",
            inputs: vec![],
            outputs: vec![PortSpec {
                name: "value",
                ty: NUM,
                doc: "",
            }],
            params: vec![],
        }
    }
    fn eval(&self, _inputs: &[Value], _params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        for step in 0.. {
            ctx.check()?;
            ctx.progress((step % 100) as f32 / 100.0);
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        unreachable!("the loop only ends by cancellation")
    }
}

#[test]
fn cancellation_stops_a_long_node_and_skips_its_dependants() {
    let mut reg = registry();
    reg.register(Arc::new(Spin)).unwrap();
    let spec = GraphSpec {
        nodes: vec![
            node("long", "spin", &[], &[]),
            node("after", "clamp", &[], &[("x", "long")]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let progressed = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let seen = progressed.clone();
    let opts = RunOptions {
        progress: Some(Arc::new(move |node: &str, _| {
            assert_eq!(node, "long");
            seen.store(true, std::sync::atomic::Ordering::SeqCst);
        })),
        ..RunOptions::default()
    };
    let token = opts.cancel.clone();
    let canceller = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(50));
        token.cancel();
    });
    let e = Engine::new().run_with(&g, &opts);
    canceller.join().unwrap();
    assert!(!e.ok());
    assert_eq!(e.with_status(Status::Cancelled), ["long", "after"]);
    assert!(progressed.load(std::sync::atomic::Ordering::SeqCst));
}

/// One edit of the property test.
#[derive(Clone, Debug)]
enum Edit {
    A(f64),
    B(f64),
    Max(f64),
    /// Renames a node (by position) to one of two names.
    Rename(usize, bool),
    /// A new process: a fresh engine on the same store.
    NewProcess,
    /// Corrupts the payload of the n-th stored entry.
    Corrupt(usize),
}

fn edit() -> impl proptest::strategy::Strategy<Value = Edit> {
    use proptest::prelude::*;
    let value = prop::sample::select(vec![1.0, 2.0, 3.0, 8.0, 12.0]);
    prop_oneof![
        value.clone().prop_map(Edit::A),
        value.prop_map(Edit::B),
        prop::sample::select(vec![5.0, 10.0, 20.0]).prop_map(Edit::Max),
        (0..5usize, any::<bool>()).prop_map(|(i, b)| Edit::Rename(i, b)),
        Just(Edit::NewProcess),
        (0..20usize).prop_map(Edit::Corrupt),
    ]
}

/// The chain with the edited values and names.
fn edited(a: f64, b: f64, max: f64, names: &[String; 5]) -> GraphSpec {
    let [na, nb, ns, nc, nd] = names.each_ref().map(String::as_str);
    let s_inputs = [("a", na), ("b", nb)];
    let d_inputs = [("a", nc), ("b", nb)];
    GraphSpec {
        nodes: vec![
            node(na, "number", &[("value", ParamValue::Float(a))], &[]),
            node(nb, "number", &[("value", ParamValue::Float(b))], &[]),
            node(ns, "add", &[], &s_inputs),
            node(nc, "clamp", &[("max", ParamValue::Float(max))], &[("x", ns)]),
            node(nd, "add", &[], &d_inputs),
        ],
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// Any sequence of edits, new processes and corrupted entries: the incremental result
    /// equals a from-scratch evaluation, node by node.
    #[test]
    fn incremental_results_equal_from_scratch(edits in proptest::collection::vec(edit(), 1..25)) {
        let reg = registry();
        let store = Arc::new(MapStore::default());
        let mut engine = Engine::with_store(store.clone());
        let (mut a, mut b, mut max) = (3.0, 4.0, 10.0);
        let base = ["a", "b", "s", "c", "d"];
        let mut names: [String; 5] = base.map(String::from);
        for e in edits {
            match e {
                Edit::A(v) => a = v,
                Edit::B(v) => b = v,
                Edit::Max(v) => max = v,
                Edit::Rename(i, alt) => names[i] = if alt { format!("{}2", base[i]) } else { base[i].to_owned() },
                Edit::NewProcess => engine = Engine::with_store(store.clone()),
                Edit::Corrupt(n) => {
                    let mut entries = store.entries.lock().unwrap();
                    let count = entries.len();
                    if let Some((_, outs)) = entries.iter_mut().nth(n % count.max(1)) {
                        outs[0].1[0] ^= 0x40;
                    }
                }
            }
            let g = Graph::build(&edited(a, b, max, &names), &reg).unwrap();
            let inc = engine.run(&g);
            let fresh = Engine::new().run(&g);
            proptest::prop_assert!(inc.ok(), "{:?}", inc.log);
            for id in &names {
                let i = g.find(id).unwrap();
                proptest::prop_assert_eq!(inc.fingerprints(i), fresh.fingerprints(i), "node {}", id);
            }
            // The one value a user reads, loaded on demand, is right.
            proptest::prop_assert_eq!(value_of(&g, &fresh, &names[4]), (a + b).min(max) + b);
        }
    }
}

/// Notes the value it passes on when that value is negative.
struct Noting;

/// A kind with one number in (`x`) and one out (`y`).
fn pass_through(id: &'static str, doc: &'static str) -> KindSpec {
    KindSpec {
        id,
        version: 1,
        doc,
        inputs: vec![PortSpec {
            name: "x",
            ty: NUM,
            doc: "",
        }],
        outputs: vec![PortSpec {
            name: "y",
            ty: NUM,
            doc: "",
        }],
        params: vec![],
    }
}

impl NodeKind for Noting {
    fn spec(&self) -> KindSpec {
        pass_through("noting", "passes a number on, noting when it is negative")
    }
    fn eval(&self, inputs: &[Value], _params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let x = num(&inputs[0]);
        if x < 0.0 {
            ctx.note(format!("{x} is negative"));
        }
        Ok(vec![Arc::new(Num(x))])
    }
}

#[test]
fn a_note_is_a_warning_of_the_run_that_computed_its_node() {
    let mut reg = registry();
    reg.register(Arc::new(Noting)).unwrap();
    let spec = |a: f64| GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(a))], &[]),
            node("n", "noting", &[], &[("x", "a")]),
        ],
    };
    let mut engine = Engine::new();
    let e = engine.run(&Graph::build(&spec(-2.0), &reg).unwrap());
    assert_eq!(e.warnings, ["`n`: -2 is negative"]);
    // From the cache: computed before, nothing new to say.
    let e = engine.run(&Graph::build(&spec(-2.0), &reg).unwrap());
    assert_eq!(e.with_status(Status::Cached).len(), 2);
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
    let e = engine.run(&Graph::build(&spec(3.0), &reg).unwrap());
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
}

#[test]
fn an_unknown_kind_is_one_error_not_one_more_per_dependant() {
    let reg = registry();
    let spec = GraphSpec {
        nodes: vec![
            node("a", "numbr", &[], &[]),
            node("c", "clamp", &[], &[("x", "a")]),
            node("d", "clamp", &[], &[("x", "nowhere")]),
        ],
    };
    let errors = Graph::build(&spec, &reg).err().unwrap();
    assert_eq!(errors.len(), 2, "{errors:?}");
    assert!(matches!(&errors[0], GraphError::UnknownKind { node, .. } if node == "a"));
    assert!(matches!(&errors[1], GraphError::Dangling { target, .. } if target == "nowhere"));
}

/// Sleeps before passing its input on.
struct Slow;

impl NodeKind for Slow {
    fn spec(&self) -> KindSpec {
        pass_through("slow", "passes a number on after 300 ms")
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        std::thread::sleep(std::time::Duration::from_millis(300));
        Ok(vec![Arc::new(Num(num(&inputs[0])))])
    }
}

/// Not a benchmark: which node the time is charged to. On one thread a slow node and a quick
/// one of the same level run one after the other; the quick one reports its own time, not the
/// level's.
#[test]
fn each_node_reports_its_own_time_not_its_levels() {
    let mut reg = registry();
    reg.register(Arc::new(Slow)).unwrap();
    let spec = GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(1.0))], &[]),
            node("slow", "slow", &[], &[("x", "a")]),
            node("quick", "clamp", &[], &[("x", "a")]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let e = pool.install(|| Engine::new().run(&g));
    let secs = |id: &str| e.log.iter().find(|l| l.node == id).unwrap().secs;
    assert!(secs("slow") >= 0.3, "{}", secs("slow"));
    assert!(
        secs("quick") < secs("slow") / 2.0,
        "quick {} slow {}",
        secs("quick"),
        secs("slow")
    );
}

#[test]
fn every_entry_reaches_the_sink_as_its_node_settles_in_log_order() {
    let reg = registry();
    let g = Graph::build(&chain(3.0, 4.0), &reg).unwrap();
    let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink_seen = seen.clone();
    let opts = RunOptions {
        on_entry: Some(Arc::new(move |e: &LogEntry| {
            sink_seen.lock().unwrap().push((e.node.clone(), e.status));
        })),
        ..RunOptions::default()
    };
    let e = Engine::new().run_with(&g, &opts);
    let logged: Vec<(String, Status)> = e.log.iter().map(|l| (l.node.clone(), l.status)).collect();
    assert_eq!(logged.len(), 5);
    // The sink gets every entry of the log, in the order the nodes settled: each after the
    // nodes it reads (the log itself is in the graph's order; `a` and `b` may settle either
    // way round).
    let seen = seen.lock().unwrap().clone();
    let (mut a, mut b) = (seen.clone(), logged);
    a.sort_by(|x, y| x.0.cmp(&y.0));
    b.sort_by(|x, y| x.0.cmp(&y.0));
    assert_eq!(a, b);
    let at = |id: &str| seen.iter().position(|(n, _)| n == id).unwrap();
    for (before, after) in [("a", "s"), ("b", "s"), ("s", "c"), ("c", "d"), ("b", "d")] {
        assert!(at(before) < at(after), "{before} settles before {after}: {seen:?}");
    }
}

/// Waits (up to 20 s) for a flag another node raises, then passes its input on.
struct Gate(Arc<std::sync::atomic::AtomicBool>);

impl NodeKind for Gate {
    fn spec(&self) -> KindSpec {
        pass_through("gate", "passes a number on once the signal node has run")
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let start = std::time::Instant::now();
        while !self.0.load(std::sync::atomic::Ordering::SeqCst) {
            if start.elapsed().as_secs() >= 20 {
                return Err("the signal never came".into());
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        Ok(vec![Arc::new(Num(num(&inputs[0])))])
    }
}

/// Raises the gate's flag.
struct Signal(Arc<std::sync::atomic::AtomicBool>);

impl NodeKind for Signal {
    fn spec(&self) -> KindSpec {
        pass_through("signal", "lets the gate through")
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        self.0.store(true, std::sync::atomic::Ordering::SeqCst);
        Ok(vec![Arc::new(Num(num(&inputs[0])))])
    }
}

/// `gate` (level 1) waits for `signal`, which is two levels deep on an independent branch:
/// run level by level, `signal` could not start before `gate` ended, and `gate` fails after
/// 20 s. Nodes that start when their own inputs are ready let it through at once.
#[test]
fn a_slow_branch_does_not_hold_up_an_independent_one() {
    let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut reg = registry();
    reg.register(Arc::new(Gate(flag.clone()))).unwrap();
    reg.register(Arc::new(Signal(flag))).unwrap();
    let spec = GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(1.0))], &[]),
            node("gate", "gate", &[], &[("x", "a")]),
            node("c", "clamp", &[], &[("x", "a")]),
            node("signal", "signal", &[], &[("x", "c")]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let settled = Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink_settled = settled.clone();
    let opts = RunOptions {
        on_entry: Some(Arc::new(move |e: &LogEntry| {
            sink_settled.lock().unwrap().push(e.node.clone())
        })),
        ..RunOptions::default()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let e = pool.install(|| Engine::new().run_with(&g, &opts));
    assert!(e.ok(), "{:?}", e.log);
    // Settled as they finished; logged in the graph's order.
    assert_eq!(*settled.lock().unwrap(), ["a", "c", "signal", "gate"]);
    let logged: Vec<&str> = e.log.iter().map(|l| l.node.as_str()).collect();
    assert_eq!(logged, ["a", "gate", "c", "signal"]);
}

/// Panics: a bug in a kind.
struct Panicking;

impl NodeKind for Panicking {
    fn spec(&self) -> KindSpec {
        pass_through("panicking", "panics")
    }
    fn eval(&self, _inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        panic!("boom")
    }
}

#[test]
fn a_kind_that_panics_fails_its_node_and_the_run_goes_on() {
    let mut reg = registry();
    reg.register(Arc::new(Panicking)).unwrap();
    let spec = GraphSpec {
        nodes: vec![
            node("a", "number", &[("value", ParamValue::Float(1.0))], &[]),
            node("p", "panicking", &[], &[("x", "a")]),
            node("after", "clamp", &[], &[("x", "p")]),
            node("other", "clamp", &[], &[("x", "a")]),
        ],
    };
    let g = Graph::build(&spec, &reg).unwrap();
    let e = Engine::new().run(&g);
    let p = e.log.iter().find(|l| l.node == "p").unwrap();
    assert_eq!(p.status, Status::Failed);
    assert_eq!(p.error.as_deref(), Some("panicked (boom): a bug in kind `panicking`"));
    assert_eq!(e.with_status(Status::Skipped), ["after"]);
    assert_eq!(value_of(&g, &e, "other"), 1.0);
}

#[test]
fn an_input_of_another_type_or_missing_is_a_typed_error_naming_the_port() {
    let inputs: Vec<Value> = vec![Arc::new(Num(2.0))];
    assert_eq!(input::<Num>(&inputs, 0, "x").map(|n| n.0), Ok(2.0));
    assert_eq!(
        input::<String>(&inputs, 0, "x").unwrap_err(),
        NodeError::WrongInput { port: "x" }
    );
    assert_eq!(
        input::<Num>(&inputs, 1, "y").unwrap_err().to_string(),
        "input `y` has the wrong type"
    );
}

/// Passes a number on after some parallel work of its own (nested rayon inside a node).
struct Busy;

impl NodeKind for Busy {
    fn spec(&self) -> KindSpec {
        pass_through("busy", "passes a number on after a parallel sum")
    }
    fn eval(&self, inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        use rayon::prelude::*;
        let s: u64 = (0..20_000u64).into_par_iter().map(|i| i % 7).sum();
        Ok(vec![Arc::new(Num(num(&inputs[0]) + (s % 2) as f64))])
    }
}

/// Many nodes finishing while others are being started, each with nested parallel work, on
/// four threads, many times: the evaluation always ends (a thread that waits inside a parallel
/// step may run another node's job, whose completion must not wait for the thread itself)
/// and always gives the same values.
#[test]
fn completions_during_parallel_lookups_never_deadlock() {
    let mut reg = registry();
    reg.register(Arc::new(Busy)).unwrap();
    let mut nodes = vec![node("root", "number", &[("value", ParamValue::Float(1.0))], &[])];
    for k in 0..60 {
        nodes.push(node(&format!("b{k}"), "busy", &[], &[("x", "root")]));
        nodes.push(node(&format!("c{k}"), "busy", &[], &[("x", &format!("b{k}"))]));
        nodes.push(node(&format!("d{k}"), "clamp", &[], &[("x", &format!("c{k}"))]));
        // Two dependants released together: their lookups run in parallel.
        nodes.push(node(&format!("e{k}"), "busy", &[], &[("x", &format!("b{k}"))]));
        nodes.push(node(&format!("f{k}"), "busy", &[], &[("x", &format!("b{k}"))]));
    }
    let spec = GraphSpec { nodes };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        let g = Graph::build(&spec, &reg).unwrap();
        let mut values = Vec::new();
        for _ in 0..40 {
            let e = pool.install(|| Engine::new().run(&g));
            assert!(e.ok(), "{:?}", e.log);
            values.push(value_of(&g, &e, "d59"));
        }
        let _ = tx.send(values);
    });
    // A deadlock never ends: the watchdog turns it into a failure.
    let values = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("the evaluations did not finish: a deadlock");
    assert!(values.iter().all(|&v| v == values[0]), "{values:?}");
}
