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
}

impl<P: Policy + ?Sized> Policy for Box<P> {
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
