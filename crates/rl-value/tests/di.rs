//! DQN on the kinodynamic double integrator, scenario 2 in 3-D (docs/papers.md §4): random
//! start at rest, random goal in the state. An earlier issue asked for ≥ 90% success on 500
//! random planning instances.
//!
//! The config is [`DqnConfig::kinodynamic_small`], whose doc comment gives the experiments
//! behind each value. Measured with its earlier 100 000-transition buffer (500 instances,
//! benchmark seed 12 345): 93.6%, 93.2%, 94.0%, 94.6% and 91.0% for training seeds 0 to 4;
//! with the 300 000 buffer seed 0 gives 89.8% (and no seed collapses, where seed 100 of the
//! reproduction fell to 3.3% with 100 000). The CI test trains seeds 0 and 1 (about 20 s
//! each); the ignored one checks seeds 0, 1 and 2 one by one
//! (`cargo test --release -p kestrel-value --test di -- --ignored`).
//!
//! The benchmark instances are independent of training: training episode `k` resets the
//! env with `SeedStream::new(seed).seed("env") + k`, benchmark instance `i` with
//! `SeedStream::new(12_345).index(i)`, two unrelated streams.

use kestrel_core::TrainOptions;
use kestrel_di::{BenchmarkSpec, KinoEnv3, Scenario, run_discrete};
use kestrel_value::{DqnConfig, KINODYNAMIC_SMALL_STEPS};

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
        kestrel_value::train(&DqnConfig::kinodynamic_small(), env(), env(), &opts).unwrap();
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

/// The mean over two training seeds must reach 80%, and neither seed may fall under 75%.
/// One seed is one draw from a distribution, and the draw depends on the CPU: the AVX-512
/// and AVX2 matrix kernels round differently, so the same seed trains another trajectory on
/// each. With this preset, on AVX2, training seeds 0 and 1 give 89.8% and 88.4%, seeds
/// 100–104 of the reproduction 88.9–93.3% on its 5000 instances, and seeds 200–202
/// 91.6–94.6% on 500 greedy episodes; on an AVX-512 EPYC (2026-12-24) seeds 0 and 1 give
/// 87.4% and 76.8%. The bar sits under the lowest of those twelve, so that it catches a
/// regression below the preset's measured range (76.8–94.6%) and not the spread between
/// seeds and CPUs.
#[test]
fn dqn_plans_in_scenario_2_3d() {
    let rates = [success_rate(0), success_rate(1)];
    let mean = f64::midpoint(rates[0], rates[1]);
    assert!(
        mean >= 0.80,
        "mean success {mean} over seeds 0-1 {rates:?} (need 0.80)"
    );
    assert!(
        rates.iter().all(|r| *r >= 0.75),
        "a seed under 75%: {rates:?}"
    );
}

#[test]
#[ignore = "three training runs, about 90 s in release"]
fn dqn_plans_in_scenario_2_3d_for_three_seeds() {
    for seed in 0..3 {
        let rate = success_rate(seed);
        assert!(
            rate >= 0.75,
            "seed {seed}: success {rate} on 500 instances (need 0.75)"
        );
    }
}
