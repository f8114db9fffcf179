//! The planning benchmark of the paper (seed §V): `N` instances, each starting at rest
//! at a random valid position, run with a policy; per-instance success and the start
//! points, and an SVG success map (blue succeeded, red failed).

use std::fmt::Write as _;
use std::path::Path;

use kestrel_core::{Env, EnvError, SeedStream};
use serde::{Deserialize, Serialize};

use crate::env::{ActionMode, Continuous, Discrete, KinoEnv, Outcome, ResetOptions};
use crate::error::DiError;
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

/// How start points are projected onto the page.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Projection {
    /// Two coordinate axes (horizontal, vertical): `Axes(0, 1)` is the x-y plane. An
    /// axis beyond the dimension reads as 0.
    Axes(usize, usize),
    /// An orthographic view along the diagonal (1, 1, 1) of the first three axes, with
    /// z up, like the paper's 3-D scatter plots. Boxes are drawn as wire frames.
    Isometric,
}

/// How to draw a success map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct SuccessMapOptions {
    /// The projection.
    pub projection: Projection,
    /// Width of the plot area in pixels (its height follows the projected workspace).
    pub width: u32,
    /// Radius of a start point in pixels.
    pub point_radius: f64,
    /// Title line.
    pub title: String,
}

impl Default for SuccessMapOptions {
    fn default() -> Self {
        Self {
            projection: Projection::Axes(0, 1),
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

    /// The same projected on two axes.
    pub fn with_axes(mut self, h: usize, v: usize) -> Self {
        self.projection = Projection::Axes(h, v);
        self
    }

    /// The same in the isometric projection.
    pub fn isometric(mut self) -> Self {
        self.projection = Projection::Isometric;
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

/// [`pd_action`] as a policy over the observations of `config`, which must be the paper's
/// raw view (positions and velocities in metres and m/s, the goal absolute, as
/// [`Scenario::config`](crate::Scenario::config) gives); the goal is read from the
/// observation where it is random, else taken from the config.
pub fn pd_policy<const D: usize>(
    config: &KinoConfig<D>,
) -> Result<impl FnMut(&[f32]) -> usize + use<D>, DiError> {
    if config.normalize_obs || config.relative_targets {
        return Err(DiError::config(
            "normalize_obs",
            "the PD policy decodes raw, absolute observations (normalize_obs and relative_targets off)",
        ));
    }
    let fixed_goal = match &config.goal {
        GoalSpec::Fixed { center } => Some(*center),
        GoalSpec::Random => None,
    };
    Ok(move |obs: &[f32]| {
        let mut p = [0.0; D];
        let mut v = [0.0; D];
        let mut g = fixed_goal.unwrap_or([0.0; D]);
        for i in 0..D {
            p[i] = f64::from(obs[i]);
            v[i] = f64::from(obs[D + i]);
            if fixed_goal.is_none() {
                g[i] = f64::from(obs[2 * D + i]);
            }
        }
        pd_action(&p, &v, &g)
    })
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

/// World point to page coordinates (before scaling; y up).
fn project<const D: usize>(proj: Projection, p: &[f64; D]) -> (f64, f64) {
    match proj {
        Projection::Axes(h, v) => (coord(p, h), coord(p, v)),
        Projection::Isometric => {
            let (x, y, z) = (coord(p, 0), coord(p, 1), coord(p, 2));
            // Orthonormal screen axes for a view along (1, 1, 1): u = (1, −1, 0)/√2,
            // w = (−1, −1, 2)/√6.
            (
                (x - y) * std::f64::consts::FRAC_1_SQRT_2,
                (2.0 * z - x - y) / 6f64.sqrt(),
            )
        }
    }
}

/// The corners of a box (over the first three axes) and its edges as corner pairs.
fn box_corners<const D: usize>(b: &Aabb<D>) -> Vec<[f64; D]> {
    let k = D.min(3);
    (0..1usize << k)
        .map(|bits| {
            let mut c = b.min;
            for i in 0..k {
                if bits >> i & 1 == 1 {
                    c[i] = b.max[i];
                }
            }
            c
        })
        .collect()
}

fn box_edges(n_corners: usize) -> Vec<(usize, usize)> {
    let mut edges = Vec::new();
    for a in 0..n_corners {
        for bit in 0..3 {
            let b = a ^ (1 << bit);
            if b < n_corners && a < b {
                edges.push((a, b));
            }
        }
    }
    edges
}

struct Page {
    x0: f64,
    y1: f64,
    scale: f64,
    ml: f64,
    mt: f64,
}

impl Page {
    fn px(&self, x: f64) -> f64 {
        self.ml + (x - self.x0) * self.scale
    }
    fn py(&self, y: f64) -> f64 {
        self.mt + (self.y1 - y) * self.scale
    }
}

fn success_map_svg<const D: usize>(r: &BenchmarkReport<D>, o: &SuccessMapOptions) -> String {
    let proj = o.projection;
    let corners: Vec<(f64, f64)> = box_corners(&r.workspace)
        .iter()
        .map(|c| project(proj, c))
        .collect();
    let fold = |f: fn(f64, f64) -> f64, init: f64, sel: fn(&(f64, f64)) -> f64| {
        corners.iter().map(sel).fold(init, f)
    };
    let (x0, x1) = (
        fold(f64::min, f64::INFINITY, |c| c.0),
        fold(f64::max, f64::NEG_INFINITY, |c| c.0),
    );
    let (y0, y1) = (
        fold(f64::min, f64::INFINITY, |c| c.1),
        fold(f64::max, f64::NEG_INFINITY, |c| c.1),
    );
    let (wx, wy) = ((x1 - x0).max(1e-12), (y1 - y0).max(1e-12));
    let w = f64::from(o.width.max(16));
    let scale = w / wx;
    let h = wy * scale;
    let (ml, mt, mb) = (40.0, 48.0, 40.0);
    let page = Page {
        x0,
        y1,
        scale,
        ml,
        mt,
    };
    let pt = |p: &[f64; D]| {
        let (x, y) = project(proj, p);
        (page.px(x), page.py(y))
    };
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
    // A box: a rectangle in an axis projection, a wire frame in the isometric one.
    let draw_box = |s: &mut String, b: &Aabb<D>, class: &str, fill: &str, stroke: &str| match proj {
        Projection::Axes(..) => {
            let (ax0, ay0) = pt(&b.min);
            let (ax1, ay1) = pt(&b.max);
            let _ = writeln!(
                s,
                r#"<rect class="{class}" x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{fill}" fill-opacity="0.6" stroke="{stroke}"/>"#,
                ax0.min(ax1),
                ay0.min(ay1),
                (ax1 - ax0).abs(),
                (ay1 - ay0).abs()
            );
        }
        Projection::Isometric => {
            let c: Vec<(f64, f64)> = box_corners(b).iter().map(&pt).collect();
            let mut d = String::new();
            for (a, e) in box_edges(c.len()) {
                let _ = write!(
                    d,
                    "M{:.2} {:.2}L{:.2} {:.2}",
                    c[a].0, c[a].1, c[e].0, c[e].1
                );
            }
            let _ = writeln!(
                s,
                r#"<path class="{class}" d="{d}" fill="none" stroke="{stroke}"/>"#
            );
        }
    };
    draw_box(&mut s, &r.workspace, "workspace", "none", "#333");
    for ob in &r.obstacles {
        match ob {
            Obstacle::Box(b) => draw_box(&mut s, b, "obstacle", "#bbbbbb", "#777"),
            Obstacle::Sphere(sp) => {
                // Orthographic projections keep a sphere's radius.
                let (cx, cy) = pt(&sp.center);
                let _ = writeln!(
                    s,
                    r##"<circle class="obstacle" cx="{cx:.2}" cy="{cy:.2}" r="{:.2}" fill="#bbbbbb" fill-opacity="0.6" stroke="#777"/>"##,
                    sp.radius * scale
                );
            }
        }
    }
    if let Some(first) = r.instances.first()
        && r.instances.iter().all(|i| i.goal == first.goal)
    {
        let (cx, cy) = pt(&first.goal);
        let _ = writeln!(
            s,
            r##"<circle class="goal" cx="{cx:.2}" cy="{cy:.2}" r="{:.2}" fill="#2ca02c" fill-opacity="0.5" stroke="#2ca02c"/>"##,
            r.goal_radius * scale
        );
    }
    for inst in &r.instances {
        let (class, color) = if inst.success() {
            ("ok", SUCCESS_COLOR)
        } else {
            ("fail", FAILURE_COLOR)
        };
        let (cx, cy) = pt(&inst.start);
        let _ = writeln!(
            s,
            r#"<circle class="{class}" cx="{cx:.2}" cy="{cy:.2}" r="{}" fill="{color}" fill-opacity="0.8"/>"#,
            o.point_radius
        );
    }
    if let Projection::Axes(ax, ay) = proj {
        let names = ["x", "y", "z"];
        let name = |a: usize| {
            names
                .get(a)
                .map_or_else(|| format!("axis {a}"), |n| (*n).to_string())
        };
        let (lx0, lx1) = (coord(&r.workspace.min, ax), coord(&r.workspace.max, ax));
        let (ly0, ly1) = (coord(&r.workspace.min, ay), coord(&r.workspace.max, ay));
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
            r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{lx0}</text>"#,
            page.px(lx0),
            mt + h + 14.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{lx1}</text>"#,
            page.px(lx1),
            mt + h + 14.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{ly0}</text>"#,
            ml - 4.0,
            page.py(ly0)
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{ly1}</text>"#,
            ml - 4.0,
            page.py(ly1) + 10.0
        );
    } else {
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">view along (1, 1, 1), z up</text>"#,
            ml + w / 2.0,
            th - 10.0
        );
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isometric_projection_is_orthonormal() {
        // Unit steps along x, y, z project to vectors of length √(2/3) (an orthographic
        // view along the diagonal), and the diagonal itself to a point.
        let o = project(Projection::Isometric, &[0.0, 0.0, 0.0]);
        for e in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
            let q = project(Projection::Isometric, &e);
            let len = (q.0 - o.0).hypot(q.1 - o.1);
            assert!((len - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        }
        let d = project(Projection::Isometric, &[1.0, 1.0, 1.0]);
        assert!(d.0.abs() < 1e-12 && d.1.abs() < 1e-12);
        assert_eq!(box_edges(8).len(), 12);
        assert_eq!(box_edges(4).len(), 4);
    }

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
