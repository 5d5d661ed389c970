//! Layout helpers shared by the figures: text, titles, legends outside the data, axis ranges,
//! tick labels and polygon clipping.

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::output::DrawResult;
use crate::style::FONT;

/// Title font size, in pixels.
pub(crate) const TITLE_SIZE: f64 = 22.0;
/// Panel caption font size, in pixels.
pub(crate) const CAPTION_SIZE: f64 = 17.0;
/// Axis description font size, in pixels.
pub(crate) const AXIS_DESC_SIZE: f64 = 15.0;
/// Tick label font size, in pixels.
pub(crate) const TICK_SIZE: f64 = 13.0;
/// Legend font size, in pixels.
pub(crate) const LEGEND_SIZE: f64 = 14.0;
/// Dark grey for secondary text ("n/a", "no data").
pub(crate) const MUTED: RGBColor = RGBColor(110, 110, 110);
/// Grid line colour.
pub(crate) const GRID: RGBColor = RGBColor(225, 225, 225);

/// Largest magnitude drawn; larger (or non-finite) values are treated as missing so that axis
/// arithmetic never overflows.
const LIMIT: f64 = 1e12;

/// Whether a value can be drawn (finite and not absurdly large).
pub(crate) fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= LIMIT
}

/// A text style in the bundled font.
pub(crate) fn text(size: f64, colour: RGBColor) -> TextStyle<'static> {
    TextStyle {
        font: (FONT, size).into_font(),
        color: colour.to_backend_color(),
        pos: Pos::default(),
    }
}

/// A categorical x axis of `n` slots centred on 0, 1, …, n − 1 (from −0.5 to n − 0.5), with one
/// tick per slot (labels come from a formatter that maps the slot index to a name).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Slots(pub(crate) usize);

impl Ranged for Slots {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let n = self.0.max(1) as f64;
        let t = (value + 0.5) / n;
        limit.0 + (f64::from(limit.1 - limit.0) * t).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        (0..self.0).map(|i| i as f64).collect()
    }

    fn range(&self) -> std::ops::Range<f64> {
        -0.5..self.0.max(1) as f64 - 0.5
    }
}

/// `text` anchored at `h`/`v`.
pub(crate) fn anchored(size: f64, colour: RGBColor, h: HPos, v: VPos) -> TextStyle<'static> {
    text(size, colour).pos(Pos::new(h, v))
}

/// Draw `title` centred at the top of `area`; returns the area below it.
pub(crate) fn titled<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
) -> DrawResult<DrawingArea<DB, Shift>> {
    let (w, _) = area.dim_in_pixel();
    let height = (TITLE_SIZE * 1.9).round() as i32;
    let style = anchored(TITLE_SIZE, BLACK, HPos::Center, VPos::Center);
    area.draw_text(title, &style, (w as i32 / 2, height / 2))?;
    Ok(area.split_vertically(height).1)
}

/// Draw a one-line note (muted, smaller than a title) centred at the top of `area`; returns
/// the area below it.
pub(crate) fn noted<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    note: &str,
) -> DrawResult<DrawingArea<DB, Shift>> {
    let (w, _) = area.dim_in_pixel();
    let height = 20;
    let style = anchored(TICK_SIZE, MUTED, HPos::Center, VPos::Center);
    area.draw_text(note, &style, (w as i32 / 2, height / 2))?;
    Ok(area.split_vertically(height).1)
}

/// A legend entry's symbol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Swatch {
    /// A thick line segment.
    Line,
    /// A filled dot.
    Dot,
    /// A cross (collision marker).
    Cross,
    /// A filled square (bars, buildings).
    Block,
}

/// One legend entry.
#[derive(Debug, Clone)]
pub(crate) struct LegendItem {
    /// Text after the symbol.
    pub(crate) label: String,
    /// Symbol colour.
    pub(crate) colour: RGBColor,
    /// Symbol shape.
    pub(crate) swatch: Swatch,
}

impl LegendItem {
    pub(crate) fn new(label: impl Into<String>, colour: RGBColor, swatch: Swatch) -> Self {
        LegendItem {
            label: label.into(),
            colour,
            swatch,
        }
    }
}

const SWATCH_W: i32 = 22;
const SWATCH_GAP: i32 = 6;
const ITEM_GAP: i32 = 26;
const ROW_H: i32 = 24;

/// Draw `items` as centred rows in a strip at the top of `area` (never over the data) and
/// return the area below the strip. No items → no strip.
pub(crate) fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[LegendItem],
) -> DrawResult<DrawingArea<DB, Shift>> {
    if items.is_empty() {
        return Ok(area.clone());
    }
    let (w, _) = area.dim_in_pixel();
    let max_w = (w as i32 - 40).max(100);
    let style = anchored(LEGEND_SIZE, BLACK, HPos::Left, VPos::Center);
    let mut widths = Vec::with_capacity(items.len());
    for item in items {
        let (tw, _) = area.estimate_text_size(&item.label, &style)?;
        widths.push(SWATCH_W + SWATCH_GAP + tw as i32);
    }
    // Greedy rows.
    let mut rows: Vec<(usize, usize, i32)> = Vec::new(); // (start, end, width)
    let mut start = 0;
    let mut row_w = 0;
    for (i, iw) in widths.iter().enumerate() {
        let add = if i == start { *iw } else { ITEM_GAP + iw };
        if i > start && row_w + add > max_w {
            rows.push((start, i, row_w));
            start = i;
            row_w = *iw;
        } else {
            row_w += add;
        }
    }
    rows.push((start, items.len(), row_w));

    let strip_h = ROW_H * rows.len() as i32 + 6;
    for (r, (s, e, rw)) in rows.iter().enumerate() {
        let cy = 3 + ROW_H * r as i32 + ROW_H / 2;
        let mut x = (w as i32 - rw) / 2;
        for i in *s..*e {
            let item = &items[i];
            draw_swatch(area, item.swatch, item.colour, (x, cy))?;
            area.draw_text(&item.label, &style, (x + SWATCH_W + SWATCH_GAP, cy))?;
            x += widths[i] + ITEM_GAP;
        }
    }
    Ok(area.split_vertically(strip_h).1)
}

fn draw_swatch<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    swatch: Swatch,
    colour: RGBColor,
    (x, cy): (i32, i32),
) -> DrawResult {
    match swatch {
        Swatch::Line => area.draw(&PathElement::new(
            vec![(x, cy), (x + SWATCH_W, cy)],
            colour.stroke_width(3),
        ))?,
        Swatch::Dot => area.draw(&Circle::new((x + SWATCH_W / 2, cy), 5, colour.filled()))?,
        Swatch::Cross => area.draw(&Cross::new(
            (x + SWATCH_W / 2, cy),
            6,
            colour.stroke_width(2),
        ))?,
        Swatch::Block => area.draw(&Rectangle::new(
            [(x + 3, cy - 7), (x + SWATCH_W - 3, cy + 7)],
            colour.filled(),
        ))?,
    }
    Ok(())
}

/// Write `message` (e.g. "no data") in the middle of `area`.
pub(crate) fn centre_note<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    message: &str,
) -> DrawResult {
    let (w, h) = area.dim_in_pixel();
    let style = anchored(CAPTION_SIZE, MUTED, HPos::Center, VPos::Center);
    area.draw_text(message, &style, (w as i32 / 2, h as i32 / 2))?;
    Ok(())
}

/// Smallest and largest usable value, if any.
pub(crate) fn bounds(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| usable(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `(lo, hi)` grown by `frac` of its span on both sides; a degenerate or unusable range
/// becomes a small range around its centre, so that it can always be drawn.
pub(crate) fn padded((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let (lo, hi) = if usable(lo) && usable(hi) {
        (lo.min(hi), lo.max(hi))
    } else {
        (0.0, 1.0)
    };
    let span = hi - lo;
    if span <= 1e-9 * lo.abs().max(hi.abs()).max(1e-9) {
        let half = (lo.abs() * 0.1).max(1.0);
        return (lo - half, hi + half);
    }
    (lo - span * frac, hi + span * frac)
}

/// A tick-label formatter for an axis spanning `(lo, hi)` with about `ticks` labels: as many
/// decimals as the tick spacing needs, no `-0`.
pub(crate) fn tick_formatter((lo, hi): (f64, f64), ticks: usize) -> impl Fn(&f64) -> String {
    let step = ((hi - lo).abs() / ticks.max(1) as f64).max(1e-12);
    let decimals = (-step.log10().floor()).clamp(0.0, 6.0) as usize;
    let big = lo.abs().max(hi.abs()) >= 1e6;
    move |v: &f64| {
        if big {
            return format!("{v:.1e}");
        }
        fmt_fixed(*v, decimals)
    }
}

/// `v` with `decimals` decimals, never `-0` or `-0.0`.
pub(crate) fn fmt_fixed(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// A large count as `0`, `500`, `25k`, `1.5M`.
pub(crate) fn fmt_count(v: f64) -> String {
    let a = v.abs();
    let (x, suffix) = if a >= 1e9 {
        (v / 1e9, "G")
    } else if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e3 {
        (v / 1e3, "k")
    } else {
        (v, "")
    };
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    let s = if s == "-0" { "0" } else { s };
    format!("{s}{suffix}")
}

/// Clip polygon `poly` to the box `[x0, x1] × [y0, y1]` (Sutherland–Hodgman; exact for the
/// convex obstacles drawn here). Vertices outside are otherwise clamped by plotters, which
/// would distort rotated shapes at the border.
pub(crate) fn clip_polygon(
    poly: &[(f64, f64)],
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Vec<(f64, f64)> {
    type Edge = (
        fn((f64, f64), f64) -> bool,
        fn((f64, f64), (f64, f64), f64) -> (f64, f64),
    );
    fn x_at(a: (f64, f64), b: (f64, f64), x: f64) -> (f64, f64) {
        let t = (x - a.0) / (b.0 - a.0);
        (x, a.1 + t * (b.1 - a.1))
    }
    fn y_at(a: (f64, f64), b: (f64, f64), y: f64) -> (f64, f64) {
        let t = (y - a.1) / (b.1 - a.1);
        (a.0 + t * (b.0 - a.0), y)
    }
    let edges: [(Edge, f64); 4] = [
        ((|p, x| p.0 >= x, x_at), x0),
        ((|p, x| p.0 <= x, x_at), x1),
        ((|p, y| p.1 >= y, y_at), y0),
        ((|p, y| p.1 <= y, y_at), y1),
    ];
    let mut out: Vec<(f64, f64)> = poly.to_vec();
    for ((inside, cut), limit) in edges {
        if out.is_empty() {
            break;
        }
        let input = std::mem::take(&mut out);
        for (i, &cur) in input.iter().enumerate() {
            let prev = input[(i + input.len() - 1) % input.len()];
            match (inside(cur, limit), inside(prev, limit)) {
                (true, true) => out.push(cur),
                (true, false) => {
                    out.push(cut(prev, cur, limit));
                    out.push(cur);
                }
                (false, true) => out.push(cut(prev, cur, limit)),
                (false, false) => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_handles_degenerate_ranges() {
        assert_eq!(padded((0.0, 10.0), 0.1), (-1.0, 11.0));
        let (lo, hi) = padded((5.0, 5.0), 0.1);
        assert!(lo < 5.0 && hi > 5.0);
        let (lo, hi) = padded((f64::NAN, 1.0), 0.1);
        assert!(lo < hi && lo.is_finite() && hi.is_finite());
        let (lo, hi) = padded((3.0, -3.0), 0.0);
        assert_eq!((lo, hi), (-3.0, 3.0));
    }

    #[test]
    fn bounds_skip_unusable_values() {
        assert_eq!(
            bounds([f64::NAN, 2.0, -1.0, f64::INFINITY, 1e300]),
            Some((-1.0, 2.0))
        );
        assert_eq!(bounds([f64::NAN]), None);
    }

    #[test]
    fn tick_and_count_formats() {
        let f = tick_formatter((0.0, 1.0), 5);
        assert_eq!(f(&0.2), "0.2");
        assert_eq!(f(&-0.0), "0.0");
        assert_eq!(fmt_fixed(-0.04, 1), "0.0");
        let f = tick_formatter((-200.0, 100.0), 6);
        assert_eq!(f(&-150.0), "-150");
        assert_eq!(fmt_count(0.0), "0");
        assert_eq!(fmt_count(25_000.0), "25k");
        assert_eq!(fmt_count(1_500_000.0), "1.5M");
        assert_eq!(fmt_count(999.0), "999");
    }

    #[test]
    fn clipping_keeps_inside_and_cuts_outside() {
        let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        assert_eq!(clip_polygon(&square, (-2.0, 2.0), (-2.0, 2.0)).len(), 4);
        let half = clip_polygon(&square, (0.0, 2.0), (-2.0, 2.0));
        assert!(half.iter().all(|p| p.0 >= 0.0));
        assert_eq!(half.len(), 4);
        assert!(clip_polygon(&square, (5.0, 6.0), (5.0, 6.0)).is_empty());
    }
}
