//! The orthonav flight log: MCAP with JSON message encoding and JSON Schema, zstd chunks.
//!
//! Every message's MCAP `log_time` and `publish_time` are its [`crate::Stamped::t`] (integer ns on the
//! log clock); the JSON body also carries it as a Foxglove `timestamp` `{sec, nsec}` so that
//! Foxglove's panels plot it. One exception: a camera frame a live run consumed after later inputs
//! is written at the log time it was consumed ([`LogWriter::write_at`]), its `timestamp` keeping
//! the exposure, and read back stamped at that exposure (an image's `timestamp` is its stamp when
//! earlier than its log time). Well-known payloads use Foxglove's schemas (`foxglove.LocationFix`,
//! `foxglove.CompressedImage` / `foxglove.RawImage`, `foxglove.CameraCalibration`), our extra fields
//! riding along as additional properties (the Foxglove schemas allow them); our own payloads use
//! the `orthonav.*` schemas in `replay/schemas/`.
//!
//! - [`LogWriter`]: buffered; writes the summary and footer on [`LogWriter::finish`] and also when
//!   dropped, so a run that stops on an error leaves a readable, indexed file.
//! - [`LogReader`]: all channels merged in log-time order, ties in file order. A finished file is
//!   streamed: the summary's chunk indexes say which chunks to decode next, so a replay holds a
//!   few chunks, not the flight. A file without a usable summary is read into memory and scanned
//!   record by record up to the damage, and reports where it stopped ([`ReadStop`]).

mod lengths;
mod message;
mod reader;
mod wire;
mod writer;

pub use message::{
    LogError, LogMessage, SCENARIO_METADATA, SCENARIO_NAV_MAP, schema_names, schema_text, topics,
};
pub use reader::{LogReader, Messages, RawMessage, RawMessages, ReadStop, read_all};
pub use writer::{LogWriter, WriteStats, WriterOptions};

#[cfg(test)]
mod tests;
