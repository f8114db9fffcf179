//! # kestrel-quad
//!
//! A 6-DOF quadrotor simulator for reinforcement learning: rigid-body dynamics with rotor
//! speeds as state, an optional first-order motor lag, X and + layouts, a fixed-step RK4
//! integrator that allocates nothing, a cascaded PID controller, two higher-level action
//! interfaces flown through it, and two tasks implementing [`kestrel_core::Env`]:
//!
//! | env | module | what |
//! |---|---|---|
//! | `quad-target` | [`target`] | docs/papers.md §2 (ETGL comparison): climb from (0, 0, 1) to (0, 0, 10) with rotor-speed actions |
//! | `quad-target-hover` | [`target`] | the same with rotor speeds around hover, `ω_hover·(1 + 0.1·a)` (ours, [`RotorMapping`]) |
//! | `quad-target-hover-rates` | [`target`] | that, with the body rates in each stacked state (45-D, ours) |
//! | `quad-target-hover-rates-linear` | [`target`] | that, with `0.05·d` subtracted from the reward (ours) |
//! | `quad-target-hover-rates-explore` | [`target`] | `quad-target-hover-rates` trained from exploring starts in a box around the climb (ours) |
//! | `quad-target-hover-rates-explore-linear` | [`target`] | that, with `0.05·d` subtracted from the reward (ours) |
//! | `quad-target-hover-rates-explore-linear-r5` | [`target`] | that, each action held for 50 ms (5 physics steps, not 3; ours) |
//! | `quad-target-hover-rates-explore-linear-r10` | [`target`] | the same, each action held for 0.1 s (10 physics steps; ours) |
//! | `quad-hover-crazyflie` | [`hover`] | Crazyflie 2.x hover from random states, normalized RPM actions |
//!
//! ```
//! use kestrel_core::Env;
//! use kestrel_quad::{PidAgent, QuadSim, QuadState, QuadTargetEnv, seed_quadcopter};
//! use nalgebra::Vector3;
//!
//! // Physics: hover thrust holds the seed quadcopter still.
//! let params = seed_quadcopter();
//! let sim = QuadSim::with_params(params)?;
//! let mut state = QuadState::hovering(Vector3::new(0.0, 0.0, 1.0), &params);
//! for _ in 0..100 {
//!     sim.step(&mut state, &[params.hover_omega(); 4])?;
//! }
//! assert!((state.position.z - 1.0).abs() < 1e-9);
//!
//! // The quad-target task, flown by the PID baseline.
//! let mut env = QuadTargetEnv::paper();
//! let mut pid = PidAgent::new(&env.config().params, env.agent_dt())?;
//! let (obs, _) = env.reset(Some(0))?;
//! assert_eq!(obs.len(), 36);
//! let last = loop {
//!     let action = pid.act(env.state(), &env.target());
//!     let step = env.step(&action)?;
//!     if step.done() { break step; }
//! };
//! assert!(last.truncated && last.info.success() == Some(true));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Equations ([`dynamics`])
//!
//! State: position `p` and velocity `v` in the world frame (z up), the unit quaternion
//! `q` (body → world), body rates `ω`, rotor speeds `Ω`. With `T_i = k_t·Ω_i²`,
//! `Q_i = k_d·Ω_i²` and rotor `i` at `(x_i, y_i)` with drag sign `s_i = (+, −, +, −)`:
//!
//! ```text
//! ṗ = v
//! v̇ = R(q)·(0, 0, ΣT_i)/m − (0, 0, g) − (c/m)·v          (c: translational drag, kg/s)
//! q̇ = ½·q ⊗ (0, ω)
//! ω̇ = I⁻¹·(τ − ω × I·ω),   τ = (Σ y_i T_i, −Σ x_i T_i, Σ s_i Q_i)
//! Ω̇ = (Ω_cmd − Ω)/τ_m                                   (motor lag, optional)
//! ```
//!
//! `+` layout ([`Layout::Plus`], the seed quadcopter and the NumPy anchor): rotors at
//! `(l, 0), (0, l), (−l, 0), (0, −l)`, so roll torque `l·(T₁ − T₃)` and pitch torque
//! `l·(T₂ − T₀)`. `X` layout ([`Layout::X`], the Crazyflie): rotors at `(±d, ±d)`,
//! `d = l/√2`, ordered front-left, rear-left, rear-right, front-right. Positive roll
//! tilts the thrust toward −y, positive pitch toward +x.
//!
//! The rigid body is integrated with classical RK4 at a fixed step (default 0.01 s,
//! paper) and the quaternion is renormalized after each step. The motor lag is linear,
//! so it is solved exactly and sampled at the RK4 stage times. Commands are validated:
//! NaN is always an error; a speed outside `[ω_min, ω_max]` is an error or is clipped
//! ([`CommandPolicy`]). A step whose result is non-finite or spins faster than
//! [`SimConfig::max_body_rate`] returns [`QuadError::Diverged`] and leaves the state alone.
//!
//! ## Units of the seed quadcopter ([`seed_quadcopter`])
//!
//! Table 1 of the ETGL paper: m 1.25 kg, l 0.25 m, k_t 2.98e-5, k_d 1.14e-7,
//! I = diag(0.0118, 0.0118, 0.0223) kg·m², drag 0.15 kg/s, g 9.81 m/s², rotor speed in
//! [0, 900]. The paper calls the rotor speeds RPM, but the thrust `k_t·ω²` only makes
//! sense with `ω` the **raw** value in [0, 900]: hover is then at `ω ≈ 320.7` and the
//! thrust-to-weight ratio is ≈ 7.9. Were 900 RPM converted to rad/s (94.2), the four
//! rotors would give 1.06 N against a weight of 12.26 N, and the drone could not fly.
//! This crate therefore uses the raw unit, as the paper's own simulator must have.
//! The Crazyflie ([`crazyflie2`]) uses RPM with k_f 3.16e-10 N/RPM² and k_m 7.94e-12
//! N·m/RPM² (hover ≈ 14 476 RPM, maximum ≈ 21 714 RPM for thrust-to-weight 2.25).
//!
//! ## Tasks
//!
//! `quad-target` ([`QuadTargetEnv`], [`QuadTargetConfig`]): eq. 29 state
//! `[x, y, z, sin φ, cos φ, sin θ, cos θ, sin ψ, cos ψ, v_x, v_y, v_z]` after each of the
//! 3 repeated physics steps, concatenated into 36 values; reward
//! `R = tanh(1 − (0.004·d² + 0.008·‖(φ, θ, ψ)‖))` (eq. 31–35); crash (z < 0.15 m or
//! |φ|, |θ| > π/3) terminates with −100; 15 s episodes; success (ours): no crash and
//! `d < 0.5` m throughout the last 3 s.
//!
//! `quad-hover-crazyflie` ([`CrazyflieHoverEnv`], [`HoverConfig`]): see [`hover`].
//!
//! ## Control ([`control`], [`interface`])
//!
//! [`CascadePid`]: position (P) → velocity (PID) → thrust vector and attitude (P on the
//! quaternion error) → body rate (PID) → [`Mixer`], with clamped, conditionally
//! integrated integrators that only run inside an error band (anti-windup) and output
//! limits on every loop. The loops work in accelerations, so one tuning
//! ([`CascadeConfig::default`]) flies both presets. Measured (tests/control.rs): a
//! (1, −1, 1) m step settles to 5 cm within 3 s with < 10 cm overshoot on both presets;
//! the 9 m climb of `quad-target` at the 0.03 s agent period reaches 0.5 m by 5 s.
//!
//! [`AttitudeInterface`] maps `[pitch, roll, yaw rate, climb] ∈ [-1, 1]^4` to
//! 25° / 25° / 90°/s / 1.5 m/s set points (docs/papers.md §1) and holds them for a control
//! period (default 0.1 s) with the PID at every physics step; [`VelocityInterface`] does
//! the same for `[v_x, v_y, v_z, yaw rate]`.
//!
//! ## PID baseline
//!
//! `cargo run --release -p kestrel-quad --example pid_baseline` (also asserted in
//! tests/envs.rs), 100 episodes each; the PID reads the true state (see [`baseline`]):
//!
//! | task | success | tracking RMSE, last 3 s (m) | RMSE, whole episode (m) |
//! |---|---|---|---|
//! | `quad-target`, paper start (deterministic) | 100 % | 0.0010 | 2.78 |
//! | `quad-target`, start ±0.5 m, ±10° | 100 % | 0.0020 | 2.78 |
//! | `quad-hover-crazyflie` | 100 % | 0.0065 (final distance) | — |
//!
//! For comparison, the paper's learned agents reach tracking RMSEs of 0.206 m (ETGL-DDPG)
//! to 1.138 m (DDPG); the whole-episode RMSE is dominated by the 9 m climb.
#![warn(missing_docs)]

pub mod baseline;
pub mod control;
pub mod dynamics;
pub mod error;
pub mod hover;
pub mod interface;
pub mod params;
pub mod target;

pub use baseline::{BaselineReport, PidAgent, evaluate_pid_on_hover, evaluate_pid_on_target};
pub use control::{CascadeConfig, CascadePid, Mixer, Pid, PidGains, YawMode};
pub use dynamics::{CommandPolicy, QuadSim, QuadState, SimConfig, Wrench};
pub use error::QuadError;
pub use hover::{CrazyflieHoverEnv, HoverConfig};
pub use interface::{
    AttitudeCommand, AttitudeInterface, AttitudeLimits, InterfaceConfig, VelocityCommand,
    VelocityInterface, VelocityLimits,
};
pub use params::{Layout, QuadParams, crazyflie2, seed_quadcopter};
pub use target::{QuadTargetConfig, QuadTargetEnv, RotorMapping, normalize_rotor_speeds};

/// Names of the envs this crate provides (for a CLI registry).
pub const ENV_NAMES: [&str; 11] = [
    "quad-target",
    "quad-target-hover",
    "quad-target-hover-rates",
    "quad-target-hover-rates-linear",
    "quad-target-hover-rates-explore",
    "quad-target-hover-rates-explore-linear",
    "quad-target-hover-rates-explore-linear-r5",
    "quad-target-hover-rates-explore-linear-r10",
    "quad-target-hover-rates-explore-linear4x-r2",
    "quad-hover-crazyflie",
    "quad-hover-crazyflie-linear-r2",
];

/// Every env of [`ENV_NAMES`] with a one-line description, in the same order: the one list
/// that the CLI's registry and the Python bindings show.
pub const ENV_DESCRIPTIONS: [(&str, &str); 11] = [
    (
        "quad-target",
        "quadrotor target reaching, docs/papers.md §2: 36-D obs, 4 rotor speeds, 15 s",
    ),
    (
        "quad-target-hover",
        "quad-target with rotor speeds around hover, w_hover (1 + 0.1 a) (ours)",
    ),
    (
        "quad-target-hover-rates",
        "quad-target-hover with the body rates observed: 45-D obs (ours)",
    ),
    (
        "quad-target-hover-rates-linear",
        "quad-target-hover-rates with 0.05 d subtracted from the reward (ours)",
    ),
    (
        "quad-target-hover-rates-explore",
        "quad-target-hover-rates from exploring starts around the climb (ours)",
    ),
    (
        "quad-target-hover-rates-explore-linear",
        "quad-target-hover-rates-explore with 0.05 d subtracted from the reward (ours)",
    ),
    (
        "quad-target-hover-rates-explore-linear-r5",
        "quad-target-hover-rates-explore-linear, each action held 50 ms (ours)",
    ),
    (
        "quad-target-hover-rates-explore-linear-r10",
        "quad-target-hover-rates-explore-linear, each action held 0.1 s (ours)",
    ),
    (
        "quad-target-hover-rates-explore-linear4x-r2",
        "quad-target-hover-rates-explore with 0.2 d subtracted, each action held 20 ms (ours)",
    ),
    (
        "quad-hover-crazyflie",
        "Crazyflie 2.x hover and position task, normalized RPM actions",
    ),
    (
        "quad-hover-crazyflie-linear-r2",
        "Crazyflie hover, linear distance cost, each action held 20 ms (50 Hz)",
    ),
];

/// The env called `name` with its default config, boxed, or `None` for an unknown name.
///
/// ```
/// let env = kestrel_quad::make_env("quad-target").unwrap();
/// assert_eq!(env.observation_space().flat_dim(), 36);
/// let rates = kestrel_quad::make_env("quad-target-hover-rates").unwrap();
/// assert_eq!(rates.observation_space().flat_dim(), 45);
/// assert!(kestrel_quad::make_env("cartpole").is_none());
/// ```
pub fn make_env(name: &str) -> Option<kestrel_core::DynContinuousEnv> {
    if name == "quad-hover-crazyflie" {
        return Some(Box::new(CrazyflieHoverEnv::standard()));
    }
    if name == "quad-hover-crazyflie-linear-r2" {
        return Some(Box::new(
            CrazyflieHoverEnv::new(HoverConfig::linear_r2()).expect("the named configs are valid"),
        ));
    }
    let config = QuadTargetConfig::named(name)?;
    Some(Box::new(
        QuadTargetEnv::new(config).expect("the named configs are valid"),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The descriptions name every env, in [`ENV_NAMES`]' order, and each name builds.
    #[test]
    fn descriptions_cover_every_env() {
        let described: Vec<&str> = ENV_DESCRIPTIONS.iter().map(|d| d.0).collect();
        assert_eq!(described, ENV_NAMES);
        for (name, description) in ENV_DESCRIPTIONS {
            assert!(make_env(name).is_some(), "{name}");
            assert!(!description.is_empty(), "{name}");
        }
    }
}
