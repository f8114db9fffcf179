//! # kestrel-replay
#![warn(missing_docs)]

mod codec;
pub mod dual;
pub mod error;
pub mod nstep;
pub mod prioritized;
pub mod storage;
pub mod tree;
pub mod uniform;

pub use dual::{DualGoal, DualGoalConfig, DualGoalCounts, SuccessSampling, Window};
pub use error::ReplayError;
pub use nstep::{NStep, NStepTarget};
pub use prioritized::{PerConfig, Prioritized, WeightNorm};
pub use storage::{Batch, Part, ReplayConfig, Storage, Stored, Transition};
pub use tree::{MinTree, SumTree};
pub use uniform::Uniform;
