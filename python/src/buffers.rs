//! The numpy arrays of a vector step's result, made once and refilled in place: the batch of
//! observations (state vectors and camera images), rewards, flags, and the info columns with
//! their `_key` masks. The stepping threads write through raw pointers ([`Ptr`]), each its own
//! rows, while the caller holds the GIL and the arrays.

use crate::convert;
use crate::obs::{copy_f32, copy_u8, ObsSpec};
use nearmiss_camera::Image;
use nearmiss_scenarios::{Setting, StepInfo};
use numpy::{PyArray1, PyArray2, PyArray4, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PySlice, PyString};

/// A raw pointer to a numpy array's data that the stepping threads write through, each thread
/// its own rows.
#[derive(Clone, Copy)]
pub struct Ptr<T>(*mut T);
// SAFETY: a `Ptr` is only used inside the vector core's `step` and `reset`, while the GIL-holding caller
// owns a reference to the array, and every row is written by exactly one thread.
unsafe impl<T> Send for Ptr<T> {}
unsafe impl<T> Sync for Ptr<T> {}

impl<T: Copy> Ptr<T> {
    /// # Safety
    /// `i` is in bounds and no other thread writes element `i` at the same time.
    #[inline]
    pub unsafe fn set(self, i: usize, v: T) {
        *self.0.add(i) = v;
    }
}

pub fn ptr<T: numpy::Element>(a: &Bound<'_, PyArray1<T>>) -> Ptr<T> {
    Ptr(a.data())
}

/// Bytes of a cache line on the machines we run on (x86-64 and arm64 servers).
const CACHE_LINE: usize = 64;

/// `len` zeros of `T` starting on a cache line: a view into a slightly larger array.
///
/// The stepping threads write their copies' entries side by side; with the chunks of copies
/// a multiple of 64 long (`AutoReset::step_parts`), no cache line is then written by two
/// threads at once (numpy's own arrays start 16 bytes into a line, so every chunk boundary
/// of every array was a line that the two cores' caches passed back and forth at each step).
fn zeros_on_line<'py, T: numpy::Element>(
    py: Python<'py>,
    len: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let size = std::mem::size_of::<T>().max(1);
    let pad = CACHE_LINE / size;
    let whole = PyArray1::<T>::zeros(py, len + pad, false);
    let misalignment = whole.data() as usize % CACHE_LINE;
    let skip = ((CACHE_LINE - misalignment) % CACHE_LINE) / size;
    whole.call_method1(
        intern!(py, "__getitem__"),
        (PySlice::new(py, skip as isize, (skip + len) as isize, 1),),
    )
}

/// [`zeros_on_line`] as a 1-D array.
fn zeros1<'py, T: numpy::Element>(py: Python<'py>, len: usize) -> PyResult<Py<PyArray1<T>>> {
    Ok(zeros_on_line::<T>(py, len)?
        .cast_into::<PyArray1<T>>()?
        .unbind())
}

/// One set of info columns (`collision`, …, `episode_index`, `low_level_steps`): the arrays of
/// a vector-info dict, with their `_key` masks.
pub struct InfoArrays {
    collision: Py<PyArray1<bool>>,
    destination: Py<PyArray1<bool>>,
    off_map: Py<PyArray1<bool>>,
    ado_visible: Py<PyArray1<bool>>,
    t: Py<PyArray1<f64>>,
    episode: Py<PyArray1<i64>>,
    low_level_steps: Option<Py<PyArray1<i64>>>,
    setting: Py<PyArray1<Py<PyAny>>>,
    pub masks: Vec<Py<PyArray1<bool>>>,
    pub dict: Py<PyDict>,
}

/// Raw pointers of an [`InfoArrays`] for one step.
#[derive(Clone, Copy)]
pub struct InfoPtrs {
    collision: Ptr<bool>,
    destination: Ptr<bool>,
    off_map: Ptr<bool>,
    ado_visible: Ptr<bool>,
    t: Ptr<f64>,
    episode: Ptr<i64>,
    low_level_steps: Option<Ptr<i64>>,
    masks: [Option<Ptr<bool>>; 8],
}

impl InfoPtrs {
    /// Sets entry `i` of every `_key` mask.
    ///
    /// # Safety
    /// As [`Ptr::set`].
    pub unsafe fn set_masks(&self, i: usize, present: bool) {
        for m in self.masks.iter().flatten() {
            m.set(i, present);
        }
    }

    /// Sets entry `i` of every column from `info` (zeros for `None`: an absent entry).
    ///
    /// # Safety
    /// As [`Ptr::set`].
    pub unsafe fn set(&self, i: usize, info: Option<&StepInfo>, episode: i64, lls: u32) {
        let (collision, destination, off_map, ado_visible, t, episode, lls) = match info {
            Some(f) => (
                f.collision,
                f.destination,
                f.off_map,
                f.ado_visible,
                f.t,
                episode,
                i64::from(lls),
            ),
            None => (false, false, false, false, 0.0, 0, 0),
        };
        self.collision.set(i, collision);
        self.destination.set(i, destination);
        self.off_map.set(i, off_map);
        self.ado_visible.set(i, ado_visible);
        self.t.set(i, t);
        self.episode.set(i, episode);
        if let Some(p) = self.low_level_steps {
            p.set(i, lls);
        }
    }
}

impl InfoArrays {
    /// Columns for `n` copies; the masks start as `mask` (all true for the step's infos).
    pub fn new(py: Python<'_>, n: usize, high_level: bool, mask: bool) -> PyResult<Self> {
        let bools = || zeros1::<bool>(py, n);
        let dict = PyDict::new(py);
        let mut masks = Vec::new();
        let mut put = |key: &Bound<'_, PyString>, v: &Bound<'_, PyAny>| -> PyResult<()> {
            dict.set_item(key, v)?;
            let m = PyArray1::<bool>::from_vec(py, vec![mask; n]);
            dict.set_item(format!("_{}", key.to_str()?), &m)?;
            masks.push(m.unbind());
            Ok(())
        };
        let collision = bools()?;
        let destination = bools()?;
        let off_map = bools()?;
        let ado_visible = bools()?;
        let t = zeros1::<f64>(py, n)?;
        let episode = zeros1::<i64>(py, n)?;
        let setting = PyArray1::from_vec(py, (0..n).map(|_| py.None()).collect()).unbind();
        let low_level_steps = high_level.then(|| zeros1::<i64>(py, n)).transpose()?;
        put(intern!(py, "collision"), collision.bind(py).as_any())?;
        put(intern!(py, "destination"), destination.bind(py).as_any())?;
        put(intern!(py, "off_map"), off_map.bind(py).as_any())?;
        put(intern!(py, "setting"), setting.bind(py).as_any())?;
        put(intern!(py, "ado_visible"), ado_visible.bind(py).as_any())?;
        put(intern!(py, "t"), t.bind(py).as_any())?;
        put(intern!(py, "episode_index"), episode.bind(py).as_any())?;
        if let Some(l) = &low_level_steps {
            put(intern!(py, "low_level_steps"), l.bind(py).as_any())?;
        }
        Ok(Self {
            collision,
            destination,
            off_map,
            ado_visible,
            t,
            episode,
            low_level_steps,
            setting,
            masks,
            dict: dict.unbind(),
        })
    }

    pub fn ptrs(&self, py: Python<'_>) -> InfoPtrs {
        InfoPtrs {
            collision: ptr(self.collision.bind(py)),
            destination: ptr(self.destination.bind(py)),
            off_map: ptr(self.off_map.bind(py)),
            ado_visible: ptr(self.ado_visible.bind(py)),
            t: ptr(self.t.bind(py)),
            episode: ptr(self.episode.bind(py)),
            low_level_steps: self.low_level_steps.as_ref().map(|a| ptr(a.bind(py))),
            masks: std::array::from_fn(|k| self.masks.get(k).map(|m| ptr(m.bind(py)))),
        }
    }

    /// Sets entry `i` of the `setting` column (a Python object: needs the GIL).
    pub fn set_setting(&self, py: Python<'_>, i: usize, s: Option<Setting>) {
        let v = match s {
            None => py.None(),
            Some(s) => convert::setting_str(py, s).clone().into_any().unbind(),
        };
        // SAFETY: the GIL is held and the array is ours (one element replaced; the old
        // object is released under the GIL).
        unsafe { self.setting.bind(py).as_slice_mut() }.expect("contiguous")[i] = v;
    }
}

/// The arrays of one vector step's result, made once and refilled in place.
pub struct Outputs {
    pub obs: ObsBuffers,
    pub rewards: Py<PyArray1<f64>>,
    pub terms: Py<PyArray1<bool>>,
    pub truncs: Py<PyArray1<bool>>,
    pub infos: InfoArrays,
    pub finals: InfoArrays,
    pub final_obs: Py<PyArray1<Py<PyAny>>>,
    /// `_final_obs` and `_final_info`.
    pub done_masks: [Py<PyArray1<bool>>; 2],
    /// The copies whose `final_obs` entry is set (to clear at the next step).
    pub had_final: Vec<usize>,
}

/// Raw pointers of an [`Outputs`] for one step.
#[derive(Clone, Copy)]
pub struct OutputPtrs {
    pub rewards: Ptr<f64>,
    pub terms: Ptr<bool>,
    pub truncs: Ptr<bool>,
    pub infos: InfoPtrs,
    pub finals: InfoPtrs,
    pub done: [Ptr<bool>; 2],
}

impl Outputs {
    pub fn new(py: Python<'_>, spec: &ObsSpec, n: usize, high_level: bool) -> PyResult<Self> {
        Ok(Self {
            obs: ObsBuffers::new(py, spec, n)?,
            rewards: zeros1::<f64>(py, n)?,
            terms: zeros1::<bool>(py, n)?,
            truncs: zeros1::<bool>(py, n)?,
            infos: InfoArrays::new(py, n, high_level, true)?,
            finals: InfoArrays::new(py, n, high_level, false)?,
            final_obs: PyArray1::from_vec(py, (0..n).map(|_| py.None()).collect()).unbind(),
            done_masks: [zeros1::<bool>(py, n)?, zeros1::<bool>(py, n)?],
            had_final: Vec::with_capacity(n),
        })
    }

    pub fn ptrs(&self, py: Python<'_>) -> OutputPtrs {
        OutputPtrs {
            rewards: ptr(self.rewards.bind(py)),
            terms: ptr(self.terms.bind(py)),
            truncs: ptr(self.truncs.bind(py)),
            infos: self.infos.ptrs(py),
            finals: self.finals.ptrs(py),
            done: [
                ptr(self.done_masks[0].bind(py)),
                ptr(self.done_masks[1].bind(py)),
            ],
        }
    }
}

/// A camera's batch of images, `(n, height, width, channels)`.
enum ImageBatch {
    U8(Py<PyArray4<u8>>),
    F32(Py<PyArray4<f32>>),
}

/// Where a camera's images go for one step.
#[derive(Clone, Copy)]
enum ImagePtr {
    U8(Ptr<u8>, usize),
    F32(Ptr<f32>, usize),
}

/// The batch of observations: `(n, state_dim)` float32 and one `(n, H, W, C)` array per
/// camera, and the object Python sees (the state array, or the dict of all of them).
pub struct ObsBuffers {
    state: Py<PyArray2<f32>>,
    state_dim: usize,
    images: Vec<ImageBatch>,
    image_ptrs: Vec<ImagePtr>,
    object: Py<PyAny>,
}

/// Writes copies' observations into their rows of an [`ObsBuffers`].
#[derive(Clone, Copy)]
pub struct RowWriter<'a> {
    state: Ptr<f32>,
    state_dim: usize,
    images: &'a [ImagePtr],
}

// SAFETY: as for `Ptr`.
unsafe impl Send for RowWriter<'_> {}
unsafe impl Sync for RowWriter<'_> {}

impl RowWriter<'_> {
    /// Writes copy `i`'s observation.
    ///
    /// # Safety
    /// `i` is a copy of the batch and no other thread writes row `i` at the same time.
    pub unsafe fn write(&self, i: usize, values: &[f32], images: &[Image]) {
        let d = self.state_dim;
        assert_eq!(values.len(), d, "state length");
        std::slice::from_raw_parts_mut(self.state.0.add(i * d), d).copy_from_slice(values);
        assert_eq!(images.len(), self.images.len(), "one image per camera");
        for (dst, image) in self.images.iter().zip(images) {
            match *dst {
                ImagePtr::U8(p, len) => {
                    copy_u8(image, std::slice::from_raw_parts_mut(p.0.add(i * len), len))
                }
                ImagePtr::F32(p, len) => {
                    copy_f32(image, std::slice::from_raw_parts_mut(p.0.add(i * len), len))
                }
            }
        }
    }
}

impl ObsBuffers {
    /// Zeroed arrays for `n` copies.
    pub fn new(py: Python<'_>, spec: &ObsSpec, n: usize) -> PyResult<Self> {
        let state = zeros_on_line::<f32>(py, n * spec.state_dim)?
            .call_method1(intern!(py, "reshape"), (n, spec.state_dim))?
            .cast_into::<PyArray2<f32>>()?;
        let images: Vec<ImageBatch> = spec
            .cameras
            .iter()
            .map(|c| {
                let [h, w, ch] = c.shape;
                match c.kind.dtype() {
                    "float32" => {
                        ImageBatch::F32(PyArray4::<f32>::zeros(py, [n, h, w, ch], false).unbind())
                    }
                    _ => ImageBatch::U8(PyArray4::<u8>::zeros(py, [n, h, w, ch], false).unbind()),
                }
            })
            .collect();
        let object = if spec.has_cameras() {
            let d = PyDict::new(py);
            d.set_item(intern!(py, "state"), &state)?;
            for (key, batch) in spec.cameras.iter().zip(&images) {
                let a = match batch {
                    ImageBatch::U8(a) => a.bind(py).clone().into_any(),
                    ImageBatch::F32(a) => a.bind(py).clone().into_any(),
                };
                d.set_item(PyString::new(py, &key.name), a)?;
            }
            d.into_any().unbind()
        } else {
            state.clone().into_any().unbind()
        };
        Ok(Self {
            state: state.unbind(),
            state_dim: spec.state_dim,
            image_ptrs: Vec::with_capacity(images.len()),
            images,
            object,
        })
    }

    /// The writer of this step's rows (the arrays' data pointers, read afresh).
    pub fn rows(&mut self, py: Python<'_>) -> RowWriter<'_> {
        self.image_ptrs.clear();
        for b in &self.images {
            self.image_ptrs.push(match b {
                ImageBatch::U8(a) => {
                    let a = a.bind(py);
                    ImagePtr::U8(Ptr(a.data()), a.len() / a.shape()[0].max(1))
                }
                ImageBatch::F32(a) => {
                    let a = a.bind(py);
                    ImagePtr::F32(Ptr(a.data()), a.len() / a.shape()[0].max(1))
                }
            });
        }
        RowWriter {
            state: Ptr(self.state.bind(py).data()),
            state_dim: self.state_dim,
            images: &self.image_ptrs,
        }
    }

    /// The batch as Python sees it: the `(n, state_dim)` array without cameras, else the dict
    /// `{"state": …, "<camera>": (n, H, W, C), …}`.
    pub fn object<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.object.bind(py).clone()
    }
}
