//! Raw throughput of the physics step and the `quad-target` env step, without criterion:
//! run it under `/usr/bin/time` to compare wall time with CPU time on a loaded machine.
//!
//! `cargo run --release -p kestrel-quad --example throughput -- [physics|env] [steps]`

use std::hint::black_box;
use std::time::Instant;

use kestrel_core::Env;
use kestrel_quad::{QuadSim, QuadState, QuadTargetEnv, seed_quadcopter};
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "physics".into());
    let n: u32 = args.next().map_or(Ok(10_000_000), |s| s.parse())?;
    let p = seed_quadcopter();
    let t = Instant::now();
    if mode == "env" {
        let mut env = QuadTargetEnv::paper();
        env.reset(Some(0))?;
        let a = vec![(2.0 * p.hover_omega() / p.omega_max - 1.0) as f32; 4];
        for _ in 0..n {
            let s = env.step(black_box(&a))?;
            if s.done() {
                env.reset(None)?;
            }
        }
    } else {
        let sim = QuadSim::with_params(p)?;
        let mut s = QuadState::hovering(Vector3::new(0.0, 0.0, 1.0), &p);
        let h = [p.hover_omega(); 4];
        for _ in 0..n {
            sim.step(&mut s, black_box(&h))?;
        }
        black_box(s);
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{mode}: {n} steps in {secs:.3} s wall = {:.0} steps/s",
        f64::from(n) / secs
    );
    Ok(())
}
