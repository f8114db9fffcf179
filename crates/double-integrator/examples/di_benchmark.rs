//! Runs the paper's planning benchmark with the hand-written `pd_action` baseline on
//! every scenario in 2-D and 3-D, prints the success rates, and writes the success
//! maps as SVG.
//!
//! `cargo run --release -p kestrel-di --example di_benchmark -- [instances] [out_dir]`
//! (defaults: 1000 instances, the system temp dir).

use kestrel_di::{
    BenchmarkReport, BenchmarkSpec, KinoConfig, Scenario, SuccessMapOptions, pd_policy,
    run_discrete,
};

fn run<const D: usize>(
    s: Scenario,
    spec: &BenchmarkSpec<D>,
) -> Result<(KinoConfig<D>, BenchmarkReport<D>), Box<dyn std::error::Error>> {
    let cfg = s.config::<D>()?;
    let report = run_discrete(&cfg, spec, pd_policy(&cfg)?)?;
    Ok((cfg, report))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(Ok(1000), |a| a.parse())?;
    let out = args
        .next()
        .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
    std::fs::create_dir_all(&out)?;
    println!("| scenario | 2-D success | 3-D success |");
    println!("|---|---|---|");
    for s in Scenario::ALL {
        let (_, r2) = run::<2>(s, &BenchmarkSpec::new(n, 0))?;
        let (_, r3) = run::<3>(s, &BenchmarkSpec::new(n, 0))?;
        let k = s.number();
        r2.write_success_map(
            out.join(format!("di2d-s{k}-pd.svg")),
            &SuccessMapOptions::titled(format!("2-D scenario {k}, PD baseline")),
        )?;
        r3.write_success_map(
            out.join(format!("di-s{k}-pd.svg")),
            &SuccessMapOptions::titled(format!("3-D scenario {k}, PD baseline (x-y)")),
        )?;
        r3.write_success_map(
            out.join(format!("di-s{k}-pd-iso.svg")),
            &SuccessMapOptions::titled(format!("3-D scenario {k}, PD baseline")).isometric(),
        )?;
        println!(
            "| S{k} | {:.1}% | {:.1}% |",
            100.0 * r2.success_rate(),
            100.0 * r3.success_rate()
        );
    }
    println!("success maps written to {}", out.display());
    Ok(())
}
