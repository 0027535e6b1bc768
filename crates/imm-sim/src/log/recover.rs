//! Recovery of truncated or damaged MCAP logs, after the MCAP CLI's `recover` convention: keep
//! every intact record up to the first damage, then rebuild the summary and the indexes.
//!
//! [`recover`] (what `imm-sim recover` runs) writes a finished, indexed copy; [`scan`] is the
//! reading path it shares with [`super::recover_log`] and `imm-sim plot`.
//!
//! # Algorithm
//!
//! The scanner reads the top-level records of the data section one by one (opcode, `u64`
//! length, body), checking each announced length against the bytes left in the file before
//! reading it, so a garbled length never allocates. A Chunk record is decompressed whole and its
//! CRC checked (the `mcap` crate's sans-io reader with CRC pre-validation) before any of its
//! records is used, so a chunk is kept entirely or not at all. Schema, Channel and Message
//! records must refer to schemas and channels declared before them and may not redefine an id
//! differently. The scan stops at the first record that fails any of this, at a DataEnd or
//! Footer record, or at the end of the file; [`StopReason`] says which, with the byte offset.
//! Summary-section records and indexes met in the data section are skipped (they are rebuilt).

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::{self, File};
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use mcap::records::{self, Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Serialize;

use super::LogError;

/// Largest record (and largest uncompressed chunk) the scanner accepts \[bytes\] (256 MiB): a
/// length above it is taken as damage instead of being allocated. The logger's chunks are about
/// 1 MiB uncompressed at most (the `mcap` writer's default chunk size plus one message).
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Opcode + record length prefix of every MCAP record \[bytes\].
const RECORD_PREFIX: u64 = 9;

/// Why the scan of a log stopped. Every `offset` is the byte offset, in the input file, of the
/// record concerned \[bytes\]; nothing from that record on is kept.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopReason {
    /// A DataEnd or Footer record, and a summary: a finished log (nothing lost).
    Finished,
    /// A DataEnd or Footer record, but the Footer points at no summary: the flush-point trailer
    /// that [`super::McapLogger`] keeps at the end of an unfinished log, i.e. a run killed (or
    /// still running) with everything up to its last flush in the file.
    NoSummary,
    /// The file ends exactly after a complete record, without DataEnd, summary or footer (a
    /// writer that flushes whole chunks, killed between flushes).
    EndOfFile,
    /// The file ends inside the record at `offset`: a torn tail (a kill during a write, a copy
    /// of a file still being written, a truncated download).
    TruncatedRecord {
        /// Record offset \[bytes\].
        offset: u64,
        /// The record's opcode, if its first byte is present.
        opcode: Option<u8>,
        /// The announced body length \[bytes\], if the 8 length bytes are present.
        length: Option<u64>,
        /// Bytes present in the file from `offset` on \[bytes\].
        available: u64,
    },
    /// The Chunk record at `offset` still has the `mcap` writer's length placeholder
    /// (`u64::MAX`): the chunk that was open when a writer that patches lengths in the file
    /// died.
    UnfinishedChunk {
        /// Record offset \[bytes\].
        offset: u64,
    },
    /// The record at `offset` announces a body longer than [`MAX_RECORD_BYTES`].
    RecordTooLarge {
        /// Record offset \[bytes\].
        offset: u64,
        /// The record's opcode.
        opcode: u8,
        /// The announced body length \[bytes\].
        length: u64,
    },
    /// The first record after the magic is not a Header.
    MissingHeader {
        /// Record offset \[bytes\] (8, right after the magic).
        offset: u64,
        /// The opcode found there.
        opcode: u8,
    },
    /// The record at `offset` (outside chunks) does not parse.
    BadRecord {
        /// Record offset \[bytes\].
        offset: u64,
        /// The record's opcode.
        opcode: u8,
        /// The parser's message.
        detail: String,
    },
    /// The CRC of the uncompressed records of the chunk at `offset` does not match its header.
    BadChunkCrc {
        /// Record offset \[bytes\].
        offset: u64,
        /// CRC-32 stored in the chunk header.
        saved: u32,
        /// CRC-32 of the decompressed records.
        calculated: u32,
    },
    /// The chunk at `offset` does not decompress, uses an unknown compression, or holds a
    /// record that does not parse.
    BadChunk {
        /// Record offset \[bytes\].
        offset: u64,
        /// The reader's message.
        detail: String,
    },
    /// A Message (in the record or chunk at `offset`) is on a channel no Channel record
    /// declared before it.
    UndeclaredChannel {
        /// Record offset \[bytes\].
        offset: u64,
        /// The channel id.
        channel_id: u16,
    },
    /// A Channel (in the record or chunk at `offset`) refers to a schema no Schema record
    /// declared before it.
    UndeclaredSchema {
        /// Record offset \[bytes\].
        offset: u64,
        /// The schema id.
        schema_id: u16,
    },
    /// A Schema or Channel record (in the record or chunk at `offset`) redefines an id with a
    /// different content, or uses schema id 0.
    ConflictingDefinition {
        /// Record offset \[bytes\].
        offset: u64,
        /// `"schema"` or `"channel"`.
        what: &'static str,
        /// The id.
        id: u16,
    },
}

impl StopReason {
    /// `true` if the scan reached the end of the data section (a finished log).
    pub fn is_finished(&self) -> bool {
        matches!(self, StopReason::Finished)
    }

    /// `true` if nothing in the file was skipped: a finished log, a flush-point trailer, or a
    /// file that ends exactly after a complete record.
    pub fn is_clean(&self) -> bool {
        matches!(self, StopReason::Finished | StopReason::NoSummary | StopReason::EndOfFile)
    }

    /// The byte offset of the first record not kept, for the variants that have one \[bytes\].
    pub fn offset(&self) -> Option<u64> {
        match self {
            StopReason::Finished | StopReason::NoSummary | StopReason::EndOfFile => None,
            StopReason::TruncatedRecord { offset, .. }
            | StopReason::UnfinishedChunk { offset }
            | StopReason::RecordTooLarge { offset, .. }
            | StopReason::MissingHeader { offset, .. }
            | StopReason::BadRecord { offset, .. }
            | StopReason::BadChunkCrc { offset, .. }
            | StopReason::BadChunk { offset, .. }
            | StopReason::UndeclaredChannel { offset, .. }
            | StopReason::UndeclaredSchema { offset, .. }
            | StopReason::ConflictingDefinition { offset, .. } => Some(*offset),
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Finished => {
                write!(f, "finished log: the data section ends with DataEnd, then a summary")
            }
            StopReason::NoSummary => write!(
                f,
                "clean end of an unfinished log: DataEnd and a footer without summary (the \
                 logger's flush-point trailer)"
            ),
            StopReason::EndOfFile => write!(
                f,
                "clean end: the file ends after a complete record, without summary or footer"
            ),
            StopReason::TruncatedRecord { offset, opcode, length, available } => {
                write!(f, "truncated record at byte {offset}: ")?;
                match (opcode, length) {
                    (Some(op), Some(len)) => write!(
                        f,
                        "opcode {op:#04x} announces {len} bytes, the file has {} after its \
                         prefix",
                        available.saturating_sub(RECORD_PREFIX)
                    ),
                    _ => write!(f, "only {available} bytes of the record prefix"),
                }
            }
            StopReason::UnfinishedChunk { offset } => write!(
                f,
                "unfinished chunk at byte {offset}: its length is still the placeholder \
                 u64::MAX (the chunk being written when the writer died)"
            ),
            StopReason::RecordTooLarge { offset, opcode, length } => write!(
                f,
                "record at byte {offset} (opcode {opcode:#04x}) announces {length} bytes, more \
                 than the {MAX_RECORD_BYTES}-byte limit"
            ),
            StopReason::MissingHeader { offset, opcode } => write!(
                f,
                "no Header record: opcode {opcode:#04x} at byte {offset} right after the magic"
            ),
            StopReason::BadRecord { offset, opcode, detail } => {
                write!(f, "bad record at byte {offset} (opcode {opcode:#04x}): {detail}")
            }
            StopReason::BadChunkCrc { offset, saved, calculated } => write!(
                f,
                "bad chunk CRC at byte {offset}: header says {saved:08x}, data gives \
                 {calculated:08x}"
            ),
            StopReason::BadChunk { offset, detail } => {
                write!(f, "bad chunk at byte {offset}: {detail}")
            }
            StopReason::UndeclaredChannel { offset, channel_id } => write!(
                f,
                "message on undeclared channel {channel_id} in the record at byte {offset}"
            ),
            StopReason::UndeclaredSchema { offset, schema_id } => write!(
                f,
                "channel with undeclared schema {schema_id} in the record at byte {offset}"
            ),
            StopReason::ConflictingDefinition { offset, what, id } => write!(
                f,
                "{what} {id} redefined differently (or id 0) in the record at byte {offset}"
            ),
        }
    }
}

/// What a recovery (or a recovering read) kept, and why it stopped.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct RecoveryReport {
    /// The file read.
    pub input: PathBuf,
    /// The finished file written by [`recover`]; `None` for a read that wrote nothing.
    pub output: Option<PathBuf>,
    /// Messages kept.
    pub messages: u64,
    /// Messages kept per channel topic.
    pub messages_per_channel: BTreeMap<String, u64>,
    /// Intact chunks kept.
    pub chunks: u64,
    /// Schema records kept (distinct ids).
    pub schemas: u64,
    /// Channel records kept (distinct ids).
    pub channels: u64,
    /// Metadata records kept.
    pub metadata: u64,
    /// Attachment records kept.
    pub attachments: u64,
    /// Smallest log time of the messages kept \[ns\] (simulation time in imm-sim logs).
    pub first_log_time_ns: Option<u64>,
    /// Largest log time of the messages kept \[ns\].
    pub last_log_time_ns: Option<u64>,
    /// End of the last record kept, as a byte offset in the input \[bytes\]; the input's size
    /// when the scan reached DataEnd or a Footer (nothing dropped).
    pub bytes_kept: u64,
    /// Size of the input \[bytes\].
    pub input_bytes: u64,
    /// Size of the output written by [`recover`] \[bytes\]; `None` if nothing was written.
    pub output_bytes: Option<u64>,
    /// Why the scan stopped.
    pub stop: StopReason,
}

impl RecoveryReport {
    /// Simulated time covered by the messages kept, last minus first log time \[s\] (0 without
    /// messages).
    pub fn duration_s(&self) -> f64 {
        match (self.first_log_time_ns, self.last_log_time_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
            _ => 0.0,
        }
    }

    /// Input bytes after the last record kept \[bytes\].
    pub fn bytes_dropped(&self) -> u64 {
        self.input_bytes.saturating_sub(self.bytes_kept)
    }
}

impl fmt::Display for RecoveryReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "kept {} messages in {} chunks", self.messages, self.chunks)?;
        match (self.first_log_time_ns, self.last_log_time_ns) {
            (Some(a), Some(b)) => write!(
                f,
                ", log time {:.6} s .. {:.6} s ({:.6} s)",
                a as f64 * 1e-9,
                b as f64 * 1e-9,
                self.duration_s()
            )?,
            _ => write!(f, ", no log time")?,
        }
        write!(
            f,
            "; {} of {} input bytes, {} dropped; stopped: {}",
            self.bytes_kept,
            self.input_bytes,
            self.bytes_dropped(),
            self.stop
        )
    }
}

/// Where `imm-sim recover` writes by default: `input` without its `.partial` suffix; `None` if
/// the name does not end with `.partial` (or is only `.partial`).
pub fn recovered_path(input: &Path) -> Option<PathBuf> {
    let name = input.file_name()?.to_str()?;
    let stem = name.strip_suffix(".partial")?;
    if stem.is_empty() {
        return None;
    }
    Some(input.with_file_name(stem))
}

/// The schema and channel tables of a scan: id -> content.
#[derive(Clone, Default)]
struct Tables {
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, records::Channel>,
}

impl Tables {
    /// Applies a Schema or Channel record; checks a Message's channel. `Err` is the stop reason.
    fn apply(&mut self, rec: &Record<'_>, offset: u64) -> Result<(), StopReason> {
        match rec {
            Record::Schema { header, data } => {
                let content = (header.name.clone(), header.encoding.clone(), data.to_vec());
                if header.id == 0 {
                    return Err(StopReason::ConflictingDefinition {
                        offset,
                        what: "schema",
                        id: 0,
                    });
                }
                match self.schemas.get(&header.id) {
                    Some(old) if *old != content => Err(StopReason::ConflictingDefinition {
                        offset,
                        what: "schema",
                        id: header.id,
                    }),
                    Some(_) => Ok(()),
                    None => {
                        self.schemas.insert(header.id, content);
                        Ok(())
                    }
                }
            }
            Record::Channel(ch) => {
                if ch.schema_id != 0 && !self.schemas.contains_key(&ch.schema_id) {
                    return Err(StopReason::UndeclaredSchema { offset, schema_id: ch.schema_id });
                }
                match self.channels.get(&ch.id) {
                    Some(old) if old != ch => Err(StopReason::ConflictingDefinition {
                        offset,
                        what: "channel",
                        id: ch.id,
                    }),
                    Some(_) => Ok(()),
                    None => {
                        self.channels.insert(ch.id, ch.clone());
                        Ok(())
                    }
                }
            }
            Record::Message { header, .. } => {
                if self.channels.contains_key(&header.channel_id) {
                    Ok(())
                } else {
                    Err(StopReason::UndeclaredChannel { offset, channel_id: header.channel_id })
                }
            }
            _ => Ok(()),
        }
    }
}

/// Length of an Attachment body's fixed part before its data (log time, create time, name,
/// media type, data length), if the body holds it and the 4-byte CRC after the data: the
/// `mcap` crate's parser slices the body without checking this.
fn attachment_body_ok(body: &[u8]) -> bool {
    let string_end = |at: usize| -> Option<usize> {
        let len = u32::from_le_bytes(body.get(at..at + 4)?.try_into().ok()?) as usize;
        at.checked_add(4)?.checked_add(len).filter(|&e| e <= body.len())
    };
    let parts = string_end(16).and_then(string_end).and_then(|e| e.checked_add(8));
    matches!(parts, Some(header_len) if header_len.checked_add(4).is_some_and(|n| n <= body.len()))
}

/// Parses one record with the `mcap` crate, guarding the case its parser would panic on.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if opcode == op::ATTACHMENT && !attachment_body_ok(body) {
        return Err("attachment record shorter than its own fields".to_owned());
    }
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// Decompresses the Chunk record `opcode, len, body` and parses every record in it; `Err` is
/// the stop reason (the chunk is then not used at all).
fn chunk_records(body: &[u8], offset: u64) -> Result<Vec<Record<'static>>, StopReason> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES as usize),
    );
    let mut prefix = [0u8; RECORD_PREFIX as usize];
    prefix[0] = op::CHUNK;
    prefix[1..].copy_from_slice(&(body.len() as u64).to_le_bytes());
    let mut input: [&[u8]; 2] = [&prefix, body];
    let mut out = Vec::new();
    let bad = |detail: String| StopReason::BadChunk { offset, detail };
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let src = if input[0].is_empty() { &mut input[1] } else { &mut input[0] };
                let k = n.min(src.len());
                reader.insert(k).copy_from_slice(&src[..k]);
                *src = &src[k..];
                reader.notify_read(k);
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                out.push(parse(opcode, data).map_err(bad)?.into_owned());
            }
            Err(mcap::McapError::BadChunkCrc { saved, calculated }) => {
                return Err(StopReason::BadChunkCrc { offset, saved, calculated });
            }
            Err(e) => return Err(bad(e.to_string())),
        }
    }
    Ok(out)
}

/// What [`next_record`] found.
enum Next {
    /// The file ends exactly here.
    Eof,
    /// The record here cannot be read (truncated, placeholder, too large).
    Stop(StopReason),
    /// A record whose body is now in the buffer.
    Record {
        /// Its opcode.
        opcode: u8,
        /// Its body length \[bytes\].
        length: u64,
    },
}

/// Reads the record at offset `pos` of a file of `input_bytes` bytes (the reader positioned
/// there) into `buf`: checks the announced length against the bytes left before reading.
fn next_record(
    r: &mut impl Read,
    buf: &mut Vec<u8>,
    pos: u64,
    input_bytes: u64,
) -> io::Result<Next> {
    let left = input_bytes.saturating_sub(pos);
    let got = read_up_to(r, buf, RECORD_PREFIX as usize)?;
    if got == 0 {
        return Ok(Next::Eof);
    }
    let opcode = buf[0];
    if got < RECORD_PREFIX as usize {
        return Ok(Next::Stop(StopReason::TruncatedRecord {
            offset: pos,
            opcode: Some(opcode),
            length: None,
            available: got as u64,
        }));
    }
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&buf[1..9]);
    let length = u64::from_le_bytes(len_bytes);
    if opcode == op::CHUNK && length == u64::MAX {
        return Ok(Next::Stop(StopReason::UnfinishedChunk { offset: pos }));
    }
    let truncated = StopReason::TruncatedRecord {
        offset: pos,
        opcode: Some(opcode),
        length: Some(length),
        available: left,
    };
    if length > left.saturating_sub(RECORD_PREFIX) {
        return Ok(Next::Stop(truncated));
    }
    if length > MAX_RECORD_BYTES {
        return Ok(Next::Stop(StopReason::RecordTooLarge { offset: pos, opcode, length }));
    }
    // `length <= MAX_RECORD_BYTES` fits in usize on every target this crate builds for.
    let got = read_up_to(r, buf, length as usize)?;
    if (got as u64) < length {
        // The file shrank while being read.
        return Ok(Next::Stop(truncated));
    }
    Ok(Next::Record { opcode, length })
}

/// Reads `n` bytes (fewer only at the end of the file) into `buf`.
fn read_up_to(r: &mut impl Read, buf: &mut Vec<u8>, n: usize) -> io::Result<usize> {
    buf.clear();
    r.take(n as u64).read_to_end(buf)
}

/// Accumulates the report while the scan runs.
struct Tally {
    report: RecoveryReport,
    topics: HashMap<u16, String>,
}

impl Tally {
    fn count(&mut self, rec: &Record<'_>) {
        let r = &mut self.report;
        match rec {
            Record::Schema { .. } => {}
            Record::Channel(ch) => {
                self.topics.insert(ch.id, ch.topic.clone());
            }
            Record::Message { header, .. } => {
                r.messages += 1;
                let t = header.log_time;
                r.first_log_time_ns = Some(r.first_log_time_ns.map_or(t, |a| a.min(t)));
                r.last_log_time_ns = Some(r.last_log_time_ns.map_or(t, |b| b.max(t)));
                let topic = self.topics.get(&header.channel_id).cloned().unwrap_or_default();
                *r.messages_per_channel.entry(topic).or_insert(0) += 1;
            }
            Record::Metadata(_) => r.metadata += 1,
            Record::Attachment { .. } => r.attachments += 1,
            _ => {}
        }
    }
}

/// Streams the intact records of the log at `path` to `visit`, in file order (the records of a
/// chunk only once the whole chunk has decompressed, passed its CRC and its references
/// checked): Header, Schema, Channel, Message, Metadata and Attachment records. Returns the
/// report (`output` unset).
///
/// # Errors
/// [`LogError::NotMcap`] if the file does not start with the MCAP magic;
/// [`LogError::Io`] if reading fails; any error `visit` returns.
pub fn scan(
    path: &Path,
    visit: &mut dyn FnMut(&Record<'_>) -> Result<(), LogError>,
) -> Result<RecoveryReport, LogError> {
    let io_err = |what: &'static str| {
        let p = path.to_owned();
        move |source| LogError::Io { what, path: p, source }
    };
    let file = File::open(path).map_err(io_err("open"))?;
    let input_bytes = file.metadata().map_err(io_err("stat"))?.len();
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut buf = Vec::new();
    let got = read_up_to(&mut r, &mut buf, mcap::MAGIC.len()).map_err(io_err("read"))?;
    if got < mcap::MAGIC.len() || buf != mcap::MAGIC {
        return Err(LogError::NotMcap { path: path.to_owned(), bytes: input_bytes });
    }
    let mut tally = Tally {
        report: RecoveryReport {
            input: path.to_owned(),
            output: None,
            messages: 0,
            messages_per_channel: BTreeMap::new(),
            chunks: 0,
            schemas: 0,
            channels: 0,
            metadata: 0,
            attachments: 0,
            first_log_time_ns: None,
            last_log_time_ns: None,
            bytes_kept: got as u64,
            input_bytes,
            output_bytes: None,
            stop: StopReason::EndOfFile,
        },
        topics: HashMap::new(),
    };
    let mut tables = Tables::default();
    let mut pos = got as u64;
    let stop = loop {
        let (opcode, length) =
            match next_record(&mut r, &mut buf, pos, input_bytes).map_err(io_err("read"))? {
                Next::Eof => break StopReason::EndOfFile,
                Next::Stop(stop) => break stop,
                Next::Record { opcode, length } => (opcode, length),
            };
        let first = pos == mcap::MAGIC.len() as u64;
        if first && opcode != op::HEADER {
            break StopReason::MissingHeader { offset: pos, opcode };
        }
        match opcode {
            op::DATA_END => {
                // A finished log has a summary; the logger's flush-point trailer has a Footer
                // without one right after DataEnd.
                let next = next_record(&mut r, &mut buf, pos + RECORD_PREFIX + length, input_bytes)
                    .map_err(io_err("read"))?;
                let footer = match next {
                    Next::Record { opcode: op::FOOTER, .. } => parse(op::FOOTER, &buf).ok(),
                    _ => None,
                };
                tally.report.bytes_kept = input_bytes;
                break match footer {
                    Some(Record::Footer(f)) if f.summary_start == 0 => StopReason::NoSummary,
                    _ => StopReason::Finished,
                };
            }
            op::FOOTER => {
                tally.report.bytes_kept = input_bytes;
                break match parse(op::FOOTER, &buf) {
                    Ok(Record::Footer(f)) if f.summary_start == 0 => StopReason::NoSummary,
                    _ => StopReason::Finished,
                };
            }
            op::CHUNK => {
                let recs = match chunk_records(&buf, pos) {
                    Ok(recs) => recs,
                    Err(stop) => break stop,
                };
                let defines =
                    recs.iter().any(|x| matches!(x, Record::Schema { .. } | Record::Channel(_)));
                let checked = if defines {
                    let mut t = tables.clone();
                    recs.iter().try_for_each(|x| t.apply(x, pos)).map(|()| tables = t)
                } else {
                    recs.iter().try_for_each(|x| tables.apply(x, pos))
                };
                if let Err(stop) = checked {
                    break stop;
                }
                for x in &recs {
                    if is_content(x) {
                        tally.count(x);
                        visit(x)?;
                    }
                }
                tally.report.chunks += 1;
            }
            op::HEADER | op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT => {
                let rec = match parse(opcode, &buf) {
                    Ok(rec) => rec,
                    Err(detail) => break StopReason::BadRecord { offset: pos, opcode, detail },
                };
                if let Err(stop) = tables.apply(&rec, pos) {
                    break stop;
                }
                tally.count(&rec);
                visit(&rec)?;
            }
            // Indexes, statistics and unknown records: skipped (the summary is rebuilt).
            _ => {}
        }
        pos += RECORD_PREFIX + length;
        tally.report.bytes_kept = pos;
    };
    let mut report = tally.report;
    report.schemas = tables.schemas.len() as u64;
    report.channels = tables.channels.len() as u64;
    report.stop = stop;
    Ok(report)
}

/// The records [`scan`] hands to its visitor.
fn is_content(rec: &Record<'_>) -> bool {
    matches!(
        rec,
        Record::Header(_)
            | Record::Schema { .. }
            | Record::Channel(_)
            | Record::Message { .. }
            | Record::Metadata(_)
            | Record::Attachment { .. }
    )
}

/// Recovers the possibly truncated or damaged log `input` (e.g. the `.partial` file of a killed
/// run) into a finished, indexed MCAP file `output`: the Header's profile and library, every
/// Schema, Channel (same ids), Metadata and Attachment record and every Message up to the
/// first damage (see [`scan`] and [`StopReason`]), in zstd chunks, with message indexes, chunk
/// indexes, statistics, summary and footer. A finished input is copied whole.
///
/// The output is written as `<output>.recovering` and renamed when complete, so a failure never
/// leaves a complete-looking file; `input` is only read.
///
/// # Errors
/// [`LogError::BadOption`] if `output` is `input`; [`LogError::NotMcap`] if the input has no
/// MCAP magic; [`LogError::Io`] / [`LogError::Mcap`] if reading or writing fails.
pub fn recover(input: &Path, output: &Path) -> Result<RecoveryReport, LogError> {
    let same = input == output
        || matches!((fs::canonicalize(input), fs::canonicalize(output)), (Ok(a), Ok(b)) if a == b);
    if same {
        return Err(LogError::BadOption {
            field: "output",
            reason: format!("{} is the input file", output.display()),
        });
    }
    let mut tmp = output.as_os_str().to_owned();
    tmp.push(".recovering");
    let tmp = PathBuf::from(tmp);
    let res = write_recovered(input, &tmp);
    let mut report = match res {
        Ok(r) => r,
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            return Err(e);
        }
    };
    if let Err(source) = fs::rename(&tmp, output) {
        let _ = fs::remove_file(&tmp);
        return Err(LogError::Io { what: "rename to the final name", path: tmp, source });
    }
    report.output = Some(output.to_owned());
    Ok(report)
}

/// Profile and library of an input without a Header record.
const NO_HEADER: (&str, &str) = ("", "imm-sim recover");

fn write_recovered(input: &Path, tmp: &Path) -> Result<RecoveryReport, LogError> {
    let file = File::create(tmp).map_err(|source| LogError::Io {
        what: "create",
        path: tmp.to_owned(),
        source,
    })?;
    let mcap_err = |what: &str| {
        let what = what.to_owned();
        let p = tmp.to_owned();
        move |source| LogError::Mcap { what, path: p, source }
    };
    let create = |profile: &str, library: &str| {
        mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .profile(profile)
            .library(library)
            .create(BufWriter::with_capacity(
                1 << 16,
                file.try_clone().map_err(|source| LogError::Io {
                    what: "open",
                    path: tmp.to_owned(),
                    source,
                })?,
            ))
            .map_err(mcap_err("writing the header"))
    };
    let mut writer: Option<mcap::Writer<BufWriter<File>>> = None;
    let mut visit = |rec: &Record<'_>| -> Result<(), LogError> {
        if let Record::Header(h) = rec {
            if writer.is_none() {
                writer = Some(create(&h.profile, &h.library)?);
            }
            return Ok(());
        }
        let w = match writer.as_mut() {
            Some(w) => w,
            None => writer.insert(create(NO_HEADER.0, NO_HEADER.1)?),
        };
        match rec {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, data)
                    .map_err(mcap_err("writing a schema"))?;
            }
            Record::Channel(ch) => {
                w.add_channel_with_id(
                    ch.id,
                    ch.schema_id,
                    &ch.topic,
                    &ch.message_encoding,
                    &ch.metadata,
                )
                .map_err(mcap_err("writing a channel"))?;
            }
            Record::Message { header, data } => {
                w.write_to_known_channel(header, data).map_err(mcap_err("writing a message"))?;
            }
            Record::Metadata(m) => w.write_metadata(m).map_err(mcap_err("writing metadata"))?,
            Record::Attachment { header, data, .. } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name.clone(),
                    media_type: header.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(data),
                })
                .map_err(mcap_err("writing an attachment"))?,
            _ => {}
        }
        Ok(())
    };
    let mut report = scan(input, &mut visit)?;
    let mut w = match writer.take() {
        Some(w) => w,
        None => create(NO_HEADER.0, NO_HEADER.1)?,
    };
    w.finish().map_err(mcap_err("writing the summary"))?;
    let mut out = w.into_inner().into_inner().map_err(|e| LogError::Io {
        what: "write",
        path: tmp.to_owned(),
        source: e.into_error(),
    })?;
    out.flush().map_err(|source| LogError::Io { what: "write", path: tmp.to_owned(), source })?;
    drop(out);
    let bytes = file
        .metadata()
        .map_err(|source| LogError::Io { what: "stat", path: tmp.to_owned(), source })?
        .len();
    report.output_bytes = Some(bytes);
    Ok(report)
}
