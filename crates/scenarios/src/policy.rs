//! The `Policy` trait, shared by rule-based experts and (later) learned networks.

use crate::observation::Observation;
use crate::rng::Rng;
use nearmiss_sim::Control;

/// Maps observations to low-level actions (steering, acceleration).
pub trait Policy: Send {
    /// Called at the start of every episode, with the policy's own generator for the episode.
    fn reset(&mut self, rng: &mut Rng);
    /// The action for this observation. Draws (per-step perturbations) come from `rng`.
    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control;
    /// Sees an observation while another policy drives (a mode switcher's inactive modes), so
    /// that memory such as reaction timers stays current. The default acts and discards the
    /// action (drawing from `rng` as acting would); stateless policies override it to do nothing.
    fn observe(&mut self, obs: &Observation, rng: &mut Rng) {
        let _ = self.act(obs, rng);
    }
    /// The per-episode draws `reset` makes (a rule-based expert's reaction time, …), as
    /// coordinates of the episode's situation θ for stress testing ([`crate::params`]); none by
    /// default.
    fn parameters(&self) -> Vec<crate::params::Parameter> {
        Vec::new()
    }
    /// [`Policy::reset`] with those draws given as unit values (one per
    /// [`Policy::parameters`]) instead of drawn; the default ignores them.
    fn reset_with(&mut self, rng: &mut Rng, units: &[f64]) {
        let _ = units;
        self.reset(rng);
    }
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn parameters(&self) -> Vec<crate::params::Parameter> {
        (**self).parameters()
    }
    fn reset_with(&mut self, rng: &mut Rng, units: &[f64]) {
        (**self).reset_with(rng, units)
    }
    fn reset(&mut self, rng: &mut Rng) {
        (**self).reset(rng)
    }
    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control {
        (**self).act(obs, rng)
    }
    fn observe(&mut self, obs: &Observation, rng: &mut Rng) {
        (**self).observe(obs, rng)
    }
}

/// A policy whose actions are perturbed, for demonstrations with noise injected (DART,
/// Laskey et al. 2017): driven by it while the clean expert labels each state (`nearmiss
/// collect --driver noisy:SD:MODE`), the demonstrations hold the small errors a learned mode
/// makes, each labelled with the expert's correction. Steering errors give Merge's lateral
/// recoveries; acceleration errors (`noisy:SD,ACCEL_SD:MODE`) the speeds a learned mode reaches
/// when it smooths an expert's sharp go/brake rule (Cross Traffic's creep to the corner).
///
/// Each channel's error is a bias drawn once per episode plus white noise drawn every step,
/// both normal with the channel's standard deviation. Each channel draws from a stream of its
/// own, so the wrapped policy draws what it would unperturbed, and adding acceleration noise
/// leaves the steering errors as they were.
#[derive(Debug)]
pub struct ActionNoise<P> {
    inner: P,
    steering: Channel,
    acceleration: Channel,
}

/// One perturbed action channel: its standard deviation, this episode's bias and its stream.
#[derive(Debug)]
struct Channel {
    sd: f64,
    bias: f64,
    rng: Option<Rng>,
}

impl Channel {
    fn new(sd: f64) -> Self {
        Self {
            sd,
            bias: 0.0,
            rng: None,
        }
    }

    /// Starts an episode on the policy's stream `rng`, offset by `tag` so that no two
    /// channels (nor the wrapped policy) share draws.
    fn reset(&mut self, rng: &Rng, tag: u64) {
        let mut own = rng.clone();
        own.set_stream(rng.get_stream() ^ (tag << 40));
        own.set_word_pos(0);
        self.rng = Some(own);
        self.bias = self.normal();
    }

    fn normal(&mut self) -> f64 {
        use rand_distr::{Distribution, StandardNormal};
        if self.sd == 0.0 {
            return 0.0;
        }
        let z: f64 = StandardNormal.sample(self.rng.as_mut().expect("reset first"));
        self.sd * z
    }

    fn perturb(&mut self, value: f64) -> f64 {
        if self.sd == 0.0 {
            return value;
        }
        value + self.bias + self.normal()
    }
}

impl<P: Policy> ActionNoise<P> {
    /// `inner` with steering errors of standard deviation `steering_sd` (radians) and
    /// acceleration errors of `accel_sd` (m/s²).
    pub fn new(inner: P, steering_sd: f64, accel_sd: f64) -> Self {
        Self {
            inner,
            steering: Channel::new(steering_sd),
            acceleration: Channel::new(accel_sd),
        }
    }
}

impl<P: Policy> Policy for ActionNoise<P> {
    fn reset(&mut self, rng: &mut Rng) {
        self.steering.reset(rng, 1);
        self.acceleration.reset(rng, 2);
        self.inner.reset(rng);
    }

    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control {
        let u = self.inner.act(obs, rng);
        Control::new(
            self.steering.perturb(u.steering),
            self.acceleration.perturb(u.acceleration),
        )
    }

    fn observe(&mut self, obs: &Observation, rng: &mut Rng) {
        self.inner.observe(obs, rng);
    }
}
