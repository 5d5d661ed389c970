//! Routes: polylines with arc length, projection and pure-pursuit steering.

use nearmiss_sim::geometry::Point;

/// A polyline the ego follows, with cumulative arc length.
#[derive(Clone, Debug)]
pub struct Route {
    points: Vec<Point>,
    cum: Vec<f64>,
    /// The segments of non-zero length, with what projecting onto them needs (projection runs
    /// at every step of every episode).
    segments: Vec<RouteSegment>,
}

/// One segment of a route: its start, direction, squared length and length, and the arc
/// length at its start.
#[derive(Clone, Copy, Debug)]
struct RouteSegment {
    start: Point,
    d: Point,
    len2: f64,
    len: f64,
    cum: f64,
}

impl RouteSegment {
    /// The parameter in [0, 1] of the point of the segment closest to `p`, and the squared
    /// distance to it.
    #[inline]
    fn closest(&self, p: Point) -> (f64, f64) {
        let t = ((p - self.start).dot(self.d) / self.len2).clamp(0.0, 1.0);
        let q = self.start + self.d * t;
        (t, (p - q).norm_squared())
    }
}

impl Route {
    /// A route through `points` (at least two, consecutive points distinct).
    pub fn new(points: Vec<Point>) -> Self {
        let mut cum = Vec::with_capacity(points.len());
        let mut s = 0.0;
        cum.push(0.0);
        for w in points.windows(2) {
            s += w[0].distance_to(w[1]);
            cum.push(s);
        }
        let segments = points
            .windows(2)
            .zip(&cum)
            .filter_map(|(w, &cum)| {
                let d = w[1] - w[0];
                let len2 = d.norm_squared();
                (len2 != 0.0).then(|| RouteSegment {
                    start: w[0],
                    d,
                    len2,
                    len: len2.sqrt(),
                    cum,
                })
            })
            .collect();
        Self {
            points,
            cum,
            segments,
        }
    }

    /// Total length, metres.
    pub fn length(&self) -> f64 {
        *self.cum.last().unwrap_or(&0.0)
    }

    /// Waypoints.
    pub fn points(&self) -> &[Point] {
        &self.points
    }

    /// Arc length of the point of the route closest to `p`, and the signed lateral offset of
    /// `p` (positive to the left of the direction of travel).
    pub fn project(&self, p: Point) -> (f64, f64) {
        match self.nearest(p) {
            Some((s, t)) => (s.cum + t * s.len, s.d.cross(p - s.start) / s.len),
            None => (0.0, 0.0),
        }
    }

    /// The arc length of [`Route::project`], without the lateral offset.
    pub fn progress(&self, p: Point) -> f64 {
        self.nearest(p).map_or(0.0, |(s, t)| s.cum + t * s.len)
    }

    /// The segment closest to `p` (the first of equally close ones) and the parameter of the
    /// closest point on it.
    #[inline]
    fn nearest(&self, p: Point) -> Option<(&RouteSegment, f64)> {
        let mut best: Option<(&RouteSegment, f64)> = None;
        let mut best_dist2 = f64::INFINITY;
        for s in &self.segments {
            let (t, dist2) = s.closest(p);
            if dist2 < best_dist2 {
                best_dist2 = dist2;
                best = Some((s, t));
            }
        }
        best
    }

    /// The point at arc length `s` (clamped to the route; extrapolated past its end along the
    /// last segment, so look-ahead targets beyond the end stay straight).
    pub fn point_at(&self, s: f64) -> Point {
        let n = self.points.len();
        if s <= 0.0 {
            return self.points[0];
        }
        let i = match self.cum.iter().position(|&c| c >= s) {
            Some(i) => i.max(1),
            None => n - 1,
        };
        let (a, b) = (self.points[i - 1], self.points[i]);
        let seg = self.cum[i] - self.cum[i - 1];
        if seg == 0.0 {
            return b;
        }
        a + (b - a) * ((s - self.cum[i - 1]) / seg)
    }

    /// Where the ray from `origin` along `dir` first crosses the route at arc length ≥ `from_s`:
    /// (arc length on the route, distance along the ray). `None` if it does not.
    pub fn ray_crossing(&self, origin: Point, dir: Point, from_s: f64) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        for (i, w) in self.points.windows(2).enumerate() {
            let e = w[1] - w[0];
            let denom = dir.cross(e);
            if denom.abs() < 1e-12 {
                continue;
            }
            let rel = w[0] - origin;
            let t_ray = rel.cross(e) / denom;
            let u = rel.cross(dir) / denom;
            if t_ray >= 0.0 && (0.0..=1.0).contains(&u) {
                let s = self.cum[i] + u * (self.cum[i + 1] - self.cum[i]);
                if s >= from_s && best.is_none_or(|(bs, _)| s < bs) {
                    best = Some((s, t_ray));
                }
            }
        }
        best
    }
}

/// Pure-pursuit steering towards `target` for a kinematic bicycle with wheelbase `wheelbase`,
/// from a vehicle at `center` heading along the unit vector `axis`.
#[inline]
pub fn pure_pursuit(center: Point, axis: Point, target: Point, wheelbase: f64) -> f64 {
    let d = target - center;
    let ld2 = d.norm_squared();
    if ld2 < 1e-12 {
        return 0.0;
    }
    // sin α · ld = cross(axis, d); the curvature through the target is 2 sin α / ld.
    let curvature = 2.0 * axis.cross(d) / ld2;
    libm::atan(wheelbase * curvature)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l_route() -> Route {
        Route::new(vec![
            Point::new(0.0, 0.0),
            Point::new(0.0, 10.0),
            Point::new(10.0, 10.0),
        ])
    }

    #[test]
    fn projection_and_points() {
        let r = l_route();
        assert_eq!(r.length(), 20.0);
        let (s, lat) = r.project(Point::new(1.0, 5.0));
        assert!(
            (s - 5.0).abs() < 1e-12 && (lat + 1.0).abs() < 1e-12,
            "{s} {lat}"
        );
        let (s, lat) = r.project(Point::new(5.0, 11.0));
        assert!(
            (s - 15.0).abs() < 1e-12 && (lat - 1.0).abs() < 1e-12,
            "{s} {lat}"
        );
        assert_eq!(r.point_at(15.0), Point::new(5.0, 10.0));
        assert_eq!(r.point_at(25.0), Point::new(15.0, 10.0), "extrapolates");
        for p in [
            (1.0, 5.0),
            (5.0, 11.0),
            (-3.0, -4.0),
            (7.0, 9.5),
            (30.0, 30.0),
        ] {
            let p = Point::new(p.0, p.1);
            assert_eq!(
                r.progress(p),
                r.project(p).0,
                "progress is project's arc length"
            );
        }
    }

    #[test]
    fn ray_crossing_finds_the_first_ahead() {
        let r = l_route();
        let hit = r
            .ray_crossing(Point::new(5.0, 20.0), Point::new(0.0, -1.0), 0.0)
            .unwrap();
        assert!((hit.0 - 15.0).abs() < 1e-12 && (hit.1 - 10.0).abs() < 1e-12);
        assert!(r
            .ray_crossing(Point::new(5.0, 20.0), Point::new(0.0, 1.0), 0.0)
            .is_none());
        assert!(r
            .ray_crossing(Point::new(5.0, 20.0), Point::new(0.0, -1.0), 16.0)
            .is_none());
    }

    #[test]
    fn pure_pursuit_turns_towards_the_target() {
        let left = pure_pursuit(
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(5.0, 2.0),
            4.0,
        );
        let right = pure_pursuit(
            Point::new(0.0, 0.0),
            Point::new(1.0, 0.0),
            Point::new(5.0, -2.0),
            4.0,
        );
        assert!(left > 0.0 && right < 0.0 && (left + right).abs() < 1e-12);
        assert_eq!(
            pure_pursuit(
                Point::new(0.0, 0.0),
                Point::new(1.0, 0.0),
                Point::new(5.0, 0.0),
                4.0
            ),
            0.0
        );
    }
}
