//! `zlik._zlik`: the Rust side of the Python package. Arrays cross as contiguous
//! little-endian f32/f64 bytes plus shapes (the Python layer converts numpy, so the
//! wheel stays abi3 and needs no numpy headers); compute runs with the GIL released.
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes};
use std::path::PathBuf;
use std::sync::Arc;
use zlik::data::window::{assemble, Batch, Normalizer, TrialSeries, WindowSpec};
use zlik::deploy::{rollout_batch, Predictor};
use zlik::{Device, DeviceKind};

create_exception!(
    _zlik,
    ZlikError,
    PyException,
    "Any zlik failure that is not a shape, dtype or missing-file error."
);

/// Missing files become FileNotFoundError, everything else ZlikError, with the CLI's message.
fn err(e: zlik::Error) -> PyErr {
    let m = e.to_string();
    match e {
        zlik::Error::NotFound(_) => PyFileNotFoundError::new_err(m),
        zlik::Error::Shape { .. } => PyValueError::new_err(m),
        zlik::Error::Input { .. } => PyValueError::new_err(m),
        _ => ZlikError::new_err(m),
    }
}

fn f32s(b: &[u8]) -> PyResult<Vec<f32>> {
    if !b.len().is_multiple_of(4) {
        return Err(PyValueError::new_err("float32 buffer length is not a multiple of 4"));
    }
    Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

/// Float32 values of a `bytes` object, borrowed when its buffer is 4-byte aligned (as
/// CPython allocates them): with `ndarray.tobytes()` on the Python side, one copy in.
fn f32_view(b: &[u8]) -> PyResult<std::borrow::Cow<'_, [f32]>> {
    match bytemuck::try_cast_slice::<u8, f32>(b) {
        Ok(v) => Ok(std::borrow::Cow::Borrowed(v)),
        Err(_) => f32s(b).map(std::borrow::Cow::Owned),
    }
}

/// A writable `bytearray` holding `v`: the one copy out (`np.frombuffer` on it is
/// writable and copies nothing). The abi3-py39 limited API has no buffer protocol, so
/// numpy arrays cannot be handed over without a copy.
fn f32_out<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyByteArray> {
    PyByteArray::new(py, bytemuck::cast_slice(v))
}

fn bytes_of<'py, T: Copy>(py: Python<'py>, v: &[T], to: impl Fn(T) -> Vec<u8>) -> Bound<'py, PyBytes> {
    let raw: Vec<u8> = v.iter().flat_map(|&x| to(x)).collect();
    PyBytes::new(py, &raw)
}

#[pyclass(module = "zlik._zlik", frozen)]
struct Model {
    inner: Predictor,
}

#[pymethods]
impl Model {
    #[staticmethod]
    #[pyo3(signature = (path, device = "auto", minilm = None))]
    fn load(py: Python<'_>, path: PathBuf, device: &str, minilm: Option<PathBuf>) -> PyResult<Self> {
        if !path.exists() {
            return Err(PyFileNotFoundError::new_err(format!(
                "{}: no such checkpoint or run folder",
                path.display()
            )));
        }
        // "auto" honours ZLIK_DEVICE, as the CLI's --device does.
        let chosen = match (device, std::env::var("ZLIK_DEVICE")) {
            ("auto", Ok(env)) if !env.is_empty() => env,
            _ => device.to_string(),
        };
        let kind: DeviceKind = chosen.parse().map_err(|e: zlik::Error| {
            let from = if chosen == device { "device" } else { "ZLIK_DEVICE (device=\"auto\")" };
            PyValueError::new_err(format!("{from}: {e}"))
        })?;
        let inner = py
            .detach(|| Device::open(kind).and_then(|d| Predictor::load(&path, &d, minilm.as_deref())))
            .map_err(err)?;
        Ok(Self { inner })
    }

    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.model.kind.name()
    }
    #[getter]
    fn history(&self) -> usize {
        self.inner.history()
    }
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }
    #[getter]
    fn damage_dim(&self) -> usize {
        self.inner.damage_dim()
    }
    #[getter]
    fn uses_damage(&self) -> bool {
        self.inner.uses_damage()
    }
    #[getter]
    fn device(&self) -> String {
        self.inner.device.name()
    }

    /// The model's tensors as `(name, shape, float32 bytes)`, names as in the checkpoint
    /// without `model.` (the PyTorch `state_dict` keys).
    #[allow(clippy::type_complexity)]
    fn state_dict<'py>(&self, py: Python<'py>) -> PyResult<Vec<(String, Vec<usize>, Bound<'py, PyBytes>)>> {
        use zlik::nn::Module;
        self.inner
            .model
            .model
            .named_tensors()
            .into_iter()
            .map(|(name, t, _)| {
                let v = t.to_vec().map_err(err)?;
                Ok((name, t.shape().to_vec(), bytes_of(py, &v, |x: f32| x.to_le_bytes().to_vec())))
            })
            .collect()
    }

    /// z_x of each text, float32 bytes `[n, damage_dim]`.
    fn embed<'py>(&self, py: Python<'py>, texts: Vec<String>) -> PyResult<Bound<'py, PyBytes>> {
        let v = py.detach(|| zlik::cpu::on_pool(|| self.inner.embed(&texts))).map_err(err)?;
        Ok(bytes_of(py, &v, |x: f32| x.to_le_bytes().to_vec()))
    }

    /// Raw deltas `[b, P, 6]` as float32 bytes.
    #[pyo3(signature = (b, history, future_cmds, z = None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        b: usize,
        history: &[u8],
        future_cmds: &[u8],
        z: Option<&[u8]>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let (h, f) = (f32s(history)?, f32s(future_cmds)?);
        let z = z.map(f32s).transpose()?;
        // On a pool worker, so parallel kernels need no hand-off per op (cpu::on_pool).
        let y =
            py.detach(|| zlik::cpu::on_pool(|| self.inner.predict(b, &h, &f, z.as_deref()))).map_err(err)?;
        Ok(bytes_of(py, &y, |x: f32| x.to_le_bytes().to_vec()))
    }

    /// K rollouts from each of B states: histories `[B, H, 8]`, poses `[B][6]` (f64),
    /// commands `[K, T, 2]`, z `[damage_dim]` → (world poses `[B, K, T, 6]` f32 as a
    /// bytearray, finite per sample).
    #[pyo3(signature = (history, poses, cmds, k, t, z = None))]
    #[allow(clippy::too_many_arguments)]
    fn rollouts<'py>(
        &self,
        py: Python<'py>,
        history: &[u8],
        poses: Vec<[f64; 6]>,
        cmds: &[u8],
        k: usize,
        t: usize,
        z: Option<&[u8]>,
    ) -> PyResult<(Bound<'py, PyByteArray>, Vec<bool>)> {
        let (h, u) = (f32_view(history)?, f32_view(cmds)?);
        let z = z.map(f32_view).transpose()?;
        let per = h.len() / poses.len().max(1);
        if poses.is_empty() || per * poses.len() != h.len() {
            return Err(PyValueError::new_err(format!(
                "rollouts: {} history values do not split into {} states",
                h.len(),
                poses.len()
            )));
        }
        let states: Vec<zlik::plan::PlanState> = h
            .chunks(per)
            .zip(poses)
            .map(|(h, pose)| zlik::plan::PlanState { history: h.to_vec(), pose })
            .collect();
        let r = py
            .detach(|| zlik::cpu::on_pool(|| self.inner.rollouts_batched(&states, &u, k, t, z.as_deref())))
            .map_err(err)?;
        Ok((f32_out(py, &r.poses), r.finite))
    }
}

/// `[H, 8]` history rows (f32 bytearray) from world poses `[H+1, 6]` and commands `[H, 2]`.
#[pyfunction]
fn history_from_poses<'py>(
    py: Python<'py>,
    poses: Vec<[f64; 6]>,
    cmds: Vec<[f64; 2]>,
) -> PyResult<Bound<'py, PyByteArray>> {
    let h = zlik::plan::history_from_poses(&poses, &cmds).map_err(err)?;
    Ok(f32_out(py, &h))
}

/// World poses `[B, P, 6]` (float64 bytes) from poses `[B, 6]` (f64) and deltas `[B, P, 6]` (f32).
#[pyfunction]
fn rollout<'py>(
    py: Python<'py>,
    pose: &[u8],
    deltas: &[u8],
    horizon: usize,
) -> PyResult<Bound<'py, PyBytes>> {
    let pose: Vec<f64> =
        pose.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect();
    let d = f32s(deltas)?;
    let out =
        py.detach(|| rollout_batch(&pose, &d, horizon)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(bytes_of(py, &out, |x: f64| x.to_le_bytes().to_vec()))
}

#[pyclass(module = "zlik._zlik", frozen)]
struct Dataset {
    trials: Arc<Vec<TrialSeries>>,
}

#[pymethods]
impl Dataset {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        if !path.exists() {
            return Err(PyFileNotFoundError::new_err(format!("{}: no such dataset folder", path.display())));
        }
        let trials = py
            .detach(|| -> zlik::Result<Vec<TrialSeries>> {
                let mut out = vec![];
                for set in zlik::data::shard_sets(&path)? {
                    let (t, problems) = zlik::data::shard::read_dir(&set, zlik::data::RATE_HZ)?;
                    zlik::data::report_problems(&problems);
                    out.extend(t.iter().map(TrialSeries::from_trial));
                }
                Ok(out)
            })
            .map_err(err)?;
        Ok(Self { trials: Arc::new(trials) })
    }

    fn __len__(&self) -> usize {
        self.trials.len()
    }

    /// The split's windows in batches, assembled one batch at a time as Python asks
    /// (memory: the trials already loaded plus one batch, whatever the window count).
    #[pyo3(signature = (history, horizon, split, stride, seed, batch_size))]
    fn batches(
        &self,
        history: usize,
        horizon: usize,
        split: &str,
        stride: usize,
        seed: u64,
        batch_size: usize,
    ) -> PyResult<WindowBatches> {
        let ids: Vec<String> = self.trials.iter().map(|t| t.trial_id.clone()).collect();
        let (tr, va, te) = zlik::data::window::split_trials(&ids, (0.1, 0.1), seed);
        let pick: Vec<usize> = match split {
            "all" => (0..self.trials.len()).collect(),
            "train" => tr,
            "val" => va,
            "test" => te,
            other => {
                return Err(PyValueError::new_err(format!("split {other:?}: use all, train, val or test")))
            }
        };
        if history == 0 || horizon == 0 || stride == 0 || batch_size == 0 {
            return Err(PyValueError::new_err("H, P, batch_size and stride must be positive"));
        }
        let spec = WindowSpec { history, horizon, stride };
        let picks = pick
            .iter()
            .flat_map(|&i| spec.starts(self.trials[i].rows.len()).map(move |k| (i as u32, k as u32)))
            .collect();
        Ok(WindowBatches { trials: self.trials.clone(), picks, spec, next: 0, batch_size })
    }
}

/// `Dataset.batches`' iterator: window picks (trial, start) made up front, arrays
/// assembled per batch.
#[pyclass(module = "zlik._zlik")]
struct WindowBatches {
    trials: Arc<Vec<TrialSeries>>,
    picks: Vec<(u32, u32)>,
    spec: WindowSpec,
    next: usize,
    batch_size: usize,
}

#[pymethods]
impl WindowBatches {
    fn __len__(&self) -> usize {
        self.picks.len()
    }

    /// The next batch as raw arrays, or None after the last: (n, history f32 [n,H,8],
    /// future f32 [n,P,2], targets f32 [n,P,6], classes, descriptions, trial ids).
    #[allow(clippy::type_complexity)]
    fn next_batch<'py>(
        &mut self,
        py: Python<'py>,
    ) -> Option<(
        usize,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Vec<String>,
        Vec<String>,
        Vec<String>,
    )> {
        let end = (self.next + self.batch_size).min(self.picks.len());
        if self.next >= end {
            return None;
        }
        let picks = &self.picks[self.next..end];
        self.next = end;
        let trials = &self.trials;
        // Raw values: the identity normaliser.
        let raw = Normalizer { mean: [0.0; 8], std: [1.0; 8] };
        let mut b = Batch::default();
        py.detach(|| assemble(trials, picks, &self.spec, &raw, &mut b));
        let class = b.trial.iter().map(|&t| trials[t as usize].class.name().to_string()).collect();
        // What the monitor says at each window's first future step (an onset switches it).
        let desc =
            picks.iter().map(|&(t, k)| trials[t as usize].description_at(k as usize).to_string()).collect();
        let tid = b.trial.iter().map(|&t| trials[t as usize].trial_id.clone()).collect();
        let f = |v: &[f32]| bytes_of(py, v, |x: f32| x.to_le_bytes().to_vec());
        Some((b.size, f(&b.history), f(&b.future_cmds), f(&b.targets), class, desc, tid))
    }
}

/// The simulator one 20 Hz command at a time (closed-loop examples and tests).
#[pyclass(module = "zlik._zlik")]
struct Sim {
    car: zlik::sim::car::SimCar,
    #[pyo3(get)]
    description: String,
}

#[pymethods]
impl Sim {
    #[new]
    #[pyo3(signature = (vehicle = "test_fwd", damage = "none", seed = 0))]
    fn new(vehicle: &str, damage: &str, seed: u64) -> PyResult<Self> {
        let (car, description) = zlik::sim::car::SimCar::with_damage(vehicle, damage, seed).map_err(err)?;
        Ok(Self { car, description })
    }

    /// Drive `[v, ω]` for 50 ms; the world pose `[x, y, z, roll, pitch, yaw]` after it.
    fn step(&mut self, v: f64, omega: f64) -> PyResult<[f64; 6]> {
        if !v.is_finite() || !omega.is_finite() {
            return Err(PyValueError::new_err(format!("sim: non-finite command [{v}, {omega}]")));
        }
        Ok(self.car.step([v, omega]))
    }

    #[getter]
    fn pose(&self) -> [f64; 6] {
        self.car.pose()
    }

    #[getter]
    fn rolled_over(&self) -> bool {
        self.car.rolled_over()
    }
}

#[pymodule]
fn _zlik(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // Library messages (resumed runs, skipped shards) on stderr, as from the CLI.
    zlik::logger::init();
    m.add_class::<Model>()?;
    m.add_class::<Dataset>()?;
    m.add_class::<WindowBatches>()?;
    m.add_class::<Sim>()?;
    m.add_function(wrap_pyfunction!(rollout, m)?)?;
    m.add_function(wrap_pyfunction!(history_from_poses, m)?)?;
    m.add("ZlikError", m.py().get_type::<ZlikError>())?;
    Ok(())
}
