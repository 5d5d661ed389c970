//! A ready-made world for demos, docs and tests: Cross Traffic's intersection (the layout of
//! the authors' environment: four corner buildings, 120 m × 120 m), with lane markings, the ego
//! car heading north and a car coming from the east.

use crate::color::Color;
use crate::dynamics::Control;
use crate::entity::Entity;
use crate::geometry::Point;
use crate::world::{EntityId, World};
use std::f64::consts::{FRAC_PI_2, PI};

/// The demo world and its two cars.
#[derive(Clone, Debug)]
pub struct Demo {
    /// The world.
    pub world: World,
    /// The ego car (red), driving north from (20, 20) and accelerating.
    pub ego: EntityId,
    /// The cross-traffic car (blue), driving west at 8 m/s from (105, 90).
    pub ado: EntityId,
}

/// Builds the demo intersection.
pub fn cross_traffic() -> Demo {
    let mut world = World::new(0.1, 120.0, 120.0);
    // Sidewalk strips and the cross street's dashed centre line are paintings: drawn, never
    // collided with.
    for k in 0..12 {
        let x = 27.0 + 8.0 * k as f64;
        world.add(Entity::painting(
            Point::new(x, 87.5),
            Point::new(4.0, 0.3),
            0.0,
            Color::WHITE,
        ));
    }
    for (c, s) in [
        ((72.5, 107.5), (95.0, 25.0)),
        ((7.5, 107.5), (15.0, 25.0)),
        ((7.5, 40.0), (15.0, 80.0)),
        ((72.5, 40.0), (95.0, 80.0)),
    ] {
        world.add(Entity::painting(
            Point::new(c.0, c.1),
            Point::new(s.0 + 3.0, s.1 + 3.0),
            0.0,
            Color::SIDEWALK,
        ));
        world.add(Entity::rectangle_building(
            Point::new(c.0, c.1),
            Point::new(s.0, s.1),
        ));
    }
    let ego = world.add(
        Entity::car(Point::new(20.0, 20.0), FRAC_PI_2)
            .with_color(Color::EGO)
            .with_speed_limits(0.0, 20.0),
    );
    let ado = world.add(Entity::car(Point::new(105.0, 90.0), PI).with_speed(8.0));
    // Constant controls: finite.
    world
        .set_control(ego, Control::new(0.0, 1.5))
        .expect("finite");
    world
        .set_control(ado, Control::new(0.0, 0.06))
        .expect("finite");
    Demo { world, ego, ado }
}
