//! Conversions at the boundary: actions in (validated, with messages that say what was
//! expected), observations, infos and frames out.

use nearmiss_scenarios::{EnvError, Setting, SettingChoice, StepInfo};
use nearmiss_sim::render::{render_pixmap, RenderOptions};
use nearmiss_sim::{Control, World};
use numpy::{
    Element, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat, PyList, PyString, PyTuple};

pyo3::create_exception!(
    _nearmiss,
    ResetNeeded,
    PyRuntimeError,
    "Raised by `step` when the episode has ended (or never started): call `reset` first."
);

/// `mixed`, `difficult` or `easy`.
pub fn parse_setting(s: &str) -> PyResult<SettingChoice> {
    match s {
        "mixed" => Ok(SettingChoice::Mixed),
        "difficult" => Ok(SettingChoice::Difficult),
        "easy" => Ok(SettingChoice::Easy),
        _ => Err(PyValueError::new_err(format!(
            "setting must be 'mixed', 'difficult' or 'easy', got {s:?}"
        ))),
    }
}

/// The Python exception for an environment error.
pub fn env_error(e: EnvError) -> PyErr {
    match e {
        EnvError::NanAction { .. } => PyValueError::new_err(format!(
            "{e}: actions must be numbers [steering, acceleration]"
        )),
        EnvError::EpisodeOver => ResetNeeded::new_err(e.to_string()),
        EnvError::Sim(_) => PyValueError::new_err(e.to_string()),
    }
}

fn describe(obj: &Bound<'_, PyAny>) -> String {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        let dtype = a
            .dtype()
            .str()
            .map(|s| s.to_string())
            .unwrap_or_else(|_| "?".into());
        return format!("a numpy array of dtype {dtype} and shape {:?}", a.shape());
    }
    let ty = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    let repr = obj
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "?".into());
    let repr: String = repr.chars().take(60).collect();
    format!("{ty} {repr}")
}

const ACTION_EXPECTED: &str = "the action must be a float array of shape (2,) \
    [steering (rad), acceleration (m/s²)] (numpy float16/32/64, or a list or tuple of two numbers)";

/// Reads a 1-D float array of any floating dtype into `out` (its length must match).
fn read_floats<T: Element + Copy + Into<f64>>(
    a: &Bound<'_, PyArray1<T>>,
    out: &mut [f64],
) -> PyResult<()> {
    // Element by element (`get_owned` follows the strides): the two numbers of an action, where
    // a read-only borrow of the array (rust-numpy's borrow tracking) cost about a tenth of a
    // step.
    for (i, o) in out.iter_mut().enumerate() {
        let x = a.get_owned([i]).ok_or_else(|| {
            PyValueError::new_err(format!("{ACTION_EXPECTED}; got too few numbers"))
        })?;
        *o = x.into();
    }
    Ok(())
}

pyo3::import_exception!(nearmiss._common, ConcurrentUseError);

/// `nearmiss.ConcurrentUseError` for an environment entered by a second thread (the message
/// of `nearmiss._common.Exclusive`, for methods called without that wrapper).
pub fn concurrent_use() -> PyErr {
    ConcurrentUseError::new_err(
        "this environment is being used by another thread; environments are not thread-safe: \
         make one per thread (or step a vector environment, which steps its copies on several \
         threads itself)",
    )
}

/// One low-level action: `[steering, acceleration]`.
pub fn parse_action(obj: &Bound<'_, PyAny>) -> PyResult<Control> {
    let mut v = [0.0f64; 2];
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        if a.ndim() != 1 || a.shape()[0] != 2 {
            return Err(PyValueError::new_err(format!(
                "{ACTION_EXPECTED}; got {}",
                describe(obj)
            )));
        }
        if let Ok(a) = obj.cast::<PyArray1<f32>>() {
            read_floats(a, &mut v)?;
        } else if let Ok(a) = obj.cast::<PyArray1<f64>>() {
            read_floats(a, &mut v)?;
        } else if a.dtype().kind() == b'f' {
            // float16 (or another float): let numpy convert.
            let a = obj.call_method1(intern!(obj.py(), "astype"), ("float64",))?;
            read_floats(a.cast::<PyArray1<f64>>()?, &mut v)?;
        } else {
            return Err(PyValueError::new_err(format!(
                "{ACTION_EXPECTED}; got {} (convert it with .astype(numpy.float32))",
                describe(obj)
            )));
        }
    } else if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let n = obj.len()?;
        if n != 2 {
            return Err(PyValueError::new_err(format!(
                "{ACTION_EXPECTED}; got {}",
                describe(obj)
            )));
        }
        for (i, o) in v.iter_mut().enumerate() {
            let item = obj.get_item(i)?;
            *o = item.extract::<f64>().map_err(|_| {
                PyValueError::new_err(format!("{ACTION_EXPECTED}; got {}", describe(obj)))
            })?;
        }
    } else {
        return Err(PyValueError::new_err(format!(
            "{ACTION_EXPECTED}; got {}",
            describe(obj)
        )));
    }
    if v[0].is_nan() || v[1].is_nan() {
        return Err(PyValueError::new_err(format!(
            "the action [{}, {}] has a NaN component; actions must be numbers [steering, acceleration]",
            v[0], v[1]
        )));
    }
    Ok(Control::new(v[0], v[1]))
}

/// Maps a normalised action (each component in [-1, 1]) to the scenario's bounds, linearly.
#[derive(Clone, Copy, Debug)]
pub struct ActionScale {
    lo: [f64; 2],
    hi: [f64; 2],
}

impl ActionScale {
    /// The scale for `scenario`'s bounds.
    pub fn new(scenario: &nearmiss_scenarios::Scenario) -> Self {
        let a = scenario.spec.action;
        Self {
            lo: [a.steering.lo, a.acceleration.lo],
            hi: [a.steering.hi, a.acceleration.hi],
        }
    }

    /// -1 ↦ low, 1 ↦ high.
    #[inline]
    pub fn apply(&self, c: Control) -> Control {
        let f = |x: f64, i: usize| self.lo[i] + (x + 1.0) * 0.5 * (self.hi[i] - self.lo[i]);
        Control::new(f(c.steering, 0), f(c.acceleration, 1))
    }
}

/// A batch of low-level actions, shape `(n, 2)`, into `out`.
pub fn parse_actions(obj: &Bound<'_, PyAny>, n: usize, out: &mut Vec<Control>) -> PyResult<()> {
    let expected = format!(
        "the actions must be a float array of shape ({n}, 2): one [steering, acceleration] row per \
         environment"
    );
    let a = obj
        .cast::<PyUntypedArray>()
        .map_err(|_| PyValueError::new_err(format!("{expected}; got {}", describe(obj))))?;
    if a.ndim() != 2 || a.shape()[0] != n || a.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "{expected}; got {}",
            describe(obj)
        )));
    }
    out.clear();
    fn fill<T: Element + Copy + Into<f64>>(a: &Bound<'_, PyArray2<T>>, out: &mut Vec<Control>) {
        let r = a.readonly();
        // A C-contiguous array (what a policy hands over) is read as pairs; this runs on the
        // vector env's calling thread while its helpers wait, at every step.
        // (`as_slice` also accepts a Fortran-ordered array, whose pairs are not rows.)
        match r.as_slice().ok().filter(|_| r.is_c_contiguous()) {
            Some(flat) => out.extend(
                flat.chunks_exact(2)
                    .map(|p| Control::new(p[0].into(), p[1].into())),
            ),
            None => {
                for row in r.as_array().rows() {
                    out.push(Control::new(row[0].into(), row[1].into()));
                }
            }
        }
    }
    if let Ok(a) = obj.cast::<PyArray2<f32>>() {
        fill(a, out);
    } else if let Ok(a) = obj.cast::<PyArray2<f64>>() {
        fill(a, out);
    } else if a.dtype().kind() == b'f' {
        let a = obj.call_method1(intern!(obj.py(), "astype"), ("float64",))?;
        fill(a.cast::<PyArray2<f64>>()?, out);
    } else {
        return Err(PyValueError::new_err(format!(
            "{expected}; got {} (convert it with .astype(numpy.float32))",
            describe(obj)
        )));
    }
    if let Some((i, c)) = out
        .iter()
        .enumerate()
        .find(|(_, c)| c.steering.is_nan() || c.acceleration.is_nan())
    {
        return Err(PyValueError::new_err(format!(
            "the action of environment {i}, [{}, {}], has a NaN component; actions must be \
             numbers [steering, acceleration]",
            c.steering, c.acceleration
        )));
    }
    Ok(())
}

/// One high-level action: a mode index in `[0, n)`.
pub fn parse_mode(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<usize> {
    let bad = || {
        PyValueError::new_err(format!(
            "the action must be a mode index, an integer in [0, {n}) (Discrete({n})); got {}",
            describe(obj)
        ))
    };
    if obj.is_instance_of::<PyFloat>() {
        return Err(bad());
    }
    let i: i64 = if let Ok(a) = obj.cast::<PyUntypedArray>() {
        // A 0-d or one-element integer array (what some libraries pass for Discrete spaces).
        if a.len() != 1 || a.ndim() > 1 || !matches!(a.dtype().kind(), b'i' | b'u') {
            return Err(bad());
        }
        obj.call_method0(intern!(obj.py(), "item"))?
            .extract()
            .map_err(|_| bad())?
    } else {
        obj.extract().map_err(|_| bad())?
    };
    if i < 0 || i as u64 >= n as u64 {
        return Err(bad());
    }
    Ok(i as usize)
}

/// A batch of mode indices, shape `(n,)`, each in `[0, modes)`.
pub fn parse_modes(
    obj: &Bound<'_, PyAny>,
    n: usize,
    modes: usize,
    out: &mut Vec<usize>,
) -> PyResult<()> {
    let expected = format!(
        "the actions must be an integer array of shape ({n},): one mode index in [0, {modes}) per \
         environment"
    );
    let a = obj
        .cast::<PyUntypedArray>()
        .map_err(|_| PyValueError::new_err(format!("{expected}; got {}", describe(obj))))?;
    if a.ndim() != 1 || a.shape()[0] != n || !matches!(a.dtype().kind(), b'i' | b'u') {
        return Err(PyValueError::new_err(format!(
            "{expected}; got {}",
            describe(obj)
        )));
    }
    out.clear();
    let a = if let Ok(a) = obj.cast::<PyArray1<i64>>() {
        a.clone()
    } else {
        obj.call_method1(intern!(obj.py(), "astype"), ("int64",))?
            .cast_into::<PyArray1<i64>>()?
    };
    let r = a.readonly();
    for (i, &m) in r.as_array().iter().enumerate() {
        if m < 0 || m as u64 >= modes as u64 {
            return Err(PyValueError::new_err(format!(
                "{expected}; environment {i} got mode {m}"
            )));
        }
        out.push(m as usize);
    }
    Ok(())
}

/// The Python string for a setting.
pub fn setting_str<'py>(py: Python<'py>, s: Setting) -> &'py Bound<'py, PyString> {
    match s {
        Setting::Difficult => intern!(py, "difficult"),
        Setting::Easy => intern!(py, "easy"),
    }
}

/// The info keys, in order (the documented set; see `nearmiss/env.py`).
pub const INFO_KEYS: [&str; 7] = [
    "collision",
    "destination",
    "off_map",
    "setting",
    "ado_visible",
    "t",
    "episode_index",
];

/// One step's info dict.
pub fn info_dict<'py>(
    py: Python<'py>,
    info: &StepInfo,
    episode: u64,
    low_level_steps: Option<u32>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(intern!(py, "collision"), info.collision)?;
    d.set_item(intern!(py, "destination"), info.destination)?;
    d.set_item(intern!(py, "off_map"), info.off_map)?;
    d.set_item(intern!(py, "setting"), setting_str(py, info.setting))?;
    d.set_item(intern!(py, "ado_visible"), info.ado_visible)?;
    d.set_item(intern!(py, "t"), info.t)?;
    d.set_item(intern!(py, "episode_index"), episode)?;
    if let Some(n) = low_level_steps {
        d.set_item(intern!(py, "low_level_steps"), n)?;
    }
    Ok(d)
}

/// The world drawn top-down as an `(height, width, 3)` uint8 RGB array.
pub fn render_rgb<'py>(
    py: Python<'py>,
    world: &World,
    ppm: f64,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let opts = RenderOptions {
        pixels_per_metre: ppm,
        ..RenderOptions::default()
    };
    let pixmap = render_pixmap(world, &opts).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let (w, h) = (pixmap.width() as usize, pixmap.height() as usize);
    let a = unsafe { PyArray3::<u8>::new(py, [h, w, 3], false) };
    // SAFETY: a new C-contiguous array that nothing else refers to.
    let out = unsafe { a.as_slice_mut() }.expect("a new array is contiguous");
    // The pixmap is premultiplied RGBA; every colour nearmiss draws on is opaque, so dropping
    // alpha gives plain RGB.
    for (o, p) in out.chunks_exact_mut(3).zip(pixmap.data().chunks_exact(4)) {
        o.copy_from_slice(&p[..3]);
    }
    Ok(a)
}
