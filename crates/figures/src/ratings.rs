//! The user study's figure: mean rating per method with 95 % intervals on a Likert scale.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::data::{RatingBar, RatingChart};
use crate::layout::{
    anchored, centre_note, fmt_fixed, noted, text, titled, usable, Slots, AXIS_DESC_SIZE, GRID,
    MUTED, TICK_SIZE,
};
use crate::output::{save, DrawResult, Figure, FigureError};
use crate::style::{assign_colours, display_name};

/// Draw the user study's figure to `<stem>.png` and `<stem>.svg`: one bar per method (in the
/// given order) rising from the scale's lowest rating to its mean, a 95 % interval whisker,
/// the mean and `n` as labels, and each bar's annotation (e.g. "** p = 0.0012" for the test
/// against H-ReIL) above it. The y axis spans the whole scale (1–7 in the paper). A NaN mean
/// draws no bar and says "n/a"; an interval of `None` draws no whisker.
///
/// The canvas is 800 × 500 pixels, wider when there are more than about eight methods.
pub fn rating_bars(
    chart: &RatingChart,
    bars: &[RatingBar],
    stem: &Path,
) -> Result<(), FigureError> {
    save(&Ratings { chart, bars }, stem)
}

struct Ratings<'a> {
    chart: &'a RatingChart,
    bars: &'a [RatingBar],
}

impl Figure for Ratings<'_> {
    fn size(&self) -> (u32, u32) {
        (800u32.max(self.bars.len() as u32 * 90 + 120), 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let mut body = titled(root, &self.chart.title)?;
        if let Some(note) = &self.chart.note {
            body = noted(&body, note)?;
        }
        let n = self.bars.len();
        if n == 0 {
            return centre_note(&body, "no data");
        }
        let (lo, hi) = self.chart.scale;
        let (lo, hi) = if usable(lo) && usable(hi) && lo < hi {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        // Head room above the scale's top for the value label and the annotation.
        let top = hi + (hi - lo) * 0.16;
        let names: Vec<&str> = self.bars.iter().map(|b| b.name.as_str()).collect();
        let colours = assign_colours(&names);
        let labels: Vec<String> = names.iter().map(|n| display_name(n)).collect();
        let mut chart = ChartBuilder::on(&body)
            .margin_left(8)
            .margin_right(16)
            .margin_top(6)
            .margin_bottom(6)
            .x_label_area_size(34)
            .y_label_area_size(64)
            .build_cartesian_2d(Slots(n), lo..top)?;
        let name_of = |x: &f64| {
            let i = x.round();
            if i >= 0.0 && (i as usize) < n {
                labels[i as usize].clone()
            } else {
                String::new()
            }
        };
        // Whole ratings only, and none above the scale (the head room has no ticks).
        let y_fmt = |v: &f64| {
            if (v - v.round()).abs() < 1e-9 && *v <= hi + 1e-9 {
                fmt_fixed(*v, 0)
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(GRID)
            .x_label_formatter(&name_of)
            .y_label_formatter(&y_fmt)
            .y_labels(((hi - lo).round() as usize + 2).min(12))
            .y_desc(self.chart.y_desc.as_str())
            .label_style(text(TICK_SIZE, BLACK))
            .axis_desc_style(text(AXIS_DESC_SIZE, BLACK))
            .draw()?;

        let value_style = anchored(TICK_SIZE, BLACK, HPos::Center, VPos::Bottom);
        let note_style = anchored(TICK_SIZE, BLACK, HPos::Center, VPos::Bottom);
        let n_style = anchored(TICK_SIZE - 1.0, WHITE, HPos::Center, VPos::Bottom);
        let na_style = anchored(TICK_SIZE, MUTED, HPos::Center, VPos::Bottom);
        for (i, (bar, &colour)) in self.bars.iter().zip(&colours).enumerate() {
            let x = i as f64;
            let mean = bar.mean;
            let mut label_at = lo;
            if usable(mean) {
                let v = mean.clamp(lo, hi);
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.32, lo), (x + 0.32, v)],
                    colour.filled(),
                )))?;
                label_at = v;
                if let Some((a, b)) = bar.ci95.filter(|(a, b)| usable(*a) && usable(*b)) {
                    let (a, b) = (a.clamp(lo, top), b.clamp(lo, top));
                    let cap = 0.09;
                    chart.draw_series(
                        [
                            vec![(x, a), (x, b)],
                            vec![(x - cap, a), (x + cap, a)],
                            vec![(x - cap, b), (x + cap, b)],
                        ]
                        .into_iter()
                        .map(|p| PathElement::new(p, BLACK.stroke_width(2))),
                    )?;
                    label_at = label_at.max(b);
                }
                chart.draw_series(std::iter::once(
                    EmptyElement::at((x, label_at))
                        + Text::new(fmt_fixed(mean, 2), (0, -4), value_style.clone()),
                ))?;
                if v - lo > (hi - lo) * 0.08 {
                    chart.draw_series(std::iter::once(
                        EmptyElement::at((x, lo))
                            + Text::new(format!("n = {}", bar.n), (0, -4), n_style.clone()),
                    ))?;
                }
            } else {
                chart.draw_series(std::iter::once(
                    EmptyElement::at((x, lo)) + Text::new("n/a", (0, -4), na_style.clone()),
                ))?;
            }
            if let Some(note) = &bar.annotation {
                chart.draw_series(std::iter::once(
                    EmptyElement::at((x, label_at))
                        + Text::new(note.clone(), (0, -22), note_style.clone()),
                ))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tests::{assert_figure_files, TempDir};

    fn bar(name: &str, mean: f64, ci: Option<(f64, f64)>, note: Option<&str>) -> RatingBar {
        RatingBar {
            name: name.into(),
            mean,
            ci95: ci,
            n: 144,
            annotation: note.map(str::to_string),
        }
    }

    fn chart() -> RatingChart {
        RatingChart {
            title: "How good is this driving? (49 participants)".into(),
            y_desc: "rating (mean ± 95 % CI)".into(),
            scale: (1.0, 7.0),
            note: Some("vs H-ReIL: Welch t-test".into()),
        }
    }

    #[test]
    fn writes_both_files() {
        let dir = TempDir::new("ratings");
        let bars = vec![
            bar("hreil", 5.4, Some((5.2, 5.6)), None),
            bar("aggressive", 3.1, Some((2.8, 3.4)), Some("*** p = 1.2e-09")),
            bar("timid", 3.9, Some((3.6, 4.2)), Some("** p = 0.0031")),
            bar("il", 4.8, Some((4.5, 5.1)), Some("n.s. p = 0.0712")),
        ];
        rating_bars(&chart(), &bars, &dir.0.join("ratings")).expect("draw");
        assert_figure_files(&dir.0, "ratings");
    }

    #[test]
    fn odd_data_does_not_fail() {
        let dir = TempDir::new("ratings-odd");
        let bars = vec![
            bar("hreil", f64::NAN, None, None),
            bar("il", 9.0, Some((-3.0, f64::INFINITY)), Some("not testable")),
            bar("x", 1.0, None, None),
        ];
        rating_bars(&chart(), &bars, &dir.0.join("odd")).expect("draw");
        assert_figure_files(&dir.0, "odd");
        let bad_scale = RatingChart {
            scale: (7.0, 1.0),
            note: None,
            ..chart()
        };
        rating_bars(&bad_scale, &[], &dir.0.join("empty")).expect("draw empty");
        assert_figure_files(&dir.0, "empty");
    }
}
