//! Plain-data 2D geometry: points, oriented boxes, circles, rings and segments.
//!
//! Shapes are values; every query is a free function over a pair of shapes (as in parry):
//! [`intersects`] for overlap tests, [`segment_intersects`] for line-of-sight tests and
//! [`distance`] for separation distances. All lengths are metres, all angles radians measured
//! counter-clockwise from +x.
//!
//! Every predicate is *closed*: shapes that touch (share a boundary point) intersect, as in
//! CARLO, whose tests use `<=` throughout.

mod distance;
mod intersect;
pub mod parry_bridge;
mod segment;

use std::ops::{Add, Mul, Neg, Sub};

pub use distance::{distance, point_distance};
pub use intersect::{intersects, ShapeProbe};
pub use segment::{segment_intersects, SegmentProbe};

/// A point or a vector in the plane, in metres.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point {
    /// Metres towards east (+x).
    pub x: f64,
    /// Metres towards north (+y).
    pub y: f64,
}

impl Point {
    /// The point (x, y).
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    /// The unit vector at `angle` radians from +x.
    #[inline]
    pub fn from_angle(angle: f64) -> Self {
        let (s, c) = libm::sincos(angle);
        Self::new(c, s)
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: Point) -> f64 {
        self.x * o.x + self.y * o.y
    }

    /// The z component of the 3D cross product (positive when `o` is counter-clockwise of `self`).
    #[inline]
    pub fn cross(self, o: Point) -> f64 {
        self.x * o.y - self.y * o.x
    }

    /// Squared Euclidean norm.
    #[inline]
    pub fn norm_squared(self) -> f64 {
        self.dot(self)
    }

    /// Euclidean norm. A plain square root rather than `hypot`, which guards against
    /// overflow we cannot meet at road scales and was 40 % of a simulator step in a profile.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm_squared().sqrt()
    }

    /// Euclidean distance to `o`.
    #[inline]
    pub fn distance_to(self, o: Point) -> f64 {
        (self - o).norm()
    }

    /// This vector rotated counter-clockwise by a quarter turn.
    #[inline]
    pub fn perp(self) -> Point {
        Point::new(-self.y, self.x)
    }

    /// True when both coordinates are finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Point {
    type Output = Point;
    #[inline]
    fn add(self, o: Point) -> Point {
        Point::new(self.x + o.x, self.y + o.y)
    }
}

impl Sub for Point {
    type Output = Point;
    #[inline]
    fn sub(self, o: Point) -> Point {
        Point::new(self.x - o.x, self.y - o.y)
    }
}

impl Mul<f64> for Point {
    type Output = Point;
    #[inline]
    fn mul(self, k: f64) -> Point {
        Point::new(self.x * k, self.y * k)
    }
}

impl Neg for Point {
    type Output = Point;
    #[inline]
    fn neg(self) -> Point {
        Point::new(-self.x, -self.y)
    }
}

/// A rectangle of any orientation.
///
/// `half_extents.x` is half the side along `axis` (the heading), `half_extents.y` half the side
/// across it. `axis` is a unit vector; it is stored (not the angle) so that queries need no
/// trigonometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    /// Centre, metres.
    pub center: Point,
    /// Half of (length along `axis`, width across it), metres; both ≥ 0.
    pub half_extents: Point,
    /// Unit vector along the box's first side: (cos heading, sin heading).
    pub axis: Point,
}

impl OrientedBox {
    /// A box centred at `center` with full `size` (along, across the heading) at `heading` rad.
    pub fn new(center: Point, size: Point, heading: f64) -> Self {
        Self::with_axis(center, size, Point::from_angle(heading))
    }

    /// As [`OrientedBox::new`] with the heading given as the unit vector (cos, sin).
    #[inline]
    pub fn with_axis(center: Point, size: Point, axis: Point) -> Self {
        Self {
            center,
            half_extents: size * 0.5,
            axis,
        }
    }

    /// An axis-aligned box.
    pub fn axis_aligned(center: Point, size: Point) -> Self {
        Self::with_axis(center, size, Point::new(1.0, 0.0))
    }

    /// The four corners, counter-clockwise starting from front-left (CARLO's order:
    /// front-left, rear-left, rear-right, front-right).
    #[inline]
    pub fn corners(&self) -> [Point; 4] {
        let u = self.axis * self.half_extents.x;
        let v = self.axis.perp() * self.half_extents.y;
        let c = self.center;
        [c + u + v, c - u + v, c - u - v, c + u - v]
    }

    /// Half-size of the axis-aligned bounding box (about the same centre).
    #[inline]
    pub fn aabb_half_extents(&self) -> Point {
        let (ax, ay) = (self.axis.x.abs(), self.axis.y.abs());
        let h = self.half_extents;
        Point::new(ax * h.x + ay * h.y, ay * h.x + ax * h.y)
    }

    /// Radius of the smallest circle about the centre that contains the box.
    #[inline]
    pub fn bounding_radius(&self) -> f64 {
        self.half_extents.norm()
    }

    /// `p` expressed in the box's frame (x along `axis`).
    #[inline]
    pub fn to_local(&self, p: Point) -> Point {
        let d = p - self.center;
        Point::new(d.dot(self.axis), self.axis.cross(d))
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance_to_point(&self, p: Point) -> f64 {
        let l = self.to_local(p);
        let dx = (l.x.abs() - self.half_extents.x).max(0.0);
        let dy = (l.y.abs() - self.half_extents.y).max(0.0);
        Point::new(dx, dy).norm()
    }

    /// Distance from `p` to the farthest point of the box.
    pub fn max_distance_to_point(&self, p: Point) -> f64 {
        let l = self.to_local(p);
        Point::new(
            l.x.abs() + self.half_extents.x,
            l.y.abs() + self.half_extents.y,
        )
        .norm()
    }
}

/// A disc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Centre, metres.
    pub center: Point,
    /// Radius, metres, ≥ 0.
    pub radius: f64,
}

/// An annulus: the closed region between two concentric circles (CARLO's `Ring`, used for
/// roundabouts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ring {
    /// Centre, metres.
    pub center: Point,
    /// Inner radius, metres, ≥ 0.
    pub inner_radius: f64,
    /// Outer radius, metres, > `inner_radius`.
    pub outer_radius: f64,
}

/// A closed line segment from `a` to `b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// First end point.
    pub a: Point,
    /// Second end point.
    pub b: Point,
}

impl Segment {
    /// The segment from `a` to `b`.
    #[inline]
    pub const fn new(a: Point, b: Point) -> Self {
        Self { a, b }
    }

    /// Distance from `p` to the closest point of the segment.
    #[inline]
    pub fn distance_to_point(&self, p: Point) -> f64 {
        let ab = self.b - self.a;
        let len2 = ab.norm_squared();
        let t = if len2 > 0.0 {
            ((p - self.a).dot(ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.a + ab * t).distance_to(p)
    }
}

/// Any shape an entity can have.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// An oriented rectangle (cars, trucks, rectangular buildings, paintings).
    Box(OrientedBox),
    /// A disc (pedestrians, round buildings).
    Circle(Circle),
    /// An annulus (ring buildings).
    Ring(Ring),
}

impl Shape {
    /// Centre of the shape.
    pub fn center(&self) -> Point {
        match self {
            Shape::Box(b) => b.center,
            Shape::Circle(c) => c.center,
            Shape::Ring(r) => r.center,
        }
    }

    /// Distance from `p` to the closest point of the shape (0 inside).
    pub fn distance_to_point(&self, p: Point) -> f64 {
        match self {
            Shape::Box(b) => b.distance_to_point(p),
            Shape::Circle(c) => (c.center.distance_to(p) - c.radius).max(0.0),
            Shape::Ring(r) => {
                let d = r.center.distance_to(p);
                (r.inner_radius - d).max(d - r.outer_radius).max(0.0)
            }
        }
    }

    /// True when `p` lies in the (closed) shape.
    pub fn contains_point(&self, p: Point) -> bool {
        match self {
            Shape::Box(b) => {
                let l = b.to_local(p);
                l.x.abs() <= b.half_extents.x && l.y.abs() <= b.half_extents.y
            }
            Shape::Circle(c) => (p - c.center).norm_squared() <= c.radius * c.radius,
            Shape::Ring(r) => {
                let d2 = (p - r.center).norm_squared();
                d2 >= r.inner_radius * r.inner_radius && d2 <= r.outer_radius * r.outer_radius
            }
        }
    }
}
