//! # nearmiss-sim
//!
//! A 2D driving simulator with CARLO's model (Stanford ILIAD's CARLO): kinematic bicycle
//! dynamics (point mass optional), cars, trucks, pedestrians, buildings and paintings, exact
//! collision checks, line of sight blocked by buildings and vehicles, and rendering to
//! PNG, SVG and GIF. It knows nothing of scenarios or learning.
//!
//! Data flows one way: [`geometry`] (shapes and queries) ← [`entity`] (what things are) ←
//! [`world`] (time, collisions, visibility) ← [`render`] (pictures).
//!
//! ```
//! use nearmiss_sim::{Control, Entity, Point, World};
//! let mut world = World::new(0.1, 40.0, 120.0);
//! let ego = world.add(Entity::car(Point::new(22.0, 10.0), std::f64::consts::FRAC_PI_2).with_speed(10.0));
//! world.set_control(ego, Control::new(0.0, 1.0)).unwrap();
//! world.tick();
//! assert!(world.get(ego).center().y > 10.0);
//! ```

pub mod bench;
pub mod color;
pub mod demo;
pub mod dynamics;
pub mod entity;
pub mod error;
pub mod geometry;
pub mod render;
pub mod world;

pub use color::Color;
pub use dynamics::{Control, DynamicsModel, Motion, Pose};
pub use entity::{Body, Entity, EntityKind};
pub use error::SimError;
pub use geometry::{Point, Shape};
pub use world::{EntityId, FieldOfView, World};
