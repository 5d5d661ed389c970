//! The simulator behind `nearmiss.sim` (CARLO's API, in `nearmiss/sim.py`).
//!
//! `SimEntity` is one entity: *detached* (it owns its state, as a CARLO entity does before
//! `World.add`) or *attached* to a `SimWorld` (its state lives in the world, so ticking the
//! world moves it, as in CARLO). `SimWorld` is the Rust [`World`]. The Python classes add CARLO's
//! names, `Point` objects and colours by name.

use crate::guard;
use nearmiss_sim::geometry::{self, Point};
use nearmiss_sim::render::{render_png, render_svg, GifRecorder, RenderOptions};
use nearmiss_sim::{Body, Color, Control, DynamicsModel, Entity, EntityId, EntityKind, World};
use numpy::PyArray3;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

enum Slot {
    Detached(Box<Entity>),
    Attached { world: Py<SimWorld>, id: EntityId },
}

/// One entity of the CARLO-style simulator (base class of `nearmiss.sim.Entity`).
#[pyclass(subclass, module = "nearmiss._nearmiss")]
pub struct SimEntity {
    slot: Slot,
}

fn kind_name(k: EntityKind) -> &'static str {
    match k {
        EntityKind::Car => "car",
        EntityKind::Truck => "truck",
        EntityKind::Pedestrian => "pedestrian",
        EntityKind::RectangleBuilding => "rectangle-building",
        EntityKind::CircleBuilding => "circle-building",
        EntityKind::RingBuilding => "ring-building",
        EntityKind::Painting => "painting",
    }
}

fn finite(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} must be a finite number, got {v}"
        )))
    }
}

fn positive(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} must be a positive finite number, got {v}"
        )))
    }
}

fn parse_color(c: &str) -> PyResult<Color> {
    c.parse::<Color>()
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

impl SimEntity {
    fn read<R>(&self, py: Python<'_>, f: impl FnOnce(&Entity) -> R) -> R {
        match &self.slot {
            Slot::Detached(e) => f(e),
            Slot::Attached { world, id } => f(world.borrow(py).world.get(*id)),
        }
    }

    fn write<R>(&mut self, py: Python<'_>, f: impl FnOnce(&mut Entity) -> R) -> R {
        match &mut self.slot {
            Slot::Detached(e) => f(e),
            Slot::Attached { world, id } => f(world.borrow_mut(py).world.get_mut(*id)),
        }
    }

    fn snapshot(&self, py: Python<'_>) -> Entity {
        self.read(py, |e| e.clone())
    }

    fn movable_mut<R>(
        &mut self,
        py: Python<'_>,
        what: &str,
        f: impl FnOnce(&mut nearmiss_sim::Motion, &mut nearmiss_sim::Pose) -> R,
    ) -> PyResult<R> {
        self.write(py, |e| match &mut e.motion {
            Some(m) => Ok(f(m, &mut e.pose)),
            None => Err(PyTypeError::new_err(format!(
                "{what}: a {} does not move (only cars, trucks and pedestrians do)",
                kind_name(e.kind)
            ))),
        })
    }
}

#[pymethods]
impl SimEntity {
    /// A placeholder (a detached car at the origin) whatever the arguments: the Python classes
    /// build the real entity in `__init__` with [`SimEntity::_init`], so that subclasses may
    /// have any constructor signature (as CARLO's do).
    #[new]
    #[pyo3(signature = (*_args, **_kwargs))]
    fn new(_args: &Bound<'_, PyTuple>, _kwargs: Option<&Bound<'_, PyDict>>) -> Self {
        Self {
            slot: Slot::Detached(Box::new(Entity::car(Point::new(0.0, 0.0), 0.0))),
        }
    }

    /// (Re)builds a detached entity. `kind` is `car`, `truck`, `pedestrian`,
    /// `rectangle-building`, `circle-building`, `ring-building` or `painting`; `a`, `b` are the
    /// size (length, width) for rectangles, the radius (`a`) for discs, the inner and outer
    /// radii for rings.
    #[pyo3(signature = (kind, x, y, heading, a=0.0, b=0.0))]
    fn _init(&mut self, kind: &str, x: f64, y: f64, heading: f64, a: f64, b: f64) -> PyResult<()> {
        if let Slot::Attached { .. } = self.slot {
            return Err(PyValueError::new_err(
                "this entity is in a world: it cannot be rebuilt",
            ));
        }
        let c = Point::new(finite("center.x", x)?, finite("center.y", y)?);
        let heading = finite("heading", heading)?;
        let e = match kind {
            "car" => Entity::car(c, heading),
            "truck" => Entity::truck(
                c,
                heading,
                Point::new(positive("size.x", a)?, positive("size.y", b)?),
            ),
            "pedestrian" => Entity::pedestrian(c, heading),
            "rectangle-building" => {
                let mut e = Entity::rectangle_building(
                    c,
                    Point::new(positive("size.x", a)?, positive("size.y", b)?),
                );
                e.pose.set_heading(heading);
                e
            }
            "circle-building" => Entity::circle_building(c, positive("radius", a)?),
            "ring-building" => {
                let (inner, outer) = (finite("inner_radius", a)?, positive("outer_radius", b)?);
                if !(0.0..outer).contains(&inner) {
                    return Err(PyValueError::new_err(format!(
                        "a ring needs 0 <= inner_radius < outer_radius, got {inner} and {outer}"
                    )));
                }
                Entity::ring_building(c, inner, outer)
            }
            "painting" => Entity::painting(
                c,
                Point::new(positive("size.x", a)?, positive("size.y", b)?),
                heading,
                Color::WHITE,
            ),
            _ => {
                return Err(PyValueError::new_err(format!(
                    "unknown entity kind {kind:?}: expected car, truck, pedestrian, \
                     rectangle-building, circle-building, ring-building or painting"
                )))
            }
        };
        self.slot = Slot::Detached(Box::new(e));
        Ok(())
    }

    /// `car`, `pedestrian`, … (see the constructor).
    #[getter]
    fn _kind(&self, py: Python<'_>) -> &'static str {
        self.read(py, |e| kind_name(e.kind))
    }

    /// Whether the entity is in a world.
    #[getter]
    fn _attached(&self) -> bool {
        matches!(self.slot, Slot::Attached { .. })
    }

    /// Index in its world, or `None` when detached.
    #[getter]
    fn _index(&self) -> Option<usize> {
        match &self.slot {
            Slot::Detached(_) => None,
            Slot::Attached { id, .. } => Some(id.0),
        }
    }

    /// `(x, y)`, metres.
    fn _center(&self, py: Python<'_>) -> (f64, f64) {
        self.read(py, |e| (e.center().x, e.center().y))
    }

    fn _set_center(&mut self, py: Python<'_>, x: f64, y: f64) -> PyResult<()> {
        let p = Point::new(finite("center.x", x)?, finite("center.y", y)?);
        self.write(py, |e| e.pose.center = p);
        Ok(())
    }

    /// Heading, radians in [0, 2π).
    fn _heading(&self, py: Python<'_>) -> f64 {
        self.read(py, |e| e.heading())
    }

    /// Turns the entity (the velocity keeps its direction, as when CARLO's `heading` is set).
    fn _set_heading(&mut self, py: Python<'_>, h: f64) -> PyResult<()> {
        let h = finite("heading", h)?;
        self.write(py, |e| e.pose.set_heading(h));
        Ok(())
    }

    /// `(vx, vy)`, m/s.
    fn _velocity(&self, py: Python<'_>) -> (f64, f64) {
        self.read(py, |e| (e.velocity().x, e.velocity().y))
    }

    fn _set_velocity(&mut self, py: Python<'_>, vx: f64, vy: f64) -> PyResult<()> {
        let v = Point::new(finite("velocity.x", vx)?, finite("velocity.y", vy)?);
        self.movable_mut(py, "velocity", |m, _| m.set_velocity(v))
    }

    /// Speed, m/s (0 for static entities).
    fn _speed(&self, py: Python<'_>) -> f64 {
        self.read(py, |e| e.speed())
    }

    /// Sets the speed along the heading.
    fn _set_speed(&mut self, py: Python<'_>, s: f64) -> PyResult<()> {
        let s = finite("speed", s)?;
        self.movable_mut(py, "speed", |m, p| m.set_speed(s, p.axis()))
    }

    /// `(min_speed, max_speed, friction, steering, acceleration, last_acceleration, rear_dist)`
    /// of a movable entity, or `None`.
    fn _motion(&self, py: Python<'_>) -> Option<(f64, f64, f64, f64, f64, f64, f64)> {
        self.read(py, |e| {
            e.motion.map(|m| {
                (
                    m.min_speed,
                    m.max_speed,
                    m.friction,
                    m.control.steering,
                    m.control.acceleration,
                    m.last_acceleration(),
                    m.rear_dist,
                )
            })
        })
    }

    fn _set_speed_limits(&mut self, py: Python<'_>, lo: f64, hi: f64) -> PyResult<()> {
        if lo.is_nan() || hi.is_nan() {
            return Err(PyValueError::new_err(
                "speed limits must be numbers, got NaN",
            ));
        }
        self.movable_mut(py, "speed limits", |m, _| {
            m.min_speed = lo;
            m.max_speed = hi;
        })
    }

    fn _set_friction(&mut self, py: Python<'_>, f: f64) -> PyResult<()> {
        let f = finite("friction", f)?;
        self.movable_mut(py, "friction", |m, _| m.friction = f)
    }

    /// CARLO's `set_control(steering, acceleration)`: held until changed.
    fn set_control(&mut self, py: Python<'_>, steering: f64, acceleration: f64) -> PyResult<()> {
        // ±inf is refused too: one step under it turns the state into NaN.
        if !(steering.is_finite() && acceleration.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "set_control({steering}, {acceleration}): steering and acceleration must be \
                 finite numbers"
            )));
        }
        self.movable_mut(py, "set_control", |m, _| {
            m.control = Control::new(steering, acceleration)
        })
    }

    /// `bicycle` (CARLO's default) or `point-mass`.
    fn _model(&self, py: Python<'_>) -> Option<&'static str> {
        self.read(py, |e| {
            e.motion.map(|m| match m.model {
                DynamicsModel::Bicycle => "bicycle",
                DynamicsModel::PointMass => "point-mass",
            })
        })
    }

    fn _set_model(&mut self, py: Python<'_>, model: &str) -> PyResult<()> {
        let model = match model {
            "bicycle" => DynamicsModel::Bicycle,
            "point-mass" | "point_mass" => DynamicsModel::PointMass,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "model must be 'bicycle' or 'point-mass', got {model:?}"
                )))
            }
        };
        self.movable_mut(py, "model", |m, _| m.model = model)
    }

    /// Whether collision checks consider it.
    fn _collidable(&self, py: Python<'_>) -> bool {
        self.read(py, |e| e.collidable)
    }

    fn _set_collidable(&mut self, py: Python<'_>, v: bool) {
        self.write(py, |e| e.collidable = v)
    }

    /// Whether it blocks lines of sight.
    fn _blocks_view(&self, py: Python<'_>) -> bool {
        self.read(py, |e| e.blocks_view)
    }

    fn _set_blocks_view(&mut self, py: Python<'_>, v: bool) {
        self.write(py, |e| e.blocks_view = v)
    }

    /// Fill colour, `#rrggbb`.
    fn _color(&self, py: Python<'_>) -> String {
        self.read(py, |e| e.color.hex())
    }

    /// Sets the fill colour from `#rrggbb` or one of the simulator's colour names.
    fn _set_color(&mut self, py: Python<'_>, c: &str) -> PyResult<()> {
        let c = parse_color(c)?;
        self.write(py, |e| e.color = c);
        Ok(())
    }

    /// `("rectangle", length, width)`, `("circle", radius, 0)` or `("ring", inner, outer)`.
    fn _body(&self, py: Python<'_>) -> (&'static str, f64, f64) {
        self.read(py, |e| match e.body {
            Body::Rectangle { size } => ("rectangle", size.x, size.y),
            Body::Circle { radius } => ("circle", radius, 0.0),
            Body::Ring {
                inner_radius,
                outer_radius,
            } => ("ring", inner_radius, outer_radius),
        })
    }

    /// The four corners of a rectangle, counter-clockwise from front-left, or `None`.
    fn _corners(&self, py: Python<'_>) -> Option<Vec<(f64, f64)>> {
        self.read(py, |e| match e.shape() {
            nearmiss_sim::Shape::Box(b) => Some(b.corners().iter().map(|p| (p.x, p.y)).collect()),
            _ => None,
        })
    }

    /// Advances this entity alone by `dt` seconds (CARLO's `Entity.tick`).
    fn tick(&mut self, py: Python<'_>, dt: f64) -> PyResult<()> {
        let dt = positive("dt", dt)?;
        self.write(py, |e| {
            if let Some(m) = &mut e.motion {
                m.tick(&mut e.pose, dt);
            }
        });
        Ok(())
    }

    /// Whether the two shapes overlap (touching counts).
    fn _collides_with(&self, py: Python<'_>, other: &SimEntity) -> bool {
        let (a, b) = (self.read(py, |e| e.shape()), other.read(py, |e| e.shape()));
        geometry::intersects(&a, &b)
    }

    /// Whether the point lies in (or on) the shape.
    fn _contains_point(&self, py: Python<'_>, x: f64, y: f64) -> bool {
        self.read(py, |e| {
            geometry::point_distance(Point::new(x, y), &e.shape()) == 0.0
        })
    }

    /// Distance between the two shapes, metres (0 when they overlap).
    fn _distance_to(&self, py: Python<'_>, other: &SimEntity) -> f64 {
        let (a, b) = (self.read(py, |e| e.shape()), other.read(py, |e| e.shape()));
        geometry::distance(&a, &b)
    }

    /// Distance from the shape to a point, metres (0 inside).
    fn _distance_to_point(&self, py: Python<'_>, x: f64, y: f64) -> f64 {
        self.read(py, |e| {
            geometry::point_distance(Point::new(x, y), &e.shape())
        })
    }

    /// Makes this (detached) entity a copy of `other`'s state.
    fn _assign(&mut self, py: Python<'_>, other: &SimEntity) -> PyResult<()> {
        if let Slot::Attached { .. } = self.slot {
            return Err(PyValueError::new_err(
                "this entity is in a world: it cannot be rebuilt",
            ));
        }
        self.slot = Slot::Detached(Box::new(other.snapshot(py)));
        Ok(())
    }

    /// Takes the entity out of its world, keeping its state (used by `World.reset`).
    fn _detach(&mut self, py: Python<'_>) {
        if let Slot::Attached { .. } = self.slot {
            self.slot = Slot::Detached(Box::new(self.snapshot(py)));
        }
    }
}

/// The CARLO-style world (base of `nearmiss.sim.World`).
#[pyclass(module = "nearmiss._nearmiss")]
pub struct SimWorld {
    world: World,
    gif: Option<GifRecorder>,
}

fn opts(ppm: f64, antialias: bool) -> RenderOptions {
    RenderOptions {
        pixels_per_metre: ppm,
        antialias,
        ..RenderOptions::default()
    }
}

#[pymethods]
impl SimWorld {
    #[new]
    fn new(dt: f64, width: f64, height: f64) -> PyResult<Self> {
        Ok(Self {
            world: World::new(
                positive("dt", dt)?,
                positive("width", width)?,
                positive("height", height)?,
            ),
            gif: None,
        })
    }

    /// Adds a detached entity; from now on its state lives in this world. Returns its index.
    fn add(slf: &Bound<'_, Self>, entity: &Bound<'_, SimEntity>) -> PyResult<usize> {
        let mut ent = entity.borrow_mut();
        let e = match &ent.slot {
            Slot::Detached(e) => (**e).clone(),
            Slot::Attached { .. } => {
                return Err(PyValueError::new_err(
                    "this entity is already in a world; add a copy (entity.copy()) instead",
                ))
            }
        };
        let id = slf.borrow_mut().world.add(e);
        ent.slot = Slot::Attached {
            world: slf.clone().unbind(),
            id,
        };
        Ok(id.0)
    }

    /// Advances every movable entity by `dt` under its held control.
    fn tick(&mut self) -> PyResult<()> {
        guard("tick", || {
            self.world.tick();
            Ok(())
        })
    }

    /// Simulated time, seconds.
    #[getter]
    fn t(&self) -> f64 {
        self.world.t
    }

    #[setter]
    fn set_t(&mut self, t: f64) -> PyResult<()> {
        self.world.t = finite("t", t)?;
        Ok(())
    }

    /// Time step, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.world.dt
    }

    #[setter]
    fn set_dt(&mut self, dt: f64) -> PyResult<()> {
        self.world.dt = positive("dt", dt)?;
        Ok(())
    }

    /// Width, metres.
    #[getter]
    fn width(&self) -> f64 {
        self.world.width
    }

    /// Height, metres.
    #[getter]
    fn height(&self) -> f64 {
        self.world.height
    }

    /// CARLO's `collision_exists`: whether entity `index` collides with anything, or (with
    /// `None`) whether any movable entity collides with anything.
    #[pyo3(signature = (index=None))]
    fn _collision_exists(&self, index: Option<usize>) -> PyResult<bool> {
        if let Some(i) = index {
            self.check(i)?;
        }
        Ok(self.world.collision_exists(index.map(EntityId)))
    }

    /// Every colliding pair of indices (i < j).
    fn _colliding_pairs(&self) -> Vec<(usize, usize)> {
        self.world
            .colliding_pairs()
            .into_iter()
            .map(|(a, b)| (a.0, b.0))
            .collect()
    }

    /// Whether entity `target` is visible from entity `observer` (see `nearmiss_sim::World::
    /// is_visible`), optionally within `range` metres and `half_angle` radians of its heading.
    #[pyo3(signature = (observer, target, range=None, half_angle=None))]
    fn _is_visible(
        &self,
        observer: usize,
        target: usize,
        range: Option<f64>,
        half_angle: Option<f64>,
    ) -> PyResult<bool> {
        self.check(observer)?;
        self.check(target)?;
        let fov = match (range, half_angle) {
            (None, None) => None,
            (r, h) => Some(nearmiss_sim::FieldOfView {
                range: r.unwrap_or(f64::INFINITY),
                half_angle: h.unwrap_or(std::f64::consts::PI),
            }),
        };
        Ok(self
            .world
            .is_visible(EntityId(observer), EntityId(target), fov.as_ref()))
    }

    /// The world drawn top-down, `(height, width, 3)` uint8 RGB.
    fn _render<'py>(&self, py: Python<'py>, ppm: f64) -> PyResult<Bound<'py, PyArray3<u8>>> {
        guard("render", || {
            crate::convert::render_rgb(py, &self.world, ppm)
        })
    }

    /// PNG bytes.
    fn _png<'py>(&self, py: Python<'py>, ppm: f64) -> PyResult<Bound<'py, PyBytes>> {
        let png = guard("render", || {
            render_png(&self.world, &opts(ppm, true))
                .map_err(|e| PyValueError::new_err(e.to_string()))
        })?;
        Ok(PyBytes::new(py, &png))
    }

    /// SVG text.
    fn _svg(&self, ppm: f64) -> PyResult<String> {
        positive("ppm", ppm)?;
        guard("render", || Ok(render_svg(&self.world, &opts(ppm, true))))
    }

    /// Appends the current picture to the GIF being recorded (starting one if needed).
    fn _gif_push(&mut self, ppm: f64, delay_cs: u16) -> PyResult<()> {
        let world = &self.world;
        let gif = self
            .gif
            .get_or_insert_with(|| GifRecorder::new(opts(ppm, false), delay_cs));
        guard("render", || {
            gif.push(world)
                .map_err(|e| PyValueError::new_err(e.to_string()))
        })
    }

    /// Frames recorded so far.
    #[getter]
    fn _gif_frames(&self) -> usize {
        self.gif.as_ref().map_or(0, |g| g.frames())
    }

    /// Encodes the recorded frames as an animated GIF and starts afresh.
    fn _gif_finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let gif = self.gif.take().ok_or_else(|| {
            PyValueError::new_err("no frames recorded: call record_frame() after each tick first")
        })?;
        let bytes = guard("render", || {
            gif.finish()
                .map_err(|e| PyValueError::new_err(e.to_string()))
        })?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// Number of entities.
    fn __len__(&self) -> usize {
        self.world.entities().len()
    }
}

impl SimWorld {
    fn check(&self, i: usize) -> PyResult<()> {
        if i < self.world.entities().len() {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!(
                "entity index {i} is not in this world ({} entities)",
                self.world.entities().len()
            )))
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<SimEntity>()?;
    m.add_class::<SimWorld>()?;
    Ok(())
}
