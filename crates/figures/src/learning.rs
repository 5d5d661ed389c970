//! PPO learning curves: raw episodic returns with a smoothed line over them.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::data::LearningSeries;
use crate::layout::{
    bounds, centre_note, fmt_count, legend_strip, noted, padded, text, tick_formatter, titled,
    usable, LegendItem, Swatch, AXIS_DESC_SIZE, GRID, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name};

/// Fraction of a series' points in the smoothing window.
const WINDOW_FRACTION: f64 = 0.05;

/// Draw PPO learning curves to `<stem>.png` and `<stem>.svg`: for each series its raw
/// `(global step, episodic return)` points as a faint line and, over them, a bold centred moving
/// average (window: 5 % of the series' points, at least 1, odd). Points are sorted by step;
/// non-finite pairs are skipped. x: environment steps (labelled `250k`, `1.5M`), y: episodic
/// return (reward units). Series labels that are method names (`hreil`, …) get that method's
/// colour. Canvas 800 × 500 pixels.
pub fn learning_curve(
    title: &str,
    curves: &[LearningSeries],
    stem: &Path,
) -> Result<(), FigureError> {
    save(&LearningFigure { title, curves }, stem)
}

struct LearningFigure<'a> {
    title: &'a str,
    curves: &'a [LearningSeries],
}

/// Usable points sorted by step.
fn clean(series: &LearningSeries) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = series
        .points
        .iter()
        .copied()
        .filter(|(s, r)| usable(*s) && usable(*r))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

/// Odd moving-average window for `n` points.
fn window(n: usize) -> usize {
    let w = ((n as f64 * WINDOW_FRACTION).round() as usize).max(1);
    w | 1
}

/// Centred moving average of the returns (shrinking at the ends), at the same steps.
pub(crate) fn smooth(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = pts.len();
    let half = window(n) / 2;
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for (_, r) in pts {
        let last = prefix.last().copied().unwrap_or(0.0);
        prefix.push(last + r);
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(n);
            (pts[i].0, (prefix[hi] - prefix[lo]) / (hi - lo) as f64)
        })
        .collect()
}

impl Figure for LearningFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (800, 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let body = titled(root, self.title)?;
        let body = noted(
            &body,
            "faint: individual episodes; bold: centred moving average over 5 % of the episodes",
        )?;
        let labels: Vec<&str> = self.curves.iter().map(|c| c.label.as_str()).collect();
        let colours = assign_colours(&labels);
        let cleaned: Vec<Vec<(f64, f64)>> = self.curves.iter().map(clean).collect();
        let items: Vec<LegendItem> = self
            .curves
            .iter()
            .zip(&colours)
            .map(|(c, col)| LegendItem::new(display_name(&c.label), *col, Swatch::Line))
            .collect();
        let body = legend_strip(&body, &items)?;
        if cleaned.iter().all(Vec::is_empty) {
            return centre_note(&body, "no data");
        }
        let (s_lo, s_hi) = bounds(cleaned.iter().flatten().map(|p| p.0)).unwrap_or((0.0, 1.0));
        // From 0 (or the first negative step) to a little past the last step, so that a
        // marker at the last step is not cut by the border.
        let x = padded((s_lo.min(0.0), s_hi), 0.015);
        let x = if s_lo >= 0.0 { (0.0, x.1) } else { x };
        let y = padded(
            bounds(cleaned.iter().flatten().map(|p| p.1)).unwrap_or((0.0, 1.0)),
            0.05,
        );
        let mut chart = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(24)
            .x_label_area_size(46)
            .y_label_area_size(66)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
        let x_fmt = |v: &f64| fmt_count(*v);
        let y_fmt = tick_formatter(y, 6);
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(GRID)
            .x_labels(8)
            .y_labels(7)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc("environment steps")
            .y_desc("episodic return")
            .label_style(text(TICK_SIZE, BLACK))
            .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
            .draw()?;
        // All raw lines first, so that no series' smoothed line is hidden by another's noise.
        for (pts, c) in cleaned.iter().zip(&colours) {
            match pts.len() {
                0 => {}
                1 => {
                    chart.draw_series(std::iter::once(Circle::new(pts[0], 4, c.filled())))?;
                }
                _ => {
                    chart.draw_series(std::iter::once(PathElement::new(
                        pts.clone(),
                        c.mix(0.35).stroke_width(1),
                    )))?;
                }
            }
        }
        for (pts, c) in cleaned.iter().zip(&colours) {
            if pts.len() >= 2 {
                chart.draw_series(std::iter::once(PathElement::new(
                    smooth(pts),
                    c.stroke_width(3),
                )))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    #[test]
    fn smoothing_averages_a_centred_window() {
        let pts: Vec<(f64, f64)> = (0..100).map(|i| (i as f64, (i % 2) as f64)).collect();
        let s = smooth(&pts);
        assert_eq!(s.len(), 100);
        assert_eq!(window(100), 5);
        assert!((s[50].1 - 0.4).abs() < 1e-12 || (s[50].1 - 0.6).abs() < 1e-12);
        assert_eq!(smooth(&[(1.0, 2.0)]), vec![(1.0, 2.0)]);
        assert!(smooth(&[]).is_empty());
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("learn");
        let curves = vec![LearningSeries {
            label: "hreil".into(),
            points: (0..300)
                .map(|i| (i as f64 * 1000.0, (i as f64 / 30.0).tanh() * 10.0))
                .collect(),
        }];
        learning_curve("PPO", &curves, &dir.0.join("learn")).expect("draw");
        assert_figure_files(&dir.0, "learn");
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("learn-odd");
        learning_curve("empty", &[], &dir.0.join("empty")).expect("empty");
        assert_figure_files(&dir.0, "empty");
        let curves = vec![
            LearningSeries {
                label: "nan".into(),
                points: vec![(f64::NAN, 1.0), (1.0, f64::INFINITY)],
            },
            LearningSeries {
                label: "one".into(),
                points: vec![(5.0, -3.0)],
            },
            LearningSeries {
                label: "unsorted".into(),
                points: vec![(3.0, 1.0), (1.0, 1.0), (2.0, 1.0)],
            },
        ];
        learning_curve("odd", &curves, &dir.0.join("odd")).expect("odd");
        assert_figure_files(&dir.0, "odd");
    }
}
