//! Ego and ado positions per time step in the plane, coloured by mode.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::data::{Rect, TrajectoryScene, NO_MODE};
use crate::layout::{
    bounds, clip_polygon, legend_strip, padded, text, tick_formatter, titled, usable, LegendItem,
    Swatch, AXIS_DESC_SIZE, GRID, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name};

/// Building fill.
const BUILDING: RGBColor = RGBColor(190, 190, 190);
/// Building outline.
const BUILDING_EDGE: RGBColor = RGBColor(120, 120, 120);
/// Ado cars: dark greys (more cars than shades repeat them).
const ADO: [RGBColor; 3] = [
    RGBColor(40, 40, 40),
    RGBColor(100, 100, 100),
    RGBColor(145, 145, 145),
];
/// Colour of ego points whose mode has no name (or is [`NO_MODE`]).
const EGO_UNNAMED: RGBColor = RGBColor(31, 119, 180);

const MARGIN: i32 = 12;
const X_LABEL_AREA: i32 = 46;
const Y_LABEL_AREA: i32 = 62;

/// Draw one episode in the plane to `<stem>.png` and `<stem>.svg` (the paper's trajectory
/// figure): buildings as grey (oriented) rectangles, a dot per time step for each ado car (dark
/// greys) and for the ego car in the colour of the mode selected at that step (`aggressive`
/// red, `timid` green), with a legend above the plot. The axes are in metres with an **equal
/// aspect ratio**: the requested `x_range`/`y_range` (or the data's extent if a range is empty
/// or non-finite) is widened on one axis to fill the 800 × 500 canvas. Points with non-finite
/// coordinates or outside the shown area are left out; buildings are clipped at its border.
pub fn trajectory(title: &str, frame: &TrajectoryScene, stem: &Path) -> Result<(), FigureError> {
    save(&TrajectoryFigure { title, frame }, stem)
}

struct TrajectoryFigure<'a> {
    title: &'a str,
    frame: &'a TrajectoryScene,
}

/// The four corners of an oriented rectangle, counter-clockwise.
fn corners(r: &Rect) -> Vec<(f64, f64)> {
    let (c, s) = (r.heading.cos(), r.heading.sin());
    let (hl, hw) = (r.size.0.abs() / 2.0, r.size.1.abs() / 2.0);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
        .iter()
        .map(|(a, b)| (r.centre.0 + a * c - b * s, r.centre.1 + a * s + b * c))
        .collect()
}

fn rect_ok(r: &Rect) -> bool {
    usable(r.centre.0)
        && usable(r.centre.1)
        && usable(r.size.0)
        && usable(r.size.1)
        && r.heading.is_finite()
}

/// `range` if it is a usable non-empty range, else the extent of `data`, else `(0, 1)`.
fn axis_range(range: (f64, f64), data: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (a, b) = range;
    if usable(a) && usable(b) && (b - a).abs() > 1e-9 {
        (a.min(b), a.max(b))
    } else {
        padded(bounds(data).unwrap_or((0.0, 1.0)), 0.05)
    }
}

/// Widen `x` or `y` about its centre so that `px_w / px_h` pixels show them at one scale.
fn equal_aspect(x: (f64, f64), y: (f64, f64), px_w: f64, px_h: f64) -> ((f64, f64), (f64, f64)) {
    let (sx, sy) = (x.1 - x.0, y.1 - y.0);
    if !(px_w > 0.0 && px_h > 0.0 && sx > 0.0 && sy > 0.0) {
        return (x, y);
    }
    let scale = (px_w / sx).min(px_h / sy); // pixels per metre
    let (nx, ny) = (px_w / scale, px_h / scale);
    let (cx, cy) = ((x.0 + x.1) / 2.0, (y.0 + y.1) / 2.0);
    (
        (cx - nx / 2.0, cx + nx / 2.0),
        (cy - ny / 2.0, cy + ny / 2.0),
    )
}

impl Figure for TrajectoryFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (800, 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let f = self.frame;
        let body = titled(root, self.title)?;

        // Mode colours: named modes, then unnamed ones that occur.
        let mode_labels: Vec<String> = f.mode_names.iter().map(|n| display_name(n)).collect();
        let mode_colours = assign_colours(&f.mode_names);
        let ego_ok = |p: &&(f64, f64, usize)| usable(p.0) && usable(p.1);
        let has_unnamed = f
            .ego
            .iter()
            .filter(ego_ok)
            .any(|p| p.2 >= f.mode_names.len() || p.2 == NO_MODE);
        let colour_of = |mode: usize| mode_colours.get(mode).copied().unwrap_or(EGO_UNNAMED);

        let mut items: Vec<LegendItem> = Vec::new();
        for (label, colour) in mode_labels.iter().zip(&mode_colours) {
            items.push(LegendItem::new(
                format!("ego car ({label} mode)"),
                *colour,
                Swatch::Dot,
            ));
        }
        if has_unnamed {
            items.push(LegendItem::new("ego car", EGO_UNNAMED, Swatch::Dot));
        }
        let n_ados = f.ados.iter().filter(|a| !a.is_empty()).count();
        let mut ado_no = 0;
        for a in &f.ados {
            if a.is_empty() {
                continue;
            }
            let label = if n_ados == 1 {
                "ado car".to_string()
            } else {
                format!("ado car {}", ado_no + 1)
            };
            items.push(LegendItem::new(label, ADO[ado_no % ADO.len()], Swatch::Dot));
            ado_no += 1;
        }
        if f.obstacles.iter().any(rect_ok) {
            items.push(LegendItem::new("building", BUILDING, Swatch::Block));
        }
        let body = legend_strip(&body, &items)?;

        // Ranges: requested or fitted, then widened to an equal aspect ratio.
        let obstacle_pts: Vec<(f64, f64)> = f
            .obstacles
            .iter()
            .filter(|r| rect_ok(r))
            .flat_map(corners)
            .collect();
        let all_x = f
            .ego
            .iter()
            .map(|p| p.0)
            .chain(f.ados.iter().flatten().map(|p| p.0))
            .chain(obstacle_pts.iter().map(|p| p.0));
        let all_y = f
            .ego
            .iter()
            .map(|p| p.1)
            .chain(f.ados.iter().flatten().map(|p| p.1))
            .chain(obstacle_pts.iter().map(|p| p.1));
        let x = axis_range(f.x_range, all_x.collect::<Vec<_>>());
        let y = axis_range(f.y_range, all_y.collect::<Vec<_>>());
        let (w, h) = body.dim_in_pixel();
        let px_w = f64::from(w as i32 - 2 * MARGIN - Y_LABEL_AREA);
        let px_h = f64::from(h as i32 - 2 * MARGIN - X_LABEL_AREA);
        let (x, y) = equal_aspect(x, y, px_w, px_h);

        let mut chart = ChartBuilder::on(&body)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
        let x_fmt = tick_formatter(x, 8);
        let y_fmt = tick_formatter(y, 6);
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(GRID)
            .x_labels(10)
            .y_labels(7)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(text(TICK_SIZE, BLACK))
            .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
            .draw()?;

        for r in f.obstacles.iter().filter(|r| rect_ok(r)) {
            let poly = clip_polygon(&corners(r), x, y);
            if poly.len() >= 3 {
                let mut outline = poly.clone();
                outline.push(poly[0]);
                chart.draw_series(std::iter::once(Polygon::new(poly, BUILDING.filled())))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    outline,
                    BUILDING_EDGE.stroke_width(1),
                )))?;
            }
        }
        let inside = |px: f64, py: f64| {
            usable(px) && usable(py) && px >= x.0 && px <= x.1 && py >= y.0 && py <= y.1
        };
        let mut ado_no = 0;
        for a in &f.ados {
            if a.is_empty() {
                continue;
            }
            let colour = ADO[ado_no % ADO.len()];
            ado_no += 1;
            chart.draw_series(
                a.iter()
                    .filter(|p| inside(p.0, p.1))
                    .map(|p| Circle::new(*p, 3, colour.mix(0.85).filled())),
            )?;
        }
        chart.draw_series(
            f.ego
                .iter()
                .filter(|p| inside(p.0, p.1))
                .map(|p| Circle::new((p.0, p.1), 3, colour_of(p.2).filled())),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    fn scene() -> TrajectoryScene {
        TrajectoryScene {
            obstacles: vec![Rect {
                centre: (-20.0, 20.0),
                size: (30.0, 30.0),
                heading: 0.3,
            }],
            ego: (0..40)
                .map(|i| (0.0, i as f64 * 2.0, usize::from(i > 20)))
                .collect(),
            ados: vec![(0..40).map(|i| (-60.0 + i as f64 * 3.0, 40.0)).collect()],
            mode_names: vec!["aggressive".into(), "timid".into()],
            x_range: (-60.0, 60.0),
            y_range: (0.0, 80.0),
        }
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("traj");
        trajectory("Cross Traffic", &scene(), &dir.0.join("traj")).expect("draw");
        assert_figure_files(&dir.0, "traj");
    }

    #[test]
    fn equal_aspect_gives_one_scale() {
        let (x, y) = equal_aspect((0.0, 100.0), (0.0, 10.0), 600.0, 300.0);
        let sx = 600.0 / (x.1 - x.0);
        let sy = 300.0 / (y.1 - y.0);
        assert!((sx - sy).abs() < 1e-9, "{sx} vs {sy}");
        assert!(x.0 <= 0.0 && x.1 >= 100.0 && y.0 <= 0.0 && y.1 >= 10.0);
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("traj-odd");
        let empty = TrajectoryScene {
            obstacles: vec![],
            ego: vec![],
            ados: vec![],
            mode_names: vec![],
            x_range: (f64::NAN, f64::NAN),
            y_range: (1.0, 1.0),
        };
        trajectory("empty", &empty, &dir.0.join("empty")).expect("empty");
        assert_figure_files(&dir.0, "empty");
        let mut odd = scene();
        odd.x_range = (0.0, 0.0);
        odd.ego.push((f64::NAN, 1.0, 0));
        odd.ego.push((1.0, 1.0, NO_MODE));
        odd.ego.push((2.0, 2.0, 7));
        odd.ados.push(vec![]);
        odd.ados.push(vec![(f64::INFINITY, 0.0), (5.0, 5.0)]);
        odd.obstacles.push(Rect {
            centre: (f64::NAN, 0.0),
            size: (1.0, 1.0),
            heading: 0.0,
        });
        odd.obstacles.push(Rect {
            centre: (1e6, 0.0),
            size: (1.0, 1.0),
            heading: f64::INFINITY,
        });
        trajectory("odd", &odd, &dir.0.join("odd")).expect("odd");
        assert_figure_files(&dir.0, "odd");
        let mut one = empty.clone();
        one.ego.push((3.0, 4.0, 0));
        trajectory("one", &one, &dir.0.join("one")).expect("one");
        assert_figure_files(&dir.0, "one");
    }
}
