//! Raster output with tiny-skia: pixmaps and PNG.

use tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Transform};

use super::scene::{display_list, Prim, View};
use super::{RenderError, RenderOptions};
use crate::color::Color;
use crate::world::World;

/// Renders `world` top-down into a new pixmap of `ceil(width · ppm)` × `ceil(height · ppm)`
/// pixels (world origin at the lower-left, +y up).
///
/// The pixmap's data are premultiplied RGBA, as tiny-skia stores them; with opaque colours
/// (all of nearmiss's defaults) that is plain RGBA.
///
/// # Errors
/// [`RenderError::InvalidScale`], [`RenderError::InvalidWorldSize`] or
/// [`RenderError::ImageTooLarge`] (more than [`MAX_IMAGE_SIDE`](super::MAX_IMAGE_SIDE) pixels
/// on a side).
pub fn render_pixmap(world: &World, opts: &RenderOptions) -> Result<Pixmap, RenderError> {
    let view = View::checked(world, opts)?;
    let mut pixmap =
        Pixmap::new(view.width_px, view.height_px).ok_or(RenderError::ImageTooLarge {
            width_px: f64::from(view.width_px),
            height_px: f64::from(view.height_px),
        })?;
    pixmap.fill(skia_color(opts.background));

    let mut paint = Paint {
        anti_alias: opts.antialias,
        ..Paint::default()
    };
    for item in display_list(world, &view) {
        paint.set_color(skia_color(item.color));
        let (path, rule) = match item.prim {
            Prim::Quad(k) => {
                let mut pb = PathBuilder::new();
                pb.move_to(k[0].0 as f32, k[0].1 as f32);
                for &(x, y) in &k[1..] {
                    pb.line_to(x as f32, y as f32);
                }
                pb.close();
                (pb.finish(), FillRule::Winding)
            }
            Prim::Circle { center, radius } => (
                PathBuilder::from_circle(center.0 as f32, center.1 as f32, radius as f32),
                FillRule::Winding,
            ),
            Prim::Ring {
                center,
                inner,
                outer,
            } => {
                let (x, y) = (center.0 as f32, center.1 as f32);
                let mut pb = PathBuilder::new();
                pb.push_circle(x, y, outer as f32);
                // An inner radius of 0 adds nothing and leaves a disc, as it should.
                pb.push_circle(x, y, inner as f32);
                (pb.finish(), FillRule::EvenOdd)
            }
        };
        // `None` means a degenerate shape (zero size), which covers no pixel anyway.
        if let Some(path) = path {
            pixmap.fill_path(&path, &paint, rule, Transform::identity(), None);
        }
    }
    Ok(pixmap)
}

/// [`render_pixmap`] encoded as PNG bytes (8-bit RGBA).
///
/// # Errors
/// As [`render_pixmap`], plus [`RenderError::Png`] if encoding fails.
pub fn render_png(world: &World, opts: &RenderOptions) -> Result<Vec<u8>, RenderError> {
    render_pixmap(world, opts)?
        .encode_png()
        .map_err(|e| RenderError::Png(Box::new(e)))
}

fn skia_color(c: Color) -> tiny_skia::Color {
    tiny_skia::Color::from_rgba8(c.r, c.g, c.b, c.a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::entity::Entity;
    use crate::geometry::Point;
    use crate::render::scene::windshield_color;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// 40 m × 30 m at 8 px/m = 320 × 240 px.
    fn scene() -> World {
        let mut w = World::new(0.1, 40.0, 30.0);
        w.add(Entity::rectangle_building(
            Point::new(10.0, 10.0),
            Point::new(6.0, 6.0),
        ));
        w.add(Entity::car(Point::new(30.0, 20.0), 0.0).with_color(Color::EGO));
        w.add(Entity::car(Point::new(30.0, 8.0), FRAC_PI_2));
        w.add(Entity::painting(
            Point::new(20.0, 25.0),
            Point::new(4.0, 0.5),
            0.0,
            Color::WHITE,
        ));
        w
    }

    fn rgba(p: &Pixmap, x: u32, y: u32) -> Color {
        let c = p.pixel(x, y).expect("in bounds").demultiply();
        Color {
            r: c.red(),
            g: c.green(),
            b: c.blue(),
            a: c.alpha(),
        }
    }

    /// The pixel containing world point (x, y) at 8 px/m in a 30 m high world.
    fn at(p: &Pixmap, x: f64, y: f64) -> Color {
        rgba(p, (x * 8.0) as u32, ((30.0 - y) * 8.0) as u32)
    }

    #[test]
    fn draws_entities_where_they_are() {
        for antialias in [true, false] {
            let opts = RenderOptions {
                antialias,
                ..RenderOptions::default()
            };
            let p = render_pixmap(&scene(), &opts).unwrap();
            assert_eq!((p.width(), p.height()), (320, 240));
            assert_eq!(at(&p, 10.0, 10.0), Color::BUILDING);
            assert_eq!(at(&p, 30.0, 20.0), Color::EGO);
            assert_eq!(at(&p, 30.0, 8.0), Color::ADO);
            assert_eq!(at(&p, 20.0, 25.0), Color::WHITE, "painting");
            assert_eq!(at(&p, 2.0, 28.0), Color::ROAD, "background");
            assert_eq!(at(&p, 39.9, 0.1), Color::ROAD, "bottom-right corner");
        }
    }

    #[test]
    fn y_points_up() {
        // The building spans y ∈ [7, 13]: rows 136..184 of 240, i.e. in the lower half.
        let p = render_pixmap(&scene(), &RenderOptions::default()).unwrap();
        assert_eq!(rgba(&p, 80, 170), Color::BUILDING);
        assert_eq!(rgba(&p, 80, 70), Color::ROAD);
    }

    #[test]
    fn windshield_shows_the_heading() {
        let p = render_pixmap(&scene(), &RenderOptions::default()).unwrap();
        // Ego faces east: stripe 0.7–1.2 m east of its centre, none to the west.
        assert_eq!(at(&p, 30.95, 20.0), windshield_color(Color::EGO));
        assert_eq!(at(&p, 29.05, 20.0), Color::EGO);
        // The ado faces north: stripe above its centre in the picture.
        assert_eq!(at(&p, 30.0, 8.95), windshield_color(Color::ADO));
        assert_eq!(at(&p, 30.0, 7.05), Color::ADO);
    }

    #[test]
    fn carlo_draw_order() {
        let mut w = World::new(0.1, 20.0, 20.0);
        // A car parked over a building, then a painting added last but drawn first.
        w.add(Entity::car(Point::new(10.0, 10.0), PI));
        w.add(Entity::rectangle_building(
            Point::new(10.0, 10.0),
            Point::new(8.0, 8.0),
        ));
        w.add(Entity::painting(
            Point::new(10.0, 13.0),
            Point::new(2.0, 1.0),
            0.0,
            Color::WHITE,
        ));
        let p = render_pixmap(&w, &RenderOptions::default()).unwrap();
        let px = |x: f64, y: f64| rgba(&p, (x * 8.0) as u32, ((20.0 - y) * 8.0) as u32);
        assert_eq!(px(10.0, 10.0), Color::ADO, "car over building");
        assert_eq!(px(10.0, 13.0), Color::BUILDING, "painting under building");
    }

    #[test]
    fn circles_and_rings() {
        let mut w = World::new(0.1, 40.0, 20.0);
        w.add(Entity::ring_building(Point::new(10.0, 10.0), 4.0, 8.0));
        w.add(Entity::circle_building(Point::new(30.0, 10.0), 3.0).with_color(Color::WHITE));
        w.add(Entity::pedestrian(Point::new(10.0, 10.0), 0.0));
        let p = render_pixmap(&w, &RenderOptions::default()).unwrap();
        let px = |x: f64, y: f64| rgba(&p, (x * 8.0) as u32, ((20.0 - y) * 8.0) as u32);
        assert_eq!(px(10.0, 10.0), Color::PEDESTRIAN, "pedestrian in the hole");
        assert_eq!(px(12.0, 10.0), Color::ROAD, "ring's hole");
        assert_eq!(px(16.0, 10.0), Color::BUILDING, "ring's band");
        assert_eq!(px(10.0, 3.0), Color::BUILDING, "ring's band, south");
        assert_eq!(px(10.0, 19.5), Color::ROAD, "outside the ring");
        assert_eq!(px(30.0, 10.0), Color::WHITE, "disc");
        assert_eq!(px(30.0, 13.5), Color::ROAD, "outside the disc");
    }

    #[test]
    fn aliased_frames_use_only_exact_colours() {
        let opts = RenderOptions {
            antialias: false,
            ..RenderOptions::default()
        };
        let p = render_pixmap(&scene(), &opts).unwrap();
        let mut colours: Vec<_> = p.pixels().iter().map(|c| c.demultiply()).collect();
        colours.sort_by_key(|c| (c.red(), c.green(), c.blue()));
        colours.dedup();
        // Road, building, white, red, blue and the two windshields.
        assert_eq!(colours.len(), 7);
    }

    #[test]
    fn png_roundtrip() {
        let png = render_png(&scene(), &RenderOptions::default()).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let back = Pixmap::decode_png(&png).unwrap();
        assert_eq!((back.width(), back.height()), (320, 240));
        assert_eq!(at(&back, 30.0, 20.0), Color::EGO);
    }

    #[test]
    fn bad_sizes_are_errors_not_panics() {
        let opts = RenderOptions::default();
        let zero = World::new(0.1, 0.0, 0.0);
        assert!(matches!(
            render_png(&zero, &opts),
            Err(RenderError::InvalidWorldSize { .. })
        ));
        let huge = World::new(0.1, 1e6, 10.0);
        assert!(matches!(
            render_pixmap(&huge, &opts),
            Err(RenderError::ImageTooLarge { .. })
        ));
        let nan = RenderOptions {
            pixels_per_metre: f64::NAN,
            ..opts
        };
        assert!(render_pixmap(&scene(), &nan).is_err());
    }

    #[test]
    fn odd_entities_do_not_panic() {
        let mut w = scene();
        w.add(Entity::car(Point::new(f64::NAN, 1.0), 0.0));
        w.add(Entity::car(Point::new(1e30, -1e30), 1.0));
        w.add(Entity::ring_building(Point::new(5.0, 5.0), 0.0, 0.0));
        w.add(Entity::painting(
            Point::new(5.0, 5.0),
            Point::new(0.0, 3.0),
            0.3,
            Color::WHITE,
        ));
        w.add(Entity::truck(
            Point::new(-100.0, 5.0),
            0.0,
            Point::new(10.0, 3.0),
        ));
        let p = render_pixmap(&w, &RenderOptions::default()).unwrap();
        assert_eq!(at(&p, 10.0, 10.0), Color::BUILDING);
    }

    #[test]
    fn translucent_colours_blend() {
        let mut w = World::new(0.1, 10.0, 10.0);
        w.add(Entity::painting(
            Point::new(5.0, 5.0),
            Point::new(4.0, 4.0),
            0.0,
            Color {
                a: 128,
                ..Color::WHITE
            },
        ));
        let p = render_pixmap(&w, &RenderOptions::default()).unwrap();
        let c = rgba(&p, 40, 40);
        assert_eq!(c.a, 255);
        assert!(c.r > Color::ROAD.r && c.r < 255, "{c:?}");
    }
}
