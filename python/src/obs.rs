//! Observations across the boundary: the state vector alone (a float32 array) for scenarios
//! without cameras, or a dict `{"state": …, "<camera>": …}` for scenarios with cameras; and
//! the copies of them that the vector environments keep across an auto-reset. (Their batched
//! form is in [`crate::buffers`].)

use nearmiss_camera::{Image, ImageKind};
use nearmiss_scenarios::{Observation, Scenario};
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

/// One camera of the observation: its key, kind and `(height, width, channels)`.
#[derive(Clone, Debug)]
pub struct CameraKey {
    pub name: String,
    pub kind: ImageKind,
    pub shape: [usize; 3],
}

/// What an observation of a scenario is made of.
#[derive(Clone, Debug)]
pub struct ObsSpec {
    /// Length of the state vector.
    pub state_dim: usize,
    /// The cameras, in the scenario's order (empty: the observation is the state vector).
    pub cameras: Vec<CameraKey>,
}

impl ObsSpec {
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            state_dim: scenario.layout.len(),
            cameras: scenario
                .cameras
                .iter()
                .map(|c| CameraKey {
                    name: c.name.clone(),
                    kind: c.kind,
                    shape: c.shape(),
                })
                .collect(),
        }
    }

    /// Whether observations are dicts.
    pub fn has_cameras(&self) -> bool {
        !self.cameras.is_empty()
    }
}

/// Writes an image's elements into `out` (bytes for `uint8` images).
pub(crate) fn copy_u8(image: &Image, out: &mut [u8]) {
    out.copy_from_slice(&image.data);
}

/// Writes a depth image's little-endian float32 bytes into `out`.
pub(crate) fn copy_f32(image: &Image, out: &mut [f32]) {
    debug_assert_eq!(image.data.len(), out.len() * 4);
    for (o, b) in out.iter_mut().zip(image.data.chunks_exact(4)) {
        *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
}

/// One image as a fresh `(height, width, channels)` array of its dtype.
fn image_array<'py>(py: Python<'py>, key: &CameraKey, image: &Image) -> Bound<'py, PyAny> {
    assert_eq!(
        image.shape(),
        key.shape,
        "camera {:?}: image shape",
        key.name
    );
    match key.kind.dtype() {
        "float32" => {
            let a = unsafe { PyArray3::<f32>::new(py, key.shape, false) };
            // SAFETY: a new C-contiguous array that nothing else refers to.
            copy_f32(image, unsafe { a.as_slice_mut() }.expect("contiguous"));
            a.into_any()
        }
        _ => {
            let a = unsafe { PyArray3::<u8>::new(py, key.shape, false) };
            // SAFETY: as above.
            copy_u8(image, unsafe { a.as_slice_mut() }.expect("contiguous"));
            a.into_any()
        }
    }
}

/// A Python observation: the state vector as a float32 array without cameras, else a dict
/// `{"state": array, "<camera>": (H, W, C) array, …}` in the scenario's camera order.
pub fn observation<'py>(
    py: Python<'py>,
    spec: &ObsSpec,
    values: &[f32],
    images: &[Image],
) -> PyResult<Bound<'py, PyAny>> {
    let state = PyArray1::from_slice(py, values).into_any();
    if !spec.has_cameras() {
        return Ok(state);
    }
    assert_eq!(images.len(), spec.cameras.len(), "one image per camera");
    let d = PyDict::new(py);
    d.set_item(intern!(py, "state"), state)?;
    for (key, image) in spec.cameras.iter().zip(images) {
        d.set_item(PyString::new(py, &key.name), image_array(py, key, image))?;
    }
    Ok(d.into_any())
}

/// [`observation`] of an [`Observation`].
pub fn of<'py>(py: Python<'py>, spec: &ObsSpec, obs: &Observation) -> PyResult<Bound<'py, PyAny>> {
    observation(py, spec, &obs.values, &obs.images)
}

/// A copy of an observation's state vector and images, kept across an auto-reset (the
/// buffers are reused from one episode end to the next).
#[derive(Clone, Debug, Default)]
pub struct Snapshot {
    pub values: Vec<f32>,
    pub images: Vec<Image>,
}

impl Snapshot {
    /// Overwrites the copy with `obs`.
    pub fn copy_from(&mut self, obs: &Observation) {
        self.values.clear();
        self.values.extend_from_slice(&obs.values);
        if self.images.len() != obs.images.len() {
            self.images.clone_from(&obs.images);
            return;
        }
        for (dst, src) in self.images.iter_mut().zip(&obs.images) {
            dst.kind = src.kind;
            dst.width = src.width;
            dst.height = src.height;
            dst.data.clear();
            dst.data.extend_from_slice(&src.data);
        }
    }

    /// The Python observation of the copy.
    pub fn to_py<'py>(&self, py: Python<'py>, spec: &ObsSpec) -> PyResult<Bound<'py, PyAny>> {
        observation(py, spec, &self.values, &self.images)
    }
}
