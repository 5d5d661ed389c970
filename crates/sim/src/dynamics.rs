//! Vehicle dynamics: CARLO's kinematic bicycle model and its point-mass alternative.
//!
//! Both follow CARLO's `Entity.tick` term for term (same operations in the same order), so a
//! trajectory agrees with CARLO's to rounding; `tests/carlo_reference.rs` checks 1e-9 over
//! 200-step trajectories against reference values computed with numpy.

use crate::error::SimError;
use crate::geometry::Point;
use std::f64::consts::TAU;

/// Which equations of motion an entity follows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DynamicsModel {
    /// Kinematic bicycle model (Kong, Pfeiffer, Schildbach, Borrelli 2015), centre of mass at the
    /// geometric centre, l_r = l_f. CARLO's default.
    #[default]
    Bicycle,
    /// Point-mass model (Sadigh et al. 2017): heading rate = speed · steering; friction
    /// proportional to speed; trapezoidal integration. Present but commented out in CARLO.
    PointMass,
}

/// Control input held until changed: steering δ (rad; in the point-mass model, heading rate per
/// unit speed, rad/m) and commanded acceleration u (m/s²).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Control {
    /// Steering angle δ, radians (counter-clockwise positive).
    pub steering: f64,
    /// Commanded acceleration u, m/s² (negative brakes).
    pub acceleration: f64,
}

impl Control {
    /// The control (steering, acceleration).
    pub const fn new(steering: f64, acceleration: f64) -> Self {
        Self {
            steering,
            acceleration,
        }
    }

    /// The control itself if both components are finite.
    ///
    /// # Errors
    /// [`SimError::NonFiniteControl`] otherwise.
    pub fn checked(self) -> Result<Self, SimError> {
        if self.steering.is_finite() && self.acceleration.is_finite() {
            Ok(self)
        } else {
            Err(SimError::NonFiniteControl {
                steering: self.steering,
                acceleration: self.acceleration,
            })
        }
    }
}

/// Pose of any entity: centre, heading and the heading's unit vector.
///
/// The unit vector is kept so that shape queries need no trigonometry; [`Pose::new`] and
/// [`Pose::set_heading`] keep it consistent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Centre, metres.
    pub center: Point,
    heading: f64,
    axis: Point,
}

impl Pose {
    /// A pose at `center` facing `heading` radians (wrapped into [0, 2π)).
    pub fn new(center: Point, heading: f64) -> Self {
        let heading = wrap_angle(heading);
        Self {
            center,
            heading,
            axis: Point::from_angle(heading),
        }
    }

    /// Heading in [0, 2π), radians counter-clockwise from +x.
    #[inline]
    pub fn heading(&self) -> f64 {
        self.heading
    }

    /// (cos heading, sin heading).
    #[inline]
    pub fn axis(&self) -> Point {
        self.axis
    }

    /// Turns the pose to `heading` (wrapped into [0, 2π)).
    pub fn set_heading(&mut self, heading: f64) {
        *self = Pose::new(self.center, heading);
    }
}

/// Wraps an angle into [0, 2π), as CARLO's `np.mod(heading, 2π)` does (and maps the rare
/// rounding result 2π to 0).
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    if (0.0..TAU).contains(&a) {
        return a;
    }
    let r = a.rem_euclid(TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// The moving part of an entity: speed limits, friction, the held control and the model state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Equations of motion.
    pub model: DynamicsModel,
    /// Friction, m/s²: subtracted from the commanded acceleration (bicycle), or a coefficient
    /// (1/s) multiplied by the speed (point mass), as in CARLO.
    pub friction: f64,
    /// Lower speed clip, m/s.
    pub min_speed: f64,
    /// Upper speed clip, m/s (may be infinite).
    pub max_speed: f64,
    /// Distance from the centre of mass to the rear axle l_r, metres (half the long side).
    pub rear_dist: f64,
    /// Control applied at the next tick.
    pub control: Control,
    speed: f64,
    velocity: Point,
    acceleration: f64,
    angular_velocity: f64,
}

impl Motion {
    /// A resting entity with the given model, friction and rear-axle distance; speed limits
    /// [0, ∞) as in CARLO.
    pub fn new(model: DynamicsModel, friction: f64, rear_dist: f64) -> Self {
        Self {
            model,
            friction,
            min_speed: 0.0,
            max_speed: f64::INFINITY,
            rear_dist,
            control: Control::default(),
            speed: 0.0,
            velocity: Point::default(),
            acceleration: 0.0,
            angular_velocity: 0.0,
        }
    }

    /// Speed, m/s (CARLO's `speed`, the norm of the velocity).
    #[inline]
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Velocity vector, m/s.
    #[inline]
    pub fn velocity(&self) -> Point {
        self.velocity
    }

    /// The acceleration applied during the last tick, m/s² (CARLO's `acceleration`).
    #[inline]
    pub fn last_acceleration(&self) -> f64 {
        self.acceleration
    }

    /// Sets the velocity vector (as CARLO's `entity.velocity = Point(...)`); speed is its norm.
    pub fn set_velocity(&mut self, v: Point) {
        self.velocity = v;
        self.speed = v.norm();
    }

    /// Sets the speed along the given heading axis.
    pub fn set_speed(&mut self, speed: f64, axis: Point) {
        self.speed = speed;
        self.velocity = axis * speed;
    }

    /// Advances `pose` and this state by `dt` seconds under the held control.
    #[inline]
    pub fn tick(&mut self, pose: &mut Pose, dt: f64) {
        match self.model {
            DynamicsModel::Bicycle => self.tick_bicycle(pose, dt),
            DynamicsModel::PointMass => self.tick_point_mass(pose, dt),
        }
    }

    #[inline]
    fn tick_bicycle(&mut self, pose: &mut Pose, dt: f64) {
        let speed = self.speed;
        let heading = pose.heading;
        let delta = self.control.steering;
        let lr = self.rear_dist;
        let new_acceleration = self.control.acceleration - self.friction;
        let new_speed = clip(
            speed + new_acceleration * dt,
            self.min_speed,
            self.max_speed,
        );
        let s = speed + new_speed;
        if delta == 0.0 {
            // β = 0: the heading is unchanged, so its cached unit vector serves (exactly the same
            // numbers as the general branch, without trigonometry).
            let a = pose.axis;
            pose.center = Point::new(
                pose.center.x + s * a.x * dt / 2.0,
                pose.center.y + s * a.y * dt / 2.0,
            );
            self.velocity = a * new_speed;
        } else {
            // lr / (lf + lr) with lf = lr. Trigonometry is `libm`'s (see the workspace manifest):
            // the same bits on every platform.
            let beta = libm::atan(lr / (lr + lr) * libm::tan(delta));
            let new_heading = heading + (s / lr) * libm::sin(beta) * dt / 2.0;
            let (sa, ca) = libm::sincos((heading + new_heading) / 2.0 + beta);
            pose.center = Point::new(
                pose.center.x + s * ca * dt / 2.0,
                pose.center.y + s * sa * dt / 2.0,
            );
            let (sh, ch) = libm::sincos(new_heading);
            self.velocity = Point::new(new_speed * ch, new_speed * sh);
            pose.heading = wrap_angle(new_heading);
            pose.axis = if pose.heading == new_heading {
                Point::new(ch, sh)
            } else {
                Point::from_angle(pose.heading)
            };
        }
        self.speed = new_speed;
        self.acceleration = new_acceleration;
        self.angular_velocity = speed * delta;
    }

    fn tick_point_mass(&mut self, pose: &mut Pose, dt: f64) {
        let speed = self.speed;
        let heading = pose.heading;
        let new_angular_velocity = speed * self.control.steering;
        let new_acceleration = self.control.acceleration - self.friction * speed;
        let new_heading = heading + (self.angular_velocity + new_angular_velocity) * dt / 2.0;
        let new_speed = clip(
            speed + (self.acceleration + new_acceleration) * dt / 2.0,
            self.min_speed,
            self.max_speed,
        );
        let mean_speed = (speed + new_speed) / 2.0;
        let (sm, cm) = libm::sincos((new_heading + heading) / 2.0);
        let new_velocity = Point::new(mean_speed * cm, mean_speed * sm);
        pose.center = Point::new(
            pose.center.x + (self.velocity.x + new_velocity.x) * dt / 2.0,
            pose.center.y + (self.velocity.y + new_velocity.y) * dt / 2.0,
        );
        pose.set_heading(new_heading);
        // CARLO stores the mid-step velocity, so the next tick's speed is its norm.
        self.velocity = new_velocity;
        self.speed = mean_speed.abs();
        self.acceleration = new_acceleration;
        self.angular_velocity = new_angular_velocity;
    }
}

/// `np.clip`: never panics, even if the bounds are crossed (then `hi` wins, as in numpy).
#[inline]
fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    x.max(lo).min(hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn car_motion() -> Motion {
        Motion::new(DynamicsModel::Bicycle, 0.06, 2.0)
    }

    #[test]
    fn straight_line_by_hand() {
        // From rest at the origin facing +x, u = 1.06 (net 1 m/s² after friction), dt = 0.1:
        // v1 = 0.1, x1 = (0 + 0.1) · 0.1 / 2 = 0.005; v2 = 0.2, x2 = x1 + 0.3 · 0.05 = 0.02.
        let mut pose = Pose::new(Point::new(0.0, 0.0), 0.0);
        let mut m = car_motion();
        m.control = Control::new(0.0, 1.06);
        m.tick(&mut pose, 0.1);
        assert!((m.speed() - 0.1).abs() < 1e-15);
        assert!((pose.center.x - 0.005).abs() < 1e-15);
        m.tick(&mut pose, 0.1);
        assert!((pose.center.x - 0.02).abs() < 1e-15);
        assert_eq!(pose.center.y, 0.0);
        assert_eq!(pose.heading(), 0.0);
    }

    #[test]
    fn turning_by_hand() {
        // v = 10 held (u = friction), δ = 0.2, lr = 2, dt = 0.1:
        // β = atan(0.5 tan 0.2), θ' = (20 / 2) · sin β · 0.05, φ = θ'/2 + β,
        // c' = 20 · (cos φ, sin φ) · 0.05.
        let mut pose = Pose::new(Point::new(0.0, 0.0), 0.0);
        let mut m = car_motion();
        m.set_speed(10.0, pose.axis());
        m.control = Control::new(0.2, 0.06);
        m.tick(&mut pose, 0.1);
        let beta = (0.5 * 0.2f64.tan()).atan();
        let th = 10.0 * beta.sin() * 0.05;
        let phi = th / 2.0 + beta;
        assert!((pose.heading() - th).abs() < 1e-15);
        assert!((pose.center.x - phi.cos()).abs() < 1e-15);
        assert!((pose.center.y - phi.sin()).abs() < 1e-15);
        assert!((m.speed() - 10.0).abs() < 1e-15);
    }

    #[test]
    fn speed_clipping_and_braking_to_rest() {
        let mut pose = Pose::new(Point::new(0.0, 0.0), PI / 2.0);
        let mut m = car_motion();
        m.max_speed = 3.0;
        m.control = Control::new(0.0, 10.0);
        for _ in 0..10 {
            m.tick(&mut pose, 0.1);
        }
        assert_eq!(m.speed(), 3.0);
        m.control = Control::new(0.0, -100.0);
        m.tick(&mut pose, 0.1);
        assert_eq!(m.speed(), 0.0, "min_speed 0 clips: cars never reverse");
        let y = pose.center.y;
        m.tick(&mut pose, 0.1);
        assert_eq!(pose.center.y, y);
    }

    #[test]
    fn heading_wraps_into_range() {
        let mut pose = Pose::new(Point::new(0.0, 0.0), 0.01);
        let mut m = car_motion();
        m.set_speed(5.0, pose.axis());
        m.control = Control::new(-0.5, 0.06);
        m.tick(&mut pose, 0.1);
        assert!(
            pose.heading() > 6.0 && pose.heading() < TAU,
            "{}",
            pose.heading()
        );
        assert_eq!(wrap_angle(-1e-300), 0.0);
        assert_eq!(wrap_angle(TAU), 0.0);
        assert!((wrap_angle(-PI / 2.0) - 1.5 * PI).abs() < 1e-15);
    }

    #[test]
    fn point_mass_by_hand() {
        // Point mass, friction 0: from v = 2 facing +x with steering 0.1 and u = 1, dt = 0.1.
        let mut pose = Pose::new(Point::new(0.0, 0.0), 0.0);
        let mut m = Motion::new(DynamicsModel::PointMass, 0.0, 2.0);
        m.set_speed(2.0, pose.axis());
        m.control = Control::new(0.1, 1.0);
        m.tick(&mut pose, 0.1);
        // ω' = 0.2, θ' = 0.01, v' = 2 + (0 + 1) · 0.05 = 2.05, vel' = 2.025 (cos .005, sin .005).
        assert!((pose.heading() - 0.01).abs() < 1e-15);
        assert!((m.speed() - 2.025).abs() < 1e-15);
        let vx = 2.025 * 0.005f64.cos();
        assert!((pose.center.x - (2.0 + vx) * 0.05).abs() < 1e-15);
    }

    #[test]
    fn crossed_speed_bounds_do_not_panic() {
        let mut pose = Pose::new(Point::new(0.0, 0.0), 0.0);
        let mut m = car_motion();
        m.min_speed = 5.0;
        m.max_speed = 1.0;
        m.tick(&mut pose, 0.1);
        assert_eq!(m.speed(), 1.0);
    }
}
