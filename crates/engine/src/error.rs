//! The engine's errors, typed: how a node's evaluation ends when it does not succeed, why a
//! value's bytes do not decode, what a registry refuses, and what a store reports.

/// Why a node did not produce its outputs.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    /// The evaluation was cancelled and the node stopped at a check ([`crate::Context::check`]).
    #[error("cancelled")]
    Cancelled,
    /// An input is not the value its port's type promises: a bug in a kind or a decoder.
    #[error("input `{port}` has the wrong type")]
    WrongInput {
        /// The input port.
        port: &'static str,
    },
    /// The kind read a parameter it does not declare (a bug in the kind).
    #[error(transparent)]
    Param(#[from] crate::kind::UndeclaredParam),
    /// The node could not do its job; the message is for the user and names the cause.
    #[error("{0}")]
    Failed(String),
}

impl From<String> for NodeError {
    fn from(message: String) -> Self {
        Self::Failed(message)
    }
}

impl From<&str> for NodeError {
    fn from(message: &str) -> Self {
        Self::Failed(message.to_owned())
    }
}

/// Why bytes do not decode to a value ([`crate::codec::ByteReader`], [`crate::Decoder`]).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The bytes end before the value does.
    #[error("truncated at byte {at} (wanted {wanted} more of {len})")]
    Truncated {
        /// Where the read started.
        at: usize,
        /// How many bytes it needed.
        wanted: usize,
        /// How many bytes there are in all.
        len: usize,
    },
    /// A sequence's length does not fit in the bytes left (refused before allocating).
    #[error("length {count} at byte {at} exceeds the {left} bytes left")]
    Length {
        /// The length read.
        count: u64,
        /// Where it was read.
        at: usize,
        /// The bytes left after it.
        left: u64,
    },
    /// Bytes are left after the value.
    #[error("{0} trailing bytes")]
    Trailing(usize),
    /// A string is not UTF-8.
    #[error("invalid UTF-8 before byte {0}")]
    Utf8(usize),
    /// The bytes read, but do not make a valid value (what the decoder says).
    #[error("{0}")]
    Invalid(String),
    /// The stream the bytes come from failed (what the system said).
    #[error("reading: {0}")]
    Read(String),
}

impl From<String> for CodecError {
    fn from(message: String) -> Self {
        Self::Invalid(message)
    }
}

impl From<&str> for CodecError {
    fn from(message: &str) -> Self {
        Self::Invalid(message.to_owned())
    }
}

/// What a [`crate::Registry`] refuses: both are programming errors in a catalogue.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RegistryError {
    /// Two kinds with one id.
    #[error("node kind `{0}` registered twice")]
    KindTwice(&'static str),
    /// Two decoders for one port type.
    #[error("a decoder for `{0}` registered twice")]
    DecoderTwice(&'static str),
}

/// What a [`crate::Store`] reports when it cannot read or write an entry: its own error type,
/// boxed (the engine only shows it).
pub type StoreError = Box<dyn std::error::Error + Send + Sync>;
