//! Overlap tests between two shapes.
//!
//! Box–box uses the separating-axis theorem after a bounding-box early exit; it is checked
//! against parry's `intersection_test` on random pairs in the tests (see `parry_bridge`).
//! The specialised test exists because it is the simulator's hot path: `nearmiss bench sim`
//! reports both timings.

use super::{Circle, OrientedBox, Point, Ring, Shape};

/// True when the two closed shapes share at least one point.
#[inline]
pub fn intersects(a: &Shape, b: &Shape) -> bool {
    match (a, b) {
        (Shape::Box(p), Shape::Box(q)) => box_box(p, q),
        (Shape::Box(p), Shape::Circle(c)) | (Shape::Circle(c), Shape::Box(p)) => box_circle(p, c),
        (Shape::Circle(p), Shape::Circle(q)) => circle_circle(p, q),
        (Shape::Box(p), Shape::Ring(r)) | (Shape::Ring(r), Shape::Box(p)) => {
            // A convex shape meets the annulus iff it reaches into the outer disc and is not
            // strictly inside the inner disc.
            p.distance_to_point(r.center) <= r.outer_radius
                && p.max_distance_to_point(r.center) >= r.inner_radius
        }
        (Shape::Circle(c), Shape::Ring(r)) | (Shape::Ring(r), Shape::Circle(c)) => {
            let d = c.center.distance_to(r.center);
            d - c.radius <= r.outer_radius && d + c.radius >= r.inner_radius
        }
        (Shape::Ring(p), Shape::Ring(q)) => ring_ring(p, q),
    }
}

/// One shape tested against many ([`intersects`] with the first shape's bounding box
/// computed once): a vehicle against every other entity, at every step.
#[derive(Clone, Copy, Debug)]
pub struct ShapeProbe {
    shape: Shape,
    /// The bounding box's half-size, for a box.
    aabb: Point,
}

impl ShapeProbe {
    /// A probe of `shape`.
    #[inline]
    pub fn new(shape: Shape) -> Self {
        let aabb = match &shape {
            Shape::Box(b) => b.aabb_half_extents(),
            _ => Point::new(0.0, 0.0),
        };
        Self { shape, aabb }
    }

    /// `intersects(probe's shape, other)`, the same answer.
    #[inline]
    pub fn intersects(&self, other: &Shape) -> bool {
        match (&self.shape, other) {
            (Shape::Box(p), Shape::Box(q)) => box_box_with(p, self.aabb, q),
            (a, b) => intersects(a, b),
        }
    }
}

/// Separating-axis test for two oriented boxes (touching counts as intersecting).
#[inline]
pub(crate) fn box_box(p: &OrientedBox, q: &OrientedBox) -> bool {
    box_box_with(p, p.aabb_half_extents(), q)
}

/// [`box_box`] given `p`'s bounding-box half-size `pe`.
#[inline]
fn box_box_with(p: &OrientedBox, pe: Point, q: &OrientedBox) -> bool {
    let d = q.center - p.center;
    // Bounding boxes first: exact for axis-aligned buildings, and free of square roots.
    let qe = q.aabb_half_extents();
    if d.x.abs() > pe.x + qe.x || d.y.abs() > pe.y + qe.y {
        return false;
    }
    // In 2D the four candidate axes are the two edge normals of each box.
    let (pu, pv) = (p.axis, p.axis.perp());
    let (qu, qv) = (q.axis, q.axis.perp());
    let (ph, qh) = (p.half_extents, q.half_extents);
    let separated = |axis: Point, own: f64| {
        let r_other = qh.x * qu.dot(axis).abs() + qh.y * qv.dot(axis).abs();
        d.dot(axis).abs() > own + r_other
    };
    if separated(pu, ph.x) || separated(pv, ph.y) {
        return false;
    }
    let separated_q = |axis: Point, own: f64| {
        let r_other = ph.x * pu.dot(axis).abs() + ph.y * pv.dot(axis).abs();
        d.dot(axis).abs() > own + r_other
    };
    !(separated_q(qu, qh.x) || separated_q(qv, qh.y))
}

#[inline]
fn box_circle(b: &OrientedBox, c: &Circle) -> bool {
    let l = b.to_local(c.center);
    let dx = (l.x.abs() - b.half_extents.x).max(0.0);
    let dy = (l.y.abs() - b.half_extents.y).max(0.0);
    dx * dx + dy * dy <= c.radius * c.radius
}

#[inline]
fn circle_circle(p: &Circle, q: &Circle) -> bool {
    let r = p.radius + q.radius;
    (p.center - q.center).norm_squared() <= r * r
}

/// Two annuli meet iff some radius r of the first admits a point at a distance from the second
/// centre within [inner, outer]; on the circle of radius r those distances span [|d−r|, d+r].
fn ring_ring(p: &Ring, q: &Ring) -> bool {
    let d = p.center.distance_to(q.center);
    let lo = p
        .inner_radius
        .max(q.inner_radius - d)
        .max(d - q.outer_radius);
    let hi = p.outer_radius.min(d + q.outer_radius);
    lo <= hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn car(x: f64, y: f64, h: f64) -> Shape {
        Shape::Box(OrientedBox::new(Point::new(x, y), Point::new(4.0, 2.0), h))
    }

    fn rotate_about_origin(s: &Shape, angle: f64, shift: Point) -> Shape {
        let rot = Point::from_angle(angle);
        let tf =
            |p: Point| Point::new(p.x * rot.x - p.y * rot.y, p.x * rot.y + p.y * rot.x) + shift;
        match *s {
            Shape::Box(b) => Shape::Box(OrientedBox {
                center: tf(b.center),
                half_extents: b.half_extents,
                axis: Point::new(
                    b.axis.x * rot.x - b.axis.y * rot.y,
                    b.axis.x * rot.y + b.axis.y * rot.x,
                ),
            }),
            Shape::Circle(c) => Shape::Circle(Circle {
                center: tf(c.center),
                ..c
            }),
            Shape::Ring(r) => Shape::Ring(Ring {
                center: tf(r.center),
                ..r
            }),
        }
    }

    fn arb_point() -> impl Strategy<Value = Point> {
        (-20.0..20.0f64, -20.0..20.0f64).prop_map(|(x, y)| Point::new(x, y))
    }

    /// Boxes and discs: the shapes without a hole.
    fn arb_solid() -> impl Strategy<Value = Shape> {
        prop_oneof![
            (arb_point(), 0.1..12.0f64, 0.1..6.0f64, 0.0..(2.0 * PI))
                .prop_map(|(c, l, w, h)| { Shape::Box(OrientedBox::new(c, Point::new(l, w), h)) }),
            (arb_point(), 0.1..8.0f64).prop_map(|(c, r)| Shape::Circle(Circle {
                center: c,
                radius: r
            })),
        ]
    }

    fn arb_shape() -> impl Strategy<Value = Shape> {
        let pt = arb_point();
        prop_oneof![
            2 => arb_solid(),
            1 => (pt, 0.0..8.0f64, 0.1..6.0f64).prop_map(|(c, r, t)| Shape::Ring(Ring {
                center: c,
                inner_radius: r,
                outer_radius: r + t
            })),
        ]
    }

    #[test]
    fn hand_cases() {
        assert!(intersects(&car(0.0, 0.0, 0.0), &car(3.9, 0.0, 0.0)));
        assert!(!intersects(&car(0.0, 0.0, 0.0), &car(4.1, 0.0, 0.0)));
        // Side by side, 2.05 m apart across the heading: clear.
        assert!(!intersects(&car(0.0, 0.0, 0.0), &car(0.0, 2.05, 0.0)));
        // Perpendicular T-bone: the crossing car's nose 0.05 m into the first car's flank.
        assert!(intersects(&car(0.0, 0.0, 0.0), &car(0.0, 2.95, PI / 2.0)));
        assert!(!intersects(&car(0.0, 0.0, 0.0), &car(0.0, 3.05, PI / 2.0)));
        // Diagonal: bounding circles overlap but SAT separates.
        assert!(!intersects(&car(0.0, 0.0, 0.0), &car(3.6, 2.6, PI / 4.0)));
    }

    #[test]
    fn ring_cases() {
        let ring = Shape::Ring(Ring {
            center: Point::new(0.0, 0.0),
            inner_radius: 10.0,
            outer_radius: 12.0,
        });
        assert!(!intersects(&ring, &car(0.0, 0.0, 0.3)), "car in the hole");
        assert!(intersects(&ring, &car(10.5, 0.0, 0.3)), "car on the ring");
        assert!(!intersects(&ring, &car(20.0, 0.0, 0.3)), "car outside");
        let small = Shape::Circle(Circle {
            center: Point::new(0.0, 0.0),
            radius: 3.0,
        });
        assert!(!intersects(&ring, &small));
        let inner = Shape::Ring(Ring {
            center: Point::new(0.0, 0.0),
            inner_radius: 1.0,
            outer_radius: 5.0,
        });
        assert!(!intersects(&ring, &inner), "concentric, nested rings");
        let crossing = Shape::Ring(Ring {
            center: Point::new(11.0, 0.0),
            inner_radius: 1.0,
            outer_radius: 2.0,
        });
        assert!(intersects(&ring, &crossing));
    }

    #[test]
    fn touching_edges_collide() {
        // Exactly touching along a full edge, and at a single corner.
        assert!(intersects(&car(0.0, 0.0, 0.0), &car(4.0, 0.0, 0.0)));
        assert!(intersects(&car(0.0, 0.0, 0.0), &car(4.0, 2.0, 0.0)));
        let c = Shape::Circle(Circle {
            center: Point::new(3.0, 0.0),
            radius: 1.0,
        });
        assert!(intersects(&car(0.0, 0.0, 0.0), &c));
        let d = Shape::Circle(Circle {
            center: Point::new(5.0, 0.0),
            radius: 1.0,
        });
        assert!(intersects(&c, &d));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        #[test]
        fn probe_agrees(a in arb_shape(), b in arb_shape()) {
            prop_assert_eq!(ShapeProbe::new(a).intersects(&b), intersects(&a, &b));
        }

        #[test]
        fn symmetric(a in arb_shape(), b in arb_shape()) {
            prop_assert_eq!(intersects(&a, &b), intersects(&b, &a));
        }

        #[test]
        fn invariant_under_rigid_motion(a in arb_shape(), b in arb_shape(), angle in 0.0..(2.0 * PI),
                                        tx in -50.0..50.0f64, ty in -50.0..50.0f64) {
            let before = intersects(&a, &b);
            let shift = Point::new(tx, ty);
            let (a2, b2) = (rotate_about_origin(&a, angle, shift), rotate_about_origin(&b, angle, shift));
            // Skip pairs within rounding distance of touching: there the answer may flip.
            let margin = crate::geometry::distance(&a, &b);
            prop_assume!(margin > 1e-9 || (before && deep_overlap(&a, &b)));
            prop_assert_eq!(before, intersects(&a2, &b2));
        }

        #[test]
        fn far_apart_never_collide(a in arb_shape(), b in arb_shape(), dir in 0.0..(2.0 * PI)) {
            // Move b so that the centres are farther apart than the sum of bounding radii.
            let reach = bounding_radius(&a) + bounding_radius(&b) + 1e-6;
            let target = a.center() + Point::from_angle(dir) * reach;
            let b = rotate_about_origin(&b, 0.0, target - b.center());
            prop_assert!(!intersects(&a, &b));
        }

        #[test]
        fn coincident_centres_collide(a in arb_solid(), b in arb_solid()) {
            // (Rings have a hole, so coincident centres need not meet.)
            let b = rotate_about_origin(&b, 0.0, a.center() - b.center());
            prop_assert!(intersects(&a, &b));
        }
    }

    fn bounding_radius(s: &Shape) -> f64 {
        match s {
            Shape::Box(b) => b.bounding_radius(),
            Shape::Circle(c) => c.radius,
            Shape::Ring(r) => r.outer_radius,
        }
    }

    /// Overlap that survives shrinking both shapes a little (so rounding cannot undo it).
    fn deep_overlap(a: &Shape, b: &Shape) -> bool {
        let shrink = |s: &Shape| match *s {
            Shape::Box(mut x) => {
                x.half_extents = x.half_extents - Point::new(1e-7, 1e-7);
                Shape::Box(x)
            }
            Shape::Circle(mut c) => {
                c.radius -= 1e-7;
                Shape::Circle(c)
            }
            Shape::Ring(mut r) => {
                r.inner_radius += 1e-7;
                r.outer_radius -= 1e-7;
                Shape::Ring(r)
            }
        };
        intersects(&shrink(a), &shrink(b))
    }
}
