//! Scripted pilots that know the layout: baselines, picture makers and a check that every
//! randomized arena can be flown.
//!
//! - [`corridor_gap_action`]: for the next level not yet passed, move sideways (then up or
//!   down) to the gap center nearest to the drone, then fly forward.
//! - [`channel_gap_action`]: a proportional attitude pilot that steers to the next row's gap
//!   with roll and flies forward with pitch when aligned.

use crate::channel::Channel;
use crate::corridor::{CorridorStatic, HOVER};

/// The free-interval center nearest to `v` among the gaps between consecutive column centers
/// of `cols` (ascending).
fn nearest_gap(cols: &[f64], v: f64) -> Option<f64> {
    cols.windows(2)
        .map(|w| 0.5 * (w[0] + w[1]))
        .min_by(|a, b| (a - v).abs().total_cmp(&(b - v).abs()))
}

/// The discrete action of the gap-seeking pilot for `env`'s current state (`0..6`).
pub fn corridor_gap_action(env: &CorridorStatic) -> usize {
    let cfg = env.config();
    let c = &cfg.corridor;
    let k = env.level();
    if k >= c.levels {
        return 0;
    }
    let Some(s) = env.shifts().get(k) else {
        return HOVER;
    };
    let p = env.position();
    let gy = nearest_gap(&c.vertical_columns(s.vertical), p.y);
    let gz = nearest_gap(&c.horizontal_columns(s.horizontal), p.z);
    let tol = 0.3;
    // Between levels the corridor is open, so align first, then fly forward.
    let steer = |g: Option<f64>, v: f64, plus: usize, minus: usize| match g {
        Some(g) if (g - v).abs() > tol => Some(if g > v { plus } else { minus }),
        _ => None,
    };
    steer(gy, p.y, 1, 2)
        .or_else(|| steer(gz, p.z, 3, 4))
        .unwrap_or(0)
}

/// The attitude action `[pitch, roll, yaw rate, climb]` of the gap-seeking pilot for `env`.
pub fn channel_gap_action(env: &Channel) -> Vec<f32> {
    let s = env.state();
    let p = s.position;
    let v = s.velocity;
    let cfg = env.config();
    let r = cfg.drone_radius;
    let next = env
        .rows()
        .iter()
        .filter(|row| row.y + 0.5 * cfg.box_depth.max(2.0 * cfg.cylinder_radius) + r > p.y)
        .min_by(|a, b| a.y.total_cmp(&b.y));
    let (gx, dy) = next.map_or((0.0, f64::INFINITY), |row| (row.gap_x, row.y - p.y));
    let ex = gx - p.x;
    let aligned = ex.abs() < 0.25;
    let want_vx = (1.2 * ex).clamp(-0.8, 0.8);
    let want_vy = if aligned || dy > 2.5 { 1.0 } else { 0.0 };
    // Yaw is held near 90 degrees: body forward is world +y, body right is world +x.
    let roll = (0.6 * (want_vx - v.x)).clamp(-1.0, 1.0);
    let pitch = (0.5 * (want_vy - v.y)).clamp(-1.0, 1.0);
    let climb = (cfg.start_height - p.z).clamp(-1.0, 1.0);
    let yaw = s.euler_angles().2;
    let yaw_rate = (2.0 * (std::f64::consts::FRAC_PI_2 - yaw)).clamp(-1.0, 1.0);
    vec![pitch as f32, roll as f32, yaw_rate as f32, climb as f32]
}
