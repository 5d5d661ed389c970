//! The world: entities, time, collisions, distances and line of sight.

use crate::dynamics::Control;
use crate::entity::Entity;
use crate::error::SimError;
use crate::geometry::{self, Point, Segment, SegmentProbe, ShapeProbe};

/// Index of an entity in its [`World`], returned by [`World::add`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EntityId(pub usize);

/// A field of view for [`World::is_visible`]: a sector of `range` metres around the observer's
/// heading, `half_angle` radians to either side (π for all around).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldOfView {
    /// Maximum sight distance, metres.
    pub range: f64,
    /// Half the opening angle, radians, in [0, π].
    pub half_angle: f64,
}

impl FieldOfView {
    /// All around, up to `range` metres.
    pub fn omnidirectional(range: f64) -> Self {
        Self {
            range,
            half_angle: std::f64::consts::PI,
        }
    }
}

/// A 2D world of `width` × `height` metres (origin at the lower-left corner, y north) that
/// advances in steps of `dt` seconds.
#[derive(Clone, Debug)]
pub struct World {
    /// Time step, seconds.
    pub dt: f64,
    /// Width, metres.
    pub width: f64,
    /// Height, metres.
    pub height: f64,
    /// Simulated time since creation, seconds.
    pub t: f64,
    entities: Vec<Entity>,
}

impl World {
    /// An empty world.
    pub fn new(dt: f64, width: f64, height: f64) -> Self {
        Self {
            dt,
            width,
            height,
            t: 0.0,
            entities: Vec::new(),
        }
    }

    /// Adds an entity and returns its id.
    pub fn add(&mut self, entity: Entity) -> EntityId {
        self.entities.push(entity);
        EntityId(self.entities.len() - 1)
    }

    /// All entities, in the order they were added.
    #[inline]
    pub fn entities(&self) -> &[Entity] {
        &self.entities
    }

    /// One entity.
    ///
    /// # Panics
    /// If `id` did not come from this world.
    #[inline]
    pub fn get(&self, id: EntityId) -> &Entity {
        &self.entities[id.0]
    }

    /// One entity, mutably.
    #[inline]
    pub fn get_mut(&mut self, id: EntityId) -> &mut Entity {
        &mut self.entities[id.0]
    }

    /// Sets the control of a movable entity (ignored for static ones).
    ///
    /// # Errors
    /// A NaN or infinite component is refused (the entity keeps its control): one tick
    /// would make its state NaN.
    #[inline]
    pub fn set_control(&mut self, id: EntityId, control: Control) -> Result<(), SimError> {
        let control = control.checked()?;
        if let Some(m) = &mut self.entities[id.0].motion {
            m.control = control;
        }
        Ok(())
    }

    /// Advances every movable entity by `dt` under its held control; `t += dt`.
    #[inline]
    pub fn tick(&mut self) {
        let dt = self.dt;
        for e in &mut self.entities {
            if let Some(m) = &mut e.motion {
                m.tick(&mut e.pose, dt);
            }
        }
        self.t += dt;
    }

    /// True when `a` and `b` are different, both collidable and their shapes overlap.
    #[inline]
    pub fn collides(&self, a: EntityId, b: EntityId) -> bool {
        let (ea, eb) = (&self.entities[a.0], &self.entities[b.0]);
        a != b && ea.collidable && eb.collidable && geometry::intersects(&ea.shape(), &eb.shape())
    }

    /// The entities that `a` collides with.
    pub fn collisions_of(&self, a: EntityId) -> impl Iterator<Item = EntityId> + '_ {
        (0..self.entities.len())
            .map(EntityId)
            .filter(move |&b| self.collides(a, b))
    }

    /// CARLO's `collision_exists`: with `Some(a)`, whether `a` collides with anything; with
    /// `None`, whether any movable entity collides with anything.
    pub fn collision_exists(&self, agent: Option<EntityId>) -> bool {
        match agent {
            Some(a) => self.collides_with_any(a),
            None => (0..self.entities.len())
                .filter(|&i| self.entities[i].is_movable())
                .any(|i| self.collides_with_any(EntityId(i))),
        }
    }

    /// Whether `a` collides with any entity: [`World::collides`] over every other entity, with
    /// `a`'s shape built once (this runs at every environment step).
    fn collides_with_any(&self, a: EntityId) -> bool {
        let ea = &self.entities[a.0];
        if !ea.collidable {
            return false;
        }
        let probe = ShapeProbe::new(ea.shape());
        self.entities
            .iter()
            .enumerate()
            .any(|(j, eb)| j != a.0 && eb.collidable && probe.intersects(&eb.shape()))
    }

    /// Every colliding pair (i < j), in index order.
    pub fn colliding_pairs(&self) -> Vec<(EntityId, EntityId)> {
        let n = self.entities.len();
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if self.collides(EntityId(i), EntityId(j)) {
                    pairs.push((EntityId(i), EntityId(j)));
                }
            }
        }
        pairs
    }

    /// Distance between the shapes of `a` and `b`, metres (0 when they overlap).
    pub fn distance(&self, a: EntityId, b: EntityId) -> f64 {
        geometry::distance(&self.entities[a.0].shape(), &self.entities[b.0].shape())
    }

    /// True when the centre of `id` lies inside the world's rectangle.
    pub fn contains(&self, id: EntityId) -> bool {
        let c = self.entities[id.0].center();
        (0.0..=self.width).contains(&c.x) && (0.0..=self.height).contains(&c.y)
    }

    /// Whether `target` is visible from `observer`.
    ///
    /// **Definition.** The observer looks from its centre. The target's sight points are its
    /// centre and its four corners (boxes) or the four compass points of its rim (discs).
    /// The target is visible if, for at least one sight point, the closed segment from the
    /// observer's centre to that point meets no entity with `blocks_view` set other than the
    /// observer and the target themselves — buildings of every shape and other vehicles
    /// (a truck, say) block; pedestrians and paintings do not. With a field of view, only sight
    /// points within `range` and within `half_angle` of the observer's heading count.
    /// A segment that merely grazes a blocker's boundary counts as blocked.
    pub fn is_visible(
        &self,
        observer: EntityId,
        target: EntityId,
        fov: Option<&FieldOfView>,
    ) -> bool {
        self.is_visible_hinted(observer, target, fov, &mut None)
    }

    /// [`World::is_visible`], trying the blocker in `hint` first and leaving there the last
    /// blocker found. Kept from one step to the next, it saves most of the search while a
    /// building hides a car for many steps. The answer does not depend on the hint (it only
    /// orders the tests).
    pub fn is_visible_hinted(
        &self,
        observer: EntityId,
        target: EntityId,
        fov: Option<&FieldOfView>,
        hint: &mut Option<usize>,
    ) -> bool {
        let eye = self.entities[observer.0].center();
        let facing = self.entities[observer.0].pose.axis();
        let cos_half = fov.map(|f| libm::cos(f.half_angle.min(std::f64::consts::PI)));
        // The blocker that hid one sight point usually hides the next: try it first.
        let n = self.entities.len();
        let last_blocker = hint;
        if last_blocker.is_some_and(|i| i >= n || i == observer.0 || i == target.0) {
            *last_blocker = None;
        }
        self.entities[target.0].sight_targets().iter().any(|&p| {
            if let (Some(f), Some(cos_half)) = (fov, cos_half) {
                let d = p - eye;
                let dist = d.norm();
                if dist > f.range || (dist > 0.0 && d.dot(facing) < cos_half * dist) {
                    return false;
                }
            }
            let seg = SegmentProbe::new(Segment::new(eye, p));
            if last_blocker.is_some_and(|i| self.blocks(i, &seg)) {
                return false;
            }
            match self.first_blocker(&seg, observer, target) {
                Some(i) => {
                    *last_blocker = Some(i);
                    false
                }
                None => true,
            }
        })
    }

    /// Whether entity `i` blocks the view along `seg`.
    #[inline]
    fn blocks(&self, i: usize, seg: &SegmentProbe) -> bool {
        let e = &self.entities[i];
        e.blocks_view && seg.intersects(&e.shape())
    }

    /// The first view-blocking entity (other than `skip_a`, `skip_b`) that `seg` meets.
    fn first_blocker(
        &self,
        seg: &SegmentProbe,
        skip_a: EntityId,
        skip_b: EntityId,
    ) -> Option<usize> {
        (0..self.entities.len()).find(|&i| i != skip_a.0 && i != skip_b.0 && self.blocks(i, seg))
    }

    /// True when the segment `from`–`to` meets no view-blocking entity other than `skip_a` and
    /// `skip_b`.
    pub fn line_of_sight(
        &self,
        from: Point,
        to: Point,
        skip_a: EntityId,
        skip_b: EntityId,
    ) -> bool {
        self.first_blocker(&SegmentProbe::new(Segment::new(from, to)), skip_a, skip_b)
            .is_none()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::Color;
    use std::f64::consts::PI;

    /// Cross Traffic's south-east building corner at (25, 80) hides the cross street.
    fn intersection() -> (World, EntityId, EntityId) {
        let mut w = World::new(0.1, 120.0, 120.0);
        for (c, s) in [
            ((72.5, 107.5), (95.0, 25.0)),
            ((7.5, 107.5), (15.0, 25.0)),
            ((7.5, 40.0), (15.0, 80.0)),
            ((72.5, 40.0), (95.0, 80.0)),
        ] {
            w.add(Entity::rectangle_building(
                Point::new(c.0, c.1),
                Point::new(s.0, s.1),
            ));
        }
        let ego = w.add(Entity::car(Point::new(20.0, 20.0), PI / 2.0).with_color(Color::EGO));
        let ado = w.add(Entity::car(Point::new(105.0, 90.0), PI));
        (w, ego, ado)
    }

    #[test]
    fn a_hint_never_changes_the_answer() {
        let (mut w, ego, ado) = intersection();
        let n = w.entities().len();
        for y in [20.0, 60.0, 79.0, 86.0, 100.0] {
            w.get_mut(ego).pose.center = Point::new(20.0, y);
            let truth = w.is_visible(ego, ado, None);
            // Every entity (the observer and the target too) and out-of-range indices.
            for h in (0..n + 2).map(Some).chain([None]) {
                let mut hint = h;
                assert_eq!(
                    w.is_visible_hinted(ego, ado, None, &mut hint),
                    truth,
                    "y {y}, hint {h:?}"
                );
                assert!(hint.is_none_or(|i| i < n && i != ego.0 && i != ado.0));
            }
        }
    }

    #[test]
    fn blocked_by_building_until_close() {
        let (mut w, ego, ado) = intersection();
        assert!(!w.is_visible(ego, ado, None));
        w.get_mut(ego).pose.center = Point::new(20.0, 86.0);
        assert!(
            w.is_visible(ego, ado, None),
            "in the intersection the street is in view"
        );
        assert!(w.is_visible(ado, ego, None), "symmetric here");
    }

    #[test]
    fn blocked_by_truck() {
        let mut w = World::new(0.1, 100.0, 100.0);
        let ego = w.add(Entity::car(Point::new(10.0, 50.0), 0.0));
        let truck = w.add(Entity::truck(
            Point::new(30.0, 50.0),
            PI / 2.0,
            Point::new(10.0, 3.0),
        ));
        let ado = w.add(Entity::car(Point::new(50.0, 50.0), PI));
        assert!(
            !w.is_visible(ego, ado, None),
            "the truck hides the oncoming car"
        );
        assert!(w.is_visible(ego, truck, None));
        w.get_mut(truck).blocks_view = false;
        assert!(w.is_visible(ego, ado, None));
        w.get_mut(truck).blocks_view = true;
        // Offset the oncoming car sideways until a corner peeks past the truck.
        w.get_mut(ado).pose.center = Point::new(50.0, 60.0);
        assert!(w.is_visible(ego, ado, None));
    }

    #[test]
    fn clear_and_field_of_view() {
        let mut w = World::new(0.1, 100.0, 100.0);
        let ego = w.add(Entity::car(Point::new(10.0, 50.0), 0.0));
        let ado = w.add(Entity::car(Point::new(40.0, 50.0), PI));
        let ped = w.add(Entity::pedestrian(Point::new(25.0, 50.0), 0.0));
        assert!(w.is_visible(ego, ado, None), "pedestrians do not block");
        assert!(w.is_visible(ego, ped, None));
        let short = FieldOfView::omnidirectional(20.0);
        assert!(!w.is_visible(ego, ado, Some(&short)));
        let ahead = FieldOfView {
            range: 100.0,
            half_angle: PI / 4.0,
        };
        assert!(w.is_visible(ego, ado, Some(&ahead)));
        w.get_mut(ego).pose.set_heading(PI);
        assert!(!w.is_visible(ego, ado, Some(&ahead)), "behind the observer");
    }

    #[test]
    fn collisions_respect_flags() {
        let mut w = World::new(0.1, 100.0, 100.0);
        let a = w.add(Entity::car(Point::new(10.0, 10.0), 0.0));
        let b = w.add(Entity::car(Point::new(12.0, 10.0), 0.0));
        let p = w.add(Entity::painting(
            Point::new(10.0, 10.0),
            Point::new(30.0, 0.2),
            0.0,
            Color::WHITE,
        ));
        assert!(w.collides(a, b));
        assert!(!w.collides(a, a));
        assert!(!w.collides(a, p), "paintings never collide");
        assert_eq!(w.colliding_pairs(), vec![(a, b)]);
        assert!(w.collision_exists(None));
        w.get_mut(b).collidable = false;
        assert!(!w.collision_exists(Some(a)));
        assert!(!w.collision_exists(None));
        assert!((w.distance(a, p) - 0.0).abs() < 1e-12);
    }

    #[test]
    fn tick_moves_only_movable() {
        let mut w = World::new(0.1, 100.0, 100.0);
        let car = w.add(Entity::car(Point::new(10.0, 10.0), PI / 2.0).with_speed(10.0));
        let house = w.add(Entity::rectangle_building(
            Point::new(50.0, 50.0),
            Point::new(5.0, 5.0),
        ));
        w.set_control(car, Control::new(0.0, 0.06)).unwrap();
        w.set_control(house, Control::new(1.0, 1.0)).unwrap();
        for _ in 0..10 {
            w.tick();
        }
        assert!((w.get(car).center().y - 20.0).abs() < 1e-9);
        assert!(w.get(car).center().x - 10.0 < 1e-9);
        assert_eq!(w.get(house).center(), Point::new(50.0, 50.0));
        assert!((w.t - 1.0).abs() < 1e-12);
        assert!(w.contains(car));
    }

    #[test]
    fn non_finite_controls_are_refused_and_the_state_stays_finite() {
        let mut w = World::new(0.1, 100.0, 100.0);
        let car = w.add(Entity::car(Point::new(10.0, 10.0), 0.0).with_speed(5.0));
        w.set_control(car, Control::new(0.1, 1.0)).unwrap();
        for bad in [
            Control::new(f64::INFINITY, 0.0),
            Control::new(0.0, f64::NEG_INFINITY),
            Control::new(f64::NAN, 0.0),
        ] {
            let e = w.set_control(car, bad).unwrap_err();
            assert!(e.is_user_error());
            assert!(e.to_string().contains("must be finite"), "{e}");
        }
        assert_eq!(w.get(car).motion.unwrap().control, Control::new(0.1, 1.0));
        w.tick();
        let e = w.get(car);
        assert!(e.center().x.is_finite() && e.speed().is_finite());
    }
}
