//! The document a graph editor works on, with no GUI in it (the editor crate draws it; tests
//! drive it directly): the graph as its file describes it, node positions, and every change as
//! an invertible [`Edit`], so undo and redo are exact. Wires are accepted only where the
//! engine's own [`can_connect`] accepts them and where they make no cycle; parameters only
//! where their [`sample_engine::ParamSpec::check`] does. Copy and paste carries nodes with their
//! wires among themselves under fresh ids. A document saved without changes is its file's own
//! text, byte for byte.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Why an edit was refused; the document is left as it was.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EditError {
    /// No node has the id.
    #[error("no node `{0}`")]
    NoNode(String),
    /// A node with the id exists already.
    #[error("node `{0}` exists")]
    NodeExists(String),
    /// The registry has no kind with the id.
    #[error("unknown kind `{0}`")]
    UnknownKind(String),
    /// A reference without a port to a node with several outputs.
    #[error("`{0}` has several outputs: name one")]
    AmbiguousOutput(String),
    /// The node has no output with the name.
    #[error("`{node}` has no output `{port}`")]
    NoOutput {
        /// The node.
        node: String,
        /// The name asked for.
        port: String,
    },
    /// The node has no input with the name.
    #[error("`{node}` has no input `{port}`")]
    NoInput {
        /// The node.
        node: String,
        /// The name asked for.
        port: String,
    },
    /// The engine's type rule refuses the wire.
    #[error("`{input}` takes {takes} but `{output}` gives {gives}")]
    WrongType {
        /// `node.port` of the input.
        input: String,
        /// The input's type.
        takes: &'static str,
        /// `node.port` of the output.
        output: String,
        /// The output's type.
        gives: &'static str,
    },
    /// The wire would close a cycle.
    #[error("wiring `{from}` into `{node}` would make a cycle")]
    Cycle {
        /// The source reference.
        from: String,
        /// The node wired into.
        node: String,
    },
    /// The kind declares no parameter with the name.
    #[error("`{kind}` has no parameter `{name}`")]
    NoParameter {
        /// The kind.
        kind: String,
        /// The name asked for.
        name: String,
    },
    /// The value is outside what the parameter takes.
    #[error("`{param}`: {message}")]
    BadValue {
        /// `node.name`.
        param: String,
        /// What is wrong, in words.
        message: sample_engine::kind::ParamError,
    },
    /// The input has no wire to remove.
    #[error("`{0}` has no wire")]
    NoWire(String),
}

use sample_engine::{NodeSpec, ParamValue, PortRef, Registry, can_connect, output_index};
use sample_graph_file::GraphFile;

/// One invertible change.
#[derive(Clone, Debug, PartialEq)]
pub enum Edit {
    /// Inserts a node at a position in file order, with its layout position.
    Insert {
        /// Where in file order.
        index: usize,
        /// The node.
        node: NodeSpec,
        /// Its position.
        at: (f32, f32),
    },
    /// Removes the node at a position in file order (the inverse of `Insert`).
    Remove {
        /// Where in file order.
        index: usize,
        /// The node, as it was.
        node: NodeSpec,
        /// Its position, as it was.
        at: (f32, f32),
    },
    /// Sets or clears a parameter.
    Param {
        /// The node.
        node: String,
        /// The parameter.
        name: String,
        /// Before.
        old: Option<ParamValue>,
        /// After.
        new: Option<ParamValue>,
    },
    /// Sets or clears an input's wire.
    Wire {
        /// The node whose input it is.
        node: String,
        /// The input port.
        port: String,
        /// Before.
        old: Option<PortRef>,
        /// After.
        new: Option<PortRef>,
    },
    /// Moves a node.
    Move {
        /// The node.
        node: String,
        /// Before.
        from: (f32, f32),
        /// After.
        to: (f32, f32),
    },
    /// Several edits as one undo step.
    Batch(Vec<Edit>),
}

impl Edit {
    /// The edit that undoes this one.
    pub fn inverse(&self) -> Edit {
        match self.clone() {
            Edit::Insert { index, node, at } => Edit::Remove { index, node, at },
            Edit::Remove { index, node, at } => Edit::Insert { index, node, at },
            Edit::Param { node, name, old, new } => Edit::Param {
                node,
                name,
                old: new,
                new: old,
            },
            Edit::Wire { node, port, old, new } => Edit::Wire {
                node,
                port,
                old: new,
                new: old,
            },
            Edit::Move { node, from, to } => Edit::Move {
                node,
                from: to,
                to: from,
            },
            Edit::Batch(edits) => Edit::Batch(edits.iter().rev().map(Edit::inverse).collect()),
        }
    }
}

/// Nodes copied, with their positions relative to the first and their wires among themselves.
#[derive(Clone, Debug, PartialEq)]
pub struct Clipboard {
    nodes: Vec<(NodeSpec, (f32, f32))>,
}

/// A graph being edited.
pub struct Document {
    registry: Registry,
    path: PathBuf,
    original: Option<String>,
    nodes: Vec<NodeSpec>,
    layout: BTreeMap<String, (f32, f32)>,
    /// Every edit since the file was read, in order (empty: the file's own state).
    undo: Vec<Edit>,
    redo: Vec<Edit>,
    /// The undo depth at which the document is the text on disk (`None`: that state is no
    /// longer reachable by undo and redo).
    saved: Option<usize>,
}

fn port_ref_text(r: &PortRef) -> String {
    match &r.port {
        Some(p) => format!("{}.{p}", r.node),
        None => r.node.clone(),
    }
}

impl Document {
    /// A document for a parsed graph file.
    pub fn from_file(file: GraphFile, registry: Registry) -> Self {
        Self {
            registry,
            path: file.path,
            original: Some(file.source),
            nodes: file.spec.nodes,
            layout: file.layout,
            undo: Vec::new(),
            redo: Vec::new(),
            saved: Some(0),
        }
    }

    /// An empty document to be saved at `path`.
    pub fn new(path: &Path, registry: Registry) -> Self {
        Self {
            registry,
            path: path.to_owned(),
            original: None,
            nodes: Vec::new(),
            layout: BTreeMap::new(),
            undo: Vec::new(),
            redo: Vec::new(),
            saved: Some(0),
        }
    }

    /// The nodes, in file order.
    pub fn nodes(&self) -> &[NodeSpec] {
        &self.nodes
    }

    /// A node's position (nodes without one sit at the origin).
    pub fn position(&self, id: &str) -> (f32, f32) {
        self.layout.get(id).copied().unwrap_or((0.0, 0.0))
    }

    /// Places the nodes the layout has no position for, in columns by depth (a node one
    /// column right of its deepest input), in file order down each column. Not an edit: the
    /// file keeps its text until something else changes.
    pub fn place_unplaced(&mut self) {
        let mut depth: BTreeMap<&str, usize> = BTreeMap::new();
        // Inputs may come later in file order: relax until stable (the graph is acyclic when
        // valid; a bound keeps an invalid one finite).
        for _ in 0..=self.nodes.len() {
            let mut changed = false;
            for n in &self.nodes {
                let d = n
                    .inputs
                    .values()
                    .filter_map(|r| depth.get(r.node.as_str()).map(|d| d + 1))
                    .max()
                    .unwrap_or(0)
                    .min(self.nodes.len());
                if depth.get(n.id.as_str()) != Some(&d) {
                    depth.insert(&n.id, d);
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let mut rows: BTreeMap<usize, usize> = BTreeMap::new();
        let mut placed = Vec::new();
        for n in &self.nodes {
            let d = depth.get(n.id.as_str()).copied().unwrap_or(0);
            let row = rows.entry(d).or_insert(0);
            if !self.layout.contains_key(&n.id) {
                placed.push((n.id.clone(), (d as f32 * 360.0, *row as f32 * 260.0)));
            }
            *row += 1;
        }
        self.layout.extend(placed);
    }

    /// Where the file goes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn index(&self, id: &str) -> Result<usize, EditError> {
        self.nodes
            .iter()
            .position(|n| n.id == id)
            .ok_or_else(|| EditError::NoNode(id.to_owned()))
    }

    /// Applies an edit and records it for undo (clearing redo).
    pub fn apply(&mut self, edit: Edit) -> Result<(), EditError> {
        self.perform(&edit)?;
        if self.saved.is_some_and(|s| self.undo.len() < s) {
            self.saved = None;
        }
        self.undo.push(edit);
        self.redo.clear();
        Ok(())
    }

    fn perform(&mut self, edit: &Edit) -> Result<(), EditError> {
        match edit {
            Edit::Insert { index, node, at } => {
                if self.nodes.iter().any(|n| n.id == node.id) {
                    return Err(EditError::NodeExists(node.id.clone()));
                }
                self.nodes.insert((*index).min(self.nodes.len()), node.clone());
                self.layout.insert(node.id.clone(), *at);
            }
            Edit::Remove { node, .. } => {
                let i = self.index(&node.id)?;
                self.nodes.remove(i);
                self.layout.remove(&node.id);
            }
            Edit::Param { node, name, new, .. } => {
                let i = self.index(node)?;
                match new {
                    Some(v) => self.nodes[i].params.insert(name.clone(), v.clone()),
                    None => self.nodes[i].params.remove(name),
                };
            }
            Edit::Wire { node, port, new, .. } => {
                let i = self.index(node)?;
                match new {
                    Some(r) => self.nodes[i].inputs.insert(port.clone(), r.clone()),
                    None => self.nodes[i].inputs.remove(port),
                };
            }
            Edit::Move { node, to, .. } => {
                self.index(node)?;
                self.layout.insert(node.clone(), *to);
            }
            Edit::Batch(edits) => {
                for (k, e) in edits.iter().enumerate() {
                    if let Err(err) = self.perform(e) {
                        // Leave the document as it was.
                        for done in edits[..k].iter().rev() {
                            self.perform(&done.inverse()).expect("undoing what was just done");
                        }
                        return Err(err);
                    }
                }
            }
        }
        Ok(())
    }

    /// Undoes the last edit; false when there is none.
    pub fn undo(&mut self) -> bool {
        let Some(e) = self.undo.pop() else { return false };
        self.perform(&e.inverse()).expect("an applied edit can be undone");
        self.redo.push(e);
        true
    }

    /// Redoes the last undone edit; false when there is none.
    pub fn redo(&mut self) -> bool {
        let Some(e) = self.redo.pop() else { return false };
        self.perform(&e).expect("an undone edit can be redone");
        self.undo.push(e);
        true
    }

    /// A fresh id for a node of a kind: `kind`, `kind2`, `kind3`...
    pub fn fresh_id(&self, base: &str) -> String {
        let taken: BTreeSet<&str> = self.nodes.iter().map(|n| n.id.as_str()).collect();
        if !taken.contains(base) {
            return base.to_owned();
        }
        (2..)
            .map(|k| format!("{base}{k}"))
            .find(|id| !taken.contains(id.as_str()))
            .expect("some id is free")
    }

    /// Adds a node of a registered kind (defaults for every parameter); returns its id.
    pub fn add_node(&mut self, kind: &str, at: (f32, f32)) -> Result<String, EditError> {
        if self.registry.get(kind).is_none() {
            return Err(EditError::UnknownKind(kind.to_owned()));
        }
        let id = self.fresh_id(kind);
        let node = NodeSpec {
            id: id.clone(),
            kind: kind.to_owned(),
            params: BTreeMap::new(),
            inputs: BTreeMap::new(),
        };
        self.apply(Edit::Insert {
            index: self.nodes.len(),
            node,
            at,
        })?;
        Ok(id)
    }

    /// Removes a node and every wire from it, as one undo step.
    pub fn remove_node(&mut self, id: &str) -> Result<(), EditError> {
        let index = self.index(id)?;
        let mut edits: Vec<Edit> = Vec::new();
        for n in &self.nodes {
            for (port, r) in &n.inputs {
                if r.node == id && n.id != id {
                    edits.push(Edit::Wire {
                        node: n.id.clone(),
                        port: port.clone(),
                        old: Some(r.clone()),
                        new: None,
                    });
                }
            }
        }
        edits.push(Edit::Remove {
            index,
            node: self.nodes[index].clone(),
            at: self.position(id),
        });
        self.apply(Edit::Batch(edits))
    }

    /// Wires `from` (`"node"` or `"node.port"`) into `node`'s input `port`, if the engine's
    /// type rule accepts it and it makes no cycle.
    pub fn connect(&mut self, from: &str, node: &str, port: &str) -> Result<(), EditError> {
        let r = PortRef::parse(from);
        let source = &self.nodes[self.index(&r.node)?];
        let target = &self.nodes[self.index(node)?];
        let out_kind = self
            .registry
            .get(&source.kind)
            .ok_or_else(|| EditError::UnknownKind(source.kind.clone()))?;
        let in_kind = self
            .registry
            .get(&target.kind)
            .ok_or_else(|| EditError::UnknownKind(target.kind.clone()))?;
        let outputs = out_kind.outputs();
        let out = match (output_index(outputs, r.port.as_deref()), &r.port) {
            (Some(i), _) => &outputs[i],
            (None, None) => return Err(EditError::AmbiguousOutput(r.node.clone())),
            (None, Some(p)) => {
                return Err(EditError::NoOutput {
                    node: r.node.clone(),
                    port: p.clone(),
                });
            }
        };
        let inputs = in_kind.inputs();
        let input = inputs
            .iter()
            .find(|i| i.name == port)
            .ok_or_else(|| EditError::NoInput {
                node: node.to_owned(),
                port: port.to_owned(),
            })?;
        if !can_connect(out, input) {
            return Err(EditError::WrongType {
                input: format!("{node}.{port}"),
                takes: input.ty,
                output: format!("{}.{}", r.node, out.name),
                gives: out.ty,
            });
        }
        if self.reaches(node, &r.node) {
            return Err(EditError::Cycle {
                from: port_ref_text(&r),
                node: node.to_owned(),
            });
        }
        let old = target.inputs.get(port).cloned();
        self.apply(Edit::Wire {
            node: node.to_owned(),
            port: port.to_owned(),
            old,
            new: Some(r),
        })
    }

    /// Whether `to` depends (through wires) on `from`, or is it.
    fn reaches(&self, from: &str, to: &str) -> bool {
        let mut stack = vec![to.to_owned()];
        let mut seen = BTreeSet::new();
        while let Some(n) = stack.pop() {
            if n == from {
                return true;
            }
            if !seen.insert(n.clone()) {
                continue;
            }
            if let Some(node) = self.nodes.iter().find(|x| x.id == n) {
                stack.extend(node.inputs.values().map(|r| r.node.clone()));
            }
        }
        false
    }

    /// Sets a parameter, checked against its declaration.
    pub fn set_param(&mut self, node: &str, name: &str, value: ParamValue) -> Result<(), EditError> {
        let n = &self.nodes[self.index(node)?];
        let kind = self
            .registry
            .get(&n.kind)
            .ok_or_else(|| EditError::UnknownKind(n.kind.clone()))?;
        let spec = kind.param(name).ok_or_else(|| EditError::NoParameter {
            kind: n.kind.clone(),
            name: name.to_owned(),
        })?;
        let value = spec.check(&value).map_err(|message| EditError::BadValue {
            param: format!("{node}.{name}"),
            message,
        })?;
        let old = n.params.get(name).cloned();
        if old.as_ref() == Some(&value) {
            return Ok(());
        }
        self.apply(Edit::Param {
            node: node.to_owned(),
            name: name.to_owned(),
            old,
            new: Some(value),
        })
    }

    /// Sets a parameter as part of a gesture still going on (a slider being dragged, text
    /// being typed): when the last edit set the same parameter, it is extended instead of a
    /// new undo step being added.
    pub fn set_param_continuing(&mut self, node: &str, name: &str, value: ParamValue) -> Result<(), EditError> {
        let extends = matches!(self.undo.last(), Some(Edit::Param { node: n, name: p, .. }) if n == node && p == name);
        let before = self.undo.len();
        self.set_param(node, name, value)?;
        if extends
            && self.undo.len() == before + 1
            && let Some(Edit::Param { new, .. }) = self.undo.pop()
            && let Some(Edit::Param { new: last, .. }) = self.undo.last_mut()
        {
            *last = new;
            // The step the save was at now ends elsewhere.
            if self.saved == Some(self.undo.len()) {
                self.saved = None;
            }
        }
        Ok(())
    }

    /// Which output of its source node a reference names (see [`output_index`]).
    pub fn source_output(&self, r: &PortRef) -> Option<usize> {
        let kind = self.registry.get(&self.node(&r.node)?.kind)?;
        output_index(kind.outputs(), r.port.as_deref())
    }

    /// Removes the wire into `node`'s input `port`.
    pub fn disconnect(&mut self, node: &str, port: &str) -> Result<(), EditError> {
        let n = &self.nodes[self.index(node)?];
        let Some(old) = n.inputs.get(port).cloned() else {
            return Err(EditError::NoWire(format!("{node}.{port}")));
        };
        self.apply(Edit::Wire {
            node: node.to_owned(),
            port: port.to_owned(),
            old: Some(old),
            new: None,
        })
    }

    /// Moves a node.
    pub fn move_node(&mut self, node: &str, to: (f32, f32)) -> Result<(), EditError> {
        let from = self.position(node);
        self.apply(Edit::Move {
            node: node.to_owned(),
            from,
            to,
        })
    }

    /// Copies nodes (with the wires among them; wires from outside are kept too).
    pub fn copy(&self, ids: &[&str]) -> Clipboard {
        Clipboard {
            nodes: self
                .nodes
                .iter()
                .filter(|n| ids.contains(&n.id.as_str()))
                .map(|n| (n.clone(), self.position(&n.id)))
                .collect(),
        }
    }

    /// Pastes copied nodes under fresh ids, moved by `offset`, as one undo step; wires among
    /// them follow the new ids. Returns the new ids.
    pub fn paste(&mut self, clip: &Clipboard, offset: (f32, f32)) -> Result<Vec<String>, EditError> {
        let mut renamed: BTreeMap<String, String> = BTreeMap::new();
        let mut taken: BTreeSet<String> = self.nodes.iter().map(|n| n.id.clone()).collect();
        for (n, _) in &clip.nodes {
            let id = (1..)
                .map(|k| {
                    if k == 1 {
                        format!("{}_copy", n.id)
                    } else {
                        format!("{}_copy{k}", n.id)
                    }
                })
                .find(|id| !taken.contains(id))
                .expect("some id is free");
            taken.insert(id.clone());
            renamed.insert(n.id.clone(), id);
        }
        let mut edits = Vec::new();
        for (k, (n, at)) in clip.nodes.iter().enumerate() {
            let mut node = n.clone();
            node.id = renamed[&n.id].clone();
            for r in node.inputs.values_mut() {
                if let Some(new) = renamed.get(&r.node) {
                    r.node = new.clone();
                }
            }
            node.inputs.retain(|_, r| taken.contains(&r.node));
            edits.push(Edit::Insert {
                index: self.nodes.len() + k,
                node,
                at: (at.0 + offset.0, at.1 + offset.1),
            });
        }
        self.apply(Edit::Batch(edits))?;
        Ok(clip.nodes.iter().map(|(n, _)| renamed[&n.id].clone()).collect())
    }

    /// Whether the document differs from the file it was read from.
    pub fn is_modified(&self) -> bool {
        self.saved != Some(self.undo.len()) || self.original.is_none()
    }

    /// Records that [`Self::text`] was just written to the file: it becomes the text an
    /// unmodified document saves.
    pub fn mark_saved(&mut self) {
        self.original = Some(self.text());
        self.saved = Some(self.undo.len());
    }

    /// Whether there is an edit to undo / to redo.
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    /// See [`Self::can_undo`].
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// The registry the document checks against.
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// A node by id.
    pub fn node(&self, id: &str) -> Option<&NodeSpec> {
        self.nodes.iter().find(|n| n.id == id)
    }

    /// The file's text: its own text, byte for byte, when nothing changed; otherwise the graph
    /// written out (with the layout).
    pub fn text(&self) -> String {
        match &self.original {
            Some(t) if self.saved == Some(self.undo.len()) => t.clone(),
            _ => sample_graph_file::write(
                &sample_engine::GraphSpec {
                    nodes: self.nodes.clone(),
                },
                &self.layout,
            ),
        }
    }
}

#[cfg(test)]
mod tests;
