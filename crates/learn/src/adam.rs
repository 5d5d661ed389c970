//! Adam (Kingma & Ba) over a flat parameter vector, for the hand-written trainers (PPO's
//! actor-critic and the CoIL network).

use serde::{Deserialize, Serialize};

/// Adam (Kingma & Ba) as PyTorch computes it, with CleanRL's ε = 1e-5 (also burn's
/// default: the same update as the `AdamConfig::new()` the CoIL trainer used before).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// First-moment estimates.
    pub m: Vec<f32>,
    /// Second-moment estimates.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    const BETA1: f64 = 0.9;
    const BETA2: f64 = 0.999;
    const EPS: f32 = 1e-5;

    /// Fresh moments for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// One step of size `lr` along `grad`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32], lr: f64) {
        self.t += 1;
        let (b1, b2) = (Self::BETA1 as f32, Self::BETA2 as f32);
        let bc1 = 1.0 - Self::BETA1.powi(self.t as i32);
        let bc2_sqrt = (1.0 - Self::BETA2.powi(self.t as i32)).sqrt() as f32;
        let step = (lr / bc1) as f32;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step * *m / (v.sqrt() / bc2_sqrt + Self::EPS);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam's first step moves every parameter by about the learning rate against its
    /// gradient's sign (the bias corrections cancel the moments' zero start).
    #[test]
    fn adam_first_step_is_the_learning_rate() {
        let mut p = vec![1.0f32, 1.0, 1.0];
        let mut adam = Adam::new(3);
        adam.step(&mut p, &[0.5, -2.0, 0.0], 0.01);
        assert!((p[0] - 0.99).abs() < 1e-4 && (p[1] - 1.01).abs() < 1e-4 && p[2] == 1.0);
    }
}
