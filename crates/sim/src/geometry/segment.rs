//! Segment-against-shape tests, used for line of sight.

use super::{OrientedBox, Point, Segment, Shape};

/// True when the closed segment shares at least one point with the closed shape.
#[inline]
pub fn segment_intersects(s: &Segment, shape: &Shape) -> bool {
    SegmentProbe::new(*s).intersects(shape)
}

/// One segment tested against many shapes ([`segment_intersects`] with the segment's bounding
/// box computed once): a line of sight against every blocker.
#[derive(Clone, Copy, Debug)]
pub struct SegmentProbe {
    s: Segment,
    /// Bounding box: (min x, max x, min y, max y).
    lo: Point,
    hi: Point,
}

impl SegmentProbe {
    /// A probe of `s`.
    #[inline]
    pub fn new(s: Segment) -> Self {
        Self {
            s,
            lo: Point::new(s.a.x.min(s.b.x), s.a.y.min(s.b.y)),
            hi: Point::new(s.a.x.max(s.b.x), s.a.y.max(s.b.y)),
        }
    }

    /// `segment_intersects(probe's segment, shape)`, the same answer.
    #[inline]
    pub fn intersects(&self, shape: &Shape) -> bool {
        let s = &self.s;
        match shape {
            Shape::Box(b) => self.intersects_box(b),
            Shape::Circle(c) => s.distance_to_point(c.center) <= c.radius,
            Shape::Ring(r) => {
                let far = s.a.distance_to(r.center).max(s.b.distance_to(r.center));
                s.distance_to_point(r.center) <= r.outer_radius && far >= r.inner_radius
            }
        }
    }

    /// Liang–Barsky clipping of the segment against the box's slabs, in the box's frame.
    #[inline]
    fn intersects_box(&self, b: &OrientedBox) -> bool {
        // Bounding boxes first: most blockers are nowhere near a given line of sight.
        // An axis-aligned box (a building): its bounding box is itself, and its frame is the
        // world's moved to its centre (`aabb_half_extents` and `to_local` multiply by 1 and 0:
        // the same numbers, up to the sign of a zero, which no comparison below sees).
        let aligned = b.axis == Point::new(1.0, 0.0);
        let e = if aligned {
            b.half_extents
        } else {
            b.aabb_half_extents()
        };
        let c = b.center;
        if self.hi.x < c.x - e.x
            || self.lo.x > c.x + e.x
            || self.hi.y < c.y - e.y
            || self.lo.y > c.y + e.y
        {
            return false;
        }
        let (p, q) = if aligned {
            (self.s.a - c, self.s.b - c)
        } else {
            (b.to_local(self.s.a), b.to_local(self.s.b))
        };
        let d = q - p;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (start, delta, half) in [(p.x, d.x, b.half_extents.x), (p.y, d.y, b.half_extents.y)] {
            if delta == 0.0 {
                if start.abs() > half {
                    return false;
                }
                continue;
            }
            let inv = 1.0 / delta;
            let (mut ta, mut tb) = ((-half - start) * inv, (half - start) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{parry_bridge, Point};
    use proptest::prelude::*;

    #[test]
    fn hand_cases() {
        let b = Shape::Box(OrientedBox::axis_aligned(
            Point::new(0.0, 0.0),
            Point::new(2.0, 2.0),
        ));
        let seg = |ax, ay, bx, by| Segment::new(Point::new(ax, ay), Point::new(bx, by));
        assert!(
            segment_intersects(&seg(-5.0, 0.0, 5.0, 0.0), &b),
            "straight through"
        );
        assert!(
            segment_intersects(&seg(-5.0, 1.0, 5.0, 1.0), &b),
            "along the top edge"
        );
        assert!(
            !segment_intersects(&seg(-5.0, 1.01, 5.0, 1.01), &b),
            "just above"
        );
        assert!(
            !segment_intersects(&seg(-5.0, 0.0, -1.5, 0.0), &b),
            "stops short"
        );
        assert!(segment_intersects(&seg(0.2, 0.2, 0.3, 0.3), &b), "inside");
        assert!(
            segment_intersects(&seg(-2.0, 0.0, 0.0, 2.0), &b),
            "touches the corner"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20000))]
        #[test]
        fn agrees_with_parry_ray_cast(cx in -10.0..10.0f64, cy in -10.0..10.0f64, l in 0.1..10.0f64,
                                      w in 0.1..5.0f64, h in 0.0..7.0f64, ax in -15.0..15.0f64,
                                      ay in -15.0..15.0f64, bx in -15.0..15.0f64, by in -15.0..15.0f64) {
            let obb = OrientedBox::new(Point::new(cx, cy), Point::new(l, w), h);
            let s = Segment::new(Point::new(ax, ay), Point::new(bx, by));
            let ours = segment_intersects(&s, &Shape::Box(obb));
            let theirs = parry_bridge::segment_intersects_box(&s, &obb);
            if ours != theirs {
                // Only grazing contacts (within rounding) may disagree.
                let grazing = parry_bridge::segment_box_distance(&s, &obb);
                prop_assert!(grazing < 1e-9, "disagree at distance {grazing}");
            }
        }

        /// Axis-aligned boxes (buildings) take their own path: the same answers as parry's,
        /// on segments that are often horizontal or vertical.
        #[test]
        fn axis_aligned_agrees_with_parry(cx in -10.0..10.0f64, cy in -10.0..10.0f64,
                                          l in 0.1..10.0f64, w in 0.1..5.0f64,
                                          ax in -15.0..15.0f64, ay in -15.0..15.0f64,
                                          bx in -15.0..15.0f64, by in -15.0..15.0f64,
                                          flat in 0..3u8) {
            let obb = OrientedBox::axis_aligned(Point::new(cx, cy), Point::new(l, w));
            let b = match flat {
                0 => Point::new(bx, ay),
                1 => Point::new(ax, by),
                _ => Point::new(bx, by),
            };
            let s = Segment::new(Point::new(ax, ay), b);
            let ours = segment_intersects(&s, &Shape::Box(obb));
            let rotated = OrientedBox::with_axis(obb.center, Point::new(l, w), Point::new(1.0, -0.0));
            prop_assert_eq!(ours, SegmentProbe::new(s).intersects(&Shape::Box(rotated)));
            let theirs = parry_bridge::segment_intersects_box(&s, &obb);
            if ours != theirs {
                let grazing = parry_bridge::segment_box_distance(&s, &obb);
                prop_assert!(grazing < 1e-9, "disagree at distance {grazing}");
            }
        }
    }
}
