//! The experiment layer end to end, through the `kestrel` binary, on tiny budgets:
//! `reproduce` writes every cell of the paper, reruns skip finished runs, a SIGKILLed
//! reproduce finishes on rerun with the weights of an uninterrupted one, `report` over
//! shards equals a local run, `eval` works on a run of every algorithm family, and bad
//! input gets errors that name the problem.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use kestrel::reproduce::paper;

fn kestrel() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kestrel"))
}

fn run(args: &[&str]) -> Output {
    let out = kestrel().args(args).output().expect("run kestrel");
    assert!(
        out.status.success(),
        "kestrel {args:?} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn fails(args: &[&str]) -> String {
    let out = kestrel().args(args).output().expect("run kestrel");
    assert!(!out.status.success(), "kestrel {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn text(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Arguments of a tiny quick reproduction.
const TINY: [&str; 6] = [
    "--quick",
    "--steps",
    "2000",
    "--instances",
    "20",
    "--jobs=2",
];

#[test]
fn quick_reproduce_reports_every_cell_and_a_rerun_skips_finished_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let mut args = vec!["reproduce", "kinodynamic", "--out", out.to_str().unwrap()];
    args.extend(TINY);
    args.extend(["--seeds", "1"]);
    run(&args);
    let report = out.join("kinodynamic/report");
    let tables = text(&report.join("tables.md"));
    let p = paper("kinodynamic").unwrap();
    for c in &p.cells {
        assert!(
            tables.contains(&format!("| {} |", c.label)),
            "{} missing:\n{tables}",
            c.label
        );
    }
    for claim in &p.claims {
        assert!(tables.contains(claim.what), "{} missing", claim.what);
    }
    assert!(text(&report.join("report.md")).contains("![learning curves](curves.svg)"));
    assert!(report.join("curves.svg").is_file());
    assert!(report.join("figures").read_dir().unwrap().count() >= p.cells.len());
    let metrics = text(&out.join("kinodynamic/s2-3d/seed-100/metrics.json"));

    let again = run(&args);
    let stdout = String::from_utf8_lossy(&again.stdout);
    let skipped = stdout.matches("already finished, skipped").count();
    assert_eq!(skipped, p.cells.len(), "{stdout}");
    assert_eq!(
        text(&out.join("kinodynamic/s2-3d/seed-100/metrics.json")),
        metrics
    );
    assert_eq!(text(&report.join("tables.md")), tables);
}

/// The network weights (every tensor) of a run's final checkpoint.
fn weights(run: &Path) -> Vec<(String, Vec<f32>)> {
    let ck = kestrel::nn::Checkpoint::load(run.join("checkpoint/agent.safetensors")).unwrap();
    let mut names: Vec<String> = ck.names().map(str::to_string).collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let t = ck.tensor(&n).unwrap().data().to_vec();
            (n, t)
        })
        .collect()
}

#[test]
fn a_sigkilled_reproduce_finishes_on_rerun_with_the_uninterrupted_weights() {
    let dir = tempfile::tempdir().unwrap();
    let args = |out: &Path| -> Vec<String> {
        [
            "reproduce",
            "kinodynamic",
            "--quick",
            "--cell",
            "s2-3d",
            "--seeds",
            "1",
            "--steps",
            "60000",
            "--checkpoint-every",
            "2000",
            "--instances",
            "20",
            "--jobs",
            "1",
            "--out",
        ]
        .iter()
        .map(ToString::to_string)
        .chain([out.display().to_string()])
        .collect()
    };
    let full = dir.path().join("full");
    run(&args(&full).iter().map(String::as_str).collect::<Vec<_>>());

    let cut = dir.path().join("cut");
    let run_dir = cut.join("kinodynamic/s2-3d/seed-100");
    let mut child = kestrel()
        .args(args(&cut))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    // Kill once the run has written its second checkpoint (mid-training).
    let progress = run_dir.join("progress.csv");
    loop {
        let ck = run_dir.join("checkpoint/agent.safetensors");
        let rows = std::fs::read_to_string(&progress).map_or(0, |t| t.lines().count());
        if ck.is_file() && rows > 60 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    assert!(
        !run_dir.join("metrics.json").exists(),
        "the run finished before it was killed; raise --steps"
    );
    let rerun = run(&args(&cut).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(String::from_utf8_lossy(&rerun.stdout).contains("resumed and finished"));
    assert_eq!(
        weights(&run_dir),
        weights(&full.join("kinodynamic/s2-3d/seed-100"))
    );
    let m = |d: &Path| {
        let j: serde_json::Value = serde_json::from_str(&text(&d.join("metrics.json"))).unwrap();
        j["metrics"].clone()
    };
    assert_eq!(m(&run_dir), m(&full.join("kinodynamic/s2-3d/seed-100")));
    // The training time is the whole run's: at least the wall time its last checkpoint
    // recorded (the killed part plus the resumed one), not only the resumed part.
    let j: serde_json::Value = serde_json::from_str(&text(&run_dir.join("metrics.json"))).unwrap();
    let recorded = kestrel_core::checkpoint::RunEnvelope::read(&run_dir)
        .unwrap()
        .wall_time();
    let train_seconds = j["train_seconds"].as_f64().unwrap();
    assert!(
        train_seconds >= recorded && recorded > 0.0,
        "train_seconds {train_seconds} < the checkpoint's {recorded}"
    );
}

#[test]
fn report_over_shards_equals_a_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("local");
    let sel = ["--cell", "s1-", "--cell", "s4-2d", "--seeds", "2"];
    let mut args = vec!["reproduce", "kinodynamic", "--out", local.to_str().unwrap()];
    args.extend(TINY);
    args.extend(sel);
    run(&args);
    let shards = dir.path().join("shards");
    for i in 0..3 {
        let shard = format!("{i}/3");
        let mut a = vec![
            "sweep",
            "kinodynamic",
            "--shard",
            &shard,
            "--out",
            shards.to_str().unwrap(),
        ];
        a.extend(TINY);
        a.extend(sel);
        run(&a);
        assert!(shards.join(format!(".shard-{i}-of-3.done")).is_file());
    }
    let merged = dir.path().join("merged");
    run(&[
        "report",
        shards.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    for f in ["tables.md", "summary.csv"] {
        assert_eq!(
            text(&merged.join(f)),
            text(&local.join("kinodynamic/report").join(f)),
            "{f}"
        );
    }
    // The emitted job script runs every shard with the same selection.
    let script = run(&[
        "sweep",
        "kinodynamic",
        "--shards",
        "3",
        "--emit",
        "slurm",
        "--seeds",
        "2",
        "--out",
        shards.to_str().unwrap(),
    ]);
    let script = String::from_utf8_lossy(&script.stdout);
    assert!(
        script.contains("#SBATCH --array=0-2") && script.contains("--seeds 2"),
        "{script}"
    );

    // Mixing budgets or studies is refused, naming the difference.
    let other = dir.path().join("other");
    let mut a = vec!["reproduce", "kinodynamic", "--out", other.to_str().unwrap()];
    a.extend(TINY);
    a.extend(["--cell", "s1-3d", "--seeds", "2"]);
    let at = a.iter().position(|x| *x == "2000").unwrap();
    a[at] = "3000";
    run(&a);
    let e = fails(&["report", local.to_str().unwrap(), other.to_str().unwrap()]);
    assert!(
        e.contains("different configs") && e.contains("budget.steps"),
        "{e}"
    );
    // A rerun into a directory of another budget is refused too.
    let e = fails(
        &a.iter()
            .map(|s| if *s == "3000" { "4000" } else { s })
            .collect::<Vec<_>>(),
    );
    assert!(
        e.contains("holds another run") && e.contains("budget.steps"),
        "{e}"
    );
}

fn train(dir: &Path, name: &str, env: &str, algo: &str, preset: &str) -> PathBuf {
    let run_dir = dir.join(name);
    run(&[
        "train",
        "--env",
        env,
        "--algo",
        algo,
        "--preset",
        preset,
        "--steps",
        "800",
        "--eval-every",
        "0",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    run_dir
}

#[test]
fn eval_works_on_a_run_of_every_family_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    for (name, env, algo, preset) in [
        ("dqn", "cartpole", "dqn", "cartpole"),
        ("td3", "pendulum", "td3", "fast"),
        ("sac", "pendulum", "sac", "fast"),
        ("ppo-d", "cartpole", "ppo", "cartpole"),
        ("trpo-c", "pendulum", "trpo", "default"),
        ("dqn-di", "di-s2", "dqn", "kinodynamic-small"),
    ] {
        let run_dir = train(dir.path(), name, env, algo, preset);
        let csv = dir.path().join(format!("{name}.csv"));
        let args = [
            "eval",
            run_dir.to_str().unwrap(),
            "--episodes",
            "3",
            "--seed",
            "7",
            "--csv",
            csv.to_str().unwrap(),
        ];
        let out = run(&args);
        let table = String::from_utf8_lossy(&out.stdout);
        assert!(
            table.contains("| return |") && table.contains("| length |"),
            "{name}: {table}"
        );
        let first = text(&csv);
        assert_eq!(first.lines().count(), 4, "{name}: {first}");
        if env == "di-s2" {
            assert!(
                table.contains("| success |") && table.contains("| violation |"),
                "{table}"
            );
        }
        run(&args);
        assert_eq!(text(&csv), first, "{name}: eval is not deterministic");
    }
    let e = fails(&["eval", dir.path().to_str().unwrap()]);
    assert!(e.contains("run.toml"), "{e}");
}

/// A trained discrete corridor cell is also flown ε-greedily (`EPS_TEST`) and with the
/// policy kept at its best training evaluation: the `eps_` and `best_` metrics are in
/// `metrics.json`, and the flights are rows of `eval-episodes.csv` under their own layout
/// names, next to the greedy ones. Its only evaluation is at the last step, so the kept
/// policy is the final one and its flights equal the greedy ones.
#[test]
fn corridor_value_cells_get_an_epsilon_test() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    run(&[
        "reproduce",
        "corridor",
        "--quick",
        "--cell",
        "ddqn",
        "--seeds",
        "1",
        "--steps",
        "300",
        "--eval-every",
        "300",
        "--instances",
        "3",
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let run_dir = out.join("corridor/ddqn/seed-5000");
    let metrics = text(&run_dir.join("metrics.json"));
    for key in [
        "eps_goal",
        "eps_level_1",
        "eps_collision",
        "eps_timeout",
        "eps_steps",
        "best_goal",
        "best_level_1",
        "best_collision",
        "best_timeout",
        "best_steps",
    ] {
        assert!(
            metrics.contains(&format!("\"{key}\"")),
            "{key} missing: {metrics}"
        );
    }
    let csv = text(&run_dir.join("eval-episodes.csv"));
    let rows = |layout: &str| {
        csv.lines()
            .filter(|l| l.split(',').nth(2) == Some(layout))
            .count()
    };
    assert_eq!(
        (
            rows("training"),
            rows("training-eps0.05"),
            rows("training-best")
        ),
        (3, 3, 3),
        "{csv}"
    );
    let flights = |layout: &str| -> Vec<String> {
        csv.lines()
            .filter(|l| l.split(',').nth(2) == Some(layout))
            .map(|l| l.replacen(layout, "", 1))
            .collect()
    };
    assert_eq!(flights("training"), flights("training-best"));
}

#[test]
fn epsilon_eval_is_deterministic_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = train(dir.path(), "dqn", "cartpole", "dqn", "cartpole");
    let rd = run_dir.to_str().unwrap();
    let csv = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let eval = |eps: &str, out: &str| {
        run(&[
            "eval",
            rd,
            "--episodes",
            "5",
            "--seed",
            "7",
            "--epsilon",
            eps,
            "--csv",
            out,
        ]);
        text(std::path::Path::new(out))
    };
    let greedy = eval("0", &csv("g.csv"));
    let random = eval("1", &csv("r1.csv"));
    assert_eq!(
        eval("1", &csv("r2.csv")),
        random,
        "epsilon eval is not deterministic"
    );
    // Uniformly random actions on CartPole end in about 22 steps on average; whatever the
    // short run learned, five fully random episodes are not its greedy ones.
    assert_ne!(random, greedy);
    let lengths: Vec<f64> = random
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    assert!(
        (8.0..60.0).contains(&mean),
        "random CartPole episodes of mean length {mean}"
    );
    let e = fails(&["eval", rd, "--epsilon", "1.5"]);
    assert!(e.contains("epsilon"), "{e}");
    let cont = train(dir.path(), "td3", "pendulum", "td3", "fast");
    let e = fails(&["eval", cont.to_str().unwrap(), "--epsilon", "0.05"]);
    assert!(e.contains("discrete"), "{e}");
}

/// `eval --env` flies a run's policy on another env of the same spaces: a policy trained from
/// exploring starts, flown from the paper's fixed start, repeats one flight in every episode
/// (a deterministic policy from one deterministic state), where its own env's starts differ.
#[test]
fn eval_on_another_env_of_the_same_spaces() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = train(
        dir.path(),
        "explore",
        "quad-target-hover-rates-explore",
        "td3",
        "fast",
    );
    let rd = run_dir.to_str().unwrap();
    let returns = |extra: &[&str], out: &str| -> Vec<String> {
        let out = dir.path().join(out);
        let mut args = vec![
            "eval",
            rd,
            "--episodes",
            "4",
            "--csv",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run(&args);
        text(&out)
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(2).unwrap().to_string())
            .collect()
    };
    let own = returns(&[], "own.csv");
    let paper = returns(&["--env", "quad-target-hover-rates"], "paper.csv");
    assert_eq!(paper.len(), 4);
    assert!(
        paper.iter().all(|r| *r == paper[0]),
        "the paper's fixed start gave different flights: {paper:?}"
    );
    assert!(
        own.iter().any(|r| *r != own[0]),
        "exploring starts gave one flight: {own:?}"
    );
    let e = fails(&["eval", rd, "--env", "pendulum"]);
    assert!(e.contains("spaces") && e.contains("pendulum"), "{e}");
    let e = fails(&["eval", rd, "--env", "nope"]);
    assert!(e.contains("nope"), "{e}");
}

#[test]
fn unknown_names_list_the_valid_ones() {
    let e = fails(&["reproduce", "nope"]);
    assert!(
        e.contains("unknown paper `nope`") && e.contains("kinodynamic"),
        "{e}"
    );
    let e = fails(&[
        "reproduce",
        "kinodynamic",
        "--cell",
        "zz",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(
        e.contains("unknown cell `zz`") && e.contains("s2-3d"),
        "{e}"
    );
    let e = fails(&["train", "--env", "nope", "--algo", "dqn", "--steps", "10"]);
    assert!(
        e.contains("unknown env `nope`") && e.contains("cartpole"),
        "{e}"
    );
    let e = fails(&[
        "train", "--env", "cartpole", "--algo", "a2c", "--steps", "10",
    ]);
    assert!(
        e.contains("unknown algorithm `a2c`") && e.contains("dqn"),
        "{e}"
    );
    let e = fails(&["sweep", "kinodynamic", "--shard", "3/3"]);
    assert!(e.contains("shard `3/3`"), "{e}");
    let e = fails(&[
        "reproduce",
        "itd3",
        "--instances",
        "0",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(e.contains("--instances must be at least 1"), "{e}");
}

#[test]
fn a_grid_sweep_runs_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let grid = dir.path().join("grid.toml");
    std::fs::write(
        &grid,
        "name = \"lr\"\nenv = \"cartpole\"\nalgo = \"dqn\"\npreset = \"cartpole\"\n\
         steps = 600\nepisodes = 3\nseeds = 2\n[grid]\nlr = [0.001, 0.0001]\n",
    )
    .unwrap();
    let out = dir.path().join("o");
    run(&[
        "sweep",
        grid.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ]);
    let cfg = text(&out.join("lr/lr=0.0001/seed-1/sweep-config.toml"));
    assert!(cfg.contains("lr = 0.0001"), "{cfg}");
    run(&[
        "report",
        out.to_str().unwrap(),
        "--out",
        dir.path().join("r").to_str().unwrap(),
    ]);
    let tables = text(&dir.path().join("r/tables.md"));
    assert!(
        tables.contains("| lr=0.001 | 2 |") && tables.contains("| lr=0.0001 | 2 |"),
        "{tables}"
    );
    std::fs::write(
        &grid,
        "name = \"bad\"\nenv = \"cartpole\"\nalgo = \"dqn\"\nsteps = 600\n[grid]\nnope = [1]\n",
    )
    .unwrap();
    let e = fails(&[
        "sweep",
        grid.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("unknown config field `nope`"), "{e}");
}

/// `reproduce itd3` writes the paper's curves over training episodes, and each point is the
/// rolling-50 success rate recomputed here from the run's own `progress.csv`.
#[test]
fn itd3_episode_curves_follow_the_training_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    run(&[
        "reproduce",
        "itd3",
        "--out",
        out.to_str().unwrap(),
        "--quick",
        "--steps",
        "1500",
        "--instances",
        "2",
        "--seeds",
        "1",
        "--cell",
        "itd3",
        "--jobs=1",
    ]);
    let report = out.join("itd3/report");
    let md = text(&report.join("report.md"));
    assert!(md.contains("episodes-success-rolling50.svg"), "{md}");
    assert!(report.join("figures/itd3-seed1000-flight.svg").is_file());
    let log = text(&out.join("itd3/itd3/seed-1000/progress.csv"));
    let success: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
        .collect();
    let progress: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    let curve = text(&report.join("curves/itd3-success-rolling50.csv"));
    let rows: Vec<Vec<f64>> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), success.len());
    for (i, r) in rows.iter().enumerate() {
        let w = &success[(i + 1).saturating_sub(50)..=i];
        let want = w.iter().sum::<f64>() / w.len() as f64;
        assert_eq!(r[0], (i + 1) as f64);
        assert!(
            (r[1] - want).abs() < 1e-12,
            "episode {}: {} vs {want}",
            i + 1,
            r[1]
        );
    }
    let crow = text(&report.join("curves/itd3-crow-fly-rolling50.csv"));
    let last: Vec<f64> = crow
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let tail = &progress[progress.len().saturating_sub(50)..];
    let want = tail.iter().sum::<f64>() / tail.len() as f64;
    assert!((last[1] - want).abs() < 1e-9, "{} vs {want}", last[1]);
}

/// The off-policy loop keeps the best training evaluation's policy in `RUN/best/`:
/// `best.json` names the step of the highest mean return in `eval.csv` (the first of
/// equals), and `eval --best` flies that policy, which here differs from the last one.
#[test]
fn the_best_evaluation_policy_is_kept_and_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("best-run");
    let rd = run_dir.to_str().unwrap();
    run(&[
        "train",
        "--env",
        "cartpole",
        "--algo",
        "dqn",
        "--preset",
        "cartpole",
        "--steps",
        "6000",
        "--eval-every",
        "1000",
        "--eval-episodes",
        "3",
        "--run-dir",
        rd,
    ]);
    // eval.csv: step, mean return, ... (header first).
    let evals: Vec<(u64, f64)> = text(&run_dir.join("eval.csv"))
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[1].parse().unwrap())
        })
        .collect();
    assert_eq!(evals.len(), 6);
    let (mut step, mut top) = (0, f64::NEG_INFINITY);
    for &(s, r) in &evals {
        if r > top {
            (step, top) = (s, r);
        }
    }
    let best: serde_json::Value =
        serde_json::from_str(&text(&run_dir.join("best").join("best.json"))).unwrap();
    assert_eq!(best["step"].as_u64().unwrap(), step, "{evals:?}");
    assert!((best["mean_return"].as_f64().unwrap() - top).abs() < 1e-9);
    assert_eq!(best["episodes"].as_u64().unwrap(), 3);
    let csv = |extra: &[&str], out: &str| -> String {
        let out = dir.path().join(out);
        let mut args = vec![
            "eval",
            rd,
            "--episodes",
            "3",
            "--csv",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run(&args);
        text(&out)
    };
    let last = csv(&[], "last.csv");
    let kept = csv(&["--best"], "best.csv");
    if step != 6000 {
        assert_ne!(last, kept, "the best policy is the last one");
    }
    // A PPO run keeps none, and says so.
    let ppo = train(dir.path(), "ppo", "cartpole", "ppo", "cartpole");
    let e = fails(&["eval", ppo.to_str().unwrap(), "--best"]);
    assert!(e.contains("best"), "{e}");
}
