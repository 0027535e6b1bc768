//! MCAP logs of closed-loop runs, readable by Foxglove, the `mcap` crate and Python's `mcap`.
//!
//! - [`McapLogger`] writes one [`TickRecord`](crate::TickRecord) per control tick as four JSON
//!   messages on the channels of [`schema::TOPICS`] (log time = publish time = simulation time
//!   in ns), a Metadata record named [`METADATA_NAME`] with every run parameter, zstd chunks, and
//!   a chunk flush every [`LogOptions::flush_interval_s`] of simulated time.
//! - The file is written as `<path>.partial` and renamed to `<path>` by
//!   [`McapLogger::finish`]; a logger dropped without `finish` (a panic, an error) leaves the
//!   `.partial` file unfinalised, exactly like a killed process would.
//! - [`read_log`] reads a complete file; [`recover_log`] streams a truncated one and returns
//!   every message before the damage.

mod error;
mod reader;
pub mod schema;
pub mod synthetic;
mod writer;

pub use error::LogError;
pub use reader::{LogContents, LoggedMessage, read_log, recover_log};
pub use writer::{
    CRATE_VERSION_KEY, LogCompression, LogOptions, LogSummary, METADATA_NAME, McapLogger,
    partial_path, time_to_ns,
};
