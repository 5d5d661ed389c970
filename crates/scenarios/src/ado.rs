//! Ado-car behaviours: how the other vehicles drive. They see the true state of the world.

use crate::rng::{uniform, StepRng};
use crate::route::pure_pursuit;
use crate::spec::{AdoPolicySpec, Interval};
use nearmiss_sim::geometry::Point;
use nearmiss_sim::{Control, Entity};
use std::f64::consts::PI;

/// Friction of a car (CARLO's 0.06 m/s²): commanding it holds the speed.
const HOLD: f64 = 0.06;

/// A vehicle's controller for one episode.
#[derive(Clone, Debug)]
pub struct AdoController {
    spec: AdoPolicySpec,
    initial_speed: f64,
    /// Episode draws: the cut-in's turning y and conflict y.
    turn_y: f64,
    conflict_y: f64,
    /// Halting: seconds left in the braking phase; `None` before it starts.
    braking_left: Option<f64>,
    triggered: bool,
}

impl AdoController {
    /// A controller following `spec`, for a vehicle that starts at `initial_speed`.
    pub fn new(spec: AdoPolicySpec, initial_speed: f64) -> Self {
        Self {
            spec,
            initial_speed,
            turn_y: 0.0,
            conflict_y: 0.0,
            braking_left: None,
            triggered: false,
        }
    }

    /// Starts an episode: draws the per-episode parameters with `draw` (an interval's value).
    pub fn reset(&mut self, draw: &mut impl FnMut(Interval) -> f64, initial_speed: f64) {
        self.initial_speed = initial_speed;
        self.braking_left = None;
        self.triggered = false;
        if let AdoPolicySpec::CutIn {
            turn_y, conflict_y, ..
        } = &self.spec
        {
            self.turn_y = draw(*turn_y);
            self.conflict_y = draw(*conflict_y);
        }
    }

    /// The control for this step, given the vehicle itself and the ego.
    pub fn act(&mut self, me: &Entity, ego: &Entity, dt: f64, rng: &mut StepRng) -> Control {
        let v = me.speed();
        match &self.spec {
            AdoPolicySpec::Cruise => Control::new(0.0, HOLD),
            AdoPolicySpec::TimeMatch {
                conflict,
                accel,
                brake,
            } => {
                let c = Point::new(conflict[0].0, conflict[1].0);
                let ahead = |e: &Entity| (c - e.center()).dot(e.pose.axis()) > -2.0;
                if !ahead(me) || !ahead(ego) {
                    return Control::new(0.0, HOLD);
                }
                let t_me = me.center().distance_to(c) / v.max(0.1);
                let t_ego = ego.center().distance_to(c) / ego.speed().max(0.1);
                let u = if t_me > t_ego {
                    uniform(rng, *accel)
                } else {
                    uniform(rng, *brake)
                };
                Control::new(0.0, u)
            }
            AdoPolicySpec::Halting {
                cruise_accel,
                trigger_y,
                brake,
                brake_time,
                resume_accel,
            } => {
                if !self.triggered && me.center().y > trigger_y.0 {
                    self.triggered = true;
                    self.braking_left = Some(brake_time.0);
                }
                match self.braking_left {
                    Some(left) if left > 0.0 => {
                        self.braking_left = Some(left - dt);
                        Control::new(0.0, uniform(rng, *brake))
                    }
                    Some(_) => Control::new(0.0, uniform(rng, *resume_accel)),
                    None if v < self.initial_speed => {
                        Control::new(0.0, uniform(rng, *cruise_accel))
                    }
                    None => Control::new(0.0, HOLD),
                }
            }
            AdoPolicySpec::CutIn {
                steer,
                target_x,
                lane_x,
                accel,
                ..
            } => {
                // Heading south: y decreases as it drives.
                let y = me.center().y;
                let cutting = y <= self.turn_y && y > self.conflict_y;
                let steering = if cutting {
                    let target = Point::new(target_x.0, self.conflict_y);
                    pure_pursuit(me.center(), me.pose.axis(), target, 4.0).clamp(-steer.0, steer.0)
                } else {
                    steer_to_x(me, lane_x.0, steer.0)
                };
                let u = if cutting && ego.speed() > 0.1 {
                    let t_me = (y - self.conflict_y).max(0.0) / v.max(0.1);
                    let t_ego = (self.conflict_y - ego.center().y).max(0.0) / ego.speed();
                    if t_me > t_ego {
                        uniform(rng, *accel)
                    } else {
                        HOLD
                    }
                } else {
                    HOLD
                };
                Control::new(steering, u)
            }
            AdoPolicySpec::Blocker {
                trigger_x,
                max_gap,
                accel,
            } => {
                let ahead = ego.center().y - me.center().y;
                let merging = ego.center().x < trigger_x.0 && ahead > 0.0 && ahead < max_gap.0;
                if merging {
                    Control::new(0.0, uniform(rng, *accel))
                } else {
                    Control::new(0.0, HOLD)
                }
            }
        }
    }
}

/// Lane keeping for a vehicle driving north or south: steer towards the line x = `goal_x`,
/// with the steering magnitude limited to `max_steer`.
fn steer_to_x(me: &Entity, goal_x: f64, max_steer: f64) -> f64 {
    let axis = me.pose.axis();
    // Nominal direction: ±y, whichever the vehicle faces; lateral error to the left of it.
    let south = axis.y < 0.0;
    let lateral = if south {
        me.center().x - goal_x
    } else {
        goal_x - me.center().x
    };
    let nominal = if south { 1.5 * PI } else { 0.5 * PI };
    let mut heading_err = me.heading() - nominal;
    if heading_err > PI {
        heading_err -= 2.0 * PI;
    } else if heading_err < -PI {
        heading_err += 2.0 * PI;
    }
    (-0.15 * lateral - 1.0 * heading_err).clamp(-max_steer, max_steer)
}
