//! Writes the sample pictures of the crate README: a depth frame and a top-down view with the
//! scripted gap pilot's trajectory, for `corridor-static` and `channel`, and the three stacked
//! frames of one `corridor-dynamic` observation side by side.
//!
//! `cargo run -p kestrel-corridor --example pictures -- docs/img`

use std::error::Error;
use std::path::PathBuf;

use kestrel_core::Env;
use kestrel_corridor::scripted::{channel_gap_action, corridor_gap_action};
use kestrel_corridor::viz::top_down_svg;
use kestrel_corridor::{Channel, CorridorConfig, CorridorDynamic, CorridorStatic};
use kestrel_raycast::{Camera, CameraConfig, image};
use nalgebra::{Point3, UnitQuaternion};

fn main() -> Result<(), Box<dyn Error>> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "docs/img".into()));
    std::fs::create_dir_all(&dir)?;

    // corridor-static, seed 3: the thesis camera's first frame, then the pilot's flight.
    let mut env = CorridorStatic::new(CorridorConfig::default())?;
    let (obs, _) = env.reset(Some(3))?;
    let (w, h) = (150, 150);
    image::write_png(
        std::fs::File::create(dir.join("corridor_static_depth.png"))?,
        w,
        h,
        &obs[..w * h],
        1.0,
    )?;
    let mut traj = vec![env.position()];
    let mut mid_frame = None;
    loop {
        let s = env.step(&corridor_gap_action(&env))?;
        traj.push(env.position());
        if mid_frame.is_none() && env.position().x > 27.0 {
            mid_frame = Some(s.obs[..w * h].to_vec());
        }
        if s.done() {
            println!("corridor-static seed 3: {:?}", s.info);
            break;
        }
    }
    if let Some(f) = mid_frame {
        image::write_png(
            std::fs::File::create(dir.join("corridor_static_depth_level2.png"))?,
            w,
            h,
            &f,
            1.0,
        )?;
    }
    let c = env.config().corridor;
    let svg = top_down_svg(
        env.scene(),
        [0.0, -0.5 * c.width],
        [c.length, 0.5 * c.width],
        &traj,
        12.0,
    );
    std::fs::write(dir.join("corridor_static_topdown.svg"), svg)?;

    // corridor-dynamic, seed 3: eight forward steps into the corridor, then the observation's
    // three frames (start, middle and end of the action, left to right) as one 450 x 150 strip,
    // where the moving obstacles shift between the frames.
    let mut dynamic = CorridorDynamic::paper();
    let (mut obs, _) = dynamic.reset(Some(3))?;
    for _ in 0..8 {
        let s = dynamic.step(&0)?;
        let done = s.done();
        obs = s.obs;
        if done {
            break;
        }
    }
    let mut strip = vec![0.0f32; 3 * w * h];
    for row in 0..h {
        for k in 0..3 {
            let src = &obs[k * w * h + row * w..k * w * h + (row + 1) * w];
            strip[row * 3 * w + k * w..row * 3 * w + (k + 1) * w].copy_from_slice(src);
        }
    }
    image::write_png(
        std::fs::File::create(dir.join("corridor_dynamic_frames.png"))?,
        3 * w,
        h,
        &strip,
        1.0,
    )?;

    // channel, seed 1: a 150 x 150 frame from the start looking down the channel (+y), and
    // the attitude pilot's flight.
    let mut ch = Channel::paper();
    ch.reset(Some(1))?;
    let p = ch.state().position;
    let cam = Camera::new(CameraConfig::default())?.with_pose(
        Point3::from(p),
        UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
    )?;
    let mut frame = vec![0.0f32; cam.pixel_count()];
    cam.render_into(ch.scene(), &mut frame)?;
    image::write_png(
        std::fs::File::create(dir.join("channel_depth.png"))?,
        150,
        150,
        &frame,
        1.0,
    )?;
    let mut traj = vec![ch.state().position];
    loop {
        let s = ch.step(&channel_gap_action(&ch))?;
        traj.push(ch.state().position);
        if s.done() {
            println!("channel seed 1: {:?}", s.info);
            break;
        }
    }
    // Drawn with y (the channel's axis) to the right: swap x and y.
    let swapped: Vec<_> = traj
        .iter()
        .map(|v| nalgebra::Vector3::new(v.y, -v.x, v.z))
        .collect();
    let mut flipped = kestrel_raycast::Scene::new();
    for prim in ch.scene().primitives() {
        if let Some(q) = swap_xy(prim) {
            flipped.push(q);
        }
    }
    let cfg = ch.config();
    let svg = top_down_svg(
        &flipped,
        [-1.0, -0.5 * cfg.width],
        [cfg.length + 1.0, 0.5 * cfg.width],
        &swapped,
        20.0,
    );
    std::fs::write(dir.join("channel_topdown.svg"), svg)?;
    println!("wrote pictures to {}", dir.display());
    Ok(())
}

/// The primitive with world (x, y) mapped to (y, -x), for drawing the channel lengthwise.
fn swap_xy(p: &kestrel_raycast::Primitive) -> Option<kestrel_raycast::Primitive> {
    use kestrel_raycast::{Aabb, Cylinder, Primitive};
    match p {
        Primitive::Cylinder(c) => {
            let (a, b) = c.endpoints();
            Cylinder::new(
                Point3::new(a.y, -a.x, a.z),
                Point3::new(b.y, -b.x, b.z),
                c.radius(),
            )
            .ok()
            .map(Into::into)
        }
        Primitive::Aabb(b) => {
            let (mn, mx) = (b.min(), b.max());
            Aabb::new(
                Point3::new(mn.y, -mx.x, mn.z),
                Point3::new(mx.y, -mn.x, mx.z),
            )
            .ok()
            .map(Into::into)
        }
        _ => None,
    }
}
