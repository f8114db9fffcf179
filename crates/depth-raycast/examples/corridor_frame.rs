//! Renders the thesis corridor as the thesis camera sees it from the start box and writes PNG and
//! PGM pictures: `cargo run -p kestrel-raycast --example corridor_frame -- [OUT_DIR]`.
//!
//! Writes `corridor_start_perspective.png` (the thesis observation: DepthPerspective, 20 m,
//! normalized; black is near, white is 20 m or nothing), `corridor_level1_planar.png` (DepthPlanar
//! from in front of level 1) and the same frames as 8-bit PGM.

use kestrel_raycast::{Camera, CameraConfig, DepthKind, LevelShift, ThesisCorridor, image};
use nalgebra::{Point3, UnitQuaternion};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "target/depth-raycast-frames".to_string());
    std::fs::create_dir_all(&dir)?;
    let shifts = [
        LevelShift {
            vertical: 1.3,
            horizontal: -0.7,
        },
        LevelShift {
            vertical: -2.1,
            horizontal: 2.4,
        },
        LevelShift {
            vertical: 0.4,
            horizontal: -2.9,
        },
        LevelShift {
            vertical: 2.8,
            horizontal: 1.1,
        },
    ];
    let scene = ThesisCorridor::default().build(&shifts)?;
    let shots = [
        (
            "corridor_start_perspective",
            DepthKind::Perspective,
            Point3::new(2.0, 0.3, 7.2),
            0.0,
        ),
        (
            "corridor_level1_planar",
            DepthKind::Planar,
            Point3::new(12.0, -1.0, 6.0),
            0.25,
        ),
    ];
    for (name, kind, pos, yaw) in shots {
        let cam = Camera::new(CameraConfig::default().with_kind(kind))?
            .with_pose(pos, UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))?;
        let mut depth = vec![0.0f32; cam.pixel_count()];
        cam.render_into(&scene, &mut depth)?;
        let (w, h) = (cam.width(), cam.height());
        image::write_png(
            std::fs::File::create(format!("{dir}/{name}.png"))?,
            w,
            h,
            &depth,
            1.0,
        )?;
        image::write_pgm(
            std::fs::File::create(format!("{dir}/{name}.pgm"))?,
            w,
            h,
            &depth,
            1.0,
        )?;
        let near = depth.iter().copied().fold(f32::INFINITY, f32::min);
        println!("{dir}/{name}.png: nearest {:.2} m", near * 20.0);
    }
    Ok(())
}
