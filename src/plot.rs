//! Figures for reports, drawn with plotters, each as SVG and as PNG: learning curves as a
//! mean line with a band, and success maps (start points coloured by outcome).
//!
//! PNGs draw their text with DejaVu Sans, embedded in the binary (license in
//! `assets/fonts/LICENSE-DejaVu.txt`), so they look the same on a machine without fonts.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::error::Error;

/// One curve: `(x, mean, band low, band high)` points in x order.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// The points.
    pub points: Vec<(f64, f64, f64, f64)>,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::parse(path, format!("drawing the figure failed: {e}"))
}

/// The font of bitmap figures (DejaVu Sans, embedded so that PNGs need no system fonts;
/// license in `assets/fonts/LICENSE-DejaVu.txt`).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Registration fails only for bytes that are not a font, which the tests rule out.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Encodes an RGB buffer as PNG.
fn encode_png(path: &Path, rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| plot_err(path, e))?;
        writer
            .write_image_data(rgb)
            .map_err(|e| plot_err(path, e))?;
    }
    Ok(out)
}

/// Renders with `draw` into a bitmap of `size` and writes it to `path` as PNG.
fn write_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), Error> {
    register_font();
    let mut rgb = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root).map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    crate::error::write_atomic(path, &encode_png(path, &rgb, size)?)
}

/// Renders with `draw` into an SVG of `size` and writes it to `path`.
fn write_svg(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), Error> {
    // The SVG backend measures text with the registered font too.
    register_font();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root).map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    crate::error::write_atomic(path, svg.as_bytes())
}

/// Draws `curves` into `<stem>.svg` and `<stem>.png`: each mean as a line, its band
/// shaded. Returns the two file names.
pub fn curves(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<[PathBuf; 2], Error> {
    const SIZE: (u32, u32) = (900, 540);
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    write_svg(&svg, SIZE, |root| {
        draw(root, title, x_label, y_label, curves).map_err(|e| e.to_string())
    })?;
    write_png(&png, SIZE, |root| {
        draw(root, title, x_label, y_label, curves).map_err(|e| e.to_string())
    })?;
    Ok([svg, png])
}

/// A 3-D path: a label and its `[x, y, z]` points.
pub type Path3 = (String, Vec<[f64; 3]>);

/// Draws `paths` as three projections side by side (xz, yz and xy), with `target` marked,
/// into `<stem>.svg` and `<stem>.png`. Returns the two file names.
pub fn projections(
    stem: &Path,
    title: &str,
    paths: &[Path3],
    target: [f64; 3],
) -> Result<[PathBuf; 2], Error> {
    const SIZE: (u32, u32) = (1200, 440);
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    write_svg(&svg, SIZE, |root| {
        draw_projections(root, title, paths, target).map_err(|e| e.to_string())
    })?;
    write_png(&png, SIZE, |root| {
        draw_projections(root, title, paths, target).map_err(|e| e.to_string())
    })?;
    Ok([svg, png])
}

/// The range of axis `k` over `paths` and `target`, padded, at least 1 wide.
fn axis_range(paths: &[Path3], target: [f64; 3], k: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (target[k], target[k]);
    for p in paths.iter().flat_map(|(_, p)| p) {
        if p[k].is_finite() {
            lo = lo.min(p[k]);
            hi = hi.max(p[k]);
        }
    }
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo)).max(0.5) * 1.1;
    (mid - half, mid + half)
}

fn draw_projections<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    paths: &[Path3],
    target: [f64; 3],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    const NAMES: [&str; 3] = ["x (m)", "y (m)", "z (m)"];
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    let panels = root.split_evenly((1, 3));
    for (panel, (h, v)) in panels.iter().zip([(0, 2), (1, 2), (0, 1)]) {
        let (x0, x1) = axis_range(paths, target, h);
        let (y0, y1) = axis_range(paths, target, v);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(NAMES[h])
            .y_desc(NAMES[v])
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for (i, (label, p)) in paths.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let series = chart.draw_series(LineSeries::new(
                p.iter()
                    .filter(|q| q[h].is_finite() && q[v].is_finite())
                    .map(|q| (q[h], q[v])),
                color.stroke_width(2),
            ))?;
            if h == 0 && v == 2 {
                series.label(label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            }
        }
        chart.draw_series(std::iter::once(Cross::new(
            (target[h], target[v]),
            6,
            BLACK.stroke_width(2),
        )))?;
        if h == 0 && v == 2 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::LowerRight)
                .draw()?;
        }
    }
    Ok(())
}

/// One bar: a label, the value and its interval `(low, high)`.
pub type Bar = (String, f64, f64, f64);

/// Draws groups of bars with their intervals as whiskers into `<stem>.svg` and
/// `<stem>.png`: one group per label of the first series, one colour per series. Returns the two
/// file names.
pub fn bars(
    stem: &Path,
    title: &str,
    y_label: &str,
    series: &[(String, Vec<Bar>)],
) -> Result<[PathBuf; 2], Error> {
    const SIZE: (u32, u32) = (900, 540);
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    write_svg(&svg, SIZE, |root| {
        draw_bars(root, title, y_label, series).map_err(|e| e.to_string())
    })?;
    write_png(&png, SIZE, |root| {
        draw_bars(root, title, y_label, series).map_err(|e| e.to_string())
    })?;
    Ok([svg, png])
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    series: &[(String, Vec<Bar>)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let groups: Vec<String> = series
        .first()
        .map(|(_, b)| b.iter().map(|b| b.0.clone()).collect())
        .unwrap_or_default();
    let mut top = 0.0f64;
    for b in series.iter().flat_map(|(_, b)| b) {
        for v in [b.1, b.3] {
            if v.is_finite() {
                top = top.max(v);
            }
        }
    }
    if top <= 0.0 {
        top = 1.0;
    }
    let n = groups.len().max(1) as f64;
    let k = series.len().max(1) as f64;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n, 0.0..top * 1.35)?;
    let names = groups.clone();
    chart
        .configure_mesh()
        .y_desc(y_label)
        .x_labels(groups.len().max(1) * 2 + 1)
        .x_label_formatter(&move |x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 1e-6 {
                names.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (j, (label, bars)) in series.iter().enumerate() {
        let color = PALETTE[j % PALETTE.len()];
        let w = 0.8 / k;
        let x = |i: usize| i as f64 + 0.1 + j as f64 * w;
        let fine = || bars.iter().enumerate().filter(|(_, b)| b.1.is_finite());
        chart
            .draw_series(fine().map(|(i, b)| {
                Rectangle::new([(x(i), 0.0), (x(i) + w * 0.9, b.1)], color.filled())
            }))?
            .label(label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
        chart.draw_series(
            fine()
                .filter(|(_, b)| b.2.is_finite() && b.3.is_finite())
                .map(|(i, b)| {
                    let c = x(i) + w * 0.45;
                    PathElement::new(vec![(c, b.2), (c, b.3)], BLACK.stroke_width(2))
                }),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

/// A success map: start points in a plane, coloured by outcome, over the workspace with
/// the obstacles' footprints.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessMap {
    /// Title.
    pub title: String,
    /// Horizontal range and label.
    pub x: (f64, f64, String),
    /// Vertical range and label.
    pub y: (f64, f64, String),
    /// `(x, y, succeeded)`.
    pub points: Vec<(f64, f64, bool)>,
    /// Obstacle footprints `(x0, y0, x1, y1)`.
    pub boxes: Vec<(f64, f64, f64, f64)>,
    /// The goal `(x, y, radius)`, if every point shares it.
    pub goal: Option<(f64, f64, f64)>,
}

/// Draws a success map as PNG (blue succeeded, red failed, as the paper's figures).
pub fn success_map_png(path: &Path, map: &SuccessMap) -> Result<(), Error> {
    write_png(path, (640, 640), |root| {
        draw_map(root, map).map_err(|e| e.to_string())
    })
}

fn draw_map<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    map: &SuccessMap,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(&map.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(44)
        .build_cartesian_2d(map.x.0..map.x.1, map.y.0..map.y.1)?;
    chart
        .configure_mesh()
        .x_desc(map.x.2.as_str())
        .y_desc(map.y.2.as_str())
        .disable_mesh()
        .draw()?;
    chart.draw_series(map.boxes.iter().map(|b| {
        Rectangle::new(
            [(b.0, b.1), (b.2, b.3)],
            RGBColor(150, 150, 150).mix(0.5).filled(),
        )
    }))?;
    let blue = RGBColor(31, 119, 180);
    let red = RGBColor(214, 39, 40);
    for ok in [true, false] {
        let color = if ok { blue } else { red };
        chart.draw_series(
            map.points
                .iter()
                .filter(|p| p.2 == ok)
                .map(|p| Circle::new((p.0, p.1), 2, color.mix(0.8).filled())),
        )?;
    }
    if let Some((gx, gy, r)) = map.goal {
        let n = 48;
        let ring: Vec<(f64, f64)> = (0..=n)
            .map(|k| {
                let t = std::f64::consts::TAU * f64::from(k) / f64::from(n);
                (gx + r * t.cos(), gy + r * t.sin())
            })
            .collect();
        chart.draw_series(std::iter::once(PathElement::new(
            ring,
            GREEN.stroke_width(3),
        )))?;
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let pts = curves.iter().flat_map(|c| c.points.iter());
    let (mut x1, mut y0, mut y1) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, _, lo, hi) in pts {
        x1 = x1.max(x);
        y0 = y0.min(lo);
        y1 = y1.max(hi);
    }
    if !y0.is_finite() || !y1.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    if y1 - y0 < 1e-9 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x1, (y0 - pad)..(y1 + pad))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if c.points.len() > 1 {
            let mut band: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0, p.3)).collect();
            band.extend(c.points.iter().rev().map(|p| (p.0, p.2)));
            chart.draw_series(std::iter::once(Polygon::new(
                band,
                color.mix(0.15).filled(),
            )))?;
        }
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_draw_an_svg_with_every_label_and_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c");
        let curves = vec![
            Curve {
                label: "alpha".into(),
                points: vec![(0.0, 0.0, -0.1, 0.1), (10.0, 0.5, 0.4, 0.6)],
            },
            Curve {
                label: "beta".into(),
                points: vec![(0.0, 1.0, 1.0, 1.0)],
            },
        ];
        let [svg, png] = super::curves(&path, "title", "step", "success", &curves).unwrap();
        let svg = std::fs::read_to_string(svg).unwrap();
        assert!(svg.contains("<svg") && svg.contains("alpha") && svg.contains("beta"));
        assert!(
            svg.contains("<polygon") || svg.contains("<path"),
            "no band drawn"
        );
        assert_png(&png, (900, 540));
    }

    fn decode(path: &Path) -> ((u32, u32), Vec<u8>) {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut reader = png::Decoder::new(file).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        ((info.width, info.height), buf)
    }

    /// Decodes a PNG and checks its size and that text and axes were drawn.
    fn assert_png(path: &Path, size: (u32, u32)) {
        let (got, buf) = decode(path);
        assert_eq!(got, size);
        let dark = buf.chunks(3).filter(|p| p.iter().all(|c| *c < 100)).count();
        assert!(dark > 100, "only {dark} dark pixels: no text or axes drawn");
    }

    #[test]
    fn success_maps_colour_points_by_outcome() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let map = SuccessMap {
            title: "map".into(),
            x: (0.0, 10.0, "x".into()),
            y: (0.0, 10.0, "y".into()),
            points: vec![(2.0, 2.0, true), (8.0, 8.0, false)],
            boxes: vec![(4.0, 4.0, 6.0, 6.0)],
            goal: Some((9.0, 1.0, 0.5)),
        };
        success_map_png(&path, &map).unwrap();
        assert_png(&path, (640, 640));
        let (_, buf) = decode(&path);
        let count = |f: &dyn Fn(&[u8]) -> bool| buf.chunks(3).filter(|p| f(p)).count();
        assert!(
            count(&|p| p[2] > 150 && p[0] < 100) > 5,
            "no blue success point"
        );
        assert!(
            count(&|p| p[0] > 180 && p[1] < 90 && p[2] < 90) > 5,
            "no red failure point"
        );
    }

    #[test]
    fn projections_draw_three_panels_and_the_target() {
        let dir = tempfile::tempdir().unwrap();
        let path: Vec<[f64; 3]> = (0..=90)
            .map(|k| [0.01 * k as f64, 0.0, 1.0 + 0.1 * k as f64])
            .collect();
        let [svg, png] = projections(
            &dir.path().join("t"),
            "flight",
            &[("ETGL".into(), path)],
            [0.0, 0.0, 10.0],
        )
        .unwrap();
        let svg = std::fs::read_to_string(svg).unwrap();
        for axis in ["x (m)", "y (m)", "z (m)", "ETGL"] {
            assert!(svg.contains(axis), "{axis} missing");
        }
        // PALETTE[0] draws the path once per panel and once in the legend.
        let blue = svg
            .lines()
            .filter(|l| l.contains("<polyline") && l.contains("#1F77B4"))
            .count();
        assert_eq!(blue, 4, "one path per panel and the legend's");
        assert_png(&png, (1200, 440));
    }

    #[test]
    fn bars_draw_every_group_and_series() {
        let dir = tempfile::tempdir().unwrap();
        let series = vec![
            (
                "ours".to_string(),
                vec![
                    ("DDPG".to_string(), 1.0, 0.8, 1.2),
                    ("ETGL".to_string(), 0.2, 0.1, 0.3),
                ],
            ),
            (
                "paper".to_string(),
                vec![
                    ("DDPG".to_string(), 1.1, f64::NAN, f64::NAN),
                    ("ETGL".to_string(), 0.21, f64::NAN, f64::NAN),
                ],
            ),
        ];
        let [svg, png] = bars(&dir.path().join("b"), "RMSE", "m", &series).unwrap();
        let svg = std::fs::read_to_string(svg).unwrap();
        for t in ["DDPG", "ETGL", "ours", "paper"] {
            assert!(svg.contains(t), "{t} missing");
        }
        assert_png(&png, (900, 540));
    }
}
