//! The planning benchmark of the paper (seed §V): `N` instances, each starting at rest
//! at a random valid position, run with a policy; per-instance success and the start
//! points, and an SVG success map (blue succeeded, red failed).

use std::fmt::Write as _;
use std::path::Path;

use kestrel_core::{Env, EnvError, SeedStream};
use serde::{Deserialize, Serialize};

use crate::env::{ActionMode, Continuous, Discrete, KinoEnv, Outcome, ResetOptions};
use crate::geometry::{Aabb, Obstacle};
use crate::scenario::{GoalSpec, KinoConfig, StartSpec};

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct BenchmarkSpec<const D: usize> {
    /// Planning instances (5000 in the paper).
    pub instances: usize,
    /// Root seed; instance `i` resets the env with `SeedStream::new(seed).index(i)`.
    pub seed: u64,
    /// Replaces the config's goal rule (the paper benchmarks scenario 2 with a fixed
    /// goal as well as with random goals).
    pub goal: Option<GoalSpec<D>>,
}

impl<const D: usize> Default for BenchmarkSpec<D> {
    fn default() -> Self {
        Self {
            instances: 5000,
            seed: 0,
            goal: None,
        }
    }
}

impl<const D: usize> BenchmarkSpec<D> {
    /// `instances` instances from `seed`, with the config's goal rule.
    pub fn new(instances: usize, seed: u64) -> Self {
        Self {
            instances,
            seed,
            goal: None,
        }
    }

    /// The same with the goal rule replaced.
    pub fn with_goal(mut self, goal: GoalSpec<D>) -> Self {
        self.goal = Some(goal);
        self
    }
}

/// One planning instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceResult<const D: usize> {
    /// Start position (the start velocity is zero).
    #[serde(with = "crate::serde_arr")]
    pub start: [f64; D],
    /// Goal centre.
    #[serde(with = "crate::serde_arr")]
    pub goal: [f64; D],
    /// The obstacles placed at random for this instance (scenario 4).
    pub random_obstacles: Vec<Obstacle<D>>,
    /// How the episode ended.
    pub outcome: Outcome,
    /// Steps taken.
    pub steps: usize,
    /// Undiscounted return.
    pub ret: f64,
}

impl<const D: usize> InstanceResult<D> {
    /// Reached the goal without a violation.
    pub fn success(&self) -> bool {
        self.outcome.is_success()
    }
}

/// All instances, with the scene needed to draw them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchmarkReport<const D: usize> {
    /// The instances in order.
    pub instances: Vec<InstanceResult<D>>,
    /// The workspace.
    pub workspace: Aabb<D>,
    /// The fixed obstacles.
    pub obstacles: Vec<Obstacle<D>>,
    /// Radius of the goal ball.
    pub goal_radius: f64,
}

impl<const D: usize> BenchmarkReport<D> {
    /// Number of successful instances.
    pub fn successes(&self) -> usize {
        self.instances.iter().filter(|r| r.success()).count()
    }

    /// Fraction of successful instances (0 with no instances).
    pub fn success_rate(&self) -> f64 {
        if self.instances.is_empty() {
            0.0
        } else {
            self.successes() as f64 / self.instances.len() as f64
        }
    }

    /// The start points with their success flags.
    pub fn starts(&self) -> Vec<([f64; D], bool)> {
        self.instances
            .iter()
            .map(|r| (r.start, r.success()))
            .collect()
    }

    /// The success map as an SVG document: the start points projected on two axes, blue
    /// for succeeded and red for failed, over the workspace, the fixed obstacles (grey)
    /// and, when every instance shares it, the goal (green).
    pub fn success_map_svg(&self, opts: &SuccessMapOptions) -> String {
        success_map_svg(self, opts)
    }

    /// Writes [`success_map_svg`](Self::success_map_svg) to `path`.
    pub fn write_success_map(
        &self,
        path: impl AsRef<Path>,
        opts: &SuccessMapOptions,
    ) -> std::io::Result<()> {
        std::fs::write(path, self.success_map_svg(opts))
    }
}

/// How to draw a success map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct SuccessMapOptions {
    /// The two axes to project on (horizontal, vertical); `[0, 1]` is the x-y plane.
    /// An axis beyond the dimension is read as 0.
    pub axes: [usize; 2],
    /// Width of the plot area in pixels (its height follows the workspace's aspect).
    pub width: u32,
    /// Radius of a start point in pixels.
    pub point_radius: f64,
    /// Title line.
    pub title: String,
}

impl Default for SuccessMapOptions {
    fn default() -> Self {
        Self {
            axes: [0, 1],
            width: 480,
            point_radius: 2.5,
            title: "Benchmark success map".into(),
        }
    }
}

impl SuccessMapOptions {
    /// Default options with a title.
    pub fn titled(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// The same with other axes.
    pub fn with_axes(mut self, h: usize, v: usize) -> Self {
        self.axes = [h, v];
        self
    }
}

/// A hand-written, obstacle-unaware baseline for the discrete action set: per axis,
/// the velocity error against a desired velocity `clamp(0.8·(goalᵢ − pᵢ), ±1.5 m/s)`;
/// the action accelerates along the axis with the largest error, in its direction.
/// It respects the 2 m/s bound by construction and solves the obstacle-free scenarios
/// from most starts, which makes it a floor for learned policies.
pub fn pd_action<const D: usize>(p: &[f64; D], v: &[f64; D], goal: &[f64; D]) -> usize {
    let mut best = (0, 0.0f64);
    for i in 0..D {
        let v_des = (0.8 * (goal[i] - p[i])).clamp(-1.5, 1.5);
        let err = v_des - v[i];
        if err.abs() > best.1.abs() {
            best = (i, err);
        }
    }
    2 * best.0 + usize::from(best.1 < 0.0)
}

/// The colour of a successful start.
pub const SUCCESS_COLOR: &str = "#1f77b4";
/// The colour of a failed start.
pub const FAILURE_COLOR: &str = "#d62728";

/// Runs the benchmark with a discrete policy `obs -> action`.
pub fn run_discrete<const D: usize>(
    config: &KinoConfig<D>,
    spec: &BenchmarkSpec<D>,
    policy: impl FnMut(&[f32]) -> usize,
) -> Result<BenchmarkReport<D>, EnvError> {
    let mut env = KinoEnv::<D, Discrete>::new(config.clone())?;
    run_with(&mut env, spec, policy)
}

/// Runs the benchmark with a continuous policy `obs -> action ∈ [−1, 1]^D`.
pub fn run_continuous<const D: usize>(
    config: &KinoConfig<D>,
    spec: &BenchmarkSpec<D>,
    policy: impl FnMut(&[f32]) -> Vec<f32>,
) -> Result<BenchmarkReport<D>, EnvError> {
    let mut env = KinoEnv::<D, Continuous>::new(config.clone())?;
    run_with(&mut env, spec, policy)
}

/// Runs the benchmark on an existing env (its config decides everything but the start
/// and, if `spec.goal` is set, the goal). An invalid action from the policy is an error.
pub fn run_with<const D: usize, M: ActionMode>(
    env: &mut KinoEnv<D, M>,
    spec: &BenchmarkSpec<D>,
    mut policy: impl FnMut(&[f32]) -> M::Action,
) -> Result<BenchmarkReport<D>, EnvError> {
    let root = SeedStream::new(spec.seed);
    let opts = ResetOptions {
        start: Some(StartSpec::Random { max_speed: 0.0 }),
        goal: spec.goal.clone(),
    };
    let mut instances = Vec::with_capacity(spec.instances);
    for i in 0..spec.instances {
        let (mut obs, _) = env.reset_with(Some(root.index(i as u64).root()), &opts)?;
        let start = env.state().p;
        let mut ret = 0.0;
        loop {
            let step = env.step(&policy(&obs))?;
            ret += step.reward;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        let outcome = env
            .outcome()
            .ok_or_else(|| EnvError::Invalid("episode ended without an outcome".into()))?;
        instances.push(InstanceResult {
            start,
            goal: env.goal(),
            random_obstacles: env.random_obstacles().to_vec(),
            outcome,
            steps: env.steps(),
            ret,
        });
    }
    let n_fixed = env.config().obstacles.len();
    Ok(BenchmarkReport {
        instances,
        workspace: env.config().workspace,
        obstacles: env.world().obstacles()[..n_fixed].to_vec(),
        goal_radius: env.config().goal_radius,
    })
}

fn coord<const D: usize>(p: &[f64; D], axis: usize) -> f64 {
    p.get(axis).copied().unwrap_or(0.0)
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn success_map_svg<const D: usize>(r: &BenchmarkReport<D>, o: &SuccessMapOptions) -> String {
    let [ax, ay] = o.axes;
    let (x0, x1) = (coord(&r.workspace.min, ax), coord(&r.workspace.max, ax));
    let (y0, y1) = (coord(&r.workspace.min, ay), coord(&r.workspace.max, ay));
    let (wx, wy) = ((x1 - x0).max(1e-12), (y1 - y0).max(1e-12));
    let w = f64::from(o.width.max(16));
    let scale = w / wx;
    let h = wy * scale;
    let (ml, mt, mb) = (40.0, 48.0, 40.0);
    let px = |x: f64| ml + (x - x0) * scale;
    let py = |y: f64| mt + (y1 - y) * scale;
    let (tw, th) = (w + ml + 20.0, h + mt + mb);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{tw:.0}" height="{th:.0}" viewBox="0 0 {tw:.0} {th:.0}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let n = r.instances.len();
    let ok = r.successes();
    let _ = writeln!(
        s,
        r#"<text x="{ml}" y="18" font-size="14">{}</text>"#,
        xml_escape(&o.title)
    );
    let rate = if n == 0 {
        0.0
    } else {
        100.0 * ok as f64 / n as f64
    };
    let _ = writeln!(
        s,
        r#"<text x="{ml}" y="36"><tspan fill="{SUCCESS_COLOR}">● succeeded {ok}</tspan>  <tspan fill="{FAILURE_COLOR}">● failed {}</tspan>  (success {rate:.1}% of {n})</text>"#,
        n - ok
    );
    let _ = writeln!(
        s,
        r##"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="none" stroke="#333"/>"##,
        px(x0),
        py(y1),
        w,
        h
    );
    for ob in &r.obstacles {
        match ob {
            Obstacle::Box(b) => {
                let (bx0, bx1) = (coord(&b.min, ax), coord(&b.max, ax));
                let (by0, by1) = (coord(&b.min, ay), coord(&b.max, ay));
                let _ = writeln!(
                    s,
                    r##"<rect class="obstacle" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="#bbbbbb" fill-opacity="0.6" stroke="#777"/>"##,
                    px(bx0),
                    py(by1),
                    (bx1 - bx0) * scale,
                    (by1 - by0) * scale
                );
            }
            Obstacle::Sphere(sp) => {
                let _ = writeln!(
                    s,
                    r##"<circle class="obstacle" cx="{:.2}" cy="{:.2}" r="{:.2}" fill="#bbbbbb" fill-opacity="0.6" stroke="#777"/>"##,
                    px(coord(&sp.center, ax)),
                    py(coord(&sp.center, ay)),
                    sp.radius * scale
                );
            }
        }
    }
    if let Some(first) = r.instances.first() {
        if r.instances.iter().all(|i| i.goal == first.goal) {
            let _ = writeln!(
                s,
                r##"<circle class="goal" cx="{:.2}" cy="{:.2}" r="{:.2}" fill="#2ca02c" fill-opacity="0.5" stroke="#2ca02c"/>"##,
                px(coord(&first.goal, ax)),
                py(coord(&first.goal, ay)),
                r.goal_radius * scale
            );
        }
    }
    for inst in &r.instances {
        let (class, color) = if inst.success() {
            ("ok", SUCCESS_COLOR)
        } else {
            ("fail", FAILURE_COLOR)
        };
        let _ = writeln!(
            s,
            r#"<circle class="{class}" cx="{:.2}" cy="{:.2}" r="{}" fill="{color}" fill-opacity="0.8"/>"#,
            px(coord(&inst.start, ax)),
            py(coord(&inst.start, ay)),
            o.point_radius
        );
    }
    let names = ["x", "y", "z"];
    let name = |a: usize| {
        names
            .get(a)
            .map_or_else(|| format!("axis {a}"), |n| (*n).to_string())
    };
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{} (m)</text>"#,
        ml + w / 2.0,
        th - 10.0,
        name(ax)
    );
    let _ = writeln!(
        s,
        r#"<text x="12" y="{:.2}" transform="rotate(-90 12 {:.2})" text-anchor="middle">{} (m)</text>"#,
        mt + h / 2.0,
        mt + h / 2.0,
        name(ay)
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{x0}</text>"#,
        px(x0),
        mt + h + 14.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{x1}</text>"#,
        px(x1),
        mt + h + 14.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{y0}</text>"#,
        ml - 4.0,
        py(y0)
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{y1}</text>"#,
        ml - 4.0,
        py(y1) + 10.0
    );
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pd_action_by_hand() {
        // From rest at (1, 1) toward (9, 9): both axes want +1.5 m/s; ties go to x.
        assert_eq!(pd_action(&[1.0, 1.0], &[0.0, 0.0], &[9.0, 9.0]), 0);
        // x already at 1.5 m/s: y is the largest error.
        assert_eq!(pd_action(&[1.0, 1.0], &[1.5, 0.0], &[9.0, 9.0]), 2);
        // Goal behind on x: −x.
        assert_eq!(pd_action(&[9.0, 5.0], &[0.0, 0.0], &[1.0, 5.0]), 1);
        // Near the goal on z, moving too fast upward: brake (−z).
        assert_eq!(
            pd_action(&[5.0, 5.0, 5.0], &[0.0, 0.0, 1.0], &[5.0, 5.0, 5.1]),
            5
        );
    }
}
