//! [`McapLogger`]: the streaming MCAP writer of a closed-loop run.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};

use super::LogError;
use super::schema::{ENCODERS, MESSAGE_ENCODING, SCHEMA_ENCODING, SCHEMA_NAMES, TOPICS, schemas};
use crate::TickRecord;

/// Name of the MCAP Metadata record that holds the run parameters.
pub const METADATA_NAME: &str = "imm-control";

/// Metadata key under which the logger always stores the imm-sim crate version.
pub const CRATE_VERSION_KEY: &str = "imm_sim_version";

/// Chunk compression of the log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LogCompression {
    /// zstd (default; what the issue asks for).
    #[default]
    Zstd,
    /// LZ4 (faster, larger files).
    Lz4,
    /// No compression.
    None,
}

/// Options of [`McapLogger`].
#[derive(Clone, Debug, PartialEq)]
pub struct LogOptions {
    /// Interval of *simulated* time between chunk flushes \[s\] (default 0.1 s). A run killed
    /// mid-way keeps every message written before the last flush. `0` flushes after every tick;
    /// `f64::INFINITY` flushes only when the 1 MiB chunk fills up and at `finish`.
    pub flush_interval_s: f64,
    /// Chunk compression (default zstd).
    pub compression: LogCompression,
    /// zstd/lz4 level; 0 = the library default (zstd 3). Default 1: the fastest zstd level,
    /// whose files are only slightly larger for these small JSON messages \[1\].
    pub compression_level: u32,
    /// Compression worker threads; 0 (default) compresses on the calling thread, which suits
    /// many parallel runs \[1\].
    pub compression_threads: u32,
}

impl Default for LogOptions {
    fn default() -> Self {
        LogOptions {
            flush_interval_s: 0.1,
            compression: LogCompression::Zstd,
            compression_level: 1,
            compression_threads: 0,
        }
    }
}

/// What [`McapLogger::finish`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogSummary {
    /// The final file.
    pub path: PathBuf,
    /// Messages written per channel topic.
    pub messages_per_channel: BTreeMap<String, u64>,
    /// Ticks logged (each is one message on every channel).
    pub ticks: u64,
    /// Chunk flushes done on the simulated-time schedule (the final one not counted).
    pub flushes: u64,
    /// File size \[bytes\].
    pub bytes: u64,
}

/// `<path>.partial`: where [`McapLogger`] writes until [`McapLogger::finish`] renames it.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s: OsString = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Simulation time \[s\] to MCAP log time \[ns\] (rounded); `None` if negative or not finite.
pub fn time_to_ns(t: f64) -> Option<u64> {
    if t.is_finite() && t >= 0.0 && t * 1e9 < u64::MAX as f64 {
        Some((t * 1e9).round() as u64)
    } else {
        None
    }
}

/// Streaming MCAP writer of a closed-loop run: one [`TickRecord`] per control tick.
///
/// Dropping the logger without calling [`finish`](Self::finish) does *not* finalise the file:
/// `<path>.partial` stays as it is (no summary, no footer), readable with [`super::recover_log`]
/// up to the last flush, and `<path>` is never created.
pub struct McapLogger {
    writer: Option<Writer<BufWriter<File>>>,
    path: PathBuf,
    partial: PathBuf,
    channel_ids: [u16; 4],
    sequence: u32,
    buf: String,
    flush_interval_s: f64,
    next_flush_t: Option<f64>,
    flushes: u64,
    ticks: u64,
}

impl McapLogger {
    /// Creates `<path>.partial`, writes the schemas, channels and a Metadata record named
    /// [`METADATA_NAME`] holding `meta` plus [`CRATE_VERSION_KEY`], and flushes them.
    ///
    /// An existing file at `path` is removed first, so a failed run never leaves an older,
    /// complete-looking log under the new run's name.
    pub fn create(
        path: &Path,
        meta: &BTreeMap<String, String>,
        opts: &LogOptions,
    ) -> Result<Self, LogError> {
        if opts.flush_interval_s.is_nan() || opts.flush_interval_s < 0.0 {
            return Err(LogError::BadOption {
                field: "flush_interval_s",
                reason: format!("{} s is not a non-negative interval", opts.flush_interval_s),
            });
        }
        let partial = partial_path(path);
        let file = File::create(&partial).map_err(|source| LogError::Io {
            what: "create",
            path: partial.clone(),
            source,
        })?;
        match fs::remove_file(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(LogError::Io {
                    what: "remove the previous log",
                    path: path.to_owned(),
                    source,
                });
            }
        }
        let mcap_err = |what: &str| {
            let what = what.to_owned();
            let p = partial.clone();
            move |source| LogError::Mcap { what, path: p, source }
        };
        let compression = match opts.compression {
            LogCompression::Zstd => Some(Compression::Zstd),
            LogCompression::Lz4 => Some(Compression::Lz4),
            LogCompression::None => None,
        };
        let mut writer = WriteOptions::new()
            .compression(compression)
            .compression_level(opts.compression_level)
            .compression_threads(opts.compression_threads)
            .library(format!("imm-sim {} (mcap-rs 0.26)", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(mcap_err("writing the header"))?;
        let mut channel_ids = [0u16; 4];
        let no_meta = BTreeMap::new();
        for (i, schema) in schemas().iter().enumerate() {
            let sid = writer
                .add_schema(SCHEMA_NAMES[i], SCHEMA_ENCODING, schema.as_bytes())
                .map_err(mcap_err(&format!("adding the schema of {}", TOPICS[i])))?;
            channel_ids[i] = writer
                .add_channel(sid, TOPICS[i], MESSAGE_ENCODING, &no_meta)
                .map_err(mcap_err(&format!("adding channel {}", TOPICS[i])))?;
        }
        let mut metadata = meta.clone();
        metadata
            .entry(CRATE_VERSION_KEY.to_owned())
            .or_insert_with(|| env!("CARGO_PKG_VERSION").to_owned());
        writer
            .write_metadata(&Metadata { name: METADATA_NAME.to_owned(), metadata })
            .map_err(mcap_err("writing the metadata"))?;
        writer.flush().map_err(mcap_err("flushing"))?;
        Ok(McapLogger {
            writer: Some(writer),
            path: path.to_owned(),
            partial,
            channel_ids,
            sequence: 0,
            buf: String::with_capacity(512),
            flush_interval_s: opts.flush_interval_s,
            next_flush_t: None,
            flushes: 0,
            ticks: 0,
        })
    }

    /// The final path (`<path>`; the data is in [`partial_path`] until `finish`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Ticks logged so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Scheduled flushes done so far.
    pub fn flushes(&self) -> u64 {
        self.flushes
    }

    fn writer(&mut self) -> Result<&mut Writer<BufWriter<File>>, LogError> {
        let partial = &self.partial;
        self.writer.as_mut().ok_or_else(|| LogError::Io {
            what: "write after an earlier failure",
            path: partial.clone(),
            source: std::io::Error::other("the logger has no open writer"),
        })
    }

    /// Logs one tick: one message on each of the four channels, with log time = publish time
    /// = `rec.t` in ns; flushes the chunk when `flush_interval_s` of simulated time has passed
    /// since the last flush.
    pub fn log(&mut self, rec: &TickRecord) -> Result<(), LogError> {
        let Some(time) = time_to_ns(rec.t) else {
            return Err(LogError::BadTime { t: rec.t, path: self.partial.clone() });
        };
        for i in 0..4 {
            if ENCODERS[i](&mut self.buf, rec).is_err() {
                return Err(LogError::Encode { channel: TOPICS[i], path: self.partial.clone() });
            }
            let header = MessageHeader {
                channel_id: self.channel_ids[i],
                sequence: self.sequence,
                log_time: time,
                publish_time: time,
            };
            let data = std::mem::take(&mut self.buf);
            let res = self.writer()?.write_to_known_channel(&header, data.as_bytes());
            self.buf = data;
            res.map_err(|source| LogError::Mcap {
                what: format!("writing a message on {}", TOPICS[i]),
                path: self.partial.clone(),
                source,
            })?;
        }
        self.sequence = self.sequence.wrapping_add(1);
        self.ticks += 1;
        let next = *self.next_flush_t.get_or_insert(rec.t + self.flush_interval_s);
        if rec.t >= next {
            self.flush()?;
            self.flushes += 1;
            self.next_flush_t = Some(rec.t + self.flush_interval_s);
        }
        Ok(())
    }

    /// Closes the current chunk and flushes it to the file now: everything logged so far
    /// survives a kill.
    pub fn flush(&mut self) -> Result<(), LogError> {
        let partial = self.partial.clone();
        self.writer()?.flush().map_err(|source| LogError::Mcap {
            what: "flushing".to_owned(),
            path: partial,
            source,
        })
    }

    /// Writes the summary and footer, closes the file and renames `<path>.partial` to `<path>`.
    pub fn finish(mut self) -> Result<LogSummary, LogError> {
        let partial = self.partial.clone();
        let mut writer = self.writer.take().ok_or_else(|| LogError::Io {
            what: "finish after an earlier failure",
            path: partial.clone(),
            source: std::io::Error::other("the logger has no open writer"),
        })?;
        let summary = writer.finish().map_err(|source| LogError::Mcap {
            what: "writing the summary".to_owned(),
            path: partial.clone(),
            source,
        })?;
        let mut file = writer.into_inner().into_inner().map_err(|e| LogError::Io {
            what: "flush",
            path: partial.clone(),
            source: e.into_error(),
        })?;
        file.flush().map_err(|source| LogError::Io {
            what: "flush",
            path: partial.clone(),
            source,
        })?;
        let bytes = file
            .metadata()
            .map_err(|source| LogError::Io { what: "stat", path: partial.clone(), source })?
            .len();
        drop(file);
        fs::rename(&partial, &self.path).map_err(|source| LogError::Io {
            what: "rename to the final name",
            path: partial.clone(),
            source,
        })?;
        let mut messages_per_channel = BTreeMap::new();
        if let Some(stats) = &summary.stats {
            for (id, n) in &stats.channel_message_counts {
                if let Some(ch) = summary.channels.get(id) {
                    messages_per_channel.insert(ch.topic.clone(), *n);
                }
            }
        }
        Ok(LogSummary {
            path: self.path.clone(),
            messages_per_channel,
            ticks: self.ticks,
            flushes: self.flushes,
            bytes,
        })
    }
}

impl Drop for McapLogger {
    fn drop(&mut self) {
        // Not finished: hand the stream back without writing a summary (mcap's own Drop would
        // finalise the file). The buffered bytes reach the file, as after a kill.
        if let Some(w) = self.writer.take() {
            drop(w.into_inner());
        }
    }
}
