//! A loaded scenario: the validated file plus what is derived from it once (routes, the
//! observation layout, the experts' context). The five built-ins are embedded in the binary.

use crate::camera_spec::CameraSetup;
use crate::expert::{Expert, ExpertContext, ModeSwitcher, SwitchRule};
use crate::observation::Component;
use crate::policy::{ActionNoise, Policy};
use crate::route::Route;
use crate::spec::{ScenarioSpec, SpecError};
use nearmiss_camera::{Ground, ImageKind};
use nearmiss_sim::geometry::Point;
use std::path::Path;
use std::sync::Arc;

/// The built-in scenario files, by name.
pub const BUILTIN: [(&str, &str); 5] = [
    (
        "cross-traffic",
        include_str!("../../../scenarios/cross-traffic.toml"),
    ),
    (
        "halting-car",
        include_str!("../../../scenarios/halting-car.toml"),
    ),
    (
        "wrong-direction",
        include_str!("../../../scenarios/wrong-direction.toml"),
    ),
    (
        "unprotected-turn",
        include_str!("../../../scenarios/unprotected-turn.toml"),
    ),
    ("merge", include_str!("../../../scenarios/merge.toml")),
];

/// The built-in camera variants (the paper's CARLA observations), by name: the first four
/// observe ego location and velocity plus a front detection image, Merge ego location and
/// velocity plus RGB front, right-front and right images.
pub const CAMERA_VARIANTS: [(&str, &str); 5] = [
    (
        "cross-traffic-camera",
        include_str!("../../../scenarios/cameras/cross-traffic-camera.toml"),
    ),
    (
        "halting-car-camera",
        include_str!("../../../scenarios/cameras/halting-car-camera.toml"),
    ),
    (
        "wrong-direction-camera",
        include_str!("../../../scenarios/cameras/wrong-direction-camera.toml"),
    ),
    (
        "unprotected-turn-camera",
        include_str!("../../../scenarios/cameras/unprotected-turn-camera.toml"),
    ),
    (
        "merge-camera",
        include_str!("../../../scenarios/cameras/merge-camera.toml"),
    ),
];

/// Every built-in, the five scenarios then their camera variants.
pub fn builtins() -> impl Iterator<Item = (&'static str, &'static str)> {
    BUILTIN.into_iter().chain(CAMERA_VARIANTS)
}

/// The largest steering noise `noisy:SD:MODE` accepts, radians: beyond a radian the "expert"
/// only drives in circles, and huge values overflow the steering to infinity.
pub const MAX_STEERING_NOISE: f64 = 1.0;

/// The largest acceleration noise `noisy:SD,ACCEL_SD:MODE` accepts, m/s²: beyond it the error
/// outweighs every scenario's whole acceleration range.
pub const MAX_ACCEL_NOISE: f64 = 5.0;

/// Why a policy name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PolicyNameError {
    /// Not a name this scenario knows.
    #[error("unknown policy {given:?}; expected one of {names}")]
    Unknown {
        /// What was given.
        given: String,
        /// The names accepted.
        names: String,
    },
    /// A malformed `noisy:SD:MODE`.
    #[error("policy {given:?}: {problem}")]
    Noisy {
        /// What was given.
        given: String,
        /// What is wrong and what was expected.
        problem: String,
    },
}

impl PolicyNameError {
    /// Always the user's: a name they typed.
    pub fn is_user_error(&self) -> bool {
        true
    }
}

/// A scenario ready to simulate.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file's content, validated.
    pub spec: ScenarioSpec,
    /// The TOML text it came from.
    pub source: String,
    /// Where it came from (`builtin:NAME` or a path).
    pub origin: String,
    /// Observation layout, in order.
    pub layout: Vec<Component>,
    /// The ego's route.
    pub route: Arc<Route>,
    /// Cameras observed beside the state vector, in the file's order.
    pub cameras: Vec<CameraSetup>,
    /// The name that keys its episodes' random streams: its own, or for a variant its base's,
    /// so that a variant's episode k is its base's episode k (common random numbers between
    /// policies that observe the same world differently).
    episodes_of: String,
    /// The ground's colours, for RGB cameras (drawn once per scenario).
    pub ground: Option<Arc<Ground>>,
    /// Its per-episode random parameters θ, in order ([`crate::params`]).
    pub parameters: Vec<crate::params::Parameter>,
    /// The situation every episode starts from, for a case file ([`crate::variant`]).
    pub case: Option<crate::variant::Case>,
    /// Where episodes' situations come from instead of the base distribution, for hard-case
    /// training ([`crate::params::Situations`]); `None` for the scenario as written.
    pub situations: Option<Arc<dyn crate::params::Situations>>,
    expert_ctx: Arc<ExpertContext>,
}

fn points(p: &[[crate::spec::Finite; 2]]) -> Vec<Point> {
    p.iter()
        .map(|q| Point::new(q[0].get(), q[1].get()))
        .collect()
}

impl Scenario {
    /// Builds a scenario from validated parts.
    ///
    /// A variant file (top-level `base = …`, see [`crate::variant`]) loads its base first: a
    /// built-in name, or a path relative to the variant's own file.
    pub fn from_source(source: &str, origin: &str) -> Result<Self, SpecError> {
        if crate::variant::is_variant(source) {
            let base = crate::variant::base_of(source).unwrap_or_default();
            let (base_source, base_origin) = Self::base_source(&base, origin)?;
            let (spec, case, recorded) =
                crate::variant::apply(source, origin, &base_source, &base_origin)?;
            let mut s = Self::from_spec(spec, recorded, origin);
            s.case = case;
            if let Some(base) = crate::variant::base_name(&base_source) {
                s.episodes_of = base;
            }
            return Ok(s);
        }
        let spec = ScenarioSpec::parse(source, origin)?;
        Ok(Self::from_spec(spec, source.to_string(), origin))
    }

    /// The text and origin of a variant's base.
    fn base_source(base: &str, origin: &str) -> Result<(String, String), SpecError> {
        if let Some((n, src)) = builtins().find(|(n, _)| *n == base) {
            return Ok((src.to_string(), format!("builtin:{n}")));
        }
        let dir = Path::new(origin).parent().unwrap_or(Path::new(""));
        let path = dir.join(base);
        let text = std::fs::read_to_string(&path).map_err(|e| SpecError {
            file: origin.to_string(),
            line: Some(1),
            column: None,
            message: format!(
                "base {base:?}: no such built-in scenario, and {} cannot be read ({e})",
                path.display()
            ),
        })?;
        Ok((text, path.display().to_string()))
    }

    /// The scenario of a validated spec; `source` is what files record of it.
    fn from_spec(spec: ScenarioSpec, source: String, origin: &str) -> Self {
        let names: Vec<&str> = spec.vehicles.iter().map(|v| v.name.as_str()).collect();
        let layout = spec
            .observation
            .components
            .iter()
            .map(|c| Component::parse(c, &names))
            .collect::<Result<Vec<_>, _>>()
            .expect("validated by ScenarioSpec::parse");
        let route = Arc::new(Route::new(points(&spec.ego.route)));
        let alternative_route = spec
            .ego
            .alternative_route
            .as_ref()
            .map(|r| Arc::new(Route::new(points(r))));
        let index = |n: &str| names.iter().position(|v| *v == n);
        let expert_ctx = Arc::new(ExpertContext {
            spec: spec.expert.clone(),
            route: Arc::clone(&route),
            alternative_route,
            watch: index(&spec.expert.watch).expect("validated"),
            front: spec.expert.front.as_deref().and_then(index),
            bounds: spec.action,
            dt: spec.dt.get(),
            wheelbase: 4.0,
        });
        let cameras: Vec<CameraSetup> = spec
            .observation
            .cameras
            .iter()
            .map(|c| c.setup().expect("validated by ScenarioSpec::check"))
            .collect();
        let ground = cameras
            .iter()
            .any(|c| c.kind == ImageKind::Rgb)
            .then(|| Arc::new(Ground::of(&crate::env::static_world(&spec))));
        Self {
            parameters: crate::params::parameters(&spec),
            case: None,
            situations: None,
            episodes_of: spec.name.clone(),
            spec,
            source,
            origin: origin.to_string(),
            layout,
            route,
            cameras,
            ground,
            expert_ctx,
        }
    }

    /// A built-in scenario by name.
    pub fn builtin(name: &str) -> Option<Result<Self, SpecError>> {
        builtins()
            .find(|(n, _)| *n == name)
            .map(|(n, src)| Self::from_source(src, &format!("builtin:{n}")))
    }

    /// A built-in name, or else a path to a scenario file.
    pub fn load(name_or_path: &str) -> Result<Self, SpecError> {
        if let Some(s) = Self::builtin(name_or_path) {
            return s;
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<&str> = builtins().map(|(n, _)| n).collect();
            return Err(SpecError {
                file: name_or_path.to_string(),
                line: None,
                column: None,
                message: format!(
                    "no such built-in scenario or file; built-ins: {}",
                    names.join(", ")
                ),
            });
        }
        let source = std::fs::read_to_string(path).map_err(|e| SpecError {
            file: name_or_path.to_string(),
            line: None,
            column: None,
            message: format!("cannot read the file: {e}"),
        })?;
        Self::from_source(&source, name_or_path)
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The name its episodes are keyed by ([`crate::rng::EpisodeKey`]): its own, or for a
    /// variant file its base's.
    pub fn episodes_of(&self) -> &str {
        &self.episodes_of
    }

    /// Number of driving modes.
    pub fn mode_count(&self) -> usize {
        self.spec.modes.len()
    }

    /// Observation component names, in layout order.
    pub fn component_names(&self) -> &[String] {
        &self.spec.observation.components
    }

    /// Index (in `spec.vehicles`) of the car whose path conflicts with the ego's.
    pub fn watch_index(&self) -> usize {
        self.expert_ctx.watch
    }

    /// The rule-based expert for mode `index`.
    pub fn expert(&self, index: usize) -> Expert {
        Expert::new(Arc::clone(&self.expert_ctx), self.spec.modes[index].clone())
    }

    /// The policy called `name`: a mode name (its expert), `random-mode` (a uniformly random
    /// mode every `decision_steps` steps), `hand-switch` (the file's hand-written rule) or
    /// `noisy:SD:MODE` (the mode's expert with steering errors of standard deviation SD
    /// radians, [`ActionNoise`]: demonstrations with noise injected) or `noisy:SD,ACCEL_SD:MODE`
    /// (also acceleration errors of ACCEL_SD m/s²).
    pub fn named_policy(&self, name: &str) -> Option<Box<dyn Policy>> {
        self.policy(name).ok()
    }

    /// [`Scenario::named_policy`], saying why a name is refused.
    ///
    /// # Errors
    /// A `noisy:SD[,ACCEL_SD]:MODE` whose SD is not in [0, [`MAX_STEERING_NOISE`]], whose
    /// ACCEL_SD is not in [0, [`MAX_ACCEL_NOISE`]] or whose mode is not the scenario's, or an
    /// unknown name.
    pub fn policy(&self, name: &str) -> Result<Box<dyn Policy>, PolicyNameError> {
        let steps = self.spec.decision_steps;
        if let Some(rest) = name.strip_prefix("noisy:") {
            let bad = |problem: String| PolicyNameError::Noisy {
                given: name.to_string(),
                problem,
            };
            let Some((sds, mode)) = rest.split_once(':') else {
                return Err(bad(
                    "expected noisy:SD:MODE or noisy:SD,ACCEL_SD:MODE".into()
                ));
            };
            let (sd, accel_sd) = sds.split_once(',').unwrap_or((sds, "0"));
            let sd = match sd.trim().parse::<f64>() {
                Ok(v) if (0.0..=MAX_STEERING_NOISE).contains(&v) => v,
                _ => {
                    return Err(bad(format!(
                        "the noise level SD must be a number of radians in [0, \
                         {MAX_STEERING_NOISE}], got {sd:?}"
                    )))
                }
            };
            let accel_sd = match accel_sd.trim().parse::<f64>() {
                Ok(v) if (0.0..=MAX_ACCEL_NOISE).contains(&v) => v,
                _ => {
                    return Err(bad(format!(
                        "the acceleration noise ACCEL_SD must be a number of m/s² in [0, \
                         {MAX_ACCEL_NOISE}], got {accel_sd:?}"
                    )))
                }
            };
            let Some(i) = self.spec.mode_index(mode) else {
                return Err(bad(format!(
                    "no mode named {mode:?}; expected one of: {}",
                    self.spec.mode_names().join(", ")
                )));
            };
            return Ok(Box::new(ActionNoise::new(self.expert(i), sd, accel_sd)));
        }
        let unknown = || PolicyNameError::Unknown {
            given: name.to_string(),
            names: self.policy_names().join(", "),
        };
        match name {
            "random-mode" => Ok(Box::new(ModeSwitcher::new(
                self.experts(),
                SwitchRule::Random,
                steps,
            ))),
            "hand-switch" => {
                let h = &self.spec.hand_switch;
                let rule = SwitchRule::Zone {
                    zone: h.zone,
                    near: h.near.map(|r| r.get()),
                    faster_than: h.faster_than.map(|f| f.get()),
                    watch: self.watch_index(),
                    inside: self.spec.mode_index(&h.inside).ok_or_else(unknown)?,
                    outside: self.spec.mode_index(&h.outside).ok_or_else(unknown)?,
                };
                Ok(Box::new(ModeSwitcher::new(self.experts(), rule, steps)))
            }
            _ => self
                .spec
                .mode_index(name)
                .map(|i| Box::new(self.expert(i)) as Box<dyn Policy>)
                .ok_or_else(unknown),
        }
    }

    /// Names accepted by [`Scenario::named_policy`].
    pub fn policy_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.spec.modes.iter().map(|m| m.name.clone()).collect();
        v.push("random-mode".into());
        v.push("hand-switch".into());
        v.push("noisy:SD:MODE".into());
        v.push("noisy:SD,ACCEL_SD:MODE".into());
        v
    }

    /// One expert per mode, in mode order.
    pub fn experts(&self) -> Vec<Expert> {
        (0..self.mode_count()).map(|i| self.expert(i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_load() {
        for (name, _) in builtins() {
            let s = Scenario::builtin(name)
                .unwrap()
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.name(), name);
            assert!(s.mode_count() >= 2);
        }
    }

    #[test]
    fn noisy_policies_perturb_what_they_are_told() {
        use crate::env::{Env, SettingChoice};
        use crate::episode::run_episodes;
        use crate::rng::{episode_rng, Process};
        let s = Arc::new(Scenario::load("merge").unwrap());
        for bad in [
            "noisy:-1:aggressive",
            "noisy:1e308:aggressive",
            "noisy:inf:aggressive",
            "noisy:x:aggressive",
            "noisy:0.1:nope",
            "noisy:0.1",
            "noisy:0.1,-1:aggressive",
            "noisy:0.1,9:aggressive",
            "noisy:0.1,x:aggressive",
            "noisy:0.1,nan:aggressive",
        ] {
            assert!(s.named_policy(bad).is_none(), "{bad}");
            let e = s.policy(bad).err().unwrap();
            assert!(matches!(e, PolicyNameError::Noisy { .. }), "{bad}: {e}");
        }
        let e = s.policy("noisy:-1:aggressive").err().unwrap().to_string();
        assert!(e.contains("must be a number of radians in [0, 1]"), "{e}");
        assert!(matches!(
            s.policy("nope").err().unwrap(),
            PolicyNameError::Unknown { .. }
        ));
        // No noise: the expert itself.
        let run = |name: &str| {
            let make = || s.named_policy(name).unwrap();
            run_episodes(&s, make, SettingChoice::Mixed, 3, 16).unwrap()
        };
        assert_eq!(run("noisy:0:aggressive"), run("aggressive"));
        // With noise, the same observation gets the expert's acceleration (its own draws are
        // untouched) and another steering angle.
        let mut env = Env::new(Arc::clone(&s), SettingChoice::Mixed);
        let obs = env.reset_episode(3, 0).clone();
        let act = |name: &str| {
            let mut p = s.named_policy(name).unwrap();
            let mut rng = episode_rng(3, "merge", 0, Process::Policy);
            p.reset(&mut rng);
            p.act(&obs, &mut rng)
        };
        let (clean, noisy) = (act("aggressive"), act("noisy:0.02:aggressive"));
        assert_eq!(clean.acceleration, noisy.acceleration);
        assert_ne!(clean.steering, noisy.steering);
        assert!((clean.steering - noisy.steering).abs() < 0.2);
        // Acceleration noise: zero is steering noise alone, draw for draw; otherwise both move.
        assert_eq!(run("noisy:0.02,0:aggressive"), run("noisy:0.02:aggressive"));
        let both = act("noisy:0.02,0.5:aggressive");
        assert_eq!(both.steering, noisy.steering);
        assert_ne!(both.acceleration, clean.acceleration);
        assert!((both.acceleration - clean.acceleration).abs() < 4.0);
        let e = s.policy("noisy:0,9:aggressive").err().unwrap().to_string();
        assert!(
            e.contains("ACCEL_SD must be a number of m/s² in [0, 5]"),
            "{e}"
        );
    }

    #[test]
    fn unknown_name_lists_builtins() {
        let e = Scenario::load("no-such-scenario").unwrap_err();
        assert!(e.to_string().contains("cross-traffic"));
    }
}
