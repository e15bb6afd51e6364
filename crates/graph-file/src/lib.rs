//! The graph file format: RON, versioned and strict. The only crate that derives
//! `Deserialize` for graph documents; the engine's runtime types stay free to change.
//!
//! ```ron
//! (
//!     format: 1,
//!     nodes: {
//!         "mesh": (kind: "load", params: {"path": "meshes/dip40.obj"}),
//!         "blur": (kind: "region_blur", inputs: {"moments": "zernike"}),
//!     },
//!     layout: {"mesh": (0.0, 0.0)},
//! )
//! ```
//!
//! Nodes are keyed by id; each has its kind, its parameters as `name: value` pairs and its
//! inputs by reference (`"node"` or `"node.port"`). The optional layout (editor positions)
//! survives a round trip. Strictness that RON does not give by default: unknown fields and
//! duplicate keys are errors, a UTF-8 BOM is stripped, and every error points at
//! `file:line:column`.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use sample_engine::{Graph, GraphError, GraphSpec, NodeSpec, ParamKind, ParamValue, PortRef, Registry};
use serde::Deserialize;
use serde::de::{self, MapAccess, Visitor};

/// The format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// An error in a graph file, with its place.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}:{line}:{column}: {message}", path.display())]
pub struct FileError {
    /// The graph file.
    pub path: PathBuf,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

/// A map that refuses duplicate keys (RON and serde keep the last one silently).
#[derive(Debug)]
struct UniqueMap<V>(Vec<(String, V)>);

impl<V> Default for UniqueMap<V> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<'de, V: Deserialize<'de>> Deserialize<'de> for UniqueMap<V> {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V2<V>(std::marker::PhantomData<V>);
        impl<'de, V: Deserialize<'de>> Visitor<'de> for V2<V> {
            type Value = UniqueMap<V>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a map with string keys")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out: Vec<(String, V)> = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    if out.iter().any(|(k, _)| *k == key) {
                        return Err(de::Error::custom(format!("duplicate key `{key}`")));
                    }
                    let value = map.next_value()?;
                    out.push((key, value));
                }
                Ok(UniqueMap(out))
            }
        }
        d.deserialize_map(V2(std::marker::PhantomData))
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Document {
    format: u32,
    nodes: UniqueMap<NodeDoc>,
    #[serde(default)]
    layout: UniqueMap<(f32, f32)>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NodeDoc {
    kind: String,
    #[serde(default)]
    params: UniqueMap<ron::Value>,
    #[serde(default)]
    inputs: UniqueMap<String>,
}

/// A parsed graph file.
#[derive(Clone, Debug)]
pub struct GraphFile {
    /// Where it was read from (relative paths inside resolve against its folder).
    pub path: PathBuf,
    /// Its text, for locating validation errors.
    pub source: String,
    /// The graph, nodes in file order.
    pub spec: GraphSpec,
    /// Editor positions by node id.
    pub layout: BTreeMap<String, (f32, f32)>,
}

impl GraphFile {
    /// The folder relative paths resolve against.
    pub fn base_dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// Points a validation error at the node (or its parameter or input) it names.
    pub fn locate(&self, error: &GraphError) -> FileError {
        let (node, detail): (&str, Option<&str>) = match error {
            GraphError::DuplicateId(n) | GraphError::Cycle(n) => (n, None),
            GraphError::UnknownKind { node, .. } => (node, Some("kind")),
            GraphError::UnknownParam { node, param, .. } | GraphError::BadParam { node, param, .. } => {
                (node, Some(param))
            }
            GraphError::UnknownPort { node, port, .. }
            | GraphError::MissingInput { node, port }
            | GraphError::Dangling { node, port, .. }
            | GraphError::AmbiguousOutput { node, port, .. }
            | GraphError::TypeMismatch { node, port, .. } => (node, Some(port)),
        };
        let (line, column) = self.position_of(node, detail);
        FileError {
            path: self.path.clone(),
            line,
            column,
            message: error.to_string(),
        }
    }

    /// Line and column of `"node"` as a key, then of `detail` after it (1-based; 1:1 when
    /// not found).
    fn position_of(&self, node: &str, detail: Option<&str>) -> (usize, usize) {
        let s = &self.source;
        let Some(at) = find_key(s, node, 0) else { return (1, 1) };
        let at = detail
            .and_then(|d| find_key(s, d, at).or_else(|| s[at..].find(d).map(|i| at + i)))
            .unwrap_or(at);
        line_col(s, at)
    }
}

/// Byte offset of `"key"` (or a bare `key`) followed by `:` at or after `from`.
fn find_key(s: &str, key: &str, from: usize) -> Option<usize> {
    let quoted = format!("\"{key}\"");
    let mut start = from;
    while let Some(i) = s[start..].find(&quoted) {
        let at = start + i;
        if s[at + quoted.len()..].trim_start().starts_with(':') {
            return Some(at);
        }
        start = at + quoted.len();
    }
    None
}

fn line_col(s: &str, offset: usize) -> (usize, usize) {
    let before = &s[..offset.min(s.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.chars().count(), |nl| before[nl + 1..].chars().count())
        + 1;
    (line, column)
}

/// A RON error in words a graph's author uses (the format's names, not this crate's types).
fn in_words(code: &ron::error::Error) -> String {
    use ron::error::Error as E;
    let place = |outer: &Option<String>| match outer.as_deref() {
        Some("Document") | None => "at the top of the file".to_owned(),
        Some("NodeDoc") => "in a node".to_owned(),
        Some(other) => format!("in `{other}`"),
    };
    let list = |names: &[&str]| names.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ");
    match code {
        E::ExpectedComma => "expected a `,` between two entries (or a closing bracket)".into(),
        E::ExpectedString => "expected a quoted string here (names, kinds, paths and references are quoted)".into(),
        E::ExpectedMapColon => "expected a `:` between a key and its value".into(),
        E::ExpectedMapEnd => "expected `}` closing a `{ ... }` map".into(),
        E::ExpectedStructLikeEnd => "expected `)` closing a `( ... )` group".into(),
        E::ExpectedArrayEnd => "expected `]` closing a `[ ... ]` list".into(),
        E::ExpectedMap => "expected a `{ ... }` map".into(),
        E::ExpectedStructLike | E::ExpectedNamedStructLike(_) => "expected a `( ... )` group".into(),
        E::ExpectedInteger => "expected a whole number".into(),
        E::ExpectedFloat => "expected a number".into(),
        E::ExpectedBoolean => "expected true or false".into(),
        E::ExpectedStringEnd => "a string is not closed: expected a `\"`".into(),
        E::Eof => "the file ends too early: a bracket or a string is not closed".into(),
        E::TrailingCharacters => "unexpected text after the graph's closing `)`".into(),
        E::ExceededRecursionLimit => {
            "brackets nested too deeply (a graph file needs a few levels, not hundreds)".into()
        }
        E::ExpectedIdentifier => {
            "expected a field name here (such as `kind`, `params` or `inputs`), or a `)` closing the group before it"
                .into()
        }
        E::UnexpectedChar(c) => format!("unexpected character `{c}`"),
        E::NoSuchStructField { expected, found, outer } => {
            let suggestion = sample_engine::suggest(found, expected.iter().copied())
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            format!(
                "unknown field `{found}` {}{suggestion}; the fields are {}",
                place(outer),
                list(expected)
            )
        }
        E::MissingStructField { field, outer } => format!("missing field `{field}` {}", place(outer)),
        E::DuplicateStructField { field, outer } => format!("field `{field}` given twice {}", place(outer)),
        other => other.to_string(),
    }
}

/// The line an error is on and a caret under its column, for the message.
fn quote_line(text: &str, line: usize, column: usize) -> String {
    let Some(source) = text.lines().nth(line.saturating_sub(1)) else {
        return String::new();
    };
    let number = line.to_string();
    let pad = " ".repeat(number.len());
    let caret = " ".repeat(column.saturating_sub(1));
    format!("\n{pad} |\n{number} | {source}\n{pad} | {caret}^")
}

fn param_value(v: &ron::Value) -> Result<ParamValue, String> {
    use ron::Value as V;
    Ok(match v {
        V::Bool(b) => ParamValue::Bool(*b),
        V::String(s) => ParamValue::Text(s.clone()),
        V::Number(n) => match n {
            ron::Number::F32(x) => ParamValue::Float(f64::from(x.get())),
            ron::Number::F64(x) => ParamValue::Float(x.get()),
            other => match other.into_f64() {
                x if x.fract() == 0.0 && x.abs() < 9.0e15 => ParamValue::Int(x as i64),
                x => ParamValue::Float(x),
            },
        },
        V::Seq(items) => {
            let coordinates: Option<Vec<f64>> = items
                .iter()
                .map(|c| match c {
                    V::Number(n) => Some(n.into_f64()),
                    _ => None,
                })
                .collect();
            match coordinates.as_deref() {
                Some(&[x, y, z]) if [x, y, z].iter().all(|c| c.is_finite()) => ParamValue::Point([x, y, z]),
                _ => return Err("a list is a point: three finite numbers [x, y, z]".into()),
            }
        }
        _ => return Err("a parameter is true or false, a number, a quoted string or a point [x, y, z]".into()),
    })
    .and_then(|v| match v {
        ParamValue::Float(x) if !x.is_finite() => Err(format!("{x} is not a finite number")),
        v => Ok(v),
    })
}

/// Parses a graph file's text; `path` names it in errors.
pub fn parse(path: &Path, text: &str) -> Result<GraphFile, FileError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let err = |line: usize, column: usize, message: String| FileError {
        path: path.to_owned(),
        line,
        column,
        message,
    };
    let doc: Document = ron::from_str(text).map_err(|e| {
        let (line, column) = (e.span.start.line, e.span.start.col);
        err(
            line,
            column,
            format!("{}{}", in_words(&e.code), quote_line(text, line, column)),
        )
    })?;
    if doc.format != FORMAT_VERSION {
        let (l, c) = find_key(text, "format", 0)
            .or_else(|| text.find("format"))
            .map_or((1, 1), |o| line_col(text, o));
        return Err(err(
            l,
            c,
            format!(
                "format {} is not supported (this build reads format {FORMAT_VERSION})",
                doc.format
            ),
        ));
    }
    let mut nodes = Vec::with_capacity(doc.nodes.0.len());
    for (id, n) in doc.nodes.0 {
        let mut params = BTreeMap::new();
        for (name, v) in n.params.0 {
            let value = param_value(&v).map_err(|m| {
                let (l, c) = find_key(text, &id, 0)
                    .and_then(|at| find_key(text, &name, at))
                    .map_or((1, 1), |o| line_col(text, o));
                err(l, c, format!("node `{id}`: parameter `{name}`: {m}"))
            })?;
            params.insert(name, value);
        }
        let inputs = n
            .inputs
            .0
            .into_iter()
            .map(|(port, r)| (port, PortRef::parse(&r)))
            .collect();
        nodes.push(NodeSpec {
            id,
            kind: n.kind,
            params,
            inputs,
        });
    }
    Ok(GraphFile {
        path: path.to_owned(),
        source: text.to_owned(),
        spec: GraphSpec { nodes },
        layout: doc.layout.0.into_iter().collect(),
    })
}

/// Reads and parses a graph file.
pub fn read(path: &Path) -> Result<GraphFile, FileError> {
    parse_bytes(path, read_bytes(path)?)
}

/// A graph file's bytes, refused unless it is a regular file (a FIFO would block the read
/// forever and a device never end it). `run`, `check`, `watch` and `edit` all read through it.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, FileError> {
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
        return Err(FileError {
            path: path.to_owned(),
            line: 1,
            column: 1,
            message: "cannot read: not a regular file (a folder, FIFO or device)".into(),
        });
    }
    std::fs::read(path).map_err(|e| FileError {
        path: path.to_owned(),
        line: 1,
        column: 1,
        message: format!("cannot read: {e}"),
    })
}

/// Parses a graph file's bytes (already read, as `sample watch` does once they settle).
pub fn parse_bytes(path: &Path, bytes: Vec<u8>) -> Result<GraphFile, FileError> {
    let text = String::from_utf8(bytes).map_err(|e| {
        let (line, column) = line_col(
            &String::from_utf8_lossy(&e.as_bytes()[..e.utf8_error().valid_up_to()]),
            usize::MAX,
        );
        FileError {
            path: path.to_owned(),
            line,
            column,
            message: "the file is not valid UTF-8".into(),
        }
    })?;
    parse(path, &text)
}

fn quote(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Writes a graph in the file format (nodes in order, then the layout).
pub fn write(spec: &GraphSpec, layout: &BTreeMap<String, (f32, f32)>) -> String {
    let mut out = format!("(\n    format: {FORMAT_VERSION},\n    nodes: {{\n");
    for n in &spec.nodes {
        out.push_str(&format!(
            "        {}: (\n            kind: {},\n",
            quote(&n.id),
            quote(&n.kind)
        ));
        if !n.params.is_empty() {
            out.push_str("            params: {");
            let ps: Vec<String> = n
                .params
                .iter()
                .map(|(k, v)| {
                    let v = match v {
                        ParamValue::Text(s) | ParamValue::Path(s) => quote(s),
                        other => other.to_string(),
                    };
                    format!("{}: {v}", quote(k))
                })
                .collect();
            out.push_str(&ps.join(", "));
            out.push_str("},\n");
        }
        if !n.inputs.is_empty() {
            out.push_str("            inputs: {");
            let is: Vec<String> = n
                .inputs
                .iter()
                .map(|(k, r)| {
                    let target = match &r.port {
                        Some(p) => format!("{}.{p}", r.node),
                        None => r.node.clone(),
                    };
                    format!("{}: {}", quote(k), quote(&target))
                })
                .collect();
            out.push_str(&is.join(", "));
            out.push_str("},\n");
        }
        out.push_str("        ),\n");
    }
    out.push_str("    },\n");
    if !layout.is_empty() {
        out.push_str("    layout: {\n");
        for (id, (x, y)) in layout {
            out.push_str(&format!("        {}: ({x:?}, {y:?}),\n", quote(id)));
        }
        out.push_str("    },\n");
    }
    out.push_str(")\n");
    out
}

/// Why a `--set` argument is refused; each message starts with the argument.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OverrideError {
    /// Not of the form `NODE.PARAM=VALUE`.
    #[error("{arg}: expected NODE.PARAM=VALUE")]
    Shape {
        /// The argument.
        arg: String,
    },
    /// The value is not a RON literal.
    #[error("{arg}: `{value}` is not a value: {why} (text is quoted: NODE.PARAM='\"text\"')")]
    NotAValue {
        /// The argument.
        arg: String,
        /// Its value part.
        value: String,
        /// What the parser expected, in words.
        why: String,
    },
    /// A literal no parameter takes (a list that is not a point, say).
    #[error("{arg}: parameter `{param}` of node `{node}`: {why}")]
    BadValue {
        /// The argument.
        arg: String,
        /// The node it names.
        node: String,
        /// The parameter it names.
        param: String,
        /// What is wrong with the value.
        why: String,
    },
}

/// Parses `NODE.PARAM=VALUE` (VALUE a RON literal: `0.2`, `true`, `"text"`).
pub fn parse_override(s: &str) -> Result<(String, String, ParamValue), OverrideError> {
    let shape = || OverrideError::Shape { arg: s.to_owned() };
    let (target, value) = s.split_once('=').ok_or_else(shape)?;
    let (node, param) = target.split_once('.').ok_or_else(shape)?;
    let v: ron::Value = ron::from_str(value).map_err(|e| OverrideError::NotAValue {
        arg: s.to_owned(),
        value: value.to_owned(),
        why: in_words(&e.code),
    })?;
    let value = param_value(&v).map_err(|why| OverrideError::BadValue {
        arg: s.to_owned(),
        node: node.to_owned(),
        param: param.to_owned(),
        why,
    })?;
    Ok((node.to_owned(), param.to_owned(), value))
}

/// `NODE.PARAM=VALUE` with VALUE taken as text, when the graph's node NODE has a text or path
/// parameter PARAM.
fn unquoted_text(arg: &str, spec: &GraphSpec, registry: &Registry) -> Option<(String, String, ParamValue)> {
    let (target, value) = arg.split_once('=')?;
    let (node, param) = target.split_once('.')?;
    let kind = registry.get(&spec.nodes.iter().find(|n| n.id == node)?.kind)?;
    let spec = kind.params().iter().find(|p| p.name == param)?;
    matches!(spec.kind, ParamKind::Text | ParamKind::Path)
        .then(|| (node.to_owned(), param.to_owned(), ParamValue::Text(value.to_owned())))
}

/// Parses a graph file's bytes, applies `--set` overrides, resolves paths against the file's
/// folder and validates; every problem is a message with `file:line:col`.
pub fn prepare(
    path: &Path,
    bytes: Vec<u8>,
    sets: &[String],
    registry: &Registry,
) -> Result<(GraphFile, Graph), Vec<String>> {
    let mut file = parse_bytes(path, bytes).map_err(|e| vec![e.to_string()])?;
    // Which parameters the command line set, to point their errors at the argument.
    let mut from_command_line: Vec<(String, String, &str)> = Vec::new();
    for s in sets {
        let (node, param, value) = match parse_override(s) {
            Ok(parsed) => parsed,
            // Unquoted text for a text or path parameter (`--set mesh.path=part.obj`: the
            // shell has eaten the quotes, or there were none) is taken as it is.
            Err(e @ (OverrideError::NotAValue { .. } | OverrideError::BadValue { .. })) => {
                unquoted_text(s, &file.spec, registry).ok_or_else(|| vec![format!("--set {e}")])?
            }
            Err(e) => return Err(vec![format!("--set {e}")]),
        };
        let Some(n) = file.spec.nodes.iter_mut().find(|n| n.id == node) else {
            let ids = file.spec.nodes.iter().map(|n| n.id.as_str());
            let suggestion = sample_engine::suggest(&node, ids)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            return Err(vec![format!(
                "--set {s}: {} has no node `{node}`{suggestion}",
                path.display()
            )]);
        };
        n.params.insert(param.clone(), value);
        from_command_line.push((node, param, s.as_str()));
    }
    let set_by_command_line = |node: &str, param: &str| {
        from_command_line
            .iter()
            .rev()
            .find(|(n, p, _)| n == node && p == param)
            .map(|(_, _, s)| *s)
    };
    // Paths are relative to the graph file.
    let base = file.base_dir().to_owned();
    for n in &mut file.spec.nodes {
        let Some(kind) = registry.get(&n.kind) else { continue };
        for p in kind.params() {
            if p.kind != ParamKind::Path {
                continue;
            }
            if let Some(ParamValue::Text(s) | ParamValue::Path(s)) = n.params.get(p.name) {
                let resolved: PathBuf = if Path::new(s).is_absolute() {
                    PathBuf::from(s)
                } else {
                    base.join(s)
                };
                n.params.insert(
                    p.name.to_owned(),
                    ParamValue::Path(resolved.to_string_lossy().into_owned()),
                );
            }
        }
    }
    let graph = Graph::build(&file.spec, registry).map_err(|errors| {
        errors
            .iter()
            .map(|e| match e {
                GraphError::BadParam { node, param, why } => match set_by_command_line(node, param) {
                    Some(s) => format!("--set {s}: parameter `{param}` of node `{node}`: {why}"),
                    None => file.locate(e).to_string(),
                },
                GraphError::UnknownParam {
                    node,
                    param,
                    suggestion,
                } => match set_by_command_line(node, param) {
                    Some(s) => format!(
                        "--set {s}: node `{node}` has no parameter `{param}`{}",
                        suggestion
                            .as_ref()
                            .map(|s| format!(" (did you mean `{s}`?)"))
                            .unwrap_or_default()
                    ),
                    None => file.locate(e).to_string(),
                },
                e => file.locate(e).to_string(),
            })
            .collect::<Vec<_>>()
    })?;
    let overwrites = inputs_overwritten(&file, &graph);
    if overwrites.is_empty() {
        Ok((file, graph))
    } else {
        Err(overwrites)
    }
}

/// A node that writes a file another node reads (a `save` over the graph's own mesh): the run
/// would destroy its input and, under `watch`, read its own output back forever.
fn inputs_overwritten(file: &GraphFile, graph: &Graph) -> Vec<String> {
    let mut read: Vec<(PathBuf, &str)> = Vec::new();
    for &i in graph.order() {
        let node = graph.node(i);
        read.extend(
            node.kind
                .reads(&node.params)
                .iter()
                .map(|p| (sample_engine::paths::canonical(p), node.id.as_str())),
        );
    }
    let mut problems = Vec::new();
    for &i in graph.order() {
        let node = graph.node(i);
        for written in node.kind.writes(&node.params) {
            let target = sample_engine::paths::canonical(&written);
            if let Some((_, reader)) = read.iter().find(|(r, _)| *r == target) {
                let (line, column) = file.position_of(&node.id, Some("path"));
                problems.push(
                    FileError {
                        path: file.path.clone(),
                        line,
                        column,
                        message: format!(
                            "node `{}` would write {}, which node `{reader}` reads: choose another path \
                             (refusing to overwrite the graph's own input)",
                            node.id,
                            written.display()
                        ),
                    }
                    .to_string(),
                );
            }
        }
    }
    problems
}

#[cfg(test)]
mod tests;
