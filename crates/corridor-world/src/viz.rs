//! Pictures a person can look at: a top-down SVG of an arena with a trajectory. Depth frames
//! are written with kestrel-raycast's [`image`](kestrel_raycast::image) writers (PGM, PNG).

use std::fmt::Write as _;

use kestrel_raycast::{Primitive, Scene};
use nalgebra::Vector3;

/// A top-down (`x` right, `y` up) SVG of the bounded primitives of `scene` inside the rectangle
/// `[lo, hi]` (metres, world `x`/`y`), `px_per_m` pixels per metre, with `trajectory` (world
/// positions) drawn as a polyline from a green start dot to a red end dot. Half-spaces are not
/// drawn (the rectangle is the arena outline); a horizontal cylinder appears as the band it
/// covers.
pub fn top_down_svg(
    scene: &Scene,
    lo: [f64; 2],
    hi: [f64; 2],
    trajectory: &[Vector3<f64>],
    px_per_m: f64,
) -> String {
    top_down_svg_overlays(
        scene,
        lo,
        hi,
        &[Overlay {
            points: trajectory,
            color: "#1565c0",
            width: 2.0,
            ends: true,
        }],
        px_per_m,
    )
}

/// A polyline drawn over a top-down view: a trajectory, or a ray as two points.
#[derive(Debug, Clone, Copy)]
pub struct Overlay<'a> {
    /// World positions (`z` is ignored).
    pub points: &'a [Vector3<f64>],
    /// An SVG colour (`#1565c0`).
    pub color: &'a str,
    /// Stroke width in pixels.
    pub width: f64,
    /// Draw a green start dot and a red end dot.
    pub ends: bool,
}

/// [`top_down_svg`] with any number of [`Overlay`]s, drawn in order over the scene.
pub fn top_down_svg_overlays(
    scene: &Scene,
    lo: [f64; 2],
    hi: [f64; 2],
    overlays: &[Overlay<'_>],
    px_per_m: f64,
) -> String {
    let s = if px_per_m.is_finite() && px_per_m > 0.0 {
        px_per_m
    } else {
        10.0
    };
    let (w, h) = ((hi[0] - lo[0]) * s, (hi[1] - lo[1]) * s);
    let px = |x: f64| (x - lo[0]) * s;
    let py = |y: f64| (hi[1] - y) * s;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.1} {h:.1}">"#
    );
    let _ = writeln!(
        out,
        r##"<rect x="0" y="0" width="{w:.1}" height="{h:.1}" fill="#f8f8f8" stroke="#333" stroke-width="2"/>"##
    );
    for p in scene.primitives() {
        match p {
            Primitive::Cylinder(c) => {
                let (a, b) = c.endpoints();
                let r = c.radius() * s;
                if (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 {
                    let _ = writeln!(
                        out,
                        r##"<circle cx="{:.2}" cy="{:.2}" r="{r:.2}" fill="#607d8b"/>"##,
                        px(a.x),
                        py(a.y)
                    );
                } else {
                    let _ = writeln!(
                        out,
                        r##"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="#b0bec5" stroke-opacity="0.7" stroke-width="{:.2}"/>"##,
                        px(a.x),
                        py(a.y),
                        px(b.x),
                        py(b.y),
                        2.0 * r
                    );
                }
            }
            Primitive::Aabb(bx) => {
                let (mn, mx) = (bx.min(), bx.max());
                let _ = writeln!(
                    out,
                    r##"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="#8d6e63"/>"##,
                    px(mn.x),
                    py(mx.y),
                    (mx.x - mn.x) * s,
                    (mx.y - mn.y) * s
                );
            }
            Primitive::Sphere(sp) => {
                let c = sp.center();
                let _ = writeln!(
                    out,
                    r##"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="#607d8b"/>"##,
                    px(c.x),
                    py(c.y),
                    sp.radius() * s
                );
            }
            Primitive::Capsule(c) => {
                let (a, b) = c.endpoints();
                let _ = writeln!(
                    out,
                    r##"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="#607d8b" stroke-linecap="round" stroke-width="{:.2}"/>"##,
                    px(a.x),
                    py(a.y),
                    px(b.x),
                    py(b.y),
                    2.0 * c.radius() * s
                );
            }
            Primitive::Obb(o) => {
                if let Some((mn, mx)) = p.bounds() {
                    let _ = writeln!(
                        out,
                        r##"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="#8d6e63" fill-opacity="0.6"/>"##,
                        px(mn.x),
                        py(mx.y),
                        (mx.x - mn.x) * s,
                        (mx.y - mn.y) * s
                    );
                }
                let _ = o;
            }
            Primitive::Plane(_) => {}
        }
    }
    for o in overlays {
        let (Some(first), Some(last)) = (o.points.first(), o.points.last()) else {
            continue;
        };
        let pts: Vec<String> = o
            .points
            .iter()
            .map(|p| format!("{:.2},{:.2}", px(p.x), py(p.y)))
            .collect();
        let _ = writeln!(
            out,
            r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{:.2}"/>"#,
            pts.join(" "),
            o.color,
            o.width
        );
        if o.ends {
            let _ = writeln!(
                out,
                r##"<circle cx="{:.2}" cy="{:.2}" r="4" fill="#2e7d32"/>"##,
                px(first.x),
                py(first.y)
            );
            let _ = writeln!(
                out,
                r##"<circle cx="{:.2}" cy="{:.2}" r="4" fill="#c62828"/>"##,
                px(last.x),
                py(last.y)
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_raycast::{Aabb, Cylinder, Plane};
    use nalgebra::Point3;

    #[test]
    fn svg_has_one_shape_per_bounded_primitive() {
        let mut scene = Scene::new();
        scene.push(Plane::new(Point3::origin(), Vector3::z()).unwrap());
        scene.push(
            Cylinder::new(Point3::new(5.0, 2.0, 0.0), Point3::new(5.0, 2.0, 3.0), 0.5).unwrap(),
        );
        scene.push(Aabb::new(Point3::new(1.0, 1.0, 0.0), Point3::new(2.0, 3.0, 1.0)).unwrap());
        let traj = [Vector3::new(0.5, 0.5, 1.0), Vector3::new(8.0, 4.0, 1.0)];
        let svg = top_down_svg(&scene, [0.0, 0.0], [10.0, 5.0], &traj, 10.0);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        // Column at (5, 2): pixel (50, 30) with radius 5.
        assert!(
            svg.contains(r#"<circle cx="50.00" cy="30.00" r="5.00""#),
            "{svg}"
        );
        // Box (1..2, 1..3): top-left pixel (10, 20), 10 x 20.
        assert!(svg.contains(r#"<rect x="10.00" y="20.00" width="10.00" height="20.00""#));
        assert!(svg.contains("5.00,45.00 80.00,10.00"));
    }
}
