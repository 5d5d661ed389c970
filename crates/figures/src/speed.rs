//! Velocity vs position of the ego car, coloured by the selected mode.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::data::{ProfilePoint, SpeedRun, NO_MODE};
use crate::layout::{
    anchored, bounds, centre_note, legend_strip, padded, text, tick_formatter, titled, usable,
    LegendItem, Swatch, AXIS_DESC_SIZE, CAPTION_SIZE, GRID, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name};

/// Panels per row.
const MAX_COLS: usize = 4;

/// Draw the ego car's speed against its position along the road to `<stem>.png` and
/// `<stem>.svg` (the paper's Halting Car / Wrong Direction figure): one panel per method (in
/// order of first appearance, at most four per row, shared axes), every run of that method
/// overlaid semi-transparently as a line whose segments take the colour of the mode selected
/// at their start, and a black cross at the last point of each run that ended in a collision.
///
/// `mode_names[k]` names mode `k` (`aggressive` is red and `timid` green, as in the paper);
/// points whose mode is [`NO_MODE`] are drawn in the method's colour (e.g. plain IL), and a
/// mode index without a name in the palette colour of `mode k`. Points with a non-finite
/// position or speed are skipped (the line breaks there). x: position (m), y: speed (m/s).
/// The canvas is 800 × 500 pixels for one or two methods and 400 pixels per panel for three
/// or four (1600 × 500 for the paper's four); more methods wrap to further rows of 380 pixels.
pub fn speed_profile(
    title: &str,
    runs: &[SpeedRun],
    mode_names: &[String],
    stem: &Path,
) -> Result<(), FigureError> {
    save(&SpeedFigure::new(title, runs, mode_names), stem)
}

struct SpeedFigure<'a> {
    title: &'a str,
    runs: &'a [SpeedRun],
    /// Distinct methods in order of first appearance.
    methods: Vec<&'a str>,
    method_colours: Vec<RGBColor>,
    /// Legend label and colour per mode slot: the named modes first, then `extra`.
    modes: Vec<(String, RGBColor)>,
    /// Number of named modes.
    named: usize,
    /// Unnamed mode indices that occur in the data, sorted.
    extra: Vec<usize>,
}

impl<'a> SpeedFigure<'a> {
    fn new(title: &'a str, runs: &'a [SpeedRun], mode_names: &'a [String]) -> Self {
        let mut methods: Vec<&str> = Vec::new();
        for r in runs {
            if !methods.contains(&r.method.as_str()) {
                methods.push(&r.method);
            }
        }
        let named = mode_names.len();
        let mut extra: Vec<usize> = runs
            .iter()
            .flat_map(|r| r.points.iter().map(|p| p.mode))
            .filter(|m| *m != NO_MODE && *m >= named)
            .collect();
        extra.sort_unstable();
        extra.dedup();
        let mut keys: Vec<String> = mode_names.to_vec();
        let mut labels: Vec<String> = mode_names.iter().map(|n| display_name(n)).collect();
        for m in &extra {
            keys.push(format!("mode {m}"));
            labels.push(format!("mode {m}"));
        }
        // Modes and methods share one colour assignment, so that `timid` is green in both
        // roles while different names never share a colour within the figure.
        let all: Vec<&str> = keys
            .iter()
            .map(String::as_str)
            .chain(methods.iter().copied())
            .collect();
        let colours = assign_colours(&all);
        let (mode_colours, method_colours) = colours.split_at(keys.len());
        SpeedFigure {
            title,
            runs,
            methods,
            method_colours: method_colours.to_vec(),
            modes: labels
                .into_iter()
                .zip(mode_colours.iter().copied())
                .collect(),
            named,
            extra,
        }
    }

    /// Colour of a point driven by `mode` in a run of the method coloured `method_colour`.
    fn colour_of(&self, mode: usize, method_colour: RGBColor) -> Option<RGBColor> {
        if mode == NO_MODE {
            return Some(method_colour);
        }
        let slot = if mode < self.named {
            Some(mode)
        } else {
            self.extra.binary_search(&mode).ok().map(|i| self.named + i)
        };
        slot.and_then(|s| self.modes.get(s)).map(|(_, c)| *c)
    }
}

impl Figure for SpeedFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.methods.len().max(1);
        let cols = n.min(MAX_COLS);
        let rows = n.div_ceil(MAX_COLS);
        let w = 800u32.max(cols as u32 * 400);
        let h = if rows == 1 {
            500
        } else {
            130 + rows as u32 * 380
        };
        (w, h)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = titled(root, self.title)?;
        // Legend: modes that occur (or are named), method colours for mode-less points, cross.
        let mut items: Vec<LegendItem> = self
            .modes
            .iter()
            .map(|(l, c)| LegendItem::new(format!("{l} mode"), *c, Swatch::Line))
            .collect();
        for (m, c) in self.methods.iter().zip(&self.method_colours) {
            let modeless = self
                .runs
                .iter()
                .filter(|r| r.method == *m)
                .any(|r| r.points.iter().any(|p| p.mode == NO_MODE));
            if modeless {
                items.push(LegendItem::new(
                    format!("{} (no mode)", display_name(m)),
                    *c,
                    Swatch::Line,
                ));
            }
        }
        if self.runs.iter().any(|r| r.collision) {
            items.push(LegendItem::new("collision", BLACK, Swatch::Cross));
        }
        let body = legend_strip(&body, &items)?;

        if self.methods.is_empty() {
            return centre_note(&body, "no data");
        }
        let points = || {
            self.runs
                .iter()
                .flat_map(|r| r.points.iter())
                .filter(|p| usable(p.position) && usable(p.speed))
        };
        let x_range = padded(
            bounds(points().map(|p| p.position)).unwrap_or((0.0, 1.0)),
            0.02,
        );
        let (s_lo, s_hi) = bounds(points().map(|p| p.speed)).unwrap_or((0.0, 1.0));
        let y_range = padded((s_lo.min(0.0), s_hi.max(0.0)), 0.05);
        let y_range = (if s_lo >= 0.0 { 0.0 } else { y_range.0 }, y_range.1);

        let n = self.methods.len();
        let cols = n.min(MAX_COLS);
        let rows = n.div_ceil(MAX_COLS);
        let panels = body.split_evenly((rows, cols));
        for ((method, colour), area) in self
            .methods
            .iter()
            .zip(&self.method_colours)
            .zip(panels.iter())
        {
            let runs: Vec<&SpeedRun> = self.runs.iter().filter(|r| r.method == *method).collect();
            let collisions = runs.iter().filter(|r| r.collision).count();
            let caption = format!(
                "{} ({} run{}, {} collision{})",
                display_name(method),
                runs.len(),
                if runs.len() == 1 { "" } else { "s" },
                collisions,
                if collisions == 1 { "" } else { "s" }
            );
            let (w, _) = area.dim_in_pixel();
            let cap = anchored(CAPTION_SIZE, BLACK, HPos::Center, VPos::Center);
            area.draw_text(&caption, &cap, (w as i32 / 2, 12))?;
            let area = area.split_vertically(26).1;

            let mut chart = ChartBuilder::on(&area)
                .margin_left(6)
                .margin_right(16)
                .margin_top(4)
                .margin_bottom(6)
                .x_label_area_size(44)
                .y_label_area_size(58)
                .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
            let x_fmt = tick_formatter(x_range, 6);
            let y_fmt = tick_formatter(y_range, 6);
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(GRID)
                .x_labels(6)
                .y_labels(6)
                .x_label_formatter(&x_fmt)
                .y_label_formatter(&y_fmt)
                .x_desc("position along the road (m)")
                .y_desc("speed (m/s)")
                .label_style(text(TICK_SIZE, BLACK))
                .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
                .draw()?;

            // Many overlaid runs: fainter lines so that density shows.
            let alpha = (1.6 / (runs.len().max(1) as f64).sqrt()).clamp(0.18, 0.9);
            for run in &runs {
                let pts = &run.points;
                let ok = |p: &ProfilePoint| usable(p.position) && usable(p.speed);
                let colour_of = |mode: usize| self.colour_of(mode, *colour);
                // Consecutive segments of one colour are joined into one path.
                let mut path: Vec<(f64, f64)> = Vec::new();
                let mut path_colour: Option<RGBColor> = None;
                let mut flush = |path: &mut Vec<(f64, f64)>, c: Option<RGBColor>| -> DrawResult {
                    if let (Some(c), true) = (c, path.len() >= 2) {
                        chart.draw_series(std::iter::once(PathElement::new(
                            std::mem::take(path),
                            c.mix(alpha).stroke_width(2),
                        )))?;
                    }
                    path.clear();
                    Ok(())
                };
                for pt in pts {
                    if !ok(pt) {
                        flush(&mut path, path_colour)?;
                        continue;
                    }
                    let p = (pt.position, pt.speed);
                    let c = colour_of(pt.mode);
                    if c != path_colour && !path.is_empty() {
                        // The segment into this point keeps the previous mode's colour.
                        path.push(p);
                        flush(&mut path, path_colour)?;
                    }
                    path_colour = c;
                    path.push(p);
                }
                flush(&mut path, path_colour)?;
                // A run of a single drawable point shows as a dot.
                let drawable: Vec<&ProfilePoint> = pts.iter().filter(|p| ok(p)).collect();
                if let [p] = drawable.as_slice() {
                    if let Some(c) = colour_of(p.mode) {
                        chart.draw_series(std::iter::once(Circle::new(
                            (p.position, p.speed),
                            3,
                            c.mix(alpha.max(0.6)).filled(),
                        )))?;
                    }
                }
            }
            // Crosses on top of all lines.
            for run in runs.iter().filter(|r| r.collision) {
                if let Some(p) = run
                    .points
                    .iter()
                    .rev()
                    .find(|p| usable(p.position) && usable(p.speed))
                {
                    chart.draw_series(std::iter::once(Cross::new(
                        (p.position, p.speed),
                        6,
                        BLACK.stroke_width(2),
                    )))?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    fn run(method: &str, n: usize, collision: bool) -> SpeedRun {
        SpeedRun {
            method: method.into(),
            points: (0..n)
                .map(|i| ProfilePoint {
                    position: i as f64,
                    speed: 5.0 + (i as f64 * 0.3).sin(),
                    mode: usize::from(i > n / 2),
                })
                .collect(),
            collision,
        }
    }

    fn modes() -> Vec<String> {
        vec!["aggressive".into(), "timid".into()]
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("speed");
        let runs = vec![run("timid", 50, false), run("hreil", 40, true)];
        speed_profile("Halting Car", &runs, &modes(), &dir.0.join("speed")).expect("draw");
        assert_figure_files(&dir.0, "speed");
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("speed-odd");
        speed_profile("empty", &[], &[], &dir.0.join("empty")).expect("empty");
        assert_figure_files(&dir.0, "empty");
        let mut weird = run("il", 10, true);
        weird.points[3].speed = f64::NAN;
        weird.points[4].position = f64::INFINITY;
        weird.points[5].mode = NO_MODE;
        weird.points[6].mode = 1_000_000;
        let runs = vec![
            weird,
            run("single", 1, true),
            run("none", 0, true),
            SpeedRun {
                method: "nan".into(),
                points: vec![ProfilePoint {
                    position: f64::NAN,
                    speed: f64::NAN,
                    mode: 0,
                }],
                collision: true,
            },
            run("a", 3, false),
            run("b", 3, false),
        ];
        speed_profile("odd", &runs, &modes(), &dir.0.join("odd")).expect("odd");
        assert_figure_files(&dir.0, "odd");
    }
}
