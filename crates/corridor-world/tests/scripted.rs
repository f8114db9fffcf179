//! The scripted gap pilots fly every randomized arena: the layouts are solvable.

use kestrel_core::Env;
use kestrel_corridor::scripted::{channel_gap_action, corridor_gap_action};
use kestrel_corridor::{Channel, CorridorConfig, CorridorStatic};

#[test]
fn gap_pilot_reaches_the_corridor_goal() {
    let cfg = CorridorConfig::default().with_resolution(8, 8);
    let mut env = CorridorStatic::new(cfg).unwrap();
    let mut goals = 0;
    for seed in 0..10 {
        env.reset(Some(seed)).unwrap();
        let end = loop {
            let a = corridor_gap_action(&env);
            let s = env.step(&a).unwrap();
            if s.done() {
                break s;
            }
        };
        assert_eq!(end.info.flag("collision"), Some(false), "seed {seed}");
        if end.info.success() == Some(true) {
            goals += 1;
            assert_eq!(end.reward, 100.0);
        }
    }
    assert_eq!(goals, 10);
}

#[test]
fn gap_pilot_flies_the_channel() {
    let mut env = Channel::paper();
    let mut goals = 0;
    for seed in 0..10 {
        env.reset(Some(seed)).unwrap();
        let end = loop {
            let a = channel_gap_action(&env);
            let s = env.step(&a).unwrap();
            if s.done() {
                break s;
            }
        };
        if end.info.success() == Some(true) {
            goals += 1;
        }
        eprintln!(
            "seed {seed}: {:?} y {:.2}",
            end.info,
            env.state().position.y
        );
    }
    assert_eq!(goals, 10);
}
