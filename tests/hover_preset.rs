//! The `hover` TD3 preset (issue 17, "learning to fly in seconds") is registered in
//! `kestrel train`, valid, and what `--print-config` prints is the preset itself. No timing
//! is asserted (see `examples/hover_in_seconds.rs` for the timed runs).

use kestrel::ac::td3::Td3Config;
use kestrel::core::TrainOptions;
use kestrel::train::{TrainOutcome, TrainRequest, preset_names, run};

#[test]
fn hover_preset_is_registered_valid_and_printed_as_is() {
    assert!(preset_names("td3").contains(&"hover"));
    let preset = Td3Config::hover();
    preset.validate().unwrap();
    assert_eq!(preset.off.actor_hidden, [64, 64]);
    let req = TrainRequest {
        env: "quad-hover-crazyflie".into(),
        algo: "td3".into(),
        preset: "hover".into(),
        config: None,
        opts: TrainOptions::default(),
        print_config: true,
    };
    let TrainOutcome::Config(text) = run(&req).unwrap() else {
        panic!("--print-config trained")
    };
    let printed: Td3Config = toml::from_str(&text).unwrap();
    assert_eq!(printed, preset);
}
