//! `imm-sim`: reproduce the paper, run scenarios with MCAP logs, Monte Carlo sweeps, plots.

use clap::{Parser, Subcommand};
use imm_sim::log::{LogOptions, RecoveryReport, recover, recovered_path};
use imm_sim::run::{format_paper, run_paper, run_scenario};
use imm_sim::scenario::{self, Scenario};
use imm_sim::shipped::{SHIPPED, shipped};
use imm_sim::sweep::{Vary, sweep};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "imm-sim",
    version,
    about = "Closed-loop simulator of the injection axis (optimal robust tracking control)"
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
    /// Monte Carlo over uniform parameter ranges, in parallel.
    Sweep {
        /// Scenario file or shipped scenario name.
        scenario: String,
        /// A plant parameter range `name=lo:hi` (e.g. mt=40:80); `model.name` varies the controller's model.
        #[arg(long = "vary", required = true)]
        vary: Vec<String>,
        /// Number of samples.
        #[arg(long, default_value_t = 100)]
        samples: usize,
        /// Seed of the sampler (the same seed gives the same sweep).
        #[arg(long, default_value_t = 0)]
        seed: u64,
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
    /// The robustness report: the paper's design and the estimating design on load mismatch,
    /// load steps, bulk-modulus mismatch, sensor noise and ts = 1 ms, with ZOH margins.
    Robustness {
        /// Print one JSON object instead of the tables.
        #[arg(long)]
        json: bool,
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

fn load_scenario(s: &str) -> Result<Scenario, String> {
    let p = Path::new(s);
    if p.exists() || s.ends_with(".toml") {
        return scenario::load(p).map_err(|e| e.to_string());
    }
    match shipped(s) {
        Some(r) => r.map_err(|e| e.to_string()),
        None => Err(format!("{s}: no such file, and not a shipped scenario (see `imm-sim list`)")),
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

fn real_main() -> Result<(), String> {
    let cli = Cli::parse();
    match cli.command {
        Command::Paper { json, out } => {
            let report = run_paper(out.as_deref()).map_err(|e| e.to_string())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
            } else {
                print!("{}", format_paper(&report));
                if let Some(d) = &out {
                    println!("MCAP logs and plots written to {}", d.display());
                }
            }
        }
        Command::Robustness { json } => {
            let report = imm_sim::robustness::run_robustness().map_err(|e| e.to_string())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
            } else {
                print!("{}", imm_sim::robustness::format_robustness(&report));
            }
        }
        Command::Run { scenario, out, json, flush_interval } => {
            let scn = load_scenario(&scenario)?;
            let opts = LogOptions { flush_interval_s: flush_interval, ..LogOptions::default() };
            let (res, _) = run_scenario(&scn, out.as_deref(), &opts).map_err(|e| e.to_string())?;
            let m = res.metrics;
            if json {
                println!("{}", serde_json::to_string_pretty(&m).map_err(|e| e.to_string())?);
            } else {
                println!("scenario {}: {} ticks", scn.config.name, m.ticks);
                println!("  rmse            {} (rad/s, Pa, m, m/s)", fmt4(&m.rmse));
                println!("  max |e|         {}", fmt4(&m.max_abs_error));
                println!("  iae             {}", fmt4(&m.iae));
                println!("  control energy  {:.4e} V^2 s", m.control_energy);
                println!("  saturated time  {:.4e} s", m.saturated_time);
                println!("  Riccati failures {}", m.riccati_failures);
                if let Some(p) = &out {
                    println!("  log             {}", p.display());
                }
            }
        }
        Command::Sweep { scenario, vary, samples, seed, json } => {
            let scn = load_scenario(&scenario)?;
            let vary: Vec<Vary> = vary
                .iter()
                .map(|s| Vary::parse(s))
                .collect::<Result<_, _>>()
                .map_err(|e| e.to_string())?;
            let bar = indicatif::ProgressBar::new(samples as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {eta} left")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let s = sweep(&scn.config, &vary, samples, seed, &|| bar.inc(1))
                .map_err(|e| e.to_string())?;
            bar.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&s).map_err(|e| e.to_string())?);
            } else {
                println!(
                    "sweep of {} over {} samples (seed {}):",
                    scn.config.name, s.samples, s.seed
                );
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
                    println!(
                        "  {:<18} {:>12.4e} {:>12.4e} {:>12.4e}",
                        n, st.mean, st.p95, st.worst
                    );
                }
            }
        }
        Command::Plot { file, out } => {
            let recovered = imm_sim::plot::plot_log(&file, &out).map_err(|e| e.to_string())?;
            if let Some(r) = recovered {
                eprintln!("imm-sim: {} is not a finished log; recovered: {r}", file.display());
            }
            println!("wrote {}", out.display());
        }
        Command::Recover { file, out, json } => {
            let out = match out {
                Some(o) => o,
                None => recovered_path(&file).ok_or_else(|| {
                    format!("{}: the name does not end with .partial; give -o", file.display())
                })?,
            };
            let r = recover(&file, &out).map_err(|e| e.to_string())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?);
            } else {
                print_recovery(&r, &out);
            }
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
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("imm-sim: error: {e}");
            ExitCode::FAILURE
        }
    }
}
