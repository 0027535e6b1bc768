//! [`McapLogger`]: the streaming MCAP writer of a closed-loop run.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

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

/// Bytes held in memory since the last flush point beyond which [`McapLogger::log`] flushes
/// early \[bytes\] (8 MiB): bounds the memory of a run logged with a long (or infinite)
/// `flush_interval_s`; at the default 0.1 s a flush holds a few tens of kB.
pub const MAX_PENDING_BYTES: usize = 8 << 20;

/// Options of [`McapLogger`].
#[derive(Clone, Debug, PartialEq)]
pub struct LogOptions {
    /// Interval of *simulated* time between chunk flushes \[s\] (default 0.1 s). A run killed
    /// mid-way keeps every message written before the last flush (see [`McapLogger`] for exactly
    /// what the file holds). `0` flushes after every tick; `f64::INFINITY` flushes only when
    /// [`MAX_PENDING_BYTES`] have accumulated and at `finish`.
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
/// # What a killed run leaves
///
/// The `mcap` writer starts every chunk with a placeholder length (`u64::MAX`) and seeks back
/// to patch it when the chunk is complete. The logger puts a [`FlushPointStream`] under it,
/// which keeps every byte written since the last *flush point* in memory (and serves those
/// seeks there) and writes them to the file in one `write` call at the next flush point,
/// followed by the 50-byte [`FLUSH_POINT_TRAILER`] (DataEnd, a Footer without summary, the
/// magic), which the next flush point overwrites. The flush points are: the end of
/// [`create`](Self::create) (header, the chunk with the schemas and channels, the Metadata
/// record), every scheduled [`flush`](Self::flush) (every `flush_interval_s` of simulated
/// time, after the open chunk is closed), an early flush when [`MAX_PENDING_BYTES`] have
/// accumulated, and [`finish`](Self::finish) (which writes the real summary and footer instead
/// of the trailer). So at any instant `<path>.partial` holds exactly:
///
/// - the MCAP magic, the Header, a chunk with the Schema and Channel records, the Metadata
///   record, then
/// - complete Chunk records, each followed by its MessageIndex records: every message logged
///   up to the last flush point, and nothing after it; no length placeholder ever;
/// - the trailer: the file is a complete MCAP file without summary, which readers read
///   linearly (Python's `make_reader(f).iter_messages()` falls back to its `NonSeekingReader`
///   and reads every message; the `mcap` crate's `MessageStream` too);
/// - or, instead of the trailer, a torn tail, only if the process dies *during* the write of
///   a flush point (a kernel may stop a write to a regular file part-way for a fatal signal):
///   a prefix of that flush point's bytes, possibly followed by the rest of the previous
///   trailer. Readers then stop with an error at the torn record; [`super::recover`] drops it.
///
/// [`super::recover`] (`imm-sim recover`) turns any of these into a finished, indexed file.
///
/// Dropping the logger without calling [`finish`](Self::finish) does *not* finalise the file:
/// the bytes since the last flush point are discarded, so `<path>.partial` is left exactly as
/// a kill at that moment would leave it, and `<path>` is never created.
pub struct McapLogger {
    writer: Option<Writer<FlushPointStream>>,
    stream: FlushPointStream,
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
        let stream = FlushPointStream::new(file);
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
            .create(stream.clone())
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
        stream.commit().map_err(|source| LogError::Io {
            what: "write",
            path: partial.clone(),
            source,
        })?;
        Ok(McapLogger {
            writer: Some(writer),
            stream,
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

    fn writer(&mut self) -> Result<&mut Writer<FlushPointStream>, LogError> {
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
        } else if self.stream.pending_len() >= MAX_PENDING_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// A flush point: closes the current chunk and appends everything logged since the last
    /// flush point to the file, so everything logged so far survives a kill.
    pub fn flush(&mut self) -> Result<(), LogError> {
        let partial = self.partial.clone();
        let res = self.writer()?.flush();
        if let Err(source) = res {
            self.writer = None;
            return Err(LogError::Mcap { what: "flushing".to_owned(), path: partial, source });
        }
        if let Err(source) = self.stream.commit() {
            self.writer = None;
            return Err(LogError::Io { what: "write", path: partial, source });
        }
        Ok(())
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
        drop(writer.into_inner());
        let bytes = self.stream.commit_and_close().map_err(|source| LogError::Io {
            what: "write",
            path: partial.clone(),
            source,
        })?;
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
        // finalise the file). The bytes since the last flush point are never committed, so the
        // file stays as a kill at this moment would leave it.
        if let Some(w) = self.writer.take() {
            drop(w.into_inner());
        }
    }
}

/// The state shared by the clones of a [`FlushPointStream`].
#[derive(Debug)]
struct FlushPointState {
    /// The file; `None` once closed.
    file: Option<File>,
    /// Bytes in the file \[bytes\].
    committed: u64,
    /// The bytes after `committed`, not yet in the file.
    pending: Vec<u8>,
    /// The stream position (absolute offset) \[bytes\].
    pos: u64,
}

/// A `Write + Seek` stream over a file that writes to the file only at flush points.
///
/// Every byte written goes to an in-memory buffer; seeks may move anywhere inside that buffer
/// (the `mcap` writer seeks back only into the chunk it is writing, to patch its length and
/// header) but not before the last flush point, nor past the end. [`commit`](Self::commit)
/// writes the buffer and [`FLUSH_POINT_TRAILER`] to the file with one `write_all` and makes
/// the buffer's end the new flush point.
/// `Write::flush` does nothing: the `mcap` writer also flushes in the middle of finishing a
/// chunk, before the header is patched, so only the owner (which knows that no chunk is open)
/// decides when bytes reach the file.
///
/// Clones share one stream (the logger keeps a clone to commit while the `mcap` writer owns the
/// other).
#[derive(Clone, Debug)]
pub struct FlushPointStream {
    state: Arc<Mutex<FlushPointState>>,
}

impl FlushPointStream {
    /// A stream appending to `file`, which must be empty and positioned at its start.
    pub fn new(file: File) -> Self {
        FlushPointStream {
            state: Arc::new(Mutex::new(FlushPointState {
                file: Some(file),
                committed: 0,
                pending: Vec::with_capacity(1 << 16),
                pos: 0,
            })),
        }
    }

    fn lock(&self) -> io::Result<MutexGuard<'_, FlushPointState>> {
        self.state.lock().map_err(|_| io::Error::other("flush-point stream poisoned by a panic"))
    }

    /// Bytes written since the last flush point \[bytes\].
    pub fn pending_len(&self) -> usize {
        self.lock().map(|s| s.pending.len()).unwrap_or(0)
    }

    /// Bytes in the file \[bytes\].
    pub fn committed_len(&self) -> u64 {
        self.lock().map(|s| s.committed).unwrap_or(0)
    }

    /// A flush point: writes the pending bytes, followed by [`FLUSH_POINT_TRAILER`], to the
    /// file at the end of the committed bytes (over the previous trailer) in one `write_all`,
    /// and makes the end of the pending bytes the new flush point.
    pub fn commit(&self) -> io::Result<()> {
        self.commit_inner(true)
    }

    fn commit_inner(&self, trailer: bool) -> io::Result<()> {
        let mut s = self.lock()?;
        let s = &mut *s;
        let Some(file) = s.file.as_mut() else {
            return Err(io::Error::other("flush-point stream already closed"));
        };
        let n = s.pending.len();
        if trailer {
            s.pending.extend_from_slice(&FLUSH_POINT_TRAILER);
        }
        file.seek(SeekFrom::Start(s.committed))?;
        let res = file.write_all(&s.pending);
        s.pending.truncate(n);
        res?;
        s.committed += n as u64;
        s.pending.clear();
        Ok(())
    }

    /// The final flush point (no trailer: the pending bytes end with the `mcap` writer's own
    /// footer); closes the file and returns its length \[bytes\].
    pub fn commit_and_close(&self) -> io::Result<u64> {
        self.commit_inner(false)?;
        let mut s = self.lock()?;
        let len = s.committed;
        if let Some(mut file) = s.file.take() {
            // Drops what is left of the last trailer if the final bytes were shorter.
            file.set_len(len)?;
            file.flush()?;
        }
        Ok(len)
    }
}

/// What [`FlushPointStream::commit`] writes after the data of every flush point, and the next
/// flush point overwrites: a DataEnd record (data-section CRC 0, "not computed"), a Footer
/// without summary (summary start 0, summary-offset start 0, summary CRC 0) and the MCAP magic,
/// 50 bytes. With it, an unfinished log is a complete MCAP file without summary (readers fall
/// back to a linear read) at every flush point.
pub const FLUSH_POINT_TRAILER: [u8; 50] = {
    let mut t = [0u8; 50];
    // DataEnd: opcode 0x0f, length 4, data_section_crc 0.
    t[0] = 0x0f;
    t[1] = 4;
    // Footer: opcode 0x02, length 20, summary_start 0, summary_offset_start 0, summary_crc 0.
    t[13] = 0x02;
    t[14] = 20;
    // The magic.
    let magic = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
    let mut i = 0;
    while i < 8 {
        t[42 + i] = magic[i];
        i += 1;
    }
    t
};

impl Write for FlushPointStream {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut s = self.lock()?;
        let s = &mut *s;
        // `pos >= committed` and `pos <= committed + pending.len()` always hold (see `seek`).
        let off = usize::try_from(s.pos - s.committed).map_err(io::Error::other)?;
        let overlap = buf.len().min(s.pending.len() - off);
        s.pending[off..off + overlap].copy_from_slice(&buf[..overlap]);
        s.pending.extend_from_slice(&buf[overlap..]);
        s.pos += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Seek for FlushPointStream {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let mut s = self.lock()?;
        let end = s.committed + s.pending.len() as u64;
        let target = match pos {
            SeekFrom::Start(n) => Some(n),
            SeekFrom::End(d) => end.checked_add_signed(d),
            SeekFrom::Current(d) => s.pos.checked_add_signed(d),
        };
        match target {
            Some(t) if t >= s.committed && t <= end => {
                s.pos = t;
                Ok(t)
            }
            _ => Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "seek to {pos:?} outside the unflushed bytes {}..={end} of the log",
                    s.committed
                ),
            )),
        }
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.lock()?.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flush_point_stream_writes_only_at_commits() {
        let dir = std::env::temp_dir().join(format!("imm-sim-fps-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.bin");
        let s = FlushPointStream::new(File::create(&path).unwrap());
        let mut w = s.clone();
        w.write_all(b"hello world").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"");
        // Patch inside the pending bytes, as the mcap writer patches a chunk header.
        w.seek(SeekFrom::Start(6)).unwrap();
        w.write_all(b"W").unwrap();
        assert_eq!(w.stream_position().unwrap(), 7);
        w.seek(SeekFrom::End(0)).unwrap();
        w.write_all(b"!").unwrap();
        s.commit().unwrap();
        let mut want = b"hello World!".to_vec();
        want.extend_from_slice(&FLUSH_POINT_TRAILER);
        assert_eq!(fs::read(&path).unwrap(), want);
        assert_eq!((s.committed_len(), s.pending_len()), (12, 0));
        // Not before the flush point, not past the end.
        assert!(w.seek(SeekFrom::Start(11)).is_err());
        assert!(w.seek(SeekFrom::Current(1)).is_err());
        assert!(w.seek(SeekFrom::Current(-100)).is_err());
        // The next flush point overwrites the trailer; the last one has none.
        w.write_all(b"xy").unwrap();
        s.commit().unwrap();
        assert_eq!(fs::read(&path).unwrap().len(), 14 + FLUSH_POINT_TRAILER.len());
        w.write_all(b"z").unwrap();
        assert_eq!(s.commit_and_close().unwrap(), 15);
        assert_eq!(fs::read(&path).unwrap(), b"hello World!xyz");
        assert!(s.commit().is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn trailer_is_data_end_footer_and_magic() {
        let t = &FLUSH_POINT_TRAILER;
        let rec = |at: usize| {
            let len = u64::from_le_bytes(t[at + 1..at + 9].try_into().unwrap()) as usize;
            (mcap::parse_record(t[at], &t[at + 9..at + 9 + len]).unwrap(), at + 9 + len)
        };
        let (data_end, next) = rec(0);
        assert!(matches!(data_end, mcap::records::Record::DataEnd(d) if d.data_section_crc == 0));
        let (footer, next) = rec(next);
        let mcap::records::Record::Footer(f) = footer else { panic!("not a footer") };
        assert_eq!((f.summary_start, f.summary_offset_start, f.summary_crc), (0, 0, 0));
        assert_eq!(&t[next..], mcap::MAGIC);
    }
}
