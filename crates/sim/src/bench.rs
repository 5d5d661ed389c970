//! The fixed benchmark world used by `nearmiss bench sim` and `cargo bench`.
//!
//! Halting Car's layout: a 40 m × 120 m road between two buildings, the ego car behind a lead
//! car. One step = tick both cars + collision checks of the ego against the lead car and both
//! buildings. The cars are wrapped back to the start of the road when they reach the end, so a
//! benchmark of any length stays in the same regime (and never allocates).

use crate::dynamics::Control;
use crate::entity::Entity;
use crate::geometry::Point;
use crate::world::{EntityId, World};
use crate::Color;
use std::f64::consts::FRAC_PI_2;

/// The benchmark world and the ids the step function needs.
#[derive(Clone, Debug)]
pub struct BenchWorld {
    /// The world.
    pub world: World,
    /// The ego car.
    pub ego: EntityId,
    /// The lead car.
    pub lead: EntityId,
    /// The two buildings.
    pub buildings: [EntityId; 2],
    weave: bool,
    steps: u64,
}

impl BenchWorld {
    /// Halting Car's geometry with both cars driving north; `offset` shifts the initial gap a
    /// little so that independent copies are not identical.
    pub fn halting_car(offset: f64) -> Self {
        let mut world = World::new(0.1, 40.0, 120.0);
        let b1 = world.add(Entity::rectangle_building(
            Point::new(8.0, 60.0),
            Point::new(16.0, 120.0),
        ));
        let b2 = world.add(Entity::rectangle_building(
            Point::new(32.0, 60.0),
            Point::new(16.0, 120.0),
        ));
        let ego = world.add(
            Entity::car(Point::new(22.0, 10.0 + offset), FRAC_PI_2)
                .with_color(Color::EGO)
                .with_speed(8.0)
                .with_speed_limits(0.0, 10.0),
        );
        let lead = world.add(
            Entity::car(Point::new(22.0, 40.0), FRAC_PI_2)
                .with_speed(8.0)
                .with_speed_limits(0.0, 10.0),
        );
        // Constant controls: finite.
        world
            .set_control(ego, Control::new(0.0, 1.0))
            .expect("finite");
        world
            .set_control(lead, Control::new(0.0, 0.5))
            .expect("finite");
        Self {
            world,
            ego,
            lead,
            buildings: [b1, b2],
            weave: false,
            steps: 0,
        }
    }

    /// The same world with both cars weaving (lane keeping around a lateral target that sweeps ±0.5 m), so
    /// that the bicycle model's general branch (with trigonometry) is measured too.
    pub fn halting_car_weaving(offset: f64) -> Self {
        let mut b = Self::halting_car(offset);
        b.weave = true;
        b
    }

    /// One benchmark step; returns whether the ego collided with anything checked.
    #[inline]
    pub fn step(&mut self) -> bool {
        if self.weave {
            // Lane keeping towards a lateral target that sweeps ±0.5 m (a triangle wave with a
            // 4 s period), so every tick steers and takes the general, trigonometric branch.
            let phase = (self.steps % 40) as f64 / 40.0;
            let target_x = 22.0 + 0.5 * (4.0 * (phase - 0.5).abs() - 1.0);
            for id in [self.ego, self.lead] {
                let e = self.world.get(id);
                let u = e.motion.map_or(0.0, |m| m.control.acceleration);
                let steer = -0.1 * (target_x - e.center().x) - (e.heading() - FRAC_PI_2);
                // Clamped steering and a held (finite) acceleration.
                self.world
                    .set_control(id, Control::new(steer.clamp(-0.05, 0.05), u))
                    .expect("finite");
            }
        }
        self.steps += 1;
        self.world.tick();
        let w = &self.world;
        let hit = w.collides(self.ego, self.lead)
            | w.collides(self.ego, self.buildings[0])
            | w.collides(self.ego, self.buildings[1]);
        // Keep the regime stationary: wrap both cars back when the lead leaves the road.
        if w.get(self.lead).center().y > 110.0 {
            for id in [self.ego, self.lead] {
                self.world.get_mut(id).pose.center.y -= 90.0;
            }
        }
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_world_never_collides_and_stays_on_the_road() {
        let mut b = BenchWorld::halting_car(0.0);
        for _ in 0..100_000 {
            assert!(!b.step());
        }
        let y = b.world.get(b.ego).center().y;
        assert!((0.0..120.0).contains(&y));
        let mut w = BenchWorld::halting_car_weaving(0.0);
        for _ in 0..100_000 {
            assert!(!w.step());
        }
        let x = w.world.get(w.ego).center().x;
        assert!(
            (17.0..23.0).contains(&x),
            "weaving stays in the lane: x = {x}"
        );
    }
}
