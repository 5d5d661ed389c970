//! `CameraModelCore`: a camera model directory (`nearmiss train-il --camera`) loaded against a
//! scenario, its features and its branches' actions on the Gymnasium env's `Dict`
//! observations. Wrapped by `nearmiss.load_camera_model` (`nearmiss/camera.py`).

use crate::guard;
use crate::scenario::PyScenario;
use nearmiss_hreil::camera_model::CameraModel;
use nearmiss_hreil::ModelError;
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A loaded camera model.
#[pyclass(module = "nearmiss._nearmiss", frozen)]
pub struct CameraModelCore {
    model: CameraModel,
}

impl CameraModelCore {
    /// The state and images of one observation, checked against the card's shapes.
    fn checked<'a>(
        &self,
        state: &'a PyReadonlyArray1<'_, f32>,
        images: &'a [PyReadonlyArrayDyn<'_, u8>],
    ) -> PyResult<(&'a [f32], Vec<&'a [u8]>)> {
        let card = &self.model.card;
        let state = state
            .as_slice()
            .map_err(|_| PyValueError::new_err("the state must be a contiguous float32 vector"))?;
        if state.len() != card.shape.state_inputs {
            return Err(PyValueError::new_err(format!(
                "the state has {} values, the model takes {} ({})",
                state.len(),
                card.shape.state_inputs,
                card.observation.join(" ")
            )));
        }
        if images.len() != card.cameras.len() {
            return Err(PyValueError::new_err(format!(
                "{} images given, the model takes one per camera: {}",
                images.len(),
                card.cameras
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let mut out = Vec::with_capacity(images.len());
        for ((im, shape), camera) in images.iter().zip(&card.shape.images).zip(&card.cameras) {
            let want = [shape.height, shape.width, shape.channels];
            if im.shape() != want {
                return Err(PyValueError::new_err(format!(
                    "camera {}'s image has shape {:?}, the model takes {want:?} uint8",
                    camera.name,
                    im.shape()
                )));
            }
            out.push(im.as_slice().map_err(|_| {
                PyValueError::new_err(format!(
                    "camera {}'s image must be C-contiguous",
                    camera.name
                ))
            })?);
        }
        Ok((state, out))
    }

    fn branch(&self, mode: &str) -> PyResult<usize> {
        let card = &self.model.card;
        card.branches.iter().position(|b| b == mode).ok_or_else(|| {
            PyValueError::new_err(format!(
                "the model has no branch {mode:?}; it has {}",
                card.branches.join(", ")
            ))
        })
    }
}

#[pymethods]
impl CameraModelCore {
    /// Loads the camera model in `directory` for `scenario`, refusing one made for other
    /// cameras, another scenario or torn weights (`ValueError`), or unreadable files
    /// (`OSError`).
    #[new]
    fn new(scenario: &PyScenario, directory: PathBuf) -> PyResult<Self> {
        let model = guard("loading a camera model", || {
            CameraModel::load(&directory, &scenario.inner).map_err(|e| match &e {
                ModelError::Io { .. } => PyOSError::new_err(e.to_string()),
                _ => PyValueError::new_err(e.to_string()),
            })
        })?;
        Ok(Self { model })
    }

    /// Branch names (the modes, or `il`).
    #[getter]
    fn branches(&self) -> Vec<String> {
        self.model.card.branches.clone()
    }

    /// Camera names, in the observation's order.
    #[getter]
    fn cameras(&self) -> Vec<String> {
        self.model
            .card
            .cameras
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }

    /// Length of the features.
    #[getter]
    fn feature_count(&self) -> usize {
        self.model.card.shape.features()
    }

    /// The card, as JSON.
    #[getter]
    fn card_json(&self) -> String {
        serde_json::to_string(&self.model.card).unwrap_or_default()
    }

    /// The features of one observation: the state `(state_dim,)` float32 and one uint8 image
    /// `(H, W, C)` per camera.
    fn features<'py>(
        &self,
        py: Python<'py>,
        state: PyReadonlyArray1<'py, f32>,
        images: Vec<PyReadonlyArrayDyn<'py, u8>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let (s, ims) = self.checked(&state, &images)?;
        let f = guard("camera features", || Ok(self.model.features_of(s, &ims)))?;
        Ok(PyArray1::from_vec(py, f))
    }

    /// Branch `mode`'s action `[steering, acceleration]` (float32) on one observation.
    fn act<'py>(
        &self,
        py: Python<'py>,
        state: PyReadonlyArray1<'py, f32>,
        images: Vec<PyReadonlyArrayDyn<'py, u8>>,
        mode: &str,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let branch = self.branch(mode)?;
        let (s, ims) = self.checked(&state, &images)?;
        let c = guard("camera action", || {
            let f = self.model.features_of(s, &ims);
            Ok(self.model.action(&f, branch))
        })?;
        Ok(PyArray1::from_vec(
            py,
            vec![c.steering as f32, c.acceleration as f32],
        ))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<CameraModelCore>()?;
    Ok(())
}
