//! # nearmiss-learn
//!
//! Networks and learners. It knows nothing of driving: it sees tensors.
//!
//! - [`network`]: the branched CoIL MLP (shared trunk, one branch per mode) and Eq. (1)'s loss.
//! - [`camera_network`]: the paper's CARLA network: convolutional encoders of the cameras and a
//!   dense encoder of the ego's state, concatenated, with the same branched heads;
//!   [`camera_imitation`] trains it from images on [`camera_gradient`]'s hand-written
//!   forward pass and gradient.
//! - [`imitation`]: training it from samples, with normalisation, a validation split, early
//!   stopping, checkpoints and resume, on [`branched_gradient`]'s hand-written gradient.
//! - [`inference`]: a fast hand-written forward pass over the trained weights.
//! - [`ppo`]: PPO for discrete actions over any vectorised environment (the high level), on
//!   [`actor_critic`]'s hand-written gradient.
//! - [`dense`], [`adam`]: the dense layers and the optimiser under both hand-written trainers.
//! - [`checkpoint`]: weights as safetensors, checkpoints, atomic writes.
//!
//! Both kinds of network are defined on burn (their layers, initialisation and safetensors
//! files) and train on the CPU on hand-written gradients checked against burn's autodiff: at
//! their size burn's dispatch cost more than the products, and burn-flex's convolutions were
//! slow on a CPU (the camera trainer's doc gives the measurements). burn's devices remain for
//! running a network elsewhere: the CPU default is [`default_device`] (burn's Flex backend);
//! the `cuda` feature adds `Device::cuda(0)`.

pub mod actor_critic;
pub mod adam;
pub mod bench;
pub mod branched_gradient;
pub mod camera_gradient;
pub mod camera_imitation;
pub mod camera_network;
pub mod checkpoint;
pub mod dense;
pub mod error;
pub mod imitation;
pub mod inference;
pub mod network;
pub mod ppo;

pub use error::LearnError;
pub use imitation::{
    train, Checkpointing, Dataset, EpochLog, Heads, Normalizer, Progress, TrainConfig, Trained,
};
pub use inference::{load_inference, BatchScratch, InferenceMlp};
pub use network::{BranchedMlp, NetworkShape};

/// The device training uses by default: burn's Flex CPU backend.
pub fn default_device() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}
