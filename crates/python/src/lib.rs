//! # kestrel-gym
//!
//! Python bindings of every Kestrel env (the registry of the `kestrel` CLI), for the
//! `kestrel_gym` package. This crate is the Rust core, `kestrel_gym._core`:
//!
//! - `_RustEnv(name)`: one env. `reset(seed)` and `step(action)` return flat `float32`
//!   observations as NumPy arrays; the pure-Python `kestrel_gym.KestrelEnv` shapes them into
//!   the gymnasium space (a `Box`, or a `Tuple` of an image and a vector).
//! - `_RustVecEnv(name, n, parallel)`: `n` envs stepped together with the GIL released,
//!   with gymnasium 1.x next-step autoreset, returning one batched array per quantity.
//! - `env_names()`, `env_descriptions()`: the registry.
//!
//! Every error of an env (a wrong action length, a NaN, an out-of-range index, a step after
//! the end of an episode) becomes a Python exception: `ValueError` for bad input,
//! `RuntimeError` for a step that needs a reset or a diverged simulation.
//!
//! The Python-free logic (the registry, action validation, next-step autoreset) lives in
//! [`registry`] and [`core`], and `cargo test` tests it without Python. The bindings, in
//! the `python` module, only convert values; they are built with the `python` feature,
//! which maturin turns on (`pyproject.toml`).

pub mod core;
#[cfg(feature = "python")]
mod python;
pub mod registry;
