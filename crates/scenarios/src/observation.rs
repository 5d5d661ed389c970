//! Observations: a fixed-layout vector of named components, plus the same facts in structured
//! form for rule-based experts.
//!
//! Components are `ego.FIELD` or `VEHICLE.FIELD` (a vehicle named in the scenario file) with
//! FIELD one of `x`, `y`, `vx`, `vy`, `speed`, `heading`, and for vehicles also `visible`
//! (1 when seen, 0 when hidden or absent) and `dx`, `dy`, `dvx`, `dvy` (position and velocity
//! relative to the ego's, world axes: what an ego-centred sensor measures); `ego.progress` is the
//! arc length along the ego's route and `t` the time in seconds. A hidden vehicle is *masked* (its terms read 0) and
//! flagged (`visible` = 0), never dropped, so the layout is the same at every step.
//! Noise is added to other vehicles' positions and velocities (speed is the norm of the noisy
//! velocity); heading is observed without noise. The ego observes itself exactly.

use nearmiss_sim::geometry::Point;

/// A physical quantity of a vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Field {
    /// x, metres.
    X,
    /// y, metres.
    Y,
    /// x velocity, m/s.
    Vx,
    /// y velocity, m/s.
    Vy,
    /// Speed, m/s.
    Speed,
    /// Heading, radians in [0, 2π).
    Heading,
    /// 1 if observed, 0 if hidden or absent (vehicles only).
    Visible,
    /// Arc length along the route, metres (ego only).
    Progress,
    /// x relative to the ego, metres (vehicles only).
    Dx,
    /// y relative to the ego, metres (vehicles only).
    Dy,
    /// x velocity relative to the ego's, m/s (vehicles only).
    Dvx,
    /// y velocity relative to the ego's, m/s (vehicles only).
    Dvy,
}

impl Field {
    /// Whether the field is relative to the ego (and so undefined for the ego itself).
    fn relative(self) -> bool {
        matches!(self, Field::Dx | Field::Dy | Field::Dvx | Field::Dvy)
    }
}

/// One observation component.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    /// A field of the ego.
    Ego(Field),
    /// A field of the vehicle with this index in the scenario's `vehicles`.
    Vehicle(usize, Field),
    /// Simulated time, seconds.
    Time,
}

impl Component {
    /// Parses `ego.x`, `ado.visible`, `t`, … against the scenario's vehicle names.
    pub fn parse(name: &str, vehicles: &[&str]) -> Result<Self, String> {
        if name == "t" {
            return Ok(Component::Time);
        }
        let expected = "expected `t`, `ego.FIELD` or `VEHICLE.FIELD` with FIELD one of x, y, vx, vy, speed, heading, visible, dx, dy, dvx, dvy (vehicles), progress (ego)";
        let Some((who, field)) = name.split_once('.') else {
            return Err(format!("observation component {name:?}: {expected}"));
        };
        let field = match field {
            "x" => Field::X,
            "y" => Field::Y,
            "vx" => Field::Vx,
            "vy" => Field::Vy,
            "speed" => Field::Speed,
            "heading" => Field::Heading,
            "visible" => Field::Visible,
            "progress" => Field::Progress,
            "dx" => Field::Dx,
            "dy" => Field::Dy,
            "dvx" => Field::Dvx,
            "dvy" => Field::Dvy,
            _ => {
                return Err(format!(
                    "observation component {name:?}: unknown field; {expected}"
                ))
            }
        };
        if who == "ego" {
            if field == Field::Visible {
                return Err(format!(
                    "observation component {name:?}: the ego is always visible; {expected}"
                ));
            }
            if field.relative() {
                return Err(format!(
                    "observation component {name:?}: relative fields are for other vehicles; {expected}"
                ));
            }
            return Ok(Component::Ego(field));
        }
        match vehicles.iter().position(|v| *v == who) {
            Some(_) if field == Field::Progress => Err(format!(
                "observation component {name:?}: progress is an ego field; {expected}"
            )),
            Some(i) => Ok(Component::Vehicle(i, field)),
            None => Err(format!(
                "observation component {name:?}: no vehicle named {who:?} (vehicles: {vehicles:?})"
            )),
        }
    }
}

/// What is known of one vehicle at one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleObs {
    /// Centre, metres (noisy for other vehicles).
    pub position: Point,
    /// Velocity, m/s (noisy for other vehicles).
    pub velocity: Point,
    /// Norm of `velocity`, m/s.
    pub speed: f64,
    /// Heading, radians.
    pub heading: f64,
}

/// One observation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// The fixed-layout vector, in the scenario's component order.
    pub values: Vec<f32>,
    /// Simulated time, seconds.
    pub t: f64,
    /// The ego (exact).
    pub ego: VehicleObs,
    /// Arc length of the ego along its route, metres.
    pub ego_progress: f64,
    /// Every scenario vehicle: `Some` when observed, `None` when hidden or absent.
    pub vehicles: Vec<Option<VehicleObs>>,
    /// One image per camera of the scenario, in its order (empty without cameras).
    pub images: Vec<nearmiss_camera::Image>,
}

impl Observation {
    /// Rewrites `values` from the structured fields.
    pub fn fill_values(&mut self, layout: &[Component]) {
        // Written in place (the length is the layout's after the first call): a `push` per
        // component checked the capacity each time, at every environment step.
        self.values.resize(layout.len(), 0.0);
        let (ego, vehicles) = (&self.ego, &self.vehicles);
        for (dst, c) in self.values.iter_mut().zip(layout) {
            let v = match *c {
                Component::Time => self.t,
                Component::Ego(f) => field(ego, f, self.ego_progress),
                // Hidden or absent: every term reads 0, `visible` too.
                Component::Vehicle(i, f) => match &vehicles[i] {
                    None => 0.0,
                    Some(_) if f == Field::Visible => 1.0,
                    Some(o) if f.relative() => relative(o, ego, f),
                    Some(o) => field(o, f, 0.0),
                },
            };
            *dst = v as f32;
        }
    }
}

fn field(o: &VehicleObs, f: Field, progress: f64) -> f64 {
    match f {
        Field::X => o.position.x,
        Field::Y => o.position.y,
        Field::Vx => o.velocity.x,
        Field::Vy => o.velocity.y,
        Field::Speed => o.speed,
        Field::Heading => o.heading,
        Field::Visible => 1.0,
        Field::Progress => progress,
        // Relative fields need the ego: see `relative`.
        Field::Dx | Field::Dy | Field::Dvx | Field::Dvy => 0.0,
    }
}

/// A relative field of `o` seen from `ego`.
fn relative(o: &VehicleObs, ego: &VehicleObs, f: Field) -> f64 {
    match f {
        Field::Dx => o.position.x - ego.position.x,
        Field::Dy => o.position.y - ego.position.y,
        Field::Dvx => o.velocity.x - ego.velocity.x,
        Field::Dvy => o.velocity.y - ego.velocity.y,
        _ => field(o, f, 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_components() {
        let v = ["ado", "truck"];
        assert_eq!(Component::parse("ego.y", &v), Ok(Component::Ego(Field::Y)));
        assert_eq!(
            Component::parse("truck.visible", &v),
            Ok(Component::Vehicle(1, Field::Visible))
        );
        assert_eq!(Component::parse("t", &v), Ok(Component::Time));
        assert!(Component::parse("ego.visible", &v).is_err());
        assert!(Component::parse("ado.progress", &v).is_err());
        assert_eq!(
            Component::parse("ado.dvy", &v),
            Ok(Component::Vehicle(0, Field::Dvy))
        );
        assert!(Component::parse("ego.dy", &v).is_err());
        assert!(Component::parse("bus.x", &v)
            .unwrap_err()
            .contains("no vehicle named \"bus\""));
        assert!(Component::parse("ado.z", &v)
            .unwrap_err()
            .contains("unknown field"));
        assert!(Component::parse("adox", &v).is_err());
    }

    #[test]
    fn hidden_vehicles_are_masked_and_flagged() {
        let layout = [
            Component::Vehicle(0, Field::Visible),
            Component::Vehicle(0, Field::X),
            Component::Ego(Field::Y),
        ];
        let mut o = Observation {
            vehicles: vec![None],
            ego: VehicleObs {
                position: Point::new(1.0, 2.0),
                ..Default::default()
            },
            ..Default::default()
        };
        o.fill_values(&layout);
        assert_eq!(o.values, vec![0.0, 0.0, 2.0]);
        o.vehicles[0] = Some(VehicleObs {
            position: Point::new(7.0, 0.0),
            ..Default::default()
        });
        o.fill_values(&layout);
        assert_eq!(o.values, vec![1.0, 7.0, 2.0]);
    }

    #[test]
    fn relative_fields_subtract_the_ego() {
        let layout = [
            Component::Vehicle(0, Field::Dx),
            Component::Vehicle(0, Field::Dy),
            Component::Vehicle(0, Field::Dvy),
        ];
        let mut o = Observation {
            vehicles: vec![None],
            ego: VehicleObs {
                position: Point::new(24.0, 50.0),
                velocity: Point::new(0.0, 10.0),
                ..Default::default()
            },
            ..Default::default()
        };
        o.fill_values(&layout);
        assert_eq!(o.values, vec![0.0, 0.0, 0.0], "hidden: masked");
        o.vehicles[0] = Some(VehicleObs {
            position: Point::new(20.0, 62.5),
            velocity: Point::new(0.0, 14.0),
            ..Default::default()
        });
        o.fill_values(&layout);
        assert_eq!(o.values, vec![-4.0, 12.5, 4.0]);
    }
}
