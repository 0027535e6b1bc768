//! Reading MCAP logs back: whole files ([`read_log`]) and truncated ones ([`recover_log`]).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use super::LogError;

/// One message of a log, decoded from JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedMessage {
    /// Channel topic (e.g. `/state`).
    pub channel: String,
    /// Log time \[ns\] (simulation time).
    pub log_time: u64,
    /// Publish time \[ns\] (equal to the log time in imm-sim logs).
    pub publish_time: u64,
    /// Sequence number (the tick index in imm-sim logs, modulo 2^32).
    pub sequence: u32,
    /// The decoded JSON message (`Null` for a channel whose encoding is not `json`).
    pub value: serde_json::Value,
}

/// Everything read from a log, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogContents {
    /// Messages in file order (imm-sim writes them in time order).
    pub messages: Vec<LoggedMessage>,
    /// Metadata records: (name, key/value map).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// `true` if the file ended with the MCAP end magic (a finished log).
    pub complete: bool,
    /// For an incomplete file read by [`recover_log`]: where the reader stopped and why.
    pub damage: Option<String>,
}

impl LogContents {
    /// Messages on `channel`, in file order.
    pub fn channel<'a>(&'a self, channel: &'a str) -> impl Iterator<Item = &'a LoggedMessage> {
        self.messages.iter().filter(move |m| m.channel == channel)
    }

    /// Message count per channel topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let mut c = BTreeMap::new();
        for m in &self.messages {
            *c.entry(m.channel.clone()).or_insert(0) += 1;
        }
        c
    }

    /// The map of the first Metadata record called `name`, if any.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.iter().find(|(n, _)| n == name).map(|(_, m)| m)
    }
}

/// Reads a finished log: every message, decoded, and the metadata. Fails (naming the file) on
/// a truncated or damaged file; use [`recover_log`] for those.
pub fn read_log(path: &Path) -> Result<LogContents, LogError> {
    stream(path, true)
}

/// Streams a possibly truncated log (e.g. the `.partial` file of a killed run) with the `mcap`
/// crate's linear reader and returns every message before the first damage; `damage` says where
/// it stopped. A finished file reads as with [`read_log`].
pub fn recover_log(path: &Path) -> Result<LogContents, LogError> {
    stream(path, false)
}

fn stream(path: &Path, strict: bool) -> Result<LogContents, LogError> {
    let mut file = File::open(path).map_err(|source| LogError::Io {
        what: "open",
        path: path.to_owned(),
        source,
    })?;
    let mut reader = LinearReader::new();
    let mut channels: HashMap<u16, (String, bool)> = HashMap::new();
    let mut out = LogContents::default();
    let mut saw_footer = false;
    let mcap_err = |what: &str, source| LogError::Mcap {
        what: what.to_owned(),
        path: path.to_owned(),
        source,
    };
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) if strict => return Err(mcap_err("reading", e)),
            Err(e) => {
                out.damage = Some(format!("stopped after {} messages: {e}", out.messages.len()));
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n)).map_err(|source| LogError::Io {
                    what: "read",
                    path: path.to_owned(),
                    source,
                })?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) if strict => return Err(mcap_err("parsing a record", e)),
                    Err(e) => {
                        out.damage =
                            Some(format!("bad record after {} messages: {e}", out.messages.len()));
                        break;
                    }
                };
                match record {
                    Record::Channel(ch) => {
                        let json = ch.message_encoding == "json";
                        channels.insert(ch.id, (ch.topic, json));
                    }
                    Record::Message { header, data } => {
                        let Some((topic, json)) = channels.get(&header.channel_id) else {
                            return Err(LogError::UnknownChannel {
                                id: header.channel_id,
                                path: path.to_owned(),
                            });
                        };
                        let value = if *json {
                            serde_json::from_slice(&data).map_err(|source| LogError::Decode {
                                channel: topic.clone(),
                                path: path.to_owned(),
                                source,
                            })?
                        } else {
                            serde_json::Value::Null
                        };
                        out.messages.push(LoggedMessage {
                            channel: topic.clone(),
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            sequence: header.sequence,
                            value,
                        });
                    }
                    Record::Metadata(m) => out.metadata.push((m.name, m.metadata)),
                    Record::Footer(_) => saw_footer = true,
                    _ => {}
                }
            }
        }
    }
    out.complete = saw_footer && out.damage.is_none();
    Ok(out)
}
