//! `imm-sim`: reproduce the paper, run scenarios with MCAP logs, Monte Carlo sweeps, plots.
//!
//! Exit codes: 0 ok, 2 bad input (nothing was run), 3 the command completed but a run in it is
//! degraded (Riccati fallbacks, a non-finite metric, a command outside the drive limits) or a
//! sweep sample was rejected, 4 the command failed while running (an output could not be
//! written, no sweep sample ran). The definitions are those of `imm_sim::run` (its module doc),
//! and `imm-sim --help` prints them. Every `--json` document carries `"schema_version"`
//! ([`imm_sim::run::JSON_SCHEMA_VERSION`]).

use clap::{Parser, Subcommand};
use imm_sim::log::{LogError, LogOptions, RecoveryReport, recover, recovered_path};
use imm_sim::plot::PlotError;
use imm_sim::run::{
    Degradation, JSON_SCHEMA_VERSION, RunError, RunReport, RunStatus, exit_code, format_paper,
    metric_degradations, run_paper, run_scenario,
};
use imm_sim::scenario::{self, Scenario};
use imm_sim::shipped::{SHIPPED, shipped};
use imm_sim::sweep::{SweepError, SweepOptions, SweepSummary, Vary, sweep};
use serde::Serialize;
use std::fmt::Display;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The exit-code and JSON contract, printed by `imm-sim --help` (`imm_sim::run` documents the
/// same; the cli test checks that the codes and the schema version here match the constants).
const EXIT_CODES_HELP: &str = "\
Exit codes:
  0  ok: the command completed and every run in it is clean
  2  bad input, nothing was run: a usage error, a scenario that does not load, a configuration
     the simulator rejects (invalid parameter or timing, eq. (25) infeasible at the design
     point), a bad --vary range, --samples 0, an input log that cannot be read
  3  degraded: the command completed, but a run in it is degraded (a tick's Riccati solve
     failed and kept the last good gain, a metric is NaN or infinite, or an applied command
     left [u_min, u_max]), a sweep sample's configuration was rejected, or a robustness
     case's design was refused; saturation alone is not a degradation
  4  failed: an output (MCAP log, plot, directory) could not be written, the sweep's thread
     pool could not be built, or no sweep sample ran

JSON: every --json document is one object with \"schema_version\": 1 (incremented when a key
is removed, renamed or changes meaning) and, for run, paper, sweep and robustness, \"status\":
\"ok\", \"degraded\" or \"failed\" (the meaning of exit code 0, 3 or 4). NaN and infinity are
written as null. Diagnostics go to stderr; stdout holds only the report.";

/// The `sweep` subcommand's JSON layout, printed by `imm-sim sweep --help`.
const SWEEP_HELP: &str = "\
sweep --json keys: schema_version, status, names (the varied parameters, in --vary order),
lo, hi, samples, first_index, seed, completed (samples that ran), rmse, max_abs_error, iae
(four {mean, p95, worst} each, over the samples that ran), control_energy, saturated_time,
riccati_failures ({mean, p95, worst}), values (one row per sample: the drawn values), runs (one
per sample: the metrics of `run --json`, or null for a failed sample), failed ([{index, params:
{name: value}, error}]: samples whose configuration was rejected; the sweep goes on), degraded
([{index, params, degradations}]); on a cycle scenario also cycle (the cycle metrics' statistics)
and cycle_runs (per sample, as `run --json` writes them; docs/cli.md). Sample i (global index first_index + row) draws its values
from ChaCha8 keyed by --seed on stream i, so chunks run with the same seed and consecutive
--first-index values concatenate to the same sweep.
Exit code: 0 every sample ran clean, 3 a sample failed or is degraded, 4 no sample ran, 2 bad
arguments.";

/// The `run` subcommand's JSON layout, printed by `imm-sim run --help`.
const RUN_HELP: &str = "\
run --json keys: schema_version, scenario, status (\"ok\" or \"degraded\"), degradations (a list
of {kind: riccati_failures | non_finite_metrics | command_outside_limits, ...}), and the metrics:
rmse, max_abs_error, iae (four values: rad/s, Pa, m, m/s), control_energy [V^2 s],
saturated_time [s], ticks, riccati_failures, u_applied_min, u_applied_max [V].
A scenario with [cycle] (an injection cycle) adds: phase_times {fill: [t0, t1], hold: [t1, t2]}
[s], switchover_position [m], switchover_pressure [Pa], switchover_mode (stroke | pressure |
time), fill_velocity_rmse [m/s] (against the profile over stroke, pressure-limited ticks
excluded), pressure_limited_ticks, stage_positions [m], peak_pressure, peak_fill_pressure [Pa],
hold_pressure_rmse [Pa] (from 50 ms into each hold stage), hold_pressure_overshoot,
hold_pressure_overshoot_settled [-] (definitions: docs/cli.md).
Exit code: 0 clean, 3 degraded, 2 bad scenario, 4 the MCAP log could not be written.";

#[derive(Parser)]
#[command(
    name = "imm-sim",
    version,
    about = "Closed-loop simulator of the injection axis (optimal robust tracking control)",
    after_help = EXIT_CODES_HELP
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run vd1, vd2, setpoints 1-6 and the mass perturbation; print Tables 2, 3 and 4 (RMSE).
    Paper {
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
        /// Write one MCAP log and one PNG plot per run into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run one scenario (a TOML file, or the name of a shipped scenario).
    #[command(after_help = RUN_HELP)]
    Run {
        /// Scenario file or shipped scenario name (see `imm-sim list`).
        scenario: String,
        /// Write the MCAP log here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the metrics as JSON.
        #[arg(long)]
        json: bool,
        /// Chunk flush interval of the log in simulated time [s].
        #[arg(long, default_value_t = 0.1)]
        flush_interval: f64,
    },
    /// Monte Carlo over uniform parameter ranges, in parallel; a rejected sample is recorded
    /// and the sweep goes on.
    #[command(after_help = SWEEP_HELP)]
    Sweep {
        /// Scenario file or shipped scenario name.
        scenario: String,
        /// A parameter range `name=lo:hi` (e.g. mt=40:80, flow_c=0:3e4): a plant parameter; `model.name` the controller's model; on a cycle `process.name` / `model_process.name` the melt and cavity (a_s v_s0 beta_m v_c r0 r1 knee).
        #[arg(long = "vary", required = true)]
        vary: Vec<String>,
        /// Number of samples.
        #[arg(long, default_value_t = 100)]
        samples: usize,
        /// Seed of the sampler (the same seed gives the same sweep).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Global index of the first sample: run samples first_index .. first_index + samples
        /// (a chunk of a larger sweep with the same seed).
        #[arg(long, default_value_t = 0)]
        first_index: u64,
        /// Threads of the sweep's pool (default: RAYON_NUM_THREADS or every logical core).
        #[arg(long)]
        threads: Option<NonZeroUsize>,
        /// Print the summary as JSON (with every sample).
        #[arg(long)]
        json: bool,
    },
    /// Plot an MCAP log: velocity tracking, control input, the four states (PNG or SVG). An
    /// unfinished log (a killed run's `.partial`) is plotted up to its last intact chunk.
    Plot {
        /// The MCAP log.
        file: PathBuf,
        /// Output image (.png or .svg).
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
    },
    /// The robustness report: the paper's design, the estimating LQR (robust_lqr) and the
    /// constrained tracker (robust) on load mismatch, load steps and ramps, bulk-modulus
    /// mismatch, sensor noise, missing sensors, ts = 1 ms and a pressure limit, with ZOH margins.
    Robustness {
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Export the design constants of a machine file (`[plant]`, `[controller]`, `[estimator]`,
    /// `[timing] ts`) for firmware that does not design on target: the paper design's gain,
    /// scaling, limits, rho and ZOH margins; with `design = "robust"` also the constrained
    /// tracker's LQR gain, ADMM cache, Kalman gain, mass-estimate transition and limits.
    Design {
        /// The machine file (e.g. machines/default.toml).
        machine: PathBuf,
        /// Output format.
        #[arg(long, value_enum)]
        emit: EmitFormat,
        /// Write here instead of standard output.
        #[arg(short = 'o', long = "out")]
        out: Option<PathBuf>,
    },
    /// Recover an unfinished or damaged MCAP log (e.g. the `.partial` file of a killed run):
    /// write a finished, indexed copy with every message up to the last intact chunk.
    Recover {
        /// The damaged log.
        file: PathBuf,
        /// Output file (default: the input's name without `.partial`).
        #[arg(short = 'o', long = "out")]
        out: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// List the shipped scenarios.
    List,
}

/// Why a command stopped: its exit code and message.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn bad_input(e: impl Display) -> Self {
        Self { code: exit_code::BAD_INPUT, message: e.to_string() }
    }
    fn failed(e: impl Display) -> Self {
        Self { code: exit_code::FAILED, message: e.to_string() }
    }
    fn run(e: RunError) -> Self {
        Self { code: e.exit_code(), message: e.to_string() }
    }
    fn sweep(e: SweepError) -> Self {
        match e {
            SweepError::ThreadPool(_) => Self::failed(e),
            _ => Self::bad_input(e),
        }
    }
}

/// `true` if `e` is about reading `input` (bad input), not about writing an output.
fn is_input_error(e: &LogError, input: &Path) -> bool {
    match e {
        LogError::NotMcap { .. }
        | LogError::Decode { .. }
        | LogError::UnknownChannel { .. }
        | LogError::BadOption { .. } => true,
        LogError::Io { path, .. } | LogError::Mcap { path, .. } => path == input,
        _ => false,
    }
}

fn log_failure(e: LogError, input: &Path) -> Failure {
    if is_input_error(&e, input) { Failure::bad_input(e) } else { Failure::failed(e) }
}

fn plot_failure(e: PlotError, input: &Path) -> Failure {
    match e {
        PlotError::Log(e) => {
            let code =
                if is_input_error(&e, input) { exit_code::BAD_INPUT } else { exit_code::FAILED };
            Failure { code, message: format!("plot: {e}") }
        }
        PlotError::NoData { .. } | PlotError::UnsupportedFormat { .. } => Failure::bad_input(e),
        _ => Failure::failed(e),
    }
}

/// A report of another module with the document's `schema_version` (and `status`) added.
#[derive(Serialize)]
struct Versioned<'a, T: Serialize> {
    schema_version: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    status: Option<RunStatus>,
    #[serde(flatten)]
    body: &'a T,
}

fn print_json<T: Serialize>(v: &T) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(v).map_err(Failure::failed)?;
    println!("{text}");
    Ok(())
}

fn warn_degraded(what: &str, d: &[Degradation]) {
    for x in d {
        eprintln!("imm-sim: degraded: {what}: {x}");
    }
}

fn load_scenario(s: &str) -> Result<Scenario, Failure> {
    let p = Path::new(s);
    if p.exists() || s.ends_with(".toml") {
        return scenario::load(p).map_err(Failure::bad_input);
    }
    match shipped(s) {
        Some(r) => r.map_err(Failure::bad_input),
        None => Err(Failure::bad_input(format!(
            "{s}: no such file, and not a shipped scenario (see `imm-sim list`)"
        ))),
    }
}

fn fmt4(v: &[f64; 4]) -> String {
    format!("[{:.4e}, {:.4e}, {:.4e}, {:.4e}]", v[0], v[1], v[2], v[3])
}

fn print_recovery(r: &RecoveryReport, out: &Path) {
    println!("recovered {} -> {}", r.input.display(), out.display());
    println!("  messages        {} in {} chunks", r.messages, r.chunks);
    for (topic, n) in &r.messages_per_channel {
        println!("    {topic:<14} {n}");
    }
    match (r.first_log_time_ns, r.last_log_time_ns) {
        (Some(a), Some(b)) => println!(
            "  log time        {:.6} s .. {:.6} s ({:.6} s of simulated time)",
            a as f64 * 1e-9,
            b as f64 * 1e-9,
            r.duration_s()
        ),
        _ => println!("  log time        none (no messages)"),
    }
    println!(
        "  records         {} schemas, {} channels, {} metadata, {} attachments",
        r.schemas, r.channels, r.metadata, r.attachments
    );
    println!(
        "  bytes           kept {} of {} ({} dropped); wrote {}",
        r.bytes_kept,
        r.input_bytes,
        r.bytes_dropped(),
        r.output_bytes.unwrap_or(0)
    );
    println!("  stopped         {}", r.stop);
}

fn print_sweep(name: &str, s: &SweepSummary) {
    let range = if s.samples == 1 {
        format!("sample {}", s.first_index)
    } else {
        format!("samples {}..={}", s.first_index, s.first_index + s.samples as u64 - 1)
    };
    println!(
        "sweep of {name} over {} ({range}, seed {}): {} ran, {} failed, {} degraded",
        s.names.join(", "),
        s.seed,
        s.completed,
        s.failed.len(),
        s.degraded.len()
    );
    if s.completed == 0 {
        return;
    }
    println!("  {:<18} {:>12} {:>12} {:>12}", "metric", "mean", "p95", "worst");
    let names = ["x1 [rad/s]", "x2 [Pa]", "x3 [m]", "x4 [m/s]"];
    for (i, n) in names.iter().enumerate() {
        let st = s.rmse[i];
        println!(
            "  {:<18} {:>12.4e} {:>12.4e} {:>12.4e}",
            format!("rmse {n}"),
            st.mean,
            st.p95,
            st.worst
        );
    }
    for (n, st) in [
        ("control energy", s.control_energy),
        ("saturated time", s.saturated_time),
        ("Riccati failures", s.riccati_failures),
    ] {
        println!("  {:<18} {:>12.4e} {:>12.4e} {:>12.4e}", n, st.mean, st.p95, st.worst);
    }
}

/// Failed (and, separately, degraded) samples named on stderr before the rest are counted.
const MAX_SAMPLE_LINES: usize = 10;

fn param_text(p: &imm_sim::sweep::ParamValues) -> String {
    p.0.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")
}

/// The cycle metrics of `imm-sim run` (text form; `--json` has the same keys).
fn print_cycle(c: &imm_sim::metrics::CycleMetrics) {
    let [f0, f1] = c.phase_times.fill;
    println!("  fill            {f0:.4} .. {f1:.4} s");
    if let Some([h0, h1]) = c.phase_times.hold {
        println!("  hold            {h0:.4} .. {h1:.4} s");
    }
    println!(
        "  switchover      {} at y = {:.4} mm, x2 = {:.4} MPa",
        c.switchover_mode.unwrap_or("none"),
        c.switchover_position * 1e3,
        c.switchover_pressure * 1e-6
    );
    println!(
        "  fill velocity   rmse {:.4} mm/s ({} pressure-limited ticks excluded)",
        c.fill_velocity_rmse * 1e3,
        c.pressure_limited_ticks
    );
    let stages: Vec<String> = c.stage_positions.iter().map(|y| format!("{:.3}", y * 1e3)).collect();
    println!("  stage changes   [{}] mm", stages.join(", "));
    println!(
        "  peak pressure   {:.4} MPa (fill {:.4} MPa)",
        c.peak_pressure * 1e-6,
        c.peak_fill_pressure * 1e-6
    );
    println!(
        "  hold pressure   rmse {:.4e} Pa, overshoot {:.4} % (settled {:.4} %)",
        c.hold_pressure_rmse,
        c.hold_pressure_overshoot * 1e2,
        c.hold_pressure_overshoot_settled * 1e2
    );
}

fn real_main() -> Result<RunStatus, Failure> {
    let cli = Cli::parse();
    match cli.command {
        Command::Paper { json, out } => {
            let report = run_paper(out.as_deref()).map_err(Failure::run)?;
            for r in report.table2.iter().chain(&report.table3).chain(&report.table4) {
                warn_degraded(&r.scenario, &r.degradations);
            }
            if json {
                print_json(&report)?;
            } else {
                print!("{}", format_paper(&report));
                if let Some(d) = &out {
                    println!("MCAP logs and plots written to {}", d.display());
                }
            }
            Ok(report.status)
        }
        Command::Robustness { json } => {
            // the report runs shipped cases only: an error here is a broken installation
            let report = imm_sim::robustness::run_robustness().map_err(Failure::failed)?;
            let mut degraded = false;
            for row in &report.rows {
                for (design, o) in [
                    ("paper", &row.paper),
                    ("robust_lqr", &row.robust_lqr),
                    ("robust", &row.robust),
                ] {
                    let what = format!("{} ({design} design)", row.case);
                    if let Some(e) = &o.error {
                        eprintln!("imm-sim: degraded: {what}: the design was refused: {e}");
                        degraded = true;
                    }
                    if let Some(m) = &o.metrics {
                        let d = metric_degradations(m);
                        warn_degraded(&what, &d);
                        degraded |= !d.is_empty();
                    }
                    if o.u_within_limits == Some(false) {
                        eprintln!("imm-sim: degraded: {what}: the command left [u_min, u_max]");
                        degraded = true;
                    }
                }
            }
            let status = RunStatus::from_degraded(degraded);
            if json {
                print_json(&Versioned {
                    schema_version: JSON_SCHEMA_VERSION,
                    status: Some(status),
                    body: &report,
                })?;
            } else {
                print!("{}", imm_sim::robustness::format_robustness(&report));
            }
            Ok(status)
        }
        Command::Run { scenario, out, json, flush_interval } => {
            let scn = load_scenario(&scenario)?;
            let opts = LogOptions { flush_interval_s: flush_interval, ..LogOptions::default() };
            let (res, _) = run_scenario(&scn, out.as_deref(), &opts).map_err(Failure::run)?;
            let report = RunReport::from_result(&scn.config, &res);
            warn_degraded(&scn.config.name, &report.degradations);
            let m = report.metrics;
            if json {
                print_json(&report)?;
            } else {
                println!("scenario {}: {} ticks", scn.config.name, m.ticks);
                println!("  rmse            {} (rad/s, Pa, m, m/s)", fmt4(&m.rmse));
                println!("  max |e|         {}", fmt4(&m.max_abs_error));
                println!("  iae             {}", fmt4(&m.iae));
                println!("  control energy  {:.4e} V^2 s", m.control_energy);
                println!("  saturated time  {:.4e} s", m.saturated_time);
                println!("  Riccati failures {}", m.riccati_failures);
                if let Some(c) = &res.cycle {
                    print_cycle(c);
                }
                if let Some(p) = &out {
                    println!("  log             {}", p.display());
                }
            }
            Ok(report.status)
        }
        Command::Sweep { scenario, vary, samples, seed, first_index, threads, json } => {
            let scn = load_scenario(&scenario)?;
            let vary: Vec<Vary> = vary
                .iter()
                .map(|s| Vary::parse(s))
                .collect::<Result<_, _>>()
                .map_err(Failure::sweep)?;
            let bar = indicatif::ProgressBar::new(samples as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {eta} left")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let opts = SweepOptions { samples, seed, first_index, threads };
            let s = sweep(&scn.config, &vary, &opts, &|| bar.inc(1)).map_err(Failure::sweep);
            bar.finish_and_clear();
            let s = s?;
            for f in s.failed.iter().take(MAX_SAMPLE_LINES) {
                eprintln!(
                    "imm-sim: sample {} ({}) failed: {}",
                    f.index,
                    param_text(&f.params),
                    f.error
                );
            }
            for d in s.degraded.iter().take(MAX_SAMPLE_LINES) {
                warn_degraded(
                    &format!("sample {} ({})", d.index, param_text(&d.params)),
                    &d.degradations,
                );
            }
            let more = s.failed.len().saturating_sub(MAX_SAMPLE_LINES)
                + s.degraded.len().saturating_sub(MAX_SAMPLE_LINES);
            if more > 0 {
                eprintln!("imm-sim: {more} more failed or degraded samples (see --json)");
            }
            if json {
                print_json(&s)?;
            } else {
                print_sweep(&scn.config.name, &s);
            }
            Ok(s.status)
        }
        Command::Plot { file, out } => {
            let recovered =
                imm_sim::plot::plot_log(&file, &out).map_err(|e| plot_failure(e, &file))?;
            if let Some(r) = recovered {
                eprintln!("imm-sim: {} is not a finished log; recovered: {r}", file.display());
            }
            println!("wrote {}", out.display());
            Ok(RunStatus::Ok)
        }
        Command::Recover { file, out, json } => {
            let out = match out {
                Some(o) => o,
                None => recovered_path(&file).ok_or_else(|| {
                    Failure::bad_input(format!(
                        "{}: the name does not end with .partial; give -o",
                        file.display()
                    ))
                })?,
            };
            let r = recover(&file, &out).map_err(|e| log_failure(e, &file))?;
            if json {
                print_json(&Versioned {
                    schema_version: JSON_SCHEMA_VERSION,
                    status: None,
                    body: &r,
                })?;
            } else {
                print_recovery(&r, &out);
            }
            Ok(RunStatus::Ok)
        }
        Command::Design { machine, emit, out } => {
            use imm_sim::design_export::{Emit, design, emit as write_design, load};
            let m = load(&machine).map_err(Failure::bad_input)?;
            let e = design(&m).map_err(Failure::bad_input)?;
            let fmt = match emit {
                EmitFormat::C => Emit::C,
                EmitFormat::Rust => Emit::Rust,
                EmitFormat::Json => Emit::Json,
            };
            let text = write_design(&e, fmt).map_err(Failure::bad_input)?;
            match out {
                Some(p) => std::fs::write(&p, text).map_err(|err| {
                    Failure::failed(format!("{}: cannot write: {err}", p.display()))
                })?,
                None => print!("{text}"),
            }
            Ok(RunStatus::Ok)
        }
        Command::List => {
            for (name, text) in SHIPPED {
                let desc = text
                    .lines()
                    .find_map(|l| l.strip_prefix("description = \""))
                    .map(|d| d.trim_end_matches('"'))
                    .unwrap_or("");
                println!("{name:<12} {desc}");
            }
            Ok(RunStatus::Ok)
        }
    }
}

/// `imm-sim design --emit`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum EmitFormat {
    /// C99 header (`#define`s, `static const float` arrays).
    C,
    /// Rust module (`pub const`, f64).
    Rust,
    /// JSON object (f64, round-trip exact).
    Json,
}

fn main() -> ExitCode {
    match real_main() {
        Ok(status) => ExitCode::from(status.exit_code()),
        Err(Failure { code, message }) => {
            eprintln!("imm-sim: error: {message}");
            ExitCode::from(code)
        }
    }
}
