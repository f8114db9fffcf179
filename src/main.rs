//! The `kestrel` command-line tool.

use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use kestrel::registry::{self, describe_space, envs, make_env};

/// Reinforcement learning for drones: simulators, learners and paper reproductions.
#[derive(Debug, Parser)]
#[command(name = "kestrel", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the registered environments with their observation and action spaces.
    List,
    /// Check an environment against the gymnasium contract.
    CheckEnv {
        /// The env's registered name (see `kestrel list`).
        name: String,
        /// Seed of the checker's random actions.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Measure an environment's steps per second with random actions.
    BenchEnv {
        /// The env's registered name.
        name: String,
        /// Number of steps.
        #[arg(long, default_value_t = 1_000_000)]
        steps: u64,
        /// Seed of the env and the actions.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::List) => list(),
        Some(Command::CheckEnv { name, seed }) => check(&name, seed),
        Some(Command::BenchEnv { name, steps, seed }) => {
            bench(&name, steps, seed, Duration::from_secs(3600))
        }
        None => overview(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

type CliResult = Result<(), Box<dyn std::error::Error>>;

fn list() -> CliResult {
    println!(
        "{:<26} {:<34} {:<26} description",
        "env", "observation", "action"
    );
    for entry in envs() {
        let env = (entry.make)(entry.name)?;
        println!(
            "{:<26} {:<34} {:<26} {}",
            entry.name,
            describe_space(env.observation_space()),
            describe_space(env.action_space()),
            entry.description
        );
    }
    Ok(())
}

fn check(name: &str, seed: u64) -> CliResult {
    let mut env = make_env(name)?;
    let report = env
        .check(seed)
        .map_err(|e| format!("check-env {name} failed: {e}"))?;
    println!(
        "check-env {name}: ok ({} episodes, {} steps checked)",
        report.episodes, report.steps
    );
    Ok(())
}

fn bench(name: &str, steps: u64, seed: u64, budget: Duration) -> CliResult {
    let mut env = make_env(name)?;
    let t = env.bench(steps, budget, seed)?;
    println!(
        "bench-env {name}: {} steps, {} episodes in {:.3} s = {:.0} steps/s",
        t.steps,
        t.episodes,
        t.seconds,
        t.steps_per_second()
    );
    Ok(())
}

/// The bare `cargo run --release`: the env list and each env's throughput. Later
/// releases run the paper reproductions here.
fn overview() -> CliResult {
    println!(
        "kestrel {}: registered environments\n",
        env!("CARGO_PKG_VERSION")
    );
    list()?;
    println!("\nthroughput (random actions, single thread, up to 1 s each):");
    for entry in registry::envs() {
        bench(entry.name, 5_000_000, 0, Duration::from_secs(1))?;
    }
    println!("\nrun `kestrel check-env NAME` to check an env, `kestrel --help` for more.");
    Ok(())
}
