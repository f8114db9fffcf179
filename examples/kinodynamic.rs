//! §4 `kinodynamic` (docs/papers.md §4): DQN kinodynamic motion planning on the double
//! integrator, scenarios 1–4 in 3-D and 2-D, beside a PD baseline.
//!
//! `cargo run --release --example kinodynamic -- [--quick|--full] [--seeds N] [--jobs J] [--out DIR]`
//!
//! A thin call into `kestrel::reproduce` (the same as `kestrel reproduce kinodynamic`): it
//! trains every cell × seed, benchmarks each policy on held-out instances, and prints the
//! paper's table with our numbers beside it. Rerunning skips finished runs.

use std::path::PathBuf;

use kestrel::progress::Progress;
use kestrel::reproduce::run::{Selection, Workers};
use kestrel::reproduce::{Mode, reproduce};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut mode = Mode::Quick;
    let mut sel = Selection::default();
    let mut jobs = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let mut out = PathBuf::from("runs/example-kinodynamic");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--quick" => mode = Mode::Quick,
            "--full" => mode = Mode::Full,
            "--seeds" => sel.seeds = Some(value("--seeds")?.parse()?),
            "--jobs" => jobs = value("--jobs")?.parse()?,
            "--out" => out = PathBuf::from(value("--out")?),
            other => return Err(format!("unknown argument `{other}`; see the file's doc").into()),
        }
    }
    let progress = Progress::new(0);
    let r = reproduce(
        &["kinodynamic"],
        mode,
        &sel,
        Workers::new(jobs),
        &out,
        &progress,
    )?;
    for (_, rep) in r.reports {
        let rep = rep?;
        print!("{}", std::fs::read_to_string(&rep.tables)?);
        println!("report: {}", rep.report.display());
    }
    r.batch?;
    Ok(())
}
