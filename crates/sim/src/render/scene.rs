//! The display list shared by every output: what to draw, in pixel coordinates, in order.

use super::{RenderError, RenderOptions, MAX_IMAGE_SIDE};
use crate::color::Color;
use crate::entity::EntityKind;
use crate::geometry::{OrientedBox, Point, Shape};
use crate::world::World;

/// The mapping from world metres to image pixels, and the image size.
#[derive(Clone, Copy, Debug)]
pub(crate) struct View {
    ppm: f64,
    world_height: f64,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

impl View {
    /// The view of a whole world, validated for rasterising: positive finite scale and world
    /// size, image sides within [1, `MAX_IMAGE_SIDE`].
    pub fn checked(world: &World, opts: &RenderOptions) -> Result<Self, RenderError> {
        let ppm = opts.pixels_per_metre;
        if !(ppm.is_finite() && ppm > 0.0) {
            return Err(RenderError::InvalidScale(ppm));
        }
        let (w, h) = (world.width, world.height);
        if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
            return Err(RenderError::InvalidWorldSize {
                width: w,
                height: h,
            });
        }
        let (wp, hp) = ((w * ppm).ceil(), (h * ppm).ceil());
        let max = f64::from(MAX_IMAGE_SIDE);
        // Positive × positive can still underflow to 0 (1e-200 m at 1e-200 px/m).
        if !(wp >= 1.0 && hp >= 1.0 && wp <= max && hp <= max) {
            return Err(RenderError::ImageTooLarge {
                width_px: wp,
                height_px: hp,
            });
        }
        Ok(Self::lenient(world, opts))
    }

    /// The view without validation (for SVG, which has no pixel budget): a non-finite or
    /// negative size becomes 0.
    pub fn lenient(world: &World, opts: &RenderOptions) -> Self {
        let ppm = opts.pixels_per_metre;
        // `as` saturates and maps NaN to 0, which is what we want here.
        let side = |metres: f64| (metres * ppm).ceil() as u32;
        Self {
            ppm,
            world_height: world.height,
            width_px: side(world.width),
            height_px: side(world.height),
        }
    }

    /// Pixel position of a world point (+y up in the world, rows grow downwards).
    #[inline]
    pub fn px(&self, p: Point) -> (f64, f64) {
        (p.x * self.ppm, (self.world_height - p.y) * self.ppm)
    }

    /// A length in pixels.
    #[inline]
    pub fn px_len(&self, metres: f64) -> f64 {
        metres * self.ppm
    }
}

/// A filled primitive, in pixels (origin top-left, rows grow downwards).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Prim {
    /// A convex quadrilateral.
    Quad([(f64, f64); 4]),
    /// A disc.
    Circle { center: (f64, f64), radius: f64 },
    /// An annulus, to be filled even-odd.
    Ring {
        center: (f64, f64),
        inner: f64,
        outer: f64,
    },
}

impl Prim {
    fn is_finite(&self) -> bool {
        let fin = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
        match self {
            Prim::Quad(k) => k.iter().all(fin),
            Prim::Circle { center, radius } => fin(center) && radius.is_finite(),
            Prim::Ring {
                center,
                inner,
                outer,
            } => fin(center) && inner.is_finite() && outer.is_finite(),
        }
    }
}

/// One thing to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Item {
    /// What it is (the SVG class): an entity kind (`car`, `rectangle-building`, …) or
    /// `windshield`.
    pub class: &'static str,
    /// Its fill.
    pub color: Color,
    /// Its shape, in pixels.
    pub prim: Prim,
}

/// Everything to draw, back to front, in pixel coordinates. Entities whose geometry is not
/// finite are left out rather than poisoning the picture.
pub(crate) fn display_list(world: &World, view: &View) -> Vec<Item> {
    let es = world.entities();
    let paintings = es
        .iter()
        .filter(|e| !e.is_movable() && e.kind == EntityKind::Painting);
    let buildings = es
        .iter()
        .filter(|e| !e.is_movable() && e.kind != EntityKind::Painting);
    let movers = es.iter().filter(|e| e.is_movable());

    let mut items = Vec::with_capacity(es.len() + 8);
    for e in paintings.chain(buildings).chain(movers) {
        let shape = e.shape();
        let body = Item {
            class: class_of(e.kind),
            color: e.color,
            prim: prim_of(&shape, view),
        };
        if !body.prim.is_finite() {
            continue;
        }
        items.push(body);
        // The marker goes right after its own body, so a vehicle drawn later covers both.
        if let (EntityKind::Car | EntityKind::Truck, Shape::Box(b)) = (e.kind, shape) {
            let marker = Item {
                class: "windshield",
                color: windshield_color(e.color),
                prim: prim_of(&Shape::Box(windshield(&b)), view),
            };
            if marker.prim.is_finite() {
                items.push(marker);
            }
        }
    }
    items
}

fn class_of(kind: EntityKind) -> &'static str {
    match kind {
        EntityKind::Car => "car",
        EntityKind::Truck => "truck",
        EntityKind::Pedestrian => "pedestrian",
        EntityKind::RectangleBuilding => "rectangle-building",
        EntityKind::CircleBuilding => "circle-building",
        EntityKind::RingBuilding => "ring-building",
        EntityKind::Painting => "painting",
    }
}

fn prim_of(shape: &Shape, view: &View) -> Prim {
    match shape {
        Shape::Box(b) => Prim::Quad(b.corners().map(|p| view.px(p))),
        Shape::Circle(c) => Prim::Circle {
            center: view.px(c.center),
            radius: view.px_len(c.radius),
        },
        Shape::Ring(r) => Prim::Ring {
            center: view.px(r.center),
            inner: view.px_len(r.inner_radius),
            outer: view.px_len(r.outer_radius),
        },
    }
}

/// A stripe across the vehicle a little behind its front edge: 0.5 m deep, 0.8 m back, 80 %
/// of the width for a car; proportionally smaller for very short vehicles.
fn windshield(body: &OrientedBox) -> OrientedBox {
    let length = 2.0 * body.half_extents.x;
    let width = 2.0 * body.half_extents.y;
    let back = (0.2 * length).min(0.8);
    let depth = (0.15 * length).min(0.5);
    let center = body.center + body.axis * (body.half_extents.x - back - depth / 2.0);
    OrientedBox::with_axis(center, Point::new(depth, 0.8 * width), body.axis)
}

/// A darker shade of the body colour; a lighter one for bodies already too dark to darken.
pub(crate) fn windshield_color(c: Color) -> Color {
    let scale = |v: u8, k: f64, toward: f64| (f64::from(v) + (toward - f64::from(v)) * k) as u8;
    if c.r.max(c.g).max(c.b) >= 128 {
        Color {
            r: scale(c.r, 0.45, 0.0),
            g: scale(c.g, 0.45, 0.0),
            b: scale(c.b, 0.45, 0.0),
            a: c.a,
        }
    } else {
        Color {
            r: scale(c.r, 0.5, 255.0),
            g: scale(c.g, 0.5, 255.0),
            b: scale(c.b, 0.5, 255.0),
            a: c.a,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::entity::Entity;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn view_flips_y_and_validates() {
        let w = World::new(0.1, 40.0, 30.0);
        let v = View::checked(&w, &RenderOptions::default()).unwrap();
        assert_eq!((v.width_px, v.height_px), (320, 240));
        assert_eq!(v.px(Point::new(0.0, 0.0)), (0.0, 240.0));
        assert_eq!(v.px(Point::new(40.0, 30.0)), (320.0, 0.0));

        let odd = World::new(0.1, 10.01, 0.01);
        let v = View::checked(&odd, &RenderOptions::default()).unwrap();
        assert_eq!((v.width_px, v.height_px), (81, 1), "sides round up");
    }

    #[test]
    fn invalid_views_are_errors() {
        let opts = RenderOptions::default();
        for (w, h) in [(0.0, 10.0), (10.0, 0.0), (-1.0, 5.0), (f64::NAN, 5.0)] {
            assert!(matches!(
                View::checked(&World::new(0.1, w, h), &opts),
                Err(RenderError::InvalidWorldSize { .. })
            ));
        }
        let w = World::new(0.1, 10.0, 10.0);
        for ppm in [0.0, -8.0, f64::INFINITY, f64::NAN] {
            let o = RenderOptions {
                pixels_per_metre: ppm,
                ..opts
            };
            assert!(matches!(
                View::checked(&w, &o),
                Err(RenderError::InvalidScale(_))
            ));
        }
        let big = World::new(0.1, 10_000.0, 10.0);
        assert!(matches!(
            View::checked(&big, &opts),
            Err(RenderError::ImageTooLarge { .. })
        ));
        let tiny = World::new(0.1, 1e-300, 1e-300);
        let o = RenderOptions {
            pixels_per_metre: 1e-300,
            ..opts
        };
        assert!(View::checked(&tiny, &o).is_err(), "underflow to 0 px");
    }

    #[test]
    fn order_is_paintings_buildings_movers_with_markers() {
        let mut w = World::new(0.1, 50.0, 50.0);
        w.add(Entity::car(Point::new(10.0, 10.0), 0.0));
        w.add(Entity::rectangle_building(
            Point::new(30.0, 30.0),
            Point::new(5.0, 5.0),
        ));
        w.add(Entity::pedestrian(Point::new(5.0, 5.0), 0.0));
        w.add(Entity::painting(
            Point::new(25.0, 25.0),
            Point::new(4.0, 0.2),
            0.0,
            Color::WHITE,
        ));
        w.add(Entity::ring_building(Point::new(40.0, 40.0), 2.0, 4.0));
        let v = View::checked(&w, &RenderOptions::default()).unwrap();
        let classes: Vec<_> = display_list(&w, &v).iter().map(|i| i.class).collect();
        assert_eq!(
            classes,
            [
                "painting",
                "rectangle-building",
                "ring-building",
                "car",
                "windshield",
                "pedestrian"
            ]
        );
    }

    #[test]
    fn windshield_sits_near_the_front() {
        let car = OrientedBox::new(Point::new(10.0, 10.0), Point::new(4.0, 2.0), FRAC_PI_2);
        let s = windshield(&car);
        // Heading north: the stripe is 0.7–1.2 m north of the centre.
        assert!((s.center.x - 10.0).abs() < 1e-12);
        assert!((s.center.y - 10.95).abs() < 1e-12);
        assert!((s.half_extents.x - 0.25).abs() < 1e-12);
        assert!((s.half_extents.y - 0.8).abs() < 1e-12);
        assert_eq!(
            windshield_color(Color::EGO),
            Color::rgb(140, 0, 0),
            "darker red"
        );
        let dark = windshield_color(Color::rgb(0, 0, 0));
        assert!(dark.r > 100, "black cars get a light windshield");
    }

    #[test]
    fn non_finite_entities_are_skipped() {
        let mut w = World::new(0.1, 50.0, 50.0);
        w.add(Entity::car(Point::new(f64::NAN, 10.0), 0.0));
        w.add(Entity::circle_building(
            Point::new(10.0, 10.0),
            f64::INFINITY,
        ));
        w.add(Entity::car(Point::new(10.0, 10.0), 0.0));
        let v = View::checked(&w, &RenderOptions::default()).unwrap();
        assert_eq!(
            display_list(&w, &v).len(),
            2,
            "only the finite car and its marker"
        );
    }
}
