//! The PID baseline on `quad-target` and `quad-hover-crazyflie`: success rate and tracking
//! RMSE over 100 episodes.
//!
//! `cargo run --release -p kestrel-quad --example pid_baseline`

use kestrel_quad::{
    BaselineReport, CrazyflieHoverEnv, QuadTargetConfig, QuadTargetEnv, evaluate_pid_on_hover,
    evaluate_pid_on_target,
};

fn row(name: &str, r: &BaselineReport) {
    println!(
        "| {name} | {} | {:.1}% | {:.4} | {:.3} | {:.1} |",
        r.episodes,
        100.0 * r.success_rate,
        r.tracking_rmse,
        r.episode_rmse,
        r.mean_return
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("| task | episodes | success | tracking RMSE (m) | episode RMSE (m) | mean return |");
    println!("|---|---|---|---|---|---|");
    let mut env = QuadTargetEnv::paper();
    row(
        "quad-target (paper start)",
        &evaluate_pid_on_target(&mut env, 100, 0)?,
    );
    let mut c = QuadTargetConfig::default();
    c.start_position_noise = 0.5;
    c.start_attitude_noise = 10f64.to_radians();
    let mut env = QuadTargetEnv::new(c)?;
    row(
        "quad-target (start ±0.5 m, ±10°)",
        &evaluate_pid_on_target(&mut env, 100, 0)?,
    );
    let mut env = CrazyflieHoverEnv::standard();
    row(
        "quad-hover-crazyflie (final distance)",
        &evaluate_pid_on_hover(&mut env, 100, 0)?,
    );
    Ok(())
}
