//! The `hover` and `hover-r2` TD3 presets (issue 17, "learning to fly in seconds") are
//! registered in `kestrel train`, valid, and what `--print-config` prints is the preset
//! itself, on the env each is meant for. No timing
//! is asserted (see `examples/hover_in_seconds.rs` for the timed runs).

use kestrel::ac::td3::Td3Config;
use kestrel::core::TrainOptions;
use kestrel::train::{TrainOutcome, TrainRequest, preset_names, run};

#[test]
fn hover_presets_are_registered_valid_and_printed_as_is() {
    for (name, env, preset) in [
        ("hover", "quad-hover-crazyflie", Td3Config::hover()),
        (
            "hover-r2",
            "quad-hover-crazyflie-linear-r2",
            Td3Config::hover_r2(),
        ),
    ] {
        printed_as_is(name, env, &preset);
    }
    assert_eq!(Td3Config::hover_r2().actor_lr, 3e-4);
}

fn printed_as_is(name: &str, env: &str, preset: &Td3Config) {
    assert!(preset_names("td3").contains(&name));
    preset.validate().unwrap();
    assert_eq!(preset.off.actor_hidden, [64, 64]);
    let req = TrainRequest {
        env: env.into(),
        algo: "td3".into(),
        preset: name.into(),
        config: None,
        opts: TrainOptions::default(),
        print_config: true,
    };
    let TrainOutcome::Config(text) = run(&req).unwrap() else {
        panic!("--print-config trained")
    };
    let printed: Td3Config = toml::from_str(&text).unwrap();
    assert_eq!(&printed, preset);
}
