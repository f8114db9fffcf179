//! DQN on the kinodynamic double integrator, scenario 2 in 3-D (docs/papers.md §4): random
//! start at rest, random goal in the state. The acceptance: ≥ 90% success on 500
//! random planning instances.
//!
//! The config is [`DqnConfig::kinodynamic_small`], whose doc comment gives the experiments
//! behind each value. Measured with it (500 instances, benchmark seed 12 345): 93.6%, 93.2%,
//! 94.0%, 94.6% and 91.0% for training seeds 0 to 4. The CI test trains seed 0 (about 30 s
//! in the dev and release profiles); the ignored one checks seeds 0, 1 and 2
//! (`cargo test --release -p kestrel-value --test di -- --ignored`).
//!
//! The benchmark instances are independent of training: training episode `k` resets the
//! env with `SeedStream::new(seed).seed("env") + k`, benchmark instance `i` with
//! `SeedStream::new(12_345).index(i)`, two unrelated streams.

use kestrel_core::TrainOptions;
use kestrel_di::{BenchmarkSpec, KinoEnv3, Scenario, run_discrete};
use kestrel_value::{DqnConfig, KINODYNAMIC_SMALL_STEPS, dqn};

/// Trains with `seed` and returns the success rate on the 500-instance benchmark.
fn success_rate(seed: u64) -> f64 {
    let mut kc = Scenario::S2.config::<3>().unwrap();
    kc.normalize_obs = true;
    kc.relative_targets = true;
    let env = || KinoEnv3::new(kc.clone()).unwrap();
    let opts = TrainOptions {
        total_steps: KINODYNAMIC_SMALL_STEPS,
        seed,
        eval_every: 0,
        ..TrainOptions::default()
    };
    let (mut agent, report) =
        dqn::train(&DqnConfig::kinodynamic_small(), env(), env(), &opts).unwrap();
    assert_eq!(report.steps, KINODYNAMIC_SMALL_STEPS);
    let bench = run_discrete(&kc, &BenchmarkSpec::new(500, 12_345), |o| {
        agent.predict(o).unwrap()
    })
    .unwrap();
    assert_eq!(bench.instances.len(), 500);
    let rate = bench.success_rate();
    eprintln!(
        "di S2 3-D, seed {seed}: {:.1}% success on 500 instances ({} episodes, {:.1} s of training)",
        100.0 * rate,
        report.episodes,
        report.wall_time
    );
    rate
}

#[test]
fn dqn_plans_in_scenario_2_3d() {
    let rate = success_rate(0);
    assert!(rate >= 0.90, "success {rate} on 500 instances (need 0.90)");
}

#[test]
#[ignore = "three training runs, about 90 s in release"]
fn dqn_plans_in_scenario_2_3d_for_three_seeds() {
    for seed in 0..3 {
        let rate = success_rate(seed);
        assert!(
            rate >= 0.90,
            "seed {seed}: success {rate} on 500 instances (need 0.90)"
        );
    }
}
