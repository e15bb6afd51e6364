//! Graphs: the description a file format hands over ([`GraphSpec`]: nodes by id, kinds by
//! name, parameters, inputs by reference) and its validated form ([`Graph`], a petgraph
//! `StableGraph`, whose indices survive removals). Validation reports every problem it finds,
//! each naming the node, with "did you mean" where a name looks like a typo.

use std::collections::BTreeMap;
use std::sync::Arc;

use petgraph::algo::toposort;
use petgraph::stable_graph::{NodeIndex, StableDiGraph};

use crate::kind::{Kind, ParamValue, Params, PortSpec, Registry, can_connect, output_index, suggest};

/// A reference to an output: `"node"` (its only output) or `"node.port"`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PortRef {
    /// The node id.
    pub node: String,
    /// The output port, when named.
    pub port: Option<String>,
}

impl PortRef {
    /// Parses `"node"` or `"node.port"`.
    pub fn parse(s: &str) -> Self {
        match s.split_once('.') {
            Some((n, p)) => Self {
                node: n.to_owned(),
                port: Some(p.to_owned()),
            },
            None => Self {
                node: s.to_owned(),
                port: None,
            },
        }
    }
}

/// One node as a file describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeSpec {
    /// Unique id within the graph.
    pub id: String,
    /// The kind's id.
    pub kind: String,
    /// Parameters set by the file (others take their defaults).
    pub params: BTreeMap<String, ParamValue>,
    /// Inputs by port name.
    pub inputs: BTreeMap<String, PortRef>,
}

/// A graph as a file describes it, nodes in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GraphSpec {
    /// The nodes.
    pub nodes: Vec<NodeSpec>,
}

/// A problem found while validating a graph.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Two nodes share an id.
    #[error("node `{0}` is defined twice")]
    DuplicateId(String),
    /// A node names a kind nobody registered.
    #[error("node `{node}`: unknown kind `{kind}`{}", did_you_mean(.suggestion))]
    UnknownKind {
        /// The node.
        node: String,
        /// The kind it names.
        kind: String,
        /// A registered kind with a similar name.
        suggestion: Option<String>,
    },
    /// A parameter the kind does not declare.
    #[error("node `{node}`: unknown parameter `{param}`{}", did_you_mean(.suggestion))]
    UnknownParam {
        /// The node.
        node: String,
        /// The parameter.
        param: String,
        /// A declared parameter with a similar name.
        suggestion: Option<String>,
    },
    /// A parameter of the wrong type or out of range.
    #[error("node `{node}`: parameter `{param}`: {why}")]
    BadParam {
        /// The node.
        node: String,
        /// The parameter.
        param: String,
        /// What is wrong.
        why: crate::kind::ParamError,
    },
    /// An input or output port the kind does not declare.
    #[error("node `{node}`: no {direction} port `{port}` on kind `{kind}`{}", did_you_mean(.suggestion))]
    UnknownPort {
        /// The node whose port it is.
        node: String,
        /// Its kind.
        kind: String,
        /// `input` or `output`.
        direction: &'static str,
        /// The port named.
        port: String,
        /// A declared port with a similar name.
        suggestion: Option<String>,
    },
    /// An input left unconnected.
    #[error("node `{node}`: input `{port}` is not connected")]
    MissingInput {
        /// The node.
        node: String,
        /// The input.
        port: String,
    },
    /// A reference to a node that does not exist.
    #[error("node `{node}`: input `{port}` refers to `{target}`, which is not a node{}", did_you_mean(.suggestion))]
    Dangling {
        /// The node.
        node: String,
        /// The input.
        port: String,
        /// The missing node.
        target: String,
        /// An existing node id with a similar name.
        suggestion: Option<String>,
    },
    /// `"node"` used for a node with several outputs.
    #[error("node `{node}`: input `{port}`: `{target}` has several outputs; name one as `{target}.<output>`")]
    AmbiguousOutput {
        /// The node.
        node: String,
        /// The input.
        port: String,
        /// The referenced node.
        target: String,
    },
    /// A wire between ports of different types.
    #[error("node `{node}`: input `{port}` takes {expected} but `{from}` gives {found}")]
    TypeMismatch {
        /// The node.
        node: String,
        /// The input.
        port: String,
        /// The input's type.
        expected: String,
        /// The output feeding it.
        from: String,
        /// The output's type.
        found: String,
    },
    /// The graph has a cycle through these nodes.
    #[error("the graph has a cycle through node `{0}`")]
    Cycle(String),
}

fn did_you_mean(s: &Option<String>) -> String {
    s.as_ref()
        .map(|s| format!(" (did you mean `{s}`?)"))
        .unwrap_or_default()
}

/// A validated node.
#[derive(Clone)]
pub struct Node {
    /// Its id.
    pub id: String,
    /// Its kind.
    pub kind: Arc<Kind>,
    /// Every parameter, defaults filled in.
    pub params: Params,
    /// For each input port in declaration order: the node and output index feeding it.
    pub inputs: Vec<(NodeIndex, usize)>,
}

/// A validated graph: every reference resolved, every wire type-checked, no cycle.
pub struct Graph {
    graph: StableDiGraph<Node, ()>,
    order: Vec<NodeIndex>,
    by_id: BTreeMap<String, NodeIndex>,
    registry: Registry,
}

impl Graph {
    /// Validates a description against a registry, reporting every problem found.
    pub fn build(spec: &GraphSpec, registry: &Registry) -> Result<Graph, Vec<GraphError>> {
        let mut errors = Vec::new();
        let mut graph = StableDiGraph::new();
        let mut by_id = BTreeMap::new();
        let mut kinds: Vec<Option<Arc<Kind>>> = Vec::new();
        for n in &spec.nodes {
            if by_id.contains_key(&n.id) {
                errors.push(GraphError::DuplicateId(n.id.clone()));
                kinds.push(None);
                continue;
            }
            let Some(kind) = registry.get(&n.kind) else {
                errors.push(GraphError::UnknownKind {
                    node: n.id.clone(),
                    kind: n.kind.clone(),
                    suggestion: registry.suggest(&n.kind).map(str::to_owned),
                });
                kinds.push(None);
                continue;
            };
            let mut params = Params::default();
            let declared = kind.params();
            for p in declared {
                params.0.insert(p.name.to_owned(), p.default.clone());
            }
            for (name, value) in &n.params {
                match kind.param(name) {
                    None => errors.push(GraphError::UnknownParam {
                        node: n.id.clone(),
                        param: name.clone(),
                        suggestion: suggest(name, declared.iter().map(|p| p.name)).map(str::to_owned),
                    }),
                    Some(p) => match p.check(value) {
                        Ok(v) => {
                            params.0.insert(name.clone(), v);
                        }
                        Err(why) => errors.push(GraphError::BadParam {
                            node: n.id.clone(),
                            param: name.clone(),
                            why,
                        }),
                    },
                }
            }
            let index = graph.add_node(Node {
                id: n.id.clone(),
                kind: kind.clone(),
                params,
                inputs: Vec::new(),
            });
            by_id.insert(n.id.clone(), index);
            kinds.push(Some(kind.clone()));
        }
        // Wires, once every node exists.
        for (n, kind) in spec.nodes.iter().zip(&kinds) {
            let Some(kind) = kind else { continue };
            let Some(&to) = by_id.get(&n.id) else { continue };
            let ports = kind.inputs();
            for name in n.inputs.keys() {
                if !ports.iter().any(|p| p.name == name) {
                    errors.push(GraphError::UnknownPort {
                        node: n.id.clone(),
                        kind: kind.id().to_owned(),
                        direction: "input",
                        port: name.clone(),
                        suggestion: suggest(name, ports.iter().map(|p| p.name)).map(str::to_owned),
                    });
                }
            }
            let mut resolved = Vec::new();
            for port in ports {
                let Some(r) = n.inputs.get(port.name) else {
                    errors.push(GraphError::MissingInput {
                        node: n.id.clone(),
                        port: port.name.to_owned(),
                    });
                    continue;
                };
                match resolve(&graph, &by_id, &n.id, port, r) {
                    Ok((from, out)) => {
                        graph.add_edge(from, to, ());
                        resolved.push((from, out));
                    }
                    // A node whose kind is unknown was reported once; its dependants' wires
                    // to it are not a second problem.
                    Err(GraphError::Dangling { target, .. }) if spec.nodes.iter().any(|m| m.id == target) => {}
                    Err(e) => errors.push(e),
                }
            }
            if resolved.len() == ports.len() {
                graph[to].inputs = resolved;
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let order = toposort(&graph, None).map_err(|c| vec![GraphError::Cycle(graph[c.node_id()].id.clone())])?;
        Ok(Graph {
            graph,
            order,
            by_id,
            registry: registry.clone(),
        })
    }

    /// Nodes in an order where every node comes after its inputs.
    pub fn order(&self) -> &[NodeIndex] {
        &self.order
    }

    /// A node.
    pub fn node(&self, i: NodeIndex) -> &Node {
        &self.graph[i]
    }

    /// The registry the graph was validated against (kinds and decoders).
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// A node by id.
    pub fn find(&self, id: &str) -> Option<NodeIndex> {
        self.by_id.get(id).copied()
    }

    /// The nodes whose inputs include `i`'s outputs.
    pub fn dependants(&self, i: NodeIndex) -> impl Iterator<Item = NodeIndex> + '_ {
        self.graph.neighbors_directed(i, petgraph::Direction::Outgoing)
    }
}

fn resolve(
    graph: &StableDiGraph<Node, ()>,
    by_id: &BTreeMap<String, NodeIndex>,
    node: &str,
    port: &PortSpec,
    r: &PortRef,
) -> Result<(NodeIndex, usize), GraphError> {
    let Some(&from) = by_id.get(&r.node) else {
        return Err(GraphError::Dangling {
            node: node.to_owned(),
            port: port.name.to_owned(),
            target: r.node.clone(),
            suggestion: suggest(&r.node, by_id.keys().map(String::as_str)).map(str::to_owned),
        });
    };
    let source = &graph[from];
    let outputs = source.kind.outputs();
    let index = match (output_index(outputs, r.port.as_deref()), &r.port) {
        (Some(i), _) => i,
        (None, None) => {
            return Err(GraphError::AmbiguousOutput {
                node: node.to_owned(),
                port: port.name.to_owned(),
                target: r.node.clone(),
            });
        }
        (None, Some(p)) => {
            return Err(GraphError::UnknownPort {
                node: r.node.clone(),
                kind: source.kind.id().to_owned(),
                direction: "output",
                port: p.clone(),
                suggestion: suggest(p, outputs.iter().map(|o| o.name)).map(str::to_owned),
            });
        }
    };
    let out = &outputs[index];
    if !can_connect(out, port) {
        return Err(GraphError::TypeMismatch {
            node: node.to_owned(),
            port: port.name.to_owned(),
            expected: port.ty.to_owned(),
            from: format!("{}.{}", r.node, out.name),
            found: out.ty.to_owned(),
        });
    }
    Ok((from, index))
}
