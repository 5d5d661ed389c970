//! Separation distance between two shapes (0 when they overlap).

use super::{intersects, parry_bridge, Circle, Point, Ring, Shape};

/// The smallest distance between a point of `a` and a point of `b`, metres; 0 if they overlap.
pub fn distance(a: &Shape, b: &Shape) -> f64 {
    if intersects(a, b) {
        return 0.0;
    }
    match (a, b) {
        (Shape::Box(p), Shape::Box(q)) => parry_bridge::box_box_distance(p, q),
        (Shape::Box(p), Shape::Circle(c)) | (Shape::Circle(c), Shape::Box(p)) => {
            (p.distance_to_point(c.center) - c.radius).max(0.0)
        }
        (Shape::Circle(p), Shape::Circle(q)) => {
            (p.center.distance_to(q.center) - p.radius - q.radius).max(0.0)
        }
        (Shape::Box(p), Shape::Ring(r)) | (Shape::Ring(r), Shape::Box(p)) => {
            // Disjoint: the box is either beyond the outer circle or inside the hole.
            let near = p.distance_to_point(r.center);
            let far = p.max_distance_to_point(r.center);
            (near - r.outer_radius).max(r.inner_radius - far).max(0.0)
        }
        (Shape::Circle(c), Shape::Ring(r)) | (Shape::Ring(r), Shape::Circle(c)) => {
            circle_ring(c, r)
        }
        (Shape::Ring(p), Shape::Ring(q)) => {
            let d = p.center.distance_to(q.center);
            (d - p.outer_radius - q.outer_radius)
                .max(p.inner_radius - d - q.outer_radius)
                .max(q.inner_radius - d - p.outer_radius)
                .max(0.0)
        }
    }
}

fn circle_ring(c: &Circle, r: &Ring) -> f64 {
    let d = c.center.distance_to(r.center);
    (d - c.radius - r.outer_radius)
        .max(r.inner_radius - d - c.radius)
        .max(0.0)
}

/// Distance from a point to a shape (0 inside).
pub fn point_distance(p: Point, s: &Shape) -> f64 {
    s.distance_to_point(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::OrientedBox;

    #[test]
    fn hand_cases() {
        let car = |x: f64, y: f64, h: f64| {
            Shape::Box(OrientedBox::new(Point::new(x, y), Point::new(4.0, 2.0), h))
        };
        assert!((distance(&car(0.0, 0.0, 0.0), &car(10.0, 0.0, 0.0)) - 6.0).abs() < 1e-9);
        assert_eq!(distance(&car(0.0, 0.0, 0.0), &car(1.0, 0.0, 0.5)), 0.0);
        let ring = Shape::Ring(Ring {
            center: Point::new(0.0, 0.0),
            inner_radius: 10.0,
            outer_radius: 12.0,
        });
        assert!((distance(&ring, &car(0.0, 0.0, 0.0)) - (10.0 - 5f64.sqrt())).abs() < 1e-9);
        assert!((distance(&ring, &car(20.0, 0.0, 0.0)) - 6.0).abs() < 1e-9);
        let c = Shape::Circle(Circle {
            center: Point::new(0.0, 5.0),
            radius: 1.0,
        });
        assert!((distance(&c, &car(0.0, 0.0, 0.0)) - 3.0).abs() < 1e-9);
        assert!((point_distance(Point::new(0.0, 3.0), &car(0.0, 0.0, 0.0)) - 2.0).abs() < 1e-12);
    }
}
