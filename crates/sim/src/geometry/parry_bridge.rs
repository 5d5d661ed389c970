//! Conversions to parry shapes, and the queries we delegate to parry.
//!
//! parry is the reference implementation: distances between boxes go through it, and the tests
//! check our specialised overlap and segment predicates against it.

use super::{OrientedBox, Point, Segment};
use parry2d_f64::math::{Pose, Vector};
use parry2d_f64::query::{self, Ray, RayCast};
use parry2d_f64::shape::{self as pshape};

/// parry's vector type for a [`Point`].
#[inline]
pub fn vector(p: Point) -> Vector {
    Vector::new(p.x, p.y)
}

/// The parry pose of a box (translation to its centre, rotation to its axis).
#[inline]
pub fn pose(b: &OrientedBox) -> Pose {
    Pose::new(vector(b.center), b.axis.y.atan2(b.axis.x))
}

/// The parry cuboid of a box.
#[inline]
pub fn cuboid(b: &OrientedBox) -> pshape::Cuboid {
    pshape::Cuboid::new(vector(b.half_extents))
}

/// parry's overlap test for two boxes.
pub fn boxes_intersect(p: &OrientedBox, q: &OrientedBox) -> bool {
    query::intersection_test(&pose(p), &cuboid(p), &pose(q), &cuboid(q))
        .map(|r| r.intersecting)
        .unwrap_or(false)
}

/// parry's distance between two boxes (0 when they overlap).
pub fn box_box_distance(p: &OrientedBox, q: &OrientedBox) -> f64 {
    query::distance(&pose(p), &cuboid(p), &pose(q), &cuboid(q))
        .map(|r| r.distance)
        .unwrap_or(f64::NAN)
}

/// parry's ray cast of a segment against a box (solid: a segment starting inside hits).
pub fn segment_intersects_box(s: &Segment, b: &OrientedBox) -> bool {
    let ray = Ray::new(vector(s.a), vector(s.b - s.a));
    cuboid(b).intersects_ray(&pose(b), &ray, 1.0)
}

/// parry's distance between a segment and a box.
pub fn segment_box_distance(s: &Segment, b: &OrientedBox) -> f64 {
    let seg = pshape::Segment::new(vector(s.a), vector(s.b));
    query::distance(&Pose::IDENTITY, &seg, &pose(b), &cuboid(b))
        .map(|r| r.distance)
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{intersects, Shape};
    use std::f64::consts::TAU;

    /// A small deterministic generator so the 100,000 pairs are the same on every run.
    struct SplitMix(u64);
    impl SplitMix {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
    }

    #[test]
    fn box_box_agrees_with_parry_on_100k_pairs() {
        let mut rng = SplitMix(7);
        let (mut hits, mut grazing) = (0, 0);
        for _ in 0..100_000 {
            let random_box = |rng: &mut SplitMix| {
                OrientedBox::new(
                    Point::new(rng.range(-8.0, 8.0), rng.range(-8.0, 8.0)),
                    Point::new(rng.range(0.2, 10.0), rng.range(0.2, 4.0)),
                    rng.range(0.0, TAU),
                )
            };
            let (p, q) = (random_box(&mut rng), random_box(&mut rng));
            let ours = intersects(&Shape::Box(p), &Shape::Box(q));
            let theirs = boxes_intersect(&p, &q);
            hits += ours as usize;
            if ours != theirs {
                let gap = box_box_distance(&p, &q);
                assert!(
                    gap < 1e-9,
                    "disagree (ours {ours}) at distance {gap}: {p:?} {q:?}"
                );
                grazing += 1;
            }
        }
        // The sample must exercise both answers.
        assert!(hits > 10_000 && hits < 90_000, "hits = {hits}");
        assert!(grazing < 10, "grazing = {grazing}");
    }
}
