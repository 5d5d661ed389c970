//! Per-scenario bar charts: reward with 95 % CI, collision rate, completion time.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::data::MethodStats;
use crate::layout::{
    anchored, centre_note, fmt_fixed, padded, text, tick_formatter, titled, usable, Slots,
    AXIS_DESC_SIZE, CAPTION_SIZE, GRID, MUTED, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name, title_case};

/// Draw the paper's per-scenario bar charts to `<stem>.png` and `<stem>.svg`: three panels side
/// by side — average episode reward with 95 % confidence-interval error bars, collision rate
/// (%, difficult-setting episodes) and mean completion time (s, completed episodes) — one bar
/// per method in the given order, each labelled with its value. A NaN metric draws no bar and
/// says "n/a"; no methods at all gives empty panels saying "no data".
///
/// `scenario` is the figure's title (`cross-traffic` is shown as `Cross Traffic`). The canvas
/// is 1200 × 400 pixels, wider when there are more than about six methods.
pub fn method_bars(
    scenario: &str,
    methods: &[MethodStats],
    stem: &Path,
) -> Result<(), FigureError> {
    save(&Bars { scenario, methods }, stem)
}

struct Bars<'a> {
    scenario: &'a str,
    methods: &'a [MethodStats],
}

/// One panel's numbers, already in display units.
struct Panel {
    caption: &'static str,
    y_desc: &'static str,
    values: Vec<f64>,
    errors: Vec<f64>,
    unit: &'static str,
    decimals: usize,
    /// Lower bound forced to zero (rates and times cannot be negative).
    from_zero: bool,
    /// Second line under each method name.
    notes: Option<Vec<String>>,
}

impl Figure for Bars<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.methods.len() as u32;
        (1200u32.max(3 * (n * 62 + 90)), 400)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let episodes: Vec<usize> = self.methods.iter().map(|m| m.metrics.episodes).collect();
        let ep_note = match (episodes.iter().min(), episodes.iter().max()) {
            (Some(a), Some(b)) if a == b => format!(" ({a} episodes per method)"),
            (Some(a), Some(b)) => format!(" ({a}–{b} episodes per method)"),
            _ => String::new(),
        };
        let body = titled(root, &format!("{}{ep_note}", title_case(self.scenario)))?;
        let names: Vec<&str> = self.methods.iter().map(|m| m.name.as_str()).collect();
        let colours = assign_colours(&names);
        let labels: Vec<String> = names.iter().map(|n| display_name(n)).collect();
        let nan = vec![f64::NAN; self.methods.len()];
        let panels = [
            Panel {
                caption: "Average episode reward",
                y_desc: "reward (mean ± 95 % CI)",
                values: self.methods.iter().map(|m| m.metrics.reward_mean).collect(),
                errors: self.methods.iter().map(|m| m.metrics.reward_ci95).collect(),
                unit: "",
                decimals: 1,
                from_zero: false,
                notes: None,
            },
            Panel {
                caption: "Collision rate (difficult episodes)",
                y_desc: "collision rate (%)",
                values: self
                    .methods
                    .iter()
                    .map(|m| m.metrics.collision_rate * 100.0)
                    .collect(),
                errors: nan.clone(),
                unit: " %",
                decimals: 0,
                from_zero: true,
                notes: None,
            },
            Panel {
                caption: "Completion time (completed episodes)",
                y_desc: "completion time (s)",
                values: self
                    .methods
                    .iter()
                    .map(|m| m.metrics.completion_time_mean)
                    .collect(),
                errors: nan,
                unit: " s",
                decimals: 1,
                from_zero: true,
                notes: Some(
                    self.methods
                        .iter()
                        .map(|m| {
                            if usable(m.metrics.success_rate) {
                                format!("{} %", fmt_fixed(m.metrics.success_rate * 100.0, 0))
                            } else {
                                "n/a".to_string()
                            }
                        })
                        .collect(),
                ),
            },
        ];
        for (area, panel) in body.split_evenly((1, 3)).iter().zip(panels.iter()) {
            draw_panel(root, area, panel, &labels, &colours)?;
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    labels: &[String],
    colours: &[RGBColor],
) -> DrawResult {
    let (w, _) = area.dim_in_pixel();
    let cap = anchored(CAPTION_SIZE, BLACK, HPos::Center, VPos::Center);
    area.draw_text(panel.caption, &cap, (w as i32 / 2, 12))?;
    let area = area.split_vertically(28).1;
    let n = labels.len();
    if n == 0 {
        return centre_note(&area, "no data");
    }

    // Value range: bars start at zero; error bars and value labels need head room.
    let mut lo = 0.0f64;
    let mut hi = 0.0f64;
    for (v, e) in panel.values.iter().zip(&panel.errors) {
        if !usable(*v) {
            continue;
        }
        let e = if usable(*e) { e.abs() } else { 0.0 };
        lo = lo.min(v - e);
        hi = hi.max(v + e);
    }
    if panel.from_zero {
        lo = 0.0;
    }
    let (mut y0, y1) = padded((lo, hi), 0.14);
    if panel.from_zero || lo >= 0.0 {
        y0 = 0.0;
    }
    let y1 = if hi <= 0.0 && lo >= 0.0 {
        // Everything zero or missing: a plain 0..1 scale (times 10 for percentages).
        if panel.unit == " %" {
            10.0
        } else {
            1.0
        }
    } else {
        y1
    };
    let note_h = if panel.notes.is_some() { 18 } else { 0 };
    let mut chart = ChartBuilder::on(&area)
        .margin_left(6)
        .margin_right(14)
        .margin_top(6)
        .margin_bottom(4 + note_h)
        .x_label_area_size(30)
        .y_label_area_size(66)
        .build_cartesian_2d(Slots(n), y0..y1)?;
    let name_of = |x: &f64| {
        let i = x.round();
        if i >= 0.0 && (i as usize) < n {
            labels[i as usize].clone()
        } else {
            String::new()
        }
    };
    let y_fmt = tick_formatter((y0, y1), 6);
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID)
        .x_label_formatter(&name_of)
        .y_label_formatter(&y_fmt)
        .y_labels(6)
        .y_desc(panel.y_desc)
        .label_style(text(TICK_SIZE, BLACK))
        .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
        .draw()?;

    if y0 < 0.0 {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(-0.5, 0.0), (n as f64 - 0.5, 0.0)],
            BLACK.stroke_width(1),
        )))?;
    }
    let value_style = anchored(TICK_SIZE, BLACK, HPos::Center, VPos::Bottom);
    let below_style = anchored(TICK_SIZE, BLACK, HPos::Center, VPos::Top);
    let na_style = anchored(TICK_SIZE, MUTED, HPos::Center, VPos::Bottom);
    for (i, ((&v, &e), &colour)) in panel
        .values
        .iter()
        .zip(&panel.errors)
        .zip(colours)
        .enumerate()
    {
        let x = i as f64;
        if !usable(v) {
            chart.draw_series(std::iter::once(
                EmptyElement::at((x, 0.0)) + Text::new("n/a", (0, -4), na_style.clone()),
            ))?;
            continue;
        }
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - 0.34, 0.0), (x + 0.34, v)],
            colour.filled(),
        )))?;
        let e = if usable(e) { e.abs() } else { 0.0 };
        if e > 0.0 {
            // A plain whisker with caps (plotters' ErrorBar also circles the mean).
            let cap = 0.09;
            chart.draw_series(
                [
                    vec![(x, v - e), (x, v + e)],
                    vec![(x - cap, v - e), (x + cap, v - e)],
                    vec![(x - cap, v + e), (x + cap, v + e)],
                ]
                .into_iter()
                .map(|p| PathElement::new(p, BLACK.stroke_width(2))),
            )?;
        }
        let label = format!("{}{}", fmt_fixed(v, panel.decimals), panel.unit);
        if v >= 0.0 {
            chart.draw_series(std::iter::once(
                EmptyElement::at((x, v + e)) + Text::new(label, (0, -4), value_style.clone()),
            ))?;
        } else {
            chart.draw_series(std::iter::once(
                EmptyElement::at((x, v - e)) + Text::new(label, (0, 4), below_style.clone()),
            ))?;
        }
    }

    if let Some(notes) = &panel.notes {
        let style = anchored(TICK_SIZE - 1.0, MUTED, HPos::Center, VPos::Top);
        let (_, bottom) = area.get_pixel_range();
        let y = bottom.end - note_h - 2;
        for (i, note) in notes.iter().enumerate() {
            let (px, _) = chart.backend_coord(&(i as f64, y0));
            root.draw_text(note, &style, (px, y))?;
        }
        // Row label, right-aligned in the y label area.
        let (left, _) = chart.backend_coord(&(-0.5, y0));
        let label = anchored(TICK_SIZE - 1.0, MUTED, HPos::Right, VPos::Top);
        root.draw_text("success:", &label, (left - 8, y))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    fn stats(name: &str, reward: f64, ci: f64, coll: f64, time: f64) -> MethodStats {
        MethodStats::drawn(name, (reward, ci), coll, time, 1.0 - coll, 100)
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("bars");
        let methods = vec![
            stats("hreil", 12.0, 1.5, 0.05, 14.0),
            stats("il", -3.0, 2.0, 0.3, 15.0),
            stats("aggressive", 5.0, 3.0, 0.5, 10.0),
            stats("timid", 2.0, 0.5, 0.0, 22.0),
            stats("random", 1.0, 2.5, 0.25, 13.0),
        ];
        method_bars("cross-traffic", &methods, &dir.0.join("bars")).expect("draw");
        assert_figure_files(&dir.0, "bars");
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("bars-odd");
        let methods = vec![
            stats("hreil", f64::NAN, f64::NAN, f64::NAN, f64::NAN),
            stats("x", f64::INFINITY, -1.0, -0.5, 1e300),
            stats("y", -0.0, 0.0, 0.0, 0.0),
        ];
        method_bars("odd", &methods, &dir.0.join("odd")).expect("draw");
        assert_figure_files(&dir.0, "odd");
        method_bars("", &[], &dir.0.join("empty")).expect("draw empty");
        assert_figure_files(&dir.0, "empty");
        let one = vec![stats("timid", -50.0, 80.0, 1.0, 5.0)];
        method_bars("one", &one, &dir.0.join("one")).expect("draw one");
        assert_figure_files(&dir.0, "one");
    }

    #[test]
    fn bad_stem_is_an_error() {
        let err = method_bars("x", &[], Path::new("")).expect_err("empty stem");
        assert!(matches!(err, FigureError::BadStem(_)), "{err}");
    }
}
