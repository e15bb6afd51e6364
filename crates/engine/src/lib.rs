//! A generic typed dataflow engine: node kinds with stable ids and versions, named and typed
//! ports, parameters with defaults and ranges, an explicit [`Registry`], validated graphs
//! (petgraph `StableGraph`), evaluation of independent nodes in parallel, results as `Arc`
//! values cached under keys of exactly what each node reads, and early cutoff.
//!
//! Architecture invariant: the engine does no IO and knows nothing about meshes. File
//! formats, the disk cache and the node catalogue live elsewhere and depend on it.

pub mod codec;
pub mod context;
pub mod error;
pub mod eval;
pub mod graph;
pub mod kind;
pub mod paths;
pub mod store;
pub mod value;

pub use context::{CancelToken, Context, ProgressSink};
pub use error::{CodecError, NodeError, RegistryError, StoreError};
pub use eval::{Engine, EntrySink, Evaluation, LogEntry, RunOptions, Status};
pub use graph::{Graph, GraphError, GraphSpec, NodeSpec, PortRef};
pub use kind::{
    Kind, KindSpec, NodeKind, ParamError, ParamKind, ParamSpec, ParamValue, Params, PortSpec, Registry,
    UndeclaredParam, VertexParam, can_connect, output_index, suggest,
};
pub use store::{Payload, Store, StoredOutput};
pub use value::{Decoder, Fingerprint, PortValue, Value, downcast, fingerprint_of, input};

#[cfg(test)]
mod tests;
