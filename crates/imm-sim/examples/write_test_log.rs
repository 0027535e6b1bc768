//! Writes a synthetic MCAP log for the Python reader test (tests/python/test_mcap_read.py).
//!
//! `write_test_log OUT.mcap [--ticks N] [--abort-after N]`
//!
//! Writes `OUT.mcap` (N ticks, default 2000, period 1 ms, flush every 0.1 s) and a sidecar
//! `OUT.mcap.expected.json` with the expected counts and the first and last message of every
//! channel. With `--abort-after N` it logs N ticks, writes the sidecar (with `flushed_ticks`,
//! the ticks logged at the last flush) and aborts the process without finishing: the log stays
//! at `OUT.mcap.partial`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use imm_sim::log::schema::TOPICS;
use imm_sim::log::synthetic::{expected_message, synthetic_run};
use imm_sim::log::{LogOptions, McapLogger, partial_path};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("write_test_log: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut out: Option<PathBuf> = None;
    let mut ticks = 2000usize;
    let mut abort_after: Option<usize> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--ticks" => ticks = args.next().ok_or("--ticks needs a value")?.parse()?,
            "--abort-after" => {
                abort_after = Some(args.next().ok_or("--abort-after needs a value")?.parse()?)
            }
            _ if out.is_none() => out = Some(PathBuf::from(a)),
            _ => return Err(format!("unexpected argument {a}").into()),
        }
    }
    let out = out.ok_or("usage: write_test_log OUT.mcap [--ticks N] [--abort-after N]")?;
    let recs = synthetic_run(ticks, 1e-3);
    let mut meta = BTreeMap::new();
    meta.insert("scenario".to_owned(), "synthetic test log".to_owned());
    meta.insert("ticks".to_owned(), ticks.to_string());
    let mut log = McapLogger::create(&out, &meta, &LogOptions::default())?;
    let n = abort_after.unwrap_or(ticks).min(ticks);
    let mut flushed_ticks = 0;
    for (i, r) in recs[..n].iter().enumerate() {
        let before = log.flushes();
        log.log(r)?;
        if log.flushes() > before {
            flushed_ticks = i + 1;
        }
    }
    let mut channels = serde_json::Map::new();
    for t in TOPICS {
        channels.insert(
            t.to_owned(),
            serde_json::json!({
                "count": n,
                "first": expected_message(t, &recs[0]),
                "last": expected_message(t, &recs[n - 1]),
                "first_log_time": imm_sim::log::time_to_ns(recs[0].t),
                "last_log_time": imm_sim::log::time_to_ns(recs[n - 1].t),
            }),
        );
    }
    let expected = serde_json::json!({
        "ticks": n,
        "flushed_ticks": flushed_ticks,
        "metadata": meta,
        "crate_version": env!("CARGO_PKG_VERSION"),
        "channels": channels,
        "partial": partial_path(&out),
    });
    let mut sidecar = out.clone().into_os_string();
    sidecar.push(".expected.json");
    std::fs::write(&sidecar, serde_json::to_string_pretty(&expected)?)?;
    if abort_after.is_some() {
        // A crash: no finish, no destructors, buffered bytes lost.
        std::process::abort();
    }
    log.finish()?;
    Ok(())
}
