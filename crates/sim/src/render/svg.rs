//! SVG output, written by hand: the scene is a few hundred flat shapes at most.

use std::fmt::Write;

use super::scene::{display_list, Prim, View};
use super::RenderOptions;
use crate::color::Color;
use crate::world::World;

/// Renders `world` as an SVG document showing the same scene as
/// [`render_pixmap`](super::render_pixmap).
///
/// The `viewBox` is in pixels (`ceil(width · ppm)` × `ceil(height · ppm)`, origin top-left, so
/// world y is flipped). The background is a `<rect>`; every rectangular entity is a
/// `<polygon>`, discs are `<circle>`s, rings are `<path fill-rule="evenodd">`s and windshield
/// markers are extra `<polygon class="windshield">`s. Each shape's `class` names the entity
/// kind (`car`, `truck`, `pedestrian`, `rectangle-building`, `circle-building`,
/// `ring-building`, `painting`). `antialias` is left to the viewer.
///
/// SVG has no pixel budget, so this never fails: an invalid scale or world size gives an empty
/// 0 × 0 picture, and entities with non-finite coordinates are left out.
pub fn render_svg(world: &World, opts: &RenderOptions) -> String {
    let view = View::lenient(world, opts);
    let (w, h) = (view.width_px, view.height_px);
    let items = if w > 0 && h > 0 {
        display_list(world, &view)
    } else {
        Vec::new()
    };

    let mut s = String::with_capacity(256 + 96 * items.len());
    // `write!` into a String cannot fail; the results are ignored for that reason.
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#
    );
    let _ = writeln!(
        s,
        r#"<rect class="background" width="{w}" height="{h}"{}/>"#,
        fill(opts.background)
    );
    for item in &items {
        let (class, paint) = (item.class, fill(item.color));
        let _ = match item.prim {
            Prim::Quad(k) => {
                let points: Vec<String> = k
                    .iter()
                    .map(|&(x, y)| format!("{},{}", num(x), num(y)))
                    .collect();
                writeln!(
                    s,
                    r#"<polygon class="{class}" points="{}"{paint}/>"#,
                    points.join(" ")
                )
            }
            Prim::Circle { center, radius } => writeln!(
                s,
                r#"<circle class="{class}" cx="{}" cy="{}" r="{}"{paint}/>"#,
                num(center.0),
                num(center.1),
                num(radius)
            ),
            Prim::Ring {
                center,
                inner,
                outer,
            } => writeln!(
                s,
                r#"<path class="{class}" fill-rule="evenodd" d="{} {}"{paint}/>"#,
                circle_path(center, outer),
                circle_path(center, inner)
            ),
        };
    }
    s.push_str("</svg>\n");
    s
}

/// ` fill="#rrggbb"`, plus `fill-opacity` for translucent colours.
fn fill(c: Color) -> String {
    if c.a == 255 {
        format!(r#" fill="{}""#, c.hex())
    } else {
        format!(
            r#" fill="{}" fill-opacity="{}""#,
            c.hex(),
            num(f64::from(c.a) / 255.0)
        )
    }
}

/// A closed circle as two half-circle arcs (a single arc cannot close on itself).
fn circle_path((cx, cy): (f64, f64), r: f64) -> String {
    let (l, rt, y) = (num(cx - r), num(cx + r), num(cy));
    let r = num(r);
    format!("M{rt},{y} A{r},{r} 0 1,0 {l},{y} A{r},{r} 0 1,0 {rt},{y} Z")
}

/// A coordinate with at most two decimals (1/100 px is below anything visible), trailing
/// zeros trimmed and no `-0`.
fn num(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" => "0".to_string(),
        _ => s.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::entity::Entity;
    use crate::geometry::Point;
    use std::f64::consts::FRAC_PI_2;

    fn scene() -> World {
        let mut w = World::new(0.1, 40.0, 30.0);
        w.add(Entity::rectangle_building(
            Point::new(10.0, 10.0),
            Point::new(6.0, 6.0),
        ));
        w.add(Entity::ring_building(Point::new(30.0, 20.0), 2.0, 5.0));
        w.add(Entity::car(Point::new(30.0, 20.0), 0.0).with_color(Color::EGO));
        w.add(Entity::car(Point::new(30.0, 8.0), FRAC_PI_2));
        w.add(Entity::pedestrian(Point::new(5.0, 5.0), 0.0));
        w.add(Entity::painting(
            Point::new(20.0, 25.0),
            Point::new(4.0, 0.5),
            0.0,
            Color::WHITE,
        ));
        w
    }

    #[test]
    fn well_formed_document() {
        let svg = render_svg(&scene(), &RenderOptions::default());
        assert!(svg.starts_with("<svg "), "{svg}");
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains(r#"viewBox="0 0 320 240""#));
        assert_eq!(svg.matches('<').count(), svg.matches("/>").count() + 2);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
    }

    #[test]
    fn one_shape_per_entity() {
        let svg = render_svg(&scene(), &RenderOptions::default());
        let polygons = svg.matches("<polygon").count();
        let markers = svg.matches(r#"<polygon class="windshield""#).count();
        assert_eq!(polygons - markers, 4, "building, two cars, painting");
        assert_eq!(markers, 2);
        assert_eq!(svg.matches("<circle").count(), 1);
        assert_eq!(svg.matches(r#"fill-rule="evenodd""#).count(), 1);
        assert!(svg.contains(r#"class="car" points="#));
        assert!(svg.contains(r##"fill="#ff0000""##) && svg.contains(r##"fill="#0000ff""##));
        assert!(svg.contains(r##"class="background" width="320" height="240" fill="#bebebe""##));
    }

    #[test]
    fn y_is_flipped() {
        // The pedestrian at (5, 5) m in a 30 m high world: (40, 200) px.
        let svg = render_svg(&scene(), &RenderOptions::default());
        assert!(
            svg.contains(r#"<circle class="pedestrian" cx="40" cy="200" r="4""#),
            "{svg}"
        );
        // The ego spans x 28–32 m, y 19–21 m: rows 72–88 px.
        assert!(svg.contains(r#"class="car" points="256,72 224,72 224,88 256,88""#));
    }

    #[test]
    fn same_order_as_raster() {
        let svg = render_svg(&scene(), &RenderOptions::default());
        let pos = |needle: &str| svg.find(needle).unwrap_or(usize::MAX);
        assert!(pos("painting") < pos("rectangle-building"));
        assert!(pos("ring-building") < pos(r#"class="car""#));
        assert!(pos(r#"class="car""#) < pos("pedestrian"));
    }

    #[test]
    fn invalid_world_is_empty_not_a_panic() {
        let svg = render_svg(&World::new(0.1, f64::NAN, 0.0), &RenderOptions::default());
        assert!(svg.starts_with(r#"<svg xmlns="http://www.w3.org/2000/svg" width="0" height="0""#));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(!svg.contains("<polygon"));
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(num(12.0), "12");
        assert_eq!(num(12.5), "12.5");
        assert_eq!(num(0.126), "0.13");
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(-3.25), "-3.25");
        assert_eq!(
            fill(Color {
                a: 51,
                ..Color::WHITE
            }),
            r##" fill="#ffffff" fill-opacity="0.2""##
        );
    }
}
