//! Completion rate vs time limit.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::data::CompletionSeries;
use crate::layout::{
    centre_note, fmt_fixed, legend_strip, padded, text, tick_formatter, titled, usable, LegendItem,
    Swatch, AXIS_DESC_SIZE, GRID, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name};

/// Draw the completion rate against the time limit to `<stem>.png` and `<stem>.svg` (the
/// paper's Cross Traffic figure over 500 runs): for each method a step curve whose height at
/// time limit *T* (s) is the percentage of that method's runs that reached the destination
/// within *T*; runs that never completed (`None`, non-finite or negative times) count in the
/// denominator only, so a curve levels off below 100 % by its share of failures. The legend
/// (above the plot) gives each method's final completion rate and number of runs. x: time
/// limit (s) from 0 to just past the slowest completion; y: 0–100 %. Canvas 800 × 500 pixels.
pub fn completion_curve(
    title: &str,
    methods: &[CompletionSeries],
    stem: &Path,
) -> Result<(), FigureError> {
    save(&CompletionFigure { title, methods }, stem)
}

struct CompletionFigure<'a> {
    title: &'a str,
    methods: &'a [CompletionSeries],
}

/// Sorted usable completion times of one series.
fn times(series: &CompletionSeries) -> Vec<f64> {
    let mut t: Vec<f64> = series
        .completion_times
        .iter()
        .flatten()
        .copied()
        .filter(|t| usable(*t) && *t >= 0.0)
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

/// The step curve `(time limit, % completed)` from 0 to `x_max` for `runs` runs.
fn step_curve(sorted: &[f64], runs: usize, x_max: f64) -> Vec<(f64, f64)> {
    let pct = |k: usize| 100.0 * k as f64 / runs.max(1) as f64;
    let mut pts = vec![(0.0, 0.0)];
    for (k, t) in sorted.iter().enumerate() {
        pts.push((*t, pct(k)));
        pts.push((*t, pct(k + 1)));
    }
    pts.push((x_max, pct(sorted.len())));
    pts
}

impl Figure for CompletionFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (800, 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = titled(root, self.title)?;
        let names: Vec<&str> = self.methods.iter().map(|m| m.method.as_str()).collect();
        let colours = assign_colours(&names);
        let sorted: Vec<Vec<f64>> = self.methods.iter().map(times).collect();
        let items: Vec<LegendItem> = self
            .methods
            .iter()
            .zip(&sorted)
            .zip(&colours)
            .map(|((m, t), c)| {
                let runs = m.completion_times.len();
                let label = if runs == 0 {
                    format!("{}: no runs", display_name(&m.method))
                } else {
                    format!(
                        "{}: {} % of {runs}",
                        display_name(&m.method),
                        fmt_fixed(100.0 * t.len() as f64 / runs as f64, 1)
                    )
                };
                LegendItem::new(label, *c, Swatch::Line)
            })
            .collect();
        let body = legend_strip(&body, &items)?;
        if self.methods.is_empty() {
            return centre_note(&body, "no data");
        }

        let slowest = sorted
            .iter()
            .filter_map(|t| t.last().copied())
            .fold(0.0f64, f64::max);
        let x_max = if slowest > 0.0 { slowest * 1.05 } else { 1.0 };
        let x = padded((0.0, x_max), 0.0);
        let mut chart = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(20)
            .x_label_area_size(46)
            .y_label_area_size(62)
            .build_cartesian_2d(0.0..x.1, 0.0..101.0)?;
        let x_fmt = tick_formatter(x, 8);
        let y_fmt = |v: &f64| fmt_fixed(*v, 0);
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(GRID)
            .x_labels(10)
            .y_labels(11)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc("time limit (s)")
            .y_desc("runs completed within the limit (%)")
            .label_style(text(TICK_SIZE, BLACK))
            .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
            .draw()?;
        for ((m, t), c) in self.methods.iter().zip(&sorted).zip(&colours) {
            if m.completion_times.is_empty() {
                continue;
            }
            chart.draw_series(std::iter::once(PathElement::new(
                step_curve(t, m.completion_times.len(), x.1),
                c.stroke_width(2),
            )))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    #[test]
    fn step_curve_counts_failures_in_the_denominator() {
        let pts = step_curve(&[1.0, 2.0], 4, 3.0);
        assert_eq!(pts.first(), Some(&(0.0, 0.0)));
        assert_eq!(pts.last(), Some(&(3.0, 50.0)));
        assert!(pts.windows(2).all(|w| w[1].0 >= w[0].0 && w[1].1 >= w[0].1));
        let s = CompletionSeries {
            method: "x".into(),
            completion_times: vec![Some(3.0), None, Some(f64::NAN), Some(-1.0), Some(1.0)],
        };
        assert_eq!(times(&s), vec![1.0, 3.0]);
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("completion");
        let methods = vec![
            CompletionSeries {
                method: "hreil".into(),
                completion_times: (0..500)
                    .map(|i| (i % 10 != 0).then_some(10.0 + (i % 37) as f64 * 0.2))
                    .collect(),
            },
            CompletionSeries {
                method: "timid".into(),
                completion_times: (0..500).map(|i| Some(20.0 + (i % 13) as f64)).collect(),
            },
        ];
        completion_curve("Cross Traffic", &methods, &dir.0.join("c")).expect("draw");
        assert_figure_files(&dir.0, "c");
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("completion-odd");
        completion_curve("empty", &[], &dir.0.join("empty")).expect("empty");
        assert_figure_files(&dir.0, "empty");
        let methods = vec![
            CompletionSeries {
                method: "none".into(),
                completion_times: vec![],
            },
            CompletionSeries {
                method: "never".into(),
                completion_times: vec![None, Some(f64::NAN)],
            },
            CompletionSeries {
                method: "one".into(),
                completion_times: vec![Some(0.0)],
            },
        ];
        completion_curve("odd", &methods, &dir.0.join("odd")).expect("odd");
        assert_figure_files(&dir.0, "odd");
    }
}
