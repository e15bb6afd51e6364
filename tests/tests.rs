//! End-to-end tests of the `sample` binary: one test binary, one module per behaviour.

mod cache;
mod code_map;
mod fuzz_replay;
mod info;
mod malformed;
mod messages;
mod propagation;
mod run;
mod shared_data;
mod support;
mod units;
mod watch;
