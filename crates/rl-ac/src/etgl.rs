//! ETGL-DDPG: DDPG with a goal-conditioned dual replay buffer, longest n-step returns and
//! goal-conditioned exploration (docs/papers.md §2, seeds/quadcopter-drl-comparison-etgl.txt,
//! Algorithm 1 and eqs. 24–28).
//!
//! The learner is [`crate::ddpg`]'s; what ETGL adds:
//!
//! 1. **GDRB** (Algorithm 1, lines 9–11): a whole episode waits, then goes to D+ if it
//!    succeeded (`Info::success()` of its last step) and to D− otherwise; each minibatch mixes
//!    the two, `round(ρ·m)` rows from D− (ρ = `failure_ratio`, 0.5 ours; the paper says "a
//!    dynamic mixed distribution"). kestrel-replay's [`DualGoalConfig::gdrb`].
//! 2. **Longest n-step target** (eq. 24, lines 13–14):
//!    `y = Σ_{k<n} γ^k r_{t+k} + γ^n (1 − d) Q′(s_{t+n}, μ′(s_{t+n}))` with
//!    `n = min(n_max, steps to the end of the stored episode)`, n_max = 5, computed by
//!    kestrel-replay at sample time, on each side separately.
//! 3. **Goal-conditioned exploration** (§3.5): the OU noise is biased along a goal
//!    direction with a decaying weight,
//!    `a = clip(μ(s) + N_t + w_t · κ · d̂(s), −1, 1)`, `w_t = max(0, 1 − t / T_decay)`,
//!    `d̂ = d / ‖d‖`. The direction `d(s)`, in action space, comes from
//!    [`GoalDirection`]: a slice of the observation (`ObsRange { start }`, the
//!    `act_dim` elements from `start`, e.g. a relative goal position when the actions are
//!    velocity commands), a constant vector, or any function of the observation
//!    ([`EtglConfig::goal_fn`]). With `GoalDirection::None` exploration is plain OU.
//!
//! Ablations (Table 3): [`EtglConfig::fixed_n`], [`EtglConfig::one_step`],
//! [`EtglConfig::without_dual_buffer`].
//!
//! **Adaptive longest n versus fixed n.** The seed defines the longest horizon as "the
//! largest computationally admissible horizon n (bounded strictly by episode termination
//! criteria and available rollout sequence length)", n = min(n_max, steps to terminal)
//! (Algorithm 1, line 13). A window that reaches a *terminal* is exact for any rule (the
//! terminal state is absorbing: no reward after it, no bootstrap), so both rules truncate
//! there. What the adaptive rule adds is the second bound: when fewer than n_max steps
//! follow t in the stored stream and no terminal comes first — the episode was cut by its
//! time limit, or its later steps are not stored (still running, or overwritten) — it
//! shortens n to what is available and bootstraps early, `γ^k Q′(s_{t+k})`, k < n_max.
//! A fixed n does not adapt: such a row has no n-step target and is left out of the critic
//! loss ([`Batch::full_window_weights`](kestrel_replay::Batch::full_window_weights),
//! kestrel-replay's fixed-n mode; the loss is the mean over the rows that have one, the actor
//! still sees every row). This is Dopamine's rule for fixed n-step replay (a transition
//! is valid only with n stored successors or a terminal among them). On episodes that end
//! in a terminal the two rules agree row for row; on time-limited episodes (Pendulum,
//! the quadcopter task's 15 s limit) the last n − 1 steps of every episode differ.
//!
//! **εt-greedy** (optional, [`EtglConfig::search`]): the original ETGL paper's count-based
//! exploration (Futuhi et al. 2024); see [`EpsTGreedy`].

use kestrel_core::offpolicy::BuildOffPolicy;
use kestrel_core::{KRng, SeedStream};
use kestrel_replay::{DualGoalConfig, NStep};
use serde::{Deserialize, Serialize};

use crate::common::{AcError, config_err};
use crate::ddpg::{Ddpg, DdpgConfig, ExplorationHook};
use crate::offpolicy::{ActorCritic, ContinuousEnv, EnvDims, ReplaySpec, Setup, to_json};

/// Where the exploration's goal direction comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum GoalDirection {
    /// No goal term (plain OU exploration).
    None,
    /// `obs[start..start + act_dim]`.
    ObsRange {
        /// First element.
        start: usize,
    },
    /// A constant direction of length `act_dim`.
    Constant(Vec<f32>),
}

/// A goal direction computed from the observation (not serialized; overrides
/// [`EtglConfig::goal_direction`] when set).
#[derive(Clone, Copy)]
pub struct GoalFn(pub fn(&[f32]) -> Vec<f32>);

impl std::fmt::Debug for GoalFn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("GoalFn(..)")
    }
}

impl PartialEq for GoalFn {
    fn eq(&self, other: &Self) -> bool {
        std::ptr::fn_addr_eq(self.0, other.0)
    }
}

/// The n-step rule of the critic target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum NStepMode {
    /// n = min(n_max, steps to the episode end) (paper: n_max = 5).
    Longest {
        /// The longest horizon.
        n_max: usize,
    },
    /// Exactly n steps: a row needs n stored successors in its episode or a terminal among
    /// them; other rows are left out of the critic loss (see the module docs).
    Fixed {
        /// The horizon.
        n: usize,
    },
    /// One-step targets (ablation "n = 1").
    One,
}

impl NStepMode {
    fn n(self) -> usize {
        match self {
            Self::Longest { n_max } => n_max,
            Self::Fixed { n } => n,
            Self::One => 1,
        }
    }
}

/// The count-based εt-greedy search of the original ETGL-DDPG paper (Futuhi et al. 2024,
/// "ETGL-DDPG: a DDPG algorithm for sparse reward continuous control", docs/papers.md §2: an
/// optional exploration mode). The seed documents give no equation for it; this follows
/// the original's description — with probability ε, search for a less-visited state and
/// run the option (action sequence) that leads there — with visit counts over SimHash codes
/// and the search tree built over the agent's own stored transitions (ours: the method is
/// model-free, and the paper's analysis assumes deterministic dynamics, under which a
/// stored transition is a valid tree edge).
///
/// - SimHash (Tang et al. 2017, "#Exploration", eq. 2): `φ(s) = sgn(A s) ∈ {−1, 1}^k`,
///   `A_ij ~ N(0, 1)` drawn once from the run's seed.
/// - Counts: `n(φ)` is incremented for every visited state (every stored `s′`, and each
///   episode's first `s`).
/// - Tree: nodes are codes; an edge `φ(s) → φ(s′)` with action `a` is kept for each stored
///   transition (the first `max_edges` distinct successors of each code).
/// - εt-greedy: at a step where no option runs, with probability ε the search expands the
///   tree breadth-first from `φ(s_t)` to depth `depth` and selects
///   `v* = argmin_{v ∈ T \ {φ(s_t)}} n(v)` (ties: the first found, i.e. the shallowest);
///   the option is the edge actions along the path to `v*`, executed one per step (it
///   replaces the noisy action; an episode end cancels it). With no stored successor, the
///   step takes one uniformly random action (plain ε-greedy). Otherwise the agent acts
///   `μ(s) + N_t` plus the goal term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct EpsTGreedy {
    /// Probability ε of a search at a step with no option running (ours: 0.1).
    pub epsilon: f64,
    /// SimHash code length k, 1..=64 (ours: 16).
    pub hash_bits: usize,
    /// Search depth, the longest option (ours: 10).
    pub depth: usize,
    /// Distinct successors kept per code (ours: 8).
    pub max_edges: usize,
}

impl Default for EpsTGreedy {
    fn default() -> Self {
        Self {
            epsilon: 0.1,
            hash_bits: 16,
            depth: 10,
            max_edges: 8,
        }
    }
}

impl EpsTGreedy {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        if !(0.0..=1.0).contains(&self.epsilon) {
            return Err(config_err(
                "search.epsilon",
                self.epsilon,
                "must be in [0, 1]",
            ));
        }
        if !(1..=64).contains(&self.hash_bits) {
            return Err(config_err(
                "search.hash_bits",
                self.hash_bits,
                "must be in 1..=64",
            ));
        }
        if self.depth == 0 || self.max_edges == 0 {
            return Err(config_err(
                "search",
                (self.depth, self.max_edges),
                "depth and max_edges must be >= 1",
            ));
        }
        Ok(())
    }
}

/// ETGL-DDPG hyper-parameters. `Default` is docs/papers.md §2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
#[serde(deny_unknown_fields)]
pub struct EtglConfig {
    /// The DDPG learner (docs/papers.md §2: 400-300, actor lr 1e-4, critic lr 1e-3, batch 64,
    /// OU σ 0.2, θ 0.15, dt 1e-2).
    pub ddpg: DdpgConfig,
    /// n-step rule (paper: longest, n_max = 5).
    pub n_step: NStepMode,
    /// Use the GDRB (paper: true); false is the "w/o dual buffer" ablation (one uniform
    /// buffer, same n-step rule).
    pub dual_buffer: bool,
    /// Fraction of each batch from D− (ours: 0.5).
    pub failure_ratio: f64,
    /// The exploration's goal direction (ours: none by default, since it is task-specific).
    pub goal_direction: GoalDirection,
    /// A goal direction from the observation, overriding `goal_direction`.
    #[serde(skip)]
    pub goal_fn: Option<GoalFn>,
    /// Initial weight κ of the goal term, in normalized action units (ours: 0.3).
    pub goal_bias: f32,
    /// Exploring steps over which the goal weight decays linearly to 0 (ours: 50 000).
    pub goal_bias_decay_steps: u64,
    /// The original ETGL paper's count-based εt-greedy search (ours: off, `None`; the
    /// seed's Algorithm 1 explores with OU noise and the goal term only).
    #[serde(default)]
    pub search: Option<EpsTGreedy>,
}

impl Default for EtglConfig {
    fn default() -> Self {
        Self {
            ddpg: DdpgConfig::etgl_paper(),
            n_step: NStepMode::Longest { n_max: 5 },
            dual_buffer: true,
            failure_ratio: 0.5,
            goal_direction: GoalDirection::None,
            goal_fn: None,
            goal_bias: 0.3,
            goal_bias_decay_steps: 50_000,
            search: None,
        }
    }
}

impl EtglConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), AcError> {
        self.ddpg.validate()?;
        if let Some(e) = &self.search {
            e.validate()?;
        }
        if self.n_step.n() == 0 {
            return Err(config_err("n_step", self.n_step, "n must be >= 1"));
        }
        if !(0.0..=1.0).contains(&self.failure_ratio) {
            return Err(config_err(
                "failure_ratio",
                self.failure_ratio,
                "must be in [0, 1]",
            ));
        }
        if !(self.goal_bias.is_finite() && self.goal_bias >= 0.0) {
            return Err(config_err(
                "goal_bias",
                self.goal_bias,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }

    fn replay(&self) -> ReplaySpec {
        if self.dual_buffer {
            ReplaySpec::DualGoal(DualGoalConfig {
                failure_ratio: self.failure_ratio,
                ..DualGoalConfig::gdrb(self.ddpg.off.buffer_size, 1, 1)
            })
        } else {
            ReplaySpec::Uniform
        }
    }
}

/// A goal direction in action space, from the observation.
type DirFn = Box<dyn Fn(&[f32]) -> Vec<f32> + Send>;

/// The direction function of a config (`None`: no goal term).
fn goal_dir(cfg: &EtglConfig, od: usize, ad: usize) -> Result<Option<DirFn>, AcError> {
    if let Some(GoalFn(f)) = cfg.goal_fn {
        return Ok(Some(Box::new(f)));
    }
    Ok(match &cfg.goal_direction {
        GoalDirection::None => None,
        GoalDirection::ObsRange { start } => {
            let start = *start;
            if start + ad > od {
                return Err(config_err(
                    "goal_direction",
                    &cfg.goal_direction,
                    "obs[start..start + act_dim] must lie inside the observation",
                ));
            }
            Some(Box::new(move |o: &[f32]| o[start..start + ad].to_vec()))
        }
        GoalDirection::Constant(v) => {
            if v.len() != ad {
                return Err(config_err("goal_direction", v, "needs act_dim elements"));
            }
            let v = v.clone();
            Some(Box::new(move |_: &[f32]| v.clone()))
        }
    })
}

/// ETGL's exploration on top of DDPG's noise: the goal bias `w_t κ d̂(s)` added to the
/// noisy action, and optionally the εt-greedy search.
struct EtglExploration {
    dir: Option<DirFn>,
    kappa: f32,
    decay: u64,
    /// Exploring steps with the goal term so far (the `t` of `w_t`).
    t: u64,
    search: Option<Search>,
}

/// One stored edge of the search tree: successor code and the action (as bits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Edge {
    to: u64,
    action: Vec<u32>,
}

/// The εt-greedy state: SimHash projection (rebuilt from the seed), counts, edges and the
/// running option.
struct Search {
    cfg: EpsTGreedy,
    /// `A`, row-major `[k, obs_dim]`.
    proj: Vec<f32>,
    obs_dim: usize,
    act_dim: usize,
    s: SearchState,
}

/// The checkpointed part of [`Search`] (maps as sorted pairs, actions as bits).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct SearchState {
    counts: std::collections::BTreeMap<u64, u64>,
    edges: std::collections::BTreeMap<u64, Vec<Edge>>,
    option: std::collections::VecDeque<Vec<u32>>,
    fresh: bool,
}

impl Search {
    fn new(cfg: EpsTGreedy, od: usize, ad: usize, seed: u64) -> Self {
        use rand::Rng;
        let mut rng = kestrel_core::seed::rng_from_seed(seed);
        let proj = (0..cfg.hash_bits * od)
            .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        Self {
            cfg,
            proj,
            obs_dim: od,
            act_dim: ad,
            s: SearchState {
                fresh: true,
                ..SearchState::default()
            },
        }
    }

    /// `φ(s)`: bit i is 1 where `(A s)_i > 0` (the sign of SimHash, eq. 2).
    fn code(&self, obs: &[f32]) -> u64 {
        let mut c = 0u64;
        for (i, row) in self.proj.chunks_exact(self.obs_dim).enumerate() {
            let dot: f32 = row.iter().zip(obs).map(|(a, x)| a * x).sum();
            if dot > 0.0 {
                c |= 1 << i;
            }
        }
        c
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], next_obs: &[f32]) {
        let (from, to) = (self.code(obs), self.code(next_obs));
        if std::mem::take(&mut self.s.fresh) {
            *self.s.counts.entry(from).or_insert(0) += 1;
        }
        *self.s.counts.entry(to).or_insert(0) += 1;
        let edges = self.s.edges.entry(from).or_default();
        if from != to && edges.len() < self.cfg.max_edges && edges.iter().all(|e| e.to != to) {
            edges.push(Edge {
                to,
                action: action.iter().map(|v| v.to_bits()).collect(),
            });
        }
    }

    /// The option toward the least-visited code within `depth` edges of `root`
    /// (`argmin n(v)`, ties to the first found), or `None` if `root` has no stored edge.
    fn plan(&self, root: u64) -> Option<Vec<Vec<u32>>> {
        let mut parent = std::collections::BTreeMap::<u64, (u64, usize)>::new();
        let mut order = Vec::new();
        let mut frontier = vec![root];
        for _ in 0..self.cfg.depth {
            let mut next = Vec::new();
            for &u in &frontier {
                for (k, e) in self.s.edges.get(&u).into_iter().flatten().enumerate() {
                    if e.to != root && !parent.contains_key(&e.to) {
                        parent.insert(e.to, (u, k));
                        order.push(e.to);
                        next.push(e.to);
                    }
                }
            }
            frontier = next;
        }
        let count = |v: &u64| self.s.counts.get(v).copied().unwrap_or(0);
        let best = *order.iter().min_by_key(|v| count(v))?;
        let mut path = Vec::new();
        let mut v = best;
        while v != root {
            let (u, k) = parent[&v];
            path.push(self.s.edges[&u][k].action.clone());
            v = u;
        }
        path.reverse();
        Some(path)
    }

    /// εt-greedy: replaces `a` and returns true when an option runs or starts.
    fn act(&mut self, obs: &[f32], a: &mut [f32], rng: &mut KRng) -> bool {
        use rand::Rng;
        if self.s.option.is_empty() {
            if rng.random::<f64>() >= self.cfg.epsilon {
                return false;
            }
            if let Some(path) = self.plan(self.code(obs)) {
                self.s.option.extend(path);
            } else {
                for x in a.iter_mut() {
                    *x = rng.random_range(-1.0f32..=1.0);
                }
                return true;
            }
        }
        match self.s.option.pop_front() {
            Some(bits) if bits.len() == self.act_dim => {
                for (x, b) in a.iter_mut().zip(bits) {
                    *x = f32::from_bits(b);
                }
                true
            }
            _ => false,
        }
    }
}

/// The checkpointed part of [`EtglExploration`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ExplorationState {
    t: u64,
    search: Option<SearchState>,
}

impl EtglExploration {
    fn new(cfg: &EtglConfig, od: usize, ad: usize, seed: u64) -> Result<Self, AcError> {
        Ok(Self {
            dir: goal_dir(cfg, od, ad)?,
            kappa: cfg.goal_bias,
            decay: cfg.goal_bias_decay_steps.max(1),
            t: 0,
            search: cfg.search.map(|c| Search::new(c, od, ad, seed)),
        })
    }

    /// Adds `w_t κ d̂(s)` to `a`, `w_t = max(0, 1 − t / T_decay)`.
    fn goal_bias(&mut self, obs: &[f32], a: &mut [f32]) {
        let Some(dir) = &self.dir else { return };
        let w = self.kappa * (1.0 - self.t as f32 / self.decay as f32).max(0.0);
        self.t += 1;
        if w == 0.0 {
            return;
        }
        let d = dir(obs);
        let norm = d.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > 0.0 && norm.is_finite() {
            for (ai, di) in a.iter_mut().zip(&d) {
                *ai += w * di / norm;
            }
        }
    }
}

impl ExplorationHook for EtglExploration {
    fn apply(&mut self, obs: &[f32], a: &mut [f32], rng: &mut KRng) {
        if let Some(search) = &mut self.search
            && search.act(obs, a, rng)
        {
            return;
        }
        self.goal_bias(obs, a);
    }

    fn observe(&mut self, obs: &[f32], action: &[f32], next_obs: &[f32]) {
        if let Some(search) = &mut self.search {
            search.observe(obs, action, next_obs);
        }
    }

    fn episode_start(&mut self) {
        if let Some(search) = &mut self.search {
            search.s.option.clear();
            search.s.fresh = true;
        }
    }

    fn state(&self) -> Result<String, AcError> {
        to_json(&ExplorationState {
            t: self.t,
            search: self.search.as_ref().map(|s| s.s.clone()),
        })
    }

    fn set_state(&mut self, json: &str) -> Result<(), AcError> {
        let s: ExplorationState = serde_json::from_str(json)
            .map_err(|e| crate::common::ck_msg(format!("ETGL exploration state: {e}")))?;
        match (&mut self.search, s.search) {
            (Some(search), Some(st)) => search.s = st,
            (None, None) => {}
            _ => {
                return Err(crate::common::ck_msg(
                    "ETGL exploration state: εt-greedy on in one of config and checkpoint only",
                ));
            }
        }
        self.t = s.t;
        Ok(())
    }
}

fn setup(config: &EtglConfig, dims: &EnvDims, seeds: SeedStream) -> Result<Setup, AcError> {
    config.validate()?;
    let (od, ad) = (dims.obs_dim, dims.act_dim());
    let mut learner = Ddpg::new(&config.ddpg, od, ad, seeds)?;
    learner.algo = "etgl";
    if let NStepMode::Fixed { n } = config.n_step {
        learner.fixed_n = Some(n);
    }
    let hash_seed = seeds.child("init").seed("simhash");
    learner.hook = Some(Box::new(EtglExploration::new(config, od, ad, hash_seed)?));
    Ok(Setup {
        algo: "etgl",
        learner: Box::new(learner),
        off: config.ddpg.off.clone(),
        replay: config.replay(),
        nstep: NStep::new(config.n_step.n(), config.ddpg.off.gamma)?,
    })
}

/// The link to the shared loop: [`crate::train`], [`crate::trainer`], [`crate::restore`]
/// and [`crate::resume`] build this algorithm from its config with `setup` (below).
impl<E: ContinuousEnv> BuildOffPolicy<E> for EtglConfig {
    type Algorithm = ActorCritic<Self>;

    fn build(&self, env: &E, seeds: SeedStream) -> Result<ActorCritic<Self>, AcError> {
        ActorCritic::build(self, setup, env, seeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpg::ddpg_target;
    use crate::offpolicy::Buffer;
    use crate::{Critic, common::actor_mlp};
    use kestrel_nn::Tensor;
    use kestrel_replay::{Batch, Transition};

    /// Longest-n-step targets as ETGL uses them, through the GDRB: one successful episode
    /// of 7 steps with rewards 1..7, terminal at the end. For the row at step t,
    /// n = min(5, 7 − t), reward Σ_{k<n} γ^k r_{t+k}, discount γ^n (0 if the window
    /// reaches the terminal), bootstrap state s_{t+n}; the DDPG target is then
    /// `reward + discount · Q′(s_{t+n}, μ′(s_{t+n}))`, checked against a direct sum.
    #[test]
    fn longest_n_step_targets_through_gdrb() {
        let gamma = 0.9f32;
        let cfg = EtglConfig::default();
        let mut buf = Buffer::new(&cfg.replay(), 100, 1, 1, NStep::new(5, gamma).unwrap()).unwrap();
        let len = 7usize;
        for t in 0..len {
            buf.push(&Transition {
                obs: &[t as f32],
                action: &[0.1],
                reward: (t + 1) as f32,
                next_obs: &[(t + 1) as f32],
                terminated: t == len - 1,
                truncated: false,
            })
            .unwrap();
        }
        buf.end_episode(true, true);
        let mut batch = Batch::new(64, 1, 1);
        let mut rng = kestrel_core::seed::rng_from_seed(2);
        buf.sample_into(&mut batch, &mut rng).unwrap();
        let mut actor_t = actor_mlp(1, 1, &[4], 0).unwrap();
        let mut critic_t = Critic::new(1, 1, &[4], 1).unwrap();
        let bt = crate::common::BatchTensors::from_batch(&batch).unwrap();
        let y = ddpg_target(&mut actor_t, &mut critic_t, &bt.s2, &bt.r, &bt.disc).unwrap();
        let mut seen = [false; 7];
        for i in 0..batch.len() {
            let t = batch.obs_row(i)[0] as usize;
            seen[t] = true;
            let n = 5.min(len - t);
            let ret: f32 = (0..n)
                .map(|k| gamma.powi(k as i32) * (t + k + 1) as f32)
                .sum();
            let hits_terminal = t + n == len;
            let disc = if hits_terminal {
                0.0
            } else {
                gamma.powi(n as i32)
            };
            let s_n = (t + n) as f32;
            assert_eq!(batch.n_steps()[i] as usize, n, "row t={t}");
            assert!((batch.rewards()[i] - ret).abs() < 1e-4, "t={t}");
            assert!((batch.discounts()[i] - disc).abs() < 1e-6, "t={t}");
            assert_eq!(batch.next_obs_row(i), &[s_n]);
            let s = Tensor::from_slice(&[1, 1], &[s_n]).unwrap();
            let q = critic_t
                .predict(&s, &actor_t.predict(&s).unwrap())
                .unwrap()
                .data()[0];
            assert!((y.data()[i] - (ret + disc * q)).abs() < 1e-4, "t={t}");
        }
        assert!(seen.iter().all(|&s| s), "every step sampled: {seen:?}");
    }

    /// Fixed n versus adaptive longest n on a hand-built episode of 7 steps (rewards 1..7,
    /// γ = 0.9, n = 5) cut by its time limit after step 6 (truncated, not terminal). The
    /// longest rule gives every row t the horizon n_t = min(5, 7 − t) and bootstraps rows
    /// 3..6 early, from s_7 with discount γ^{n_t}; the fixed rule has a 5-step target only
    /// for rows 0..2 and leaves rows 3..6 out of the critic loss, so the two losses differ.
    /// The same episode ending in a terminal gives the same rows and weights under both.
    #[test]
    fn fixed_n_differs_from_longest_n_at_a_time_limit() {
        let gamma = 0.9f32;
        let len = 7usize;
        for terminal in [false, true] {
            let cfg = EtglConfig::fixed_n(5);
            let mut buf =
                Buffer::new(&cfg.replay(), 100, 1, 1, NStep::new(5, gamma).unwrap()).unwrap();
            for t in 0..len {
                buf.push(&Transition {
                    obs: &[t as f32],
                    action: &[0.1],
                    reward: (t + 1) as f32,
                    next_obs: &[(t + 1) as f32],
                    terminated: terminal && t == len - 1,
                    truncated: !terminal && t == len - 1,
                })
                .unwrap();
            }
            buf.end_episode(false, true);
            let mut batch = Batch::new(64, 1, 1);
            let mut rng = kestrel_core::seed::rng_from_seed(4);
            buf.sample_into(&mut batch, &mut rng).unwrap();
            let mut w = Vec::new();
            let kept = batch.full_window_weights(5, &mut w);
            let mut rows_kept = 0;
            for i in 0..batch.len() {
                let t = batch.obs_row(i)[0] as usize;
                let n = 5.min(len - t);
                // The longest rule's row, by hand.
                assert_eq!(batch.n_steps()[i] as usize, n, "t={t}");
                let ret: f32 = (0..n)
                    .map(|k| gamma.powi(k as i32) * (t + k + 1) as f32)
                    .sum();
                assert!((batch.rewards()[i] - ret).abs() < 1e-4, "t={t}");
                let disc = if terminal && t + n == len {
                    0.0
                } else {
                    gamma.powi(n as i32)
                };
                assert!((batch.discounts()[i] - disc).abs() < 1e-6, "t={t}");
                // The fixed rule keeps rows 0..2 always, rows 3..6 only before a terminal.
                let keep = t <= 2 || terminal;
                rows_kept += usize::from(keep);
                if keep {
                    assert!(w[i] > 0.0, "t={t} terminal={terminal}");
                } else {
                    assert_eq!(w[i], 0.0, "t={t}");
                }
            }
            assert_eq!(kept, rows_kept);
            if terminal {
                assert!(w.iter().all(|&x| x == 1.0), "terminal: every row kept");
            } else {
                assert!(kept < 64 && kept > 0, "kept {kept}");
                let wk = 64.0 / kept as f32;
                assert!(w.iter().all(|&x| x == 0.0 || x == wk));
            }
            // The critic losses of the two rules on this batch, with a fixed Q and target.
            let q = Tensor::zeros(&[64, 1]);
            let y = Tensor::from_vec(&[64, 1], batch.rewards().to_vec()).unwrap();
            let longest = kestrel_nn::loss::mse(&q, &y).unwrap().value;
            let fixed = kestrel_nn::loss::weighted_mse(&q, &y, &w).unwrap().value;
            let mean_kept = (0..64)
                .filter(|&i| w[i] > 0.0)
                .map(|i| batch.rewards()[i] * batch.rewards()[i])
                .sum::<f32>()
                / kept as f32;
            assert!(
                (fixed - mean_kept).abs() < 1e-3 * mean_kept,
                "{fixed} vs {mean_kept}"
            );
            if terminal {
                assert!((fixed - longest).abs() < 1e-3 * longest);
            } else {
                assert!((fixed - longest).abs() > 1.0, "{fixed} vs {longest}");
            }
        }
    }

    /// On Pendulum (every episode ends by its time limit) the fixed-n ablation trains a
    /// different critic than the full ETGL, while both stay deterministic.
    #[test]
    fn fixed_n_ablation_changes_training_on_time_limited_episodes() {
        let small = |mut c: EtglConfig| {
            c.ddpg.off = crate::OffPolicyConfig::fast();
            c.ddpg.off.learning_starts = 100;
            c.ddpg.off.actor_hidden = vec![8];
            c.ddpg.off.critic_hidden = vec![8];
            c.ddpg.off.batch_size = 16;
            c.dual_buffer = false;
            c
        };
        let opts = kestrel_core::TrainOptions {
            total_steps: 300,
            eval_every: 0,
            ..kestrel_core::TrainOptions::default()
        };
        let env = kestrel_classic::make_pendulum;
        let o = [0.5f32, 0.5, 1.0];
        let run = |c: EtglConfig| {
            crate::train(&small(c), env(), env(), &opts)
                .unwrap()
                .0
                .predict(&o)
                .unwrap()
        };
        let longest = run(EtglConfig::default());
        let fixed = run(EtglConfig::fixed_n(5));
        assert_ne!(longest, fixed);
        assert_eq!(fixed, run(EtglConfig::fixed_n(5)));
    }

    /// εt-greedy on a hand-built graph of four states in distinct SimHash cells: a → b
    /// (action 0.1) three times, a → c (0.2) twice, c → d (0.3) once. Counts (the first
    /// state of the "episode" included): n(a) = 1, n(b) = 3, n(c) = 2, n(d) = 1. From a,
    /// a depth-2 tree reaches {b, c, d}; argmin n is d, so the option is [0.2, 0.3]. With
    /// depth 1 only {b, c} are reached and the option is [0.2]. From d (no stored edge) the
    /// step is one uniformly random action.
    #[test]
    fn eps_t_greedy_goes_to_the_least_visited_reachable_state() {
        let cfg = EpsTGreedy {
            epsilon: 1.0,
            hash_bits: 16,
            depth: 2,
            max_edges: 8,
        };
        let mut s = Search::new(cfg, 2, 1, 9);
        // SimHash by hand: bit i is [A_i · x > 0].
        let x = [0.3f32, -1.2];
        let want: u64 = (0..16)
            .filter(|&i| s.proj[2 * i] * x[0] + s.proj[2 * i + 1] * x[1] > 0.0)
            .map(|i| 1u64 << i)
            .sum();
        assert_eq!(s.code(&x), want);
        let (a, b, c, d) = ([1.0f32, 0.0], [0.0f32, 1.0], [-1.0f32, 0.0], [0.0f32, -1.0]);
        let codes = [s.code(&a), s.code(&b), s.code(&c), s.code(&d)];
        for i in 0..4 {
            for j in 0..i {
                assert_ne!(codes[i], codes[j], "cells {i} and {j}");
            }
        }
        for _ in 0..3 {
            s.observe(&a, &[0.1], &b);
        }
        for _ in 0..2 {
            s.observe(&a, &[0.2], &c);
        }
        s.observe(&c, &[0.3], &d);
        let n = |v: u64| s.s.counts.get(&v).copied().unwrap_or(0);
        assert_eq!(codes.map(n), [1, 3, 2, 1]);
        assert_eq!(s.s.edges[&codes[0]].len(), 2, "a → b stored once");

        let mut depth1 = Search::new(EpsTGreedy { depth: 1, ..cfg }, 2, 1, 9);
        depth1.s = s.s.clone();
        assert_eq!(depth1.plan(codes[0]), Some(vec![vec![0.2f32.to_bits()]]));

        let mut rng = kestrel_core::seed::rng_from_seed(0);
        let mut act = [0.9f32];
        assert!(s.act(&a, &mut act, &mut rng));
        assert_eq!(act, [0.2]);
        let mut act = [0.9f32];
        assert!(s.act(&c, &mut act, &mut rng), "the option goes on");
        assert_eq!(act, [0.3]);
        let mut act = [5.0f32];
        assert!(s.act(&d, &mut act, &mut rng));
        assert!(
            act[0].abs() <= 1.0 && act[0] != 5.0,
            "random fallback: {act:?}"
        );
        // ε = 0: the policy's action is kept.
        let mut off = Search::new(
            EpsTGreedy {
                epsilon: 0.0,
                ..cfg
            },
            2,
            1,
            9,
        );
        off.s = s.s.clone();
        let mut act = [0.9f32];
        assert!(!off.act(&a, &mut act, &mut rng));
        assert_eq!(act, [0.9]);
        // Bad configs.
        assert!(
            EpsTGreedy {
                hash_bits: 65,
                ..cfg
            }
            .validate()
            .is_err()
        );
        assert!(
            EpsTGreedy {
                epsilon: 1.5,
                ..cfg
            }
            .validate()
            .is_err()
        );
        assert!(EpsTGreedy { depth: 0, ..cfg }.validate().is_err());
    }

    #[test]
    fn goal_bias_decays_and_checks_its_range() {
        let cfg = EtglConfig {
            goal_direction: GoalDirection::ObsRange { start: 1 },
            goal_bias: 0.5,
            goal_bias_decay_steps: 2,
            ..EtglConfig::default()
        };
        let mut f = EtglExploration::new(&cfg, 3, 2, 0).unwrap();
        let mut a = [0.0, 0.0];
        f.goal_bias(&[9.0, 3.0, 4.0], &mut a);
        assert!(
            (a[0] - 0.3).abs() < 1e-6 && (a[1] - 0.4).abs() < 1e-6,
            "{a:?}"
        );
        let mut a = [0.0, 0.0];
        f.goal_bias(&[9.0, 3.0, 4.0], &mut a);
        assert!((a[0] - 0.15).abs() < 1e-6, "half weight at t = 1: {a:?}");
        let mut a = [0.0, 0.0];
        f.goal_bias(&[9.0, 3.0, 4.0], &mut a);
        assert_eq!(a, [0.0, 0.0]);
        assert!(EtglExploration::new(&cfg, 2, 2, 0).is_err());
    }
}
