//! What a node kind declares: a stable id and a version, typed input and output ports,
//! parameters with type, default, range and a doc line, and how it evaluates. Kinds are
//! registered explicitly in a [`Registry`] that is passed around (nothing registers itself
//! before `main`).

use std::collections::BTreeMap;
use std::fmt;
use std::sync::Arc;

use crate::context::Context;
use crate::error::{NodeError, RegistryError};
use crate::value::{Decoder, Value};

/// A named, typed port. Types are names compared for equality (`"Mesh"`, `"Moments"`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PortSpec {
    /// The port's name, as files refer to it.
    pub name: &'static str,
    /// The value type flowing through it.
    pub ty: &'static str,
    /// One line for `sample nodes` and the editor.
    pub doc: &'static str,
}

impl PortSpec {
    /// A port with a name, a type and a line of documentation.
    pub const fn new(name: &'static str, ty: &'static str, doc: &'static str) -> Self {
        Self { name, ty, doc }
    }
}

/// The single rule for wires, used by validation and by the editor alike.
pub fn can_connect(from: &PortSpec, to: &PortSpec) -> bool {
    from.ty == to.ty
}

/// Which of a node's outputs a reference names: the named one, or with no name the only one
/// (`None` for an unknown name or an ambiguous reference). Validation and the editor share it.
pub fn output_index(outputs: &[PortSpec], port: Option<&str>) -> Option<usize> {
    match port {
        Some(p) => outputs.iter().position(|o| o.name == p),
        None => (outputs.len() == 1).then_some(0),
    }
}

/// What values a parameter takes.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamKind {
    /// true or false.
    Bool,
    /// An integer in `min..=max`.
    Int {
        /// Smallest allowed.
        min: i64,
        /// Largest allowed.
        max: i64,
    },
    /// A number in `min..=max`.
    Float {
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
    },
    /// Free text.
    Text,
    /// A file path, relative to the graph file.
    Path,
    /// A vertex of the node's mesh: its index, or a point `[x, y, z]` (mesh units) that stands
    /// for the vertex nearest the surface point nearest it.
    Vertex,
}

/// A parameter's value.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// A boolean.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A number.
    Float(f64),
    /// Text.
    Text(String),
    /// A path.
    Path(String),
    /// A point `[x, y, z]`.
    Point([f64; 3]),
}

/// What a [`ParamKind::Vertex`] parameter names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VertexParam {
    /// A vertex index.
    Index(u32),
    /// A point: the vertex nearest the surface point nearest it.
    Point([f64; 3]),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Int(i) => write!(f, "{i}"),
            ParamValue::Float(x) => write!(f, "{x:?}"),
            ParamValue::Text(s) | ParamValue::Path(s) => write!(f, "{s:?}"),
            ParamValue::Point([x, y, z]) => write!(f, "[{x:?}, {y:?}, {z:?}]"),
        }
    }
}

/// A declared parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// Its name, as files refer to it.
    pub name: &'static str,
    /// What it takes.
    pub kind: ParamKind,
    /// Its value when a graph does not set it.
    pub default: ParamValue,
    /// One line for `sample nodes` and the editor.
    pub doc: &'static str,
}

impl ParamSpec {
    /// A boolean parameter.
    pub fn bool(name: &'static str, default: bool, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Bool,
            default: ParamValue::Bool(default),
            doc,
        }
    }
    /// An integer parameter in `range`.
    pub fn int(name: &'static str, default: i64, range: std::ops::RangeInclusive<i64>, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Int {
                min: *range.start(),
                max: *range.end(),
            },
            default: ParamValue::Int(default),
            doc,
        }
    }
    /// A number parameter in `range`.
    pub fn float(name: &'static str, default: f64, range: std::ops::RangeInclusive<f64>, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Float {
                min: *range.start(),
                max: *range.end(),
            },
            default: ParamValue::Float(default),
            doc,
        }
    }
    /// A text parameter.
    pub fn text(name: &'static str, default: &str, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Text,
            default: ParamValue::Text(default.to_owned()),
            doc,
        }
    }
    /// A path parameter, empty unless a graph sets it.
    pub fn path(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Path,
            default: ParamValue::Path(String::new()),
            doc,
        }
    }
    /// A parameter naming a vertex by index or by position; vertex 0 unless a graph sets it.
    pub fn vertex(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            kind: ParamKind::Vertex,
            default: ParamValue::Int(0),
            doc,
        }
    }
    /// Checks a value against the kind and range; integers are accepted where numbers are.
    pub fn check(&self, value: &ParamValue) -> Result<ParamValue, ParamError> {
        match (&self.kind, value) {
            (ParamKind::Bool, ParamValue::Bool(_)) | (ParamKind::Text, ParamValue::Text(_)) => Ok(value.clone()),
            (ParamKind::Path, ParamValue::Path(_)) => Ok(value.clone()),
            (ParamKind::Path, ParamValue::Text(s)) => Ok(ParamValue::Path(s.clone())),
            (ParamKind::Int { min, max }, ParamValue::Int(i)) => {
                if (min..=max).contains(&i) {
                    Ok(value.clone())
                } else {
                    Err(ParamError::OutOfRange(out_of_range(
                        *i as f64,
                        *min as f64,
                        *max as f64,
                    )))
                }
            }
            (ParamKind::Float { min, max }, ParamValue::Float(_) | ParamValue::Int(_)) => {
                let x = match value {
                    ParamValue::Float(x) => *x,
                    ParamValue::Int(i) => *i as f64,
                    _ => unreachable!("matched above"),
                };
                if x.is_finite() && x >= *min && x <= *max {
                    Ok(ParamValue::Float(x))
                } else {
                    Err(ParamError::OutOfRange(out_of_range(x, *min, *max)))
                }
            }
            (ParamKind::Vertex, ParamValue::Int(i)) => {
                if (0..=i64::from(u32::MAX)).contains(i) {
                    Ok(value.clone())
                } else {
                    Err(ParamError::NoSuchVertex(*i))
                }
            }
            (ParamKind::Vertex, ParamValue::Point(p)) => {
                if p.iter().all(|c| c.is_finite()) {
                    Ok(value.clone())
                } else {
                    Err(ParamError::NotAPoint(value.to_string()))
                }
            }
            (kind, v) => Err(ParamError::WrongKind {
                expected: describe(kind),
                found: v.to_string(),
            }),
        }
    }
}

/// Why a parameter value is refused ([`ParamSpec::check`]), in words a user reads.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParamError {
    /// A number outside the parameter's range: the value and the range, in words.
    #[error("{0}")]
    OutOfRange(String),
    /// A vertex index that cannot exist.
    #[error("vertex {0} does not exist: an index is a whole number from 0 to {max}", max = u32::MAX)]
    NoSuchVertex(i64),
    /// A point with a coordinate that is not a finite number.
    #[error("{0} is not a point: every coordinate must be a finite number")]
    NotAPoint(String),
    /// A value of another kind (text for a number, say).
    #[error("expected {expected}, found {found}")]
    WrongKind {
        /// What the parameter takes, in words.
        expected: String,
        /// The value given.
        found: String,
    },
}

/// A range in words: `from 0 to 1000000`, or `0 or more` when the top is a sentinel (1e15
/// and up).
fn range(min: f64, max: f64) -> String {
    if max >= 1e15 {
        format!("{min} or more")
    } else {
        format!("from {min} to {max}")
    }
}

/// Why `x` is refused by a range check.
fn out_of_range(x: f64, min: f64, max: f64) -> String {
    if !x.is_finite() {
        format!("{x} is not a finite number")
    } else if x < min {
        format!("{x} is less than {min}, the least allowed")
    } else {
        format!("{x} is more than {max}, the most allowed")
    }
}

/// What a parameter of this kind takes, in words (not the Rust type).
fn describe(kind: &ParamKind) -> String {
    match kind {
        ParamKind::Bool => "true or false".into(),
        ParamKind::Int { min, max } => format!("a whole number {}", range(*min as f64, *max as f64)),
        ParamKind::Float { min, max } => format!("a number {}", range(*min, *max)),
        ParamKind::Text => "a string (quoted)".into(),
        ParamKind::Path => "a path (a quoted string)".into(),
        ParamKind::Vertex => "a vertex index (a whole number, 0 or more) or a point [x, y, z]".into(),
    }
}

/// The parameter values a node evaluates with: every declared parameter, defaults filled in.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Params(pub BTreeMap<String, ParamValue>);

impl Params {
    /// A boolean parameter.
    pub fn bool(&self, name: &str) -> Result<bool, UndeclaredParam> {
        match self.0.get(name) {
            Some(ParamValue::Bool(b)) => Ok(*b),
            _ => Err(UndeclaredParam::new(name, "a boolean")),
        }
    }
    /// An integer parameter.
    pub fn int(&self, name: &str) -> Result<i64, UndeclaredParam> {
        match self.0.get(name) {
            Some(ParamValue::Int(i)) => Ok(*i),
            _ => Err(UndeclaredParam::new(name, "a whole number")),
        }
    }
    /// A number parameter.
    pub fn float(&self, name: &str) -> Result<f64, UndeclaredParam> {
        match self.0.get(name) {
            Some(ParamValue::Float(x)) => Ok(*x),
            Some(ParamValue::Int(i)) => Ok(*i as f64),
            _ => Err(UndeclaredParam::new(name, "a number")),
        }
    }
    /// A vertex parameter: an index or a point.
    pub fn vertex(&self, name: &str) -> Result<VertexParam, UndeclaredParam> {
        match self.0.get(name) {
            Some(ParamValue::Int(i)) if (0..=i64::from(u32::MAX)).contains(i) => Ok(VertexParam::Index(*i as u32)),
            Some(ParamValue::Point(p)) => Ok(VertexParam::Point(*p)),
            _ => Err(UndeclaredParam::new(name, "a vertex")),
        }
    }
    /// A text or path parameter.
    pub fn text(&self, name: &str) -> Result<&str, UndeclaredParam> {
        match self.0.get(name) {
            Some(ParamValue::Text(s) | ParamValue::Path(s)) => Ok(s),
            _ => Err(UndeclaredParam::new(name, "text")),
        }
    }
}

/// A kind read a parameter its spec does not declare (or declares with another type). Graphs
/// fill every declared parameter with its default, so this is a defect in the kind: it fails
/// the node with this message rather than fall back on a second, hidden default.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("parameter `{name}` is not declared as {expected} by its node kind")]
pub struct UndeclaredParam {
    name: String,
    expected: &'static str,
}

impl UndeclaredParam {
    fn new(name: &str, expected: &'static str) -> Self {
        Self {
            name: name.to_owned(),
            expected,
        }
    }
}

impl From<UndeclaredParam> for String {
    fn from(e: UndeclaredParam) -> String {
        e.to_string()
    }
}

/// Everything a node kind declares.
#[derive(Clone, Debug, PartialEq)]
pub struct KindSpec {
    /// Stable id, as graph files name it (`"load"`, `"heightmap"`).
    pub id: &'static str,
    /// Bumped whenever the kind's results change for the same inputs: old cache entries then
    /// stop matching.
    pub version: u32,
    /// One line for `sample nodes`.
    pub doc: &'static str,
    /// Input ports, in the order `eval` receives them.
    pub inputs: Vec<PortSpec>,
    /// Output ports, in the order `eval` returns them.
    pub outputs: Vec<PortSpec>,
    /// Parameters.
    pub params: Vec<ParamSpec>,
}

/// A node kind: its declaration and how it evaluates.
pub trait NodeKind: Send + Sync {
    /// The declaration.
    fn spec(&self) -> KindSpec;

    /// Computes the outputs from the inputs; an error is the node's failure message. Long
    /// kinds call `ctx.check()?` between chunks of work and report `ctx.progress`.
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError>;

    /// What the node reads besides its inputs and parameters (a file's content, say), as a
    /// fingerprint that enters its cache key. The engine never reads files itself.
    fn external_fingerprint(&self, _params: &Params) -> Result<Option<crate::Fingerprint>, NodeError> {
        Ok(None)
    }

    /// The files the node reads (not those it writes): what `sample watch` watches.
    fn reads(&self, _params: &Params) -> Vec<std::path::PathBuf> {
        Vec::new()
    }

    /// The files the node writes: a graph that writes one of the files it reads is refused
    /// before it runs (it would overwrite its own input, then chase it under `watch`).
    fn writes(&self, _params: &Params) -> Vec<std::path::PathBuf> {
        Vec::new()
    }

    /// True for kinds that act outside the process (writing a file): a cached result is
    /// loaded and its values' [`crate::PortValue::still_valid`] checked before it is trusted.
    fn has_effects(&self) -> bool {
        false
    }

    /// Builds ahead, from the node's input values, what its next evaluation would build first
    /// (an index, a memo of work a parameter change does not redo), so that an edit is answered
    /// at once: called by long-lived callers between evaluations ([`crate::Evaluation::prepare`])
    /// on nodes whose result came from the cache. Never changes a result. True when it
    /// built something; the default does nothing.
    fn prepare(&self, _inputs: &[Value], _params: &Params, _ctx: &Context<'_>) -> Result<bool, NodeError> {
        Ok(false)
    }
}

/// A registered kind: its declaration, read once when it is registered, beside its behaviour.
/// The evaluator's hot loop reads ids, versions and ports from here, never rebuilding them.
pub struct Kind {
    spec: KindSpec,
    behaviour: Arc<dyn NodeKind>,
}

impl fmt::Debug for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Kind")
            .field("id", &self.spec.id)
            .finish_non_exhaustive()
    }
}

impl Kind {
    /// Reads a behaviour's declaration once.
    pub fn new(behaviour: Arc<dyn NodeKind>) -> Self {
        Self {
            spec: behaviour.spec(),
            behaviour,
        }
    }
    /// The whole declaration.
    pub fn spec(&self) -> &KindSpec {
        &self.spec
    }
    /// The stable id.
    pub fn id(&self) -> &'static str {
        self.spec.id
    }
    /// The version.
    pub fn version(&self) -> u32 {
        self.spec.version
    }
    /// The doc line.
    pub fn doc(&self) -> &'static str {
        self.spec.doc
    }
    /// The input ports.
    pub fn inputs(&self) -> &[PortSpec] {
        &self.spec.inputs
    }
    /// The output ports.
    pub fn outputs(&self) -> &[PortSpec] {
        &self.spec.outputs
    }
    /// The parameters.
    pub fn params(&self) -> &[ParamSpec] {
        &self.spec.params
    }
    /// The declared parameter with a name.
    pub fn param(&self, name: &str) -> Option<&ParamSpec> {
        self.spec.params.iter().find(|p| p.name == name)
    }
    /// See [`NodeKind::eval`].
    pub fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        self.behaviour.eval(inputs, params, ctx)
    }
    /// See [`NodeKind::external_fingerprint`].
    pub fn external_fingerprint(&self, params: &Params) -> Result<Option<crate::Fingerprint>, NodeError> {
        self.behaviour.external_fingerprint(params)
    }
    /// See [`NodeKind::reads`].
    pub fn reads(&self, params: &Params) -> Vec<std::path::PathBuf> {
        self.behaviour.reads(params)
    }
    /// See [`NodeKind::writes`].
    pub fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
        self.behaviour.writes(params)
    }
    /// See [`NodeKind::has_effects`].
    pub fn has_effects(&self) -> bool {
        self.behaviour.has_effects()
    }
    /// See [`NodeKind::prepare`].
    pub fn prepare(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<bool, NodeError> {
        self.behaviour.prepare(inputs, params, ctx)
    }
}

/// The kinds a program knows, by id, and how to decode each port type from a persistent
/// cache.
#[derive(Clone, Default)]
pub struct Registry {
    kinds: BTreeMap<&'static str, Arc<Kind>>,
    decoders: BTreeMap<&'static str, Decoder>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a kind; two kinds with one id are a programming error and refused.
    pub fn register(&mut self, behaviour: Arc<dyn NodeKind>) -> Result<(), RegistryError> {
        let kind = Kind::new(behaviour);
        let id = kind.id();
        if self.kinds.insert(id, Arc::new(kind)).is_some() {
            return Err(RegistryError::KindTwice(id));
        }
        Ok(())
    }

    /// Says how values of a port type are decoded from the bytes their
    /// [`crate::PortValue::encode`] wrote; two decoders for one type are refused.
    pub fn register_decoder(&mut self, ty: &'static str, decoder: Decoder) -> Result<(), RegistryError> {
        if self.decoders.insert(ty, decoder).is_some() {
            return Err(RegistryError::DecoderTwice(ty));
        }
        Ok(())
    }

    /// The decoder for a port type.
    pub fn decoder(&self, ty: &str) -> Option<Decoder> {
        self.decoders.get(ty).copied()
    }

    /// The kind with an id.
    pub fn get(&self, id: &str) -> Option<&Arc<Kind>> {
        self.kinds.get(id)
    }

    /// Every kind, by id.
    pub fn kinds(&self) -> impl Iterator<Item = &Arc<Kind>> {
        self.kinds.values()
    }

    /// The registered id closest to `word`, for "did you mean".
    pub fn suggest(&self, word: &str) -> Option<&'static str> {
        suggest(word, self.kinds.keys().copied())
    }
}

/// The candidate closest to `word` by edit distance (Levenshtein, the strsim crate), if it is
/// close enough to be a typo.
pub fn suggest<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::levenshtein(word, c), c))
        .filter(|&(d, c)| d <= (c.len().max(word.len()).div_ceil(3)).max(1))
        .min()
        .map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_catch_typos_only() {
        let ids = ["heightmap", "zernike", "region_blur", "load"];
        assert_eq!(suggest("hieghtmap", ids.iter().copied()), Some("heightmap"));
        assert_eq!(suggest("zernik", ids.iter().copied()), Some("zernike"));
        assert_eq!(suggest("render", ids.iter().copied()), None);
    }

    #[test]
    fn a_parameter_its_kind_does_not_declare_fails_the_node_with_no_hidden_default() {
        let none = Params::default();
        assert_eq!(
            none.float("radius").unwrap_err().to_string(),
            "parameter `radius` is not declared as a number by its node kind"
        );
        let mut some = Params::default();
        some.0.insert("radius".into(), ParamValue::Int(2));
        assert_eq!(some.float("radius"), Ok(2.0));
        assert!(some.text("radius").is_err(), "declared with another type");
        assert!(some.bool("radius").is_err());
    }

    #[test]
    fn a_vertex_is_an_index_or_a_finite_point() {
        let p = ParamSpec::vertex("query", "");
        assert_eq!(p.check(&ParamValue::Int(7)), Ok(ParamValue::Int(7)));
        let point = ParamValue::Point([1.0, -2.5, 3.0]);
        assert_eq!(p.check(&point), Ok(point.clone()));
        assert_eq!(point.to_string(), "[1.0, -2.5, 3.0]");
        assert_eq!(p.check(&ParamValue::Int(-1)), Err(ParamError::NoSuchVertex(-1)));
        assert!(
            p.check(&ParamValue::Int(-1))
                .unwrap_err()
                .to_string()
                .contains("does not exist")
        );
        assert!(p.check(&ParamValue::Point([0.0, f64::NAN, 0.0])).is_err());
        assert_eq!(
            p.check(&ParamValue::Float(2.5)).unwrap_err().to_string(),
            "expected a vertex index (a whole number, 0 or more) or a point [x, y, z], found 2.5"
        );
        let mut set = Params::default();
        set.0.insert("query".into(), point);
        assert_eq!(set.vertex("query"), Ok(VertexParam::Point([1.0, -2.5, 3.0])));
        set.0.insert("query".into(), ParamValue::Int(3));
        assert_eq!(set.vertex("query"), Ok(VertexParam::Index(3)));
    }

    #[test]
    fn params_are_checked_against_kind_and_range() {
        let p = ParamSpec {
            name: "k",
            kind: ParamKind::Int { min: 1, max: 10 },
            default: ParamValue::Int(3),
            doc: "",
        };
        assert!(p.check(&ParamValue::Int(5)).is_ok());
        assert_eq!(
            p.check(&ParamValue::Int(11)).unwrap_err().to_string(),
            "11 is more than 10, the most allowed"
        );
        // In words, not the Rust type.
        let e = p.check(&ParamValue::Float(3.5)).unwrap_err();
        assert_eq!(e.to_string(), "expected a whole number from 1 to 10, found 3.5");
        let f = ParamSpec {
            name: "t",
            kind: ParamKind::Float { min: 0.0, max: 1.0 },
            default: ParamValue::Float(0.5),
            doc: "",
        };
        assert_eq!(f.check(&ParamValue::Int(1)), Ok(ParamValue::Float(1.0)));
        assert!(f.check(&ParamValue::Float(f64::NAN)).is_err());
        let g = ParamSpec {
            kind: ParamKind::Float { min: 0.0, max: 1e30 },
            ..f
        };
        assert_eq!(
            g.check(&ParamValue::Float(-1.0)).unwrap_err().to_string(),
            "-1 is less than 0, the least allowed"
        );
    }
}
