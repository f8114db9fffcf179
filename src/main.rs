//! The `kestrel` command-line tool.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use kestrel::eval::{EvalOptions, evaluate_run_on};
use kestrel::progress::Progress;
use kestrel::registry::{describe_space, envs, make_env};
use kestrel::reproduce::run::{Selection, Workers, run_jobs};
use kestrel::reproduce::{BudgetOverrides, Mode};
use kestrel::sweep::{Shard, Spec, slurm_script};
use kestrel::train::{TrainOutcome, TrainRequest};

/// Reinforcement learning for drones: simulators, learners and paper reproductions.
///
/// Without a subcommand, runs the main job: `reproduce all --quick` (every reproduced
/// paper on its quick budget, in about ten minutes on two cores), into `runs/<date>/`.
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
    /// Train an algorithm on an environment, printing a line per evaluation.
    Train {
        /// The env's registered name (see `kestrel list`).
        #[arg(long)]
        env: String,
        /// The algorithm: dqn, ddqn, ddpg, td3, itd3, sd3, etgl, sac, ppo, trpo.
        #[arg(long)]
        algo: String,
        /// A named preset of the algorithm's config: `auto` (the preset tuned for this env or
        /// its paper, if any, else `default`), `default` (paper/author values), or a name.
        #[arg(long, default_value = "auto")]
        preset: String,
        /// A TOML file holding the whole config (see --print-config); overrides --preset.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Root seed of the run.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Env steps to train for.
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
        /// Evaluate every this many steps.
        #[arg(long, default_value_t = 5_000)]
        eval_every: u64,
        /// Episodes per evaluation.
        #[arg(long, default_value_t = 10)]
        eval_episodes: usize,
        /// Run directory (config, progress.csv, eval.csv, checkpoints).
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// With --run-dir, also write a checkpoint every this many steps (0: only at the
        /// end). A checkpoint holds the whole replay buffer.
        #[arg(long, default_value_t = 0)]
        checkpoint_every: u64,
        /// Threads for the matrix products and convolutions (default 1). The run is
        /// deterministic for a given count; one and two threads round differently.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
        threads: u16,
        /// Print the config as TOML and exit.
        #[arg(long)]
        print_config: bool,
    },
    /// Resume a run from its run directory's last checkpoint (see `train --run-dir`).
    Resume {
        /// The run directory.
        run_dir: PathBuf,
        /// Train to this many env steps in total (default: the run's budget).
        #[arg(long)]
        steps: Option<u64>,
    },
    /// Evaluate a trained run deterministically: the return and every metric its env
    /// reports, as a table and as CSV.
    Eval {
        /// The run directory (written by `train --run-dir`, `reproduce` or `sweep`).
        run_dir: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Episode `k` resets the env with seed `seed + k`.
        #[arg(long, default_value_t = EvalOptions::default().seed)]
        seed: u64,
        /// Where to write the per-episode CSV (default: RUN_DIR/eval-seed<S>-<K>.csv, with
        /// -eps<E> before .csv with --epsilon, -on-<ENV> with --env and -best with --best).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Discrete actions: a uniformly random action with this probability instead of the
        /// greedy one (default 0; 0.05 is the Atari test protocol), a diagnostic of greedy
        /// loops.
        #[arg(long, default_value_t = 0.0)]
        epsilon: f64,
        /// Evaluate on this registered env instead of the run's; it must have the same
        /// observation and action spaces (for example a policy trained from exploring starts
        /// flown from the paper's start).
        #[arg(long)]
        env: Option<String>,
        /// Evaluate the policy kept at the run's best training evaluation (RUN_DIR/best/,
        /// as SB3's best_model.zip; off-policy runs) instead of the last checkpoint's.
        #[arg(long)]
        best: bool,
    },
    /// Reproduce a paper (or `all`): every cell × seed, then the report with the paper's
    /// numbers beside ours.
    Reproduce {
        /// The paper's id (see `kestrel reproduce --help` or docs/papers.md), or `all`.
        paper: String,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Merge run directories (one reproduce, or the shards of a sweep) into a report.
    Report {
        /// Run directories, or directories holding them.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where to write report.md, tables.md, summary.csv and the figures (default:
        /// FIRST_DIR/report).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run one shard of a sweep (a paper's cells × seeds, or a TOML grid over config
    /// fields), or emit a Slurm job-array script that runs every shard.
    Sweep {
        /// A paper id or a TOML grid file.
        spec: String,
        /// The shard to run, `I/N` (0-based).
        #[arg(long)]
        shard: Option<Shard>,
        /// With `--emit slurm`: the number of shards (array tasks).
        #[arg(long)]
        shards: Option<usize>,
        /// Print a job script for this scheduler instead of running (`slurm`).
        #[arg(long)]
        emit: Option<String>,
        /// Print the shard's runs instead of running them.
        #[arg(long)]
        list: bool,
        #[command(flatten)]
        run: RunArgs,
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

/// Options shared by `reproduce` and `sweep`.
#[derive(Debug, Clone, Args)]
struct RunArgs {
    /// The quick budget (the default): minutes per paper, still showing learning.
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The paper's protocol (or the reduced budget its report states).
    #[arg(long)]
    full: bool,
    /// Training seeds per cell (default: the paper's for the mode).
    #[arg(long)]
    seeds: Option<usize>,
    /// Runs at a time, each on its own thread (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Threads for each run's matrix products and convolutions (default 1). A run is
    /// deterministic for a given count; one and two threads round differently.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
    threads: u16,
    /// Output directory (default: runs/<date>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Only the cells whose id starts with this (repeatable): `s2-3d`, `s1-`, `pd-`.
    #[arg(long = "cell")]
    cells: Vec<String>,
    /// Override the env steps of every trained run (smoke runs).
    #[arg(long)]
    steps: Option<u64>,
    /// Override the number of final evaluation instances.
    #[arg(long)]
    instances: Option<usize>,
    /// Override the checkpoint interval (env steps).
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Override the evaluation interval during training (env steps).
    #[arg(long)]
    eval_every: Option<u64>,
}

impl RunArgs {
    fn mode(&self) -> Mode {
        if self.full { Mode::Full } else { Mode::Quick }
    }

    fn selection(&self) -> Selection {
        Selection {
            seeds: self.seeds,
            cells: self.cells.clone(),
            overrides: BudgetOverrides {
                steps: self.steps,
                instances: self.instances,
                checkpoint_every: self.checkpoint_every,
                eval_every: self.eval_every,
            },
        }
    }

    fn workers(&self) -> Workers {
        let jobs = self.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
        });
        Workers::new(jobs).with_threads(usize::from(self.threads))
    }

    fn out(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(default_out)
    }

    /// The arguments that select runs, for the shards of an emitted job script.
    fn passthrough(&self) -> Vec<String> {
        let mut a = vec![if self.full { "--full" } else { "--quick" }.to_string()];
        let mut opt = |name: &str, v: Option<String>| {
            if let Some(v) = v {
                a.push(name.to_string());
                a.push(v);
            }
        };
        opt("--seeds", self.seeds.map(|v| v.to_string()));
        opt("--steps", self.steps.map(|v| v.to_string()));
        opt("--instances", self.instances.map(|v| v.to_string()));
        opt(
            "--checkpoint-every",
            self.checkpoint_every.map(|v| v.to_string()),
        );
        opt("--eval-every", self.eval_every.map(|v| v.to_string()));
        opt(
            "--threads",
            (self.threads != 1).then(|| self.threads.to_string()),
        );
        for c in &self.cells {
            a.push("--cell".into());
            a.push(c.clone());
        }
        a
    }
}

/// `runs/<UTC date>`.
fn default_out() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = (secs / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    PathBuf::from("runs").join(format!("{y:04}-{m:02}-{d:02}"))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::List) => list(),
        Some(Command::CheckEnv { name, seed }) => check(&name, seed),
        Some(Command::Train {
            env,
            algo,
            preset,
            config,
            seed,
            steps,
            eval_every,
            eval_episodes,
            run_dir,
            checkpoint_every,
            threads,
            print_config,
        }) => {
            if threads > 1 {
                kestrel::nn::set_parallelism(kestrel::nn::Parallelism::Rayon(usize::from(threads)));
            }
            let opts = kestrel::core::TrainOptions {
                total_steps: steps,
                seed,
                eval_every,
                eval_episodes,
                run_dir,
                checkpoint_every,
                verbose: true,
            };
            let req = TrainRequest {
                env,
                algo,
                preset,
                config,
                opts,
                print_config,
            };
            train(&req)
        }
        Some(Command::Resume { run_dir, steps }) => resume(&run_dir, steps),
        Some(Command::Eval {
            run_dir,
            episodes,
            seed,
            csv,
            epsilon,
            env,
            best,
        }) => {
            let opts = EvalOptions {
                episodes,
                seed,
                epsilon,
                best,
            };
            eval(&run_dir, &opts, env.as_deref(), csv)
        }
        Some(Command::Reproduce { paper, run }) => reproduce(&paper, &run),
        Some(Command::Report { dirs, out }) => report(&dirs, out),
        Some(Command::Sweep {
            spec,
            shard,
            shards,
            emit,
            list,
            run,
        }) => sweep(&spec, shard, shards, emit.as_deref(), list, &run),
        Some(Command::BenchEnv { name, steps, seed }) => {
            bench(&name, steps, seed, Duration::from_secs(3600))
        }
        None => main_job(),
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
    let all = envs();
    // The name column fits the longest name.
    let w = all.iter().map(|e| e.name.len()).max().unwrap_or(0).max(3);
    println!(
        "{:<w$} {:<34} {:<26} description",
        "env", "observation", "action"
    );
    for entry in all {
        let env = (entry.make)(entry.name)?;
        println!(
            "{:<w$} {:<34} {:<26} {}",
            entry.name,
            describe_space(env.observation_space()),
            describe_space(env.action_space()),
            entry.description
        );
    }
    Ok(())
}

fn train(req: &TrainRequest) -> CliResult {
    match kestrel::train::run(req).map_err(|e| e.to_string())? {
        TrainOutcome::Config(toml) => print!("{toml}"),
        TrainOutcome::Trained(report) => {
            println!(
                "trained {} on {} (seed {}): {} steps, {} episodes in {:.1} s",
                req.algo, req.env, req.opts.seed, report.steps, report.episodes, report.wall_time
            );
            if let Some(e) = report.last_eval() {
                println!(
                    "final evaluation: mean return {:.2} ± {:.2} over {} episodes",
                    e.mean_return,
                    e.std_return,
                    e.returns.len()
                );
            }
            if let Some(best) = report
                .evals
                .iter()
                .max_by(|a, b| a.mean_return.total_cmp(&b.mean_return))
            {
                println!(
                    "best evaluation: mean return {:.2} at step {}",
                    best.mean_return, best.step
                );
            }
        }
    }
    Ok(())
}

fn resume(dir: &std::path::Path, steps: Option<u64>) -> CliResult {
    let spec = kestrel::train::RunSpec::read(dir).map_err(|e| e.to_string())?;
    if let TrainOutcome::Trained(report) =
        kestrel::train::resume(dir, steps).map_err(|e| e.to_string())?
    {
        println!(
            "resumed {} on {} (seed {}): {} steps, {} episodes, {:.1} s in total",
            spec.algo, spec.env, spec.seed, report.steps, report.episodes, report.wall_time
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

/// The bare `cargo run --release`: every reproduced paper on its quick budget.
fn main_job() -> CliResult {
    println!(
        "kestrel {}: the main job, `kestrel reproduce all --quick` ({} at a time)\n\
         (`kestrel --help` lists the subcommands: list, train, eval, reproduce, report, sweep, ...)\n",
        env!("CARGO_PKG_VERSION"),
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
    );
    let run = RunArgs {
        quick: true,
        full: false,
        seeds: None,
        jobs: None,
        threads: 1,
        out: None,
        cells: Vec::new(),
        steps: None,
        instances: None,
        checkpoint_every: None,
        eval_every: None,
    };
    reproduce("all", &run)
}

fn eval(
    dir: &std::path::Path,
    opts: &EvalOptions,
    env: Option<&str>,
    csv: Option<PathBuf>,
) -> CliResult {
    let summary = evaluate_run_on(dir, env, opts)?;
    print!("{}", summary.table());
    let path = csv.unwrap_or_else(|| {
        let mut name = format!("eval-seed{}-{}", opts.seed, opts.episodes);
        if opts.epsilon > 0.0 {
            let _ = write!(name, "-eps{}", opts.epsilon);
        }
        if let Some(env) = env {
            let _ = write!(name, "-on-{env}");
        }
        if opts.best {
            name.push_str("-best");
        }
        dir.join(name + ".csv")
    });
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    kestrel::core::harness::atomic_write(&path, summary.csv().as_bytes())?;
    println!("\nper-episode CSV: {}", path.display());
    Ok(())
}

fn reproduce(which: &str, run: &RunArgs) -> CliResult {
    let out = run.out();
    let ids = [which];
    let progress = Progress::new(0);
    let r = kestrel::reproduce::reproduce(
        &ids,
        run.mode(),
        &run.selection(),
        run.workers(),
        &out,
        &progress,
    )?;
    if let Ok(b) = &r.batch {
        println!("all runs finished in {:.1} s", b.seconds);
    }
    let mut paths = Vec::new();
    for (id, rep) in &r.reports {
        match rep {
            Ok(rep) => {
                print!(
                    "\n{}",
                    std::fs::read_to_string(&rep.tables).unwrap_or_default()
                );
                println!(
                    "{id}: {} of {} of the paper's numbers met; report: {}",
                    rep.claims_met.0,
                    rep.claims_met.1,
                    rep.report.display()
                );
                paths.push(rep.report.clone());
            }
            Err(e) => eprintln!("{id}: no report: {e}"),
        }
    }
    r.batch?;
    if paths.len() > 1 {
        println!("\nreports:");
        for p in &paths {
            println!("  {}", p.display());
        }
    }
    Ok(())
}

fn report(dirs: &[PathBuf], out: Option<PathBuf>) -> CliResult {
    let out = out.unwrap_or_else(|| dirs[0].join("report"));
    let r = kestrel::report::report(dirs, &out)?;
    print!("{}", std::fs::read_to_string(&r.tables)?);
    println!(
        "{}: {} finished runs, {} unfinished; report: {}",
        r.study,
        r.finished,
        r.unfinished.len(),
        r.report.display()
    );
    Ok(())
}

fn sweep(
    spec_arg: &str,
    shard: Option<Shard>,
    shards: Option<usize>,
    emit: Option<&str>,
    list: bool,
    run: &RunArgs,
) -> CliResult {
    let spec = Spec::parse(spec_arg)?;
    let out = run.out();
    let all = spec.jobs(run.mode(), &run.selection(), &out)?;
    if let Some(kind) = emit {
        if kind != "slurm" {
            return Err(format!("unknown --emit `{kind}`; known: slurm").into());
        }
        let n = shards.ok_or("--emit slurm needs --shards N")?;
        if n == 0 {
            return Err("--shards must be at least 1".into());
        }
        let exe = std::env::current_exe()?;
        let spec_abs = match &spec {
            Spec::Grid(_) => std::path::absolute(spec_arg)?.display().to_string(),
            Spec::Paper(id) => id.clone(),
        };
        let out_abs = std::path::absolute(&out)?;
        print!(
            "{}",
            slurm_script(&exe, &spec_abs, &run.passthrough(), n, &out_abs)
        );
        return Ok(());
    }
    let shard = shard.unwrap_or(Shard { index: 0, count: 1 });
    let jobs = shard.select(&all);
    if list {
        for j in &jobs {
            println!("{}\t{}", j.spec.label(), j.dir.display());
        }
        return Ok(());
    }
    println!(
        "shard {}/{}: {} of {} runs",
        shard.index,
        shard.count,
        jobs.len(),
        all.len()
    );
    let progress = Progress::new(jobs.len());
    let b = run_jobs(&jobs, run.workers(), &progress)?;
    std::fs::create_dir_all(&out)?;
    kestrel::core::harness::atomic_write(
        &shard.done_file(&out),
        b.statuses.len().to_string().as_bytes(),
    )?;
    println!(
        "shard {}/{} finished in {:.1} s; merge with `kestrel report {}`",
        shard.index,
        shard.count,
        b.seconds,
        out.display()
    );
    Ok(())
}
