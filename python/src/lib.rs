//! `levsim._levsim`: the Rust side of the Python package (python/levsim/__init__.py wraps it
//! in numpy arrays). Every error is a Python exception with levsim's one-line cause; no
//! panic crosses into Python (PyO3 turns one into `PanicException`, and nothing here
//! unwraps user input).
use std::sync::Mutex;

use levsim_control::closed_loop::MimoController;
use levsim_control::config::ControllerConfig;
use levsim_control::controller::Controller as RustController;
use levsim_engine::{EngineKind, Initial};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::columns::{Column, Columnar};
use levsim_sim::in_process::controller_setup;
use levsim_sim::plant_sim::PlantSim;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Merge `over` into `base` (tables recursively, everything else replaced).
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Plant parameters from a TOML text (or the defaults) with JSON overrides; every error
/// names the field.
fn params(text: Option<&str>, overrides_json: Option<&str>) -> PyResult<Params> {
    let base = match text {
        Some(t) => Params::from_toml_str(t, "config").map_err(value_err)?,
        None => Params::default(),
    };
    let Some(over) = overrides_json else {
        return Ok(base);
    };
    let over: serde_json::Value = serde_json::from_str(over).map_err(value_err)?;
    let over = toml::Value::try_from(over)
        .map_err(|e| value_err(format!("config overrides: {e} (TOML has no null)")))?;
    let mut merged = toml::Value::try_from(&base).map_err(value_err)?;
    merge(&mut merged, over);
    let text = toml::to_string(&merged).map_err(value_err)?;
    // the line numbers are of the merged text, not of anything the user wrote: keep the key
    Params::from_toml_str(&text, "overrides").map_err(|e| {
        let msg = e.to_string();
        let msg = match (msg.find(": line "), msg.find(", key ")) {
            (Some(a), Some(b)) if a < b => format!("{}: {}", &msg[..a], &msg[b + 2..]),
            _ => msg,
        };
        PyValueError::new_err(msg)
    })
}

fn engine_kind(name: &str) -> PyResult<EngineKind> {
    EngineKind::from_name(name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "engine {name:?}: expected \"sampled\", \"averaged\" or \"carrier\""
        ))
    })
}

fn f64_bytes<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    PyBytes::new(py, &b)
}

fn u32_bytes<'py>(py: Python<'py>, v: &[u32]) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    PyBytes::new(py, &b)
}

/// The model: `levsim model --json` and `levsim model --export`.
#[pyfunction]
#[pyo3(signature = (config=None, overrides=None, controller=None))]
fn model_json(
    py: Python<'_>,
    config: Option<&str>,
    overrides: Option<&str>,
    controller: Option<&str>,
) -> PyResult<(String, String)> {
    let p = params(config, overrides)?;
    let ctrl = match controller {
        Some(t) => ControllerConfig::from_toml_str(t, "controller").map_err(value_err)?,
        None => ControllerConfig::default(),
    };
    py.detach(|| {
        let sys = CoupledSystem::new(&p).map_err(|e| e.to_string())?;
        ctrl.check_sampling(sys.ts).map_err(|e| e.to_string())?;
        let k = MimoController::from_config(&ctrl, sys.ts).map_err(|e| e.to_string())?;
        let loops = ctrl.state_space.is_none().then_some(&ctrl.loops);
        let a = levsim_analysis::analyse(&sys, &k, loops, true);
        let export = levsim_analysis::report::export(&a, &sys, &k);
        let checks = levsim_analysis::design::checks(&sys, &a, &k, ctrl.disturbance.width_s);
        let report = levsim_analysis::design_report::model_document(&a.report, &checks)
            .map_err(|e| e.to_string())?
            .to_string();
        let export = serde_json::to_string(&export).map_err(|e| e.to_string())?;
        Ok::<_, String>((report, export))
    })
    .map_err(value_err)
}

/// Closed-loop identification from recordings: `levsim identify --closed-loop`'s `id.json`
/// (docs/identification.md).
#[pyfunction]
#[pyo3(signature = (recordings, config=None, overrides=None, excitation=None, feedthrough=None, fit_max_hz=30.0, max_order=20, compare_model=false))]
#[allow(clippy::too_many_arguments)] // Python keyword arguments
fn identify_closed_loop_json(
    py: Python<'_>,
    recordings: Vec<String>,
    config: Option<&str>,
    overrides: Option<&str>,
    excitation: Option<&str>,
    feedthrough: Option<&str>,
    fit_max_hz: f64,
    max_order: usize,
    compare_model: bool,
) -> PyResult<String> {
    use levsim_analysis::closed_loop_id::{identify_closed_loop, ClosedLoopRequest};
    let params = match (config, overrides) {
        (None, None) => None,
        _ => Some(params(config, overrides)?),
    };
    let excitation = match excitation {
        Some(t) => Some(
            ControllerConfig::from_toml_str(t, "excitation")
                .map_err(value_err)?
                .excitation,
        ),
        None => None,
    };
    let feedthrough = match feedthrough {
        Some(f) => Some(
            levsim_control::feedthrough::FirTaps::load(std::path::Path::new(f))
                .map_err(value_err)?,
        ),
        None => None,
    };
    let req = ClosedLoopRequest {
        params,
        excitation,
        feedthrough,
        fit_max_hz,
        max_order,
        compare_model,
    };
    py.detach(|| {
        let mut recs = Vec::new();
        for path in &recordings {
            let rec = levsim_record::reader::read_recording(std::path::Path::new(path))
                .map_err(|e| e.to_string())?;
            recs.push((path.clone(), rec));
        }
        let r = identify_closed_loop(&recs, &req).map_err(|e| e.to_string())?;
        serde_json::to_string(&r.report(recordings.clone())).map_err(|e| e.to_string())
    })
    .map_err(value_err)
}

/// (q, q̇, u applied over the previous tick, flags).
type TruthTuple = ([f64; 5], [f64; 5], [f64; 4], u32);

/// The plant, in process, in lockstep (python/levsim/__init__.py: `Plant`).
#[pyclass(frozen)]
struct Plant {
    sim: Mutex<PlantSim>,
}

fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn plant_err(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

#[pymethods]
impl Plant {
    #[new]
    #[pyo3(signature = (engine="sampled", config=None, overrides=None, initial=None, seed=None))]
    fn new(
        engine: &str,
        config: Option<&str>,
        overrides: Option<&str>,
        initial: Option<&str>,
        seed: Option<u64>,
    ) -> PyResult<Self> {
        let kind = engine_kind(engine)?;
        let p = params(config, overrides)?;
        let init: Initial = initial.unwrap_or("").parse().map_err(value_err)?;
        let sim = PlantSim::new(&p, kind, &init, seed).map_err(value_err)?;
        Ok(Plant {
            sim: Mutex::new(sim),
        })
    }

    /// Sample period (s).
    #[getter]
    fn ts(&self) -> f64 {
        locked(&self.sim).ts_s()
    }

    /// Ticks stepped so far.
    #[getter]
    fn seq(&self) -> u64 {
        locked(&self.sim).seq()
    }

    /// The current sample ζ[k] and its flags.
    fn sample(&self) -> PyResult<([f64; 6], u32)> {
        let s = locked(&self.sim).sample().map_err(plant_err)?;
        Ok((s.zeta, s.flags))
    }

    /// Apply u over tick k; returns ζ[k+1].
    fn step(&self, u: [f64; 4]) -> PyResult<[f64; 6]> {
        let mut sim = locked(&self.sim);
        sim.step(u).map_err(plant_err)?;
        Ok(sim.sample().map_err(plant_err)?.zeta)
    }

    /// (q, q̇, u applied over the previous tick, flags) at the current sample.
    fn truth(&self) -> PyResult<TruthTuple> {
        let t = locked(&self.sim).truth().map_err(plant_err)?;
        Ok((t.q, t.q_dot, t.u_applied_v, t.flags))
    }

    /// Open loop: u (n × 4 little-endian f64) → ζ before each command (n × 6), q and q̇ (n × 5),
    /// the applied u (n × 4) and the flags (n), as bytes. Without the GIL.
    fn simulate<'py>(&self, py: Python<'py>, u: &[u8]) -> PyResult<Bound<'py, PyDict>> {
        if !u.len().is_multiple_of(32) {
            return Err(PyValueError::new_err("u must have 4 float64 columns"));
        }
        let cmds: Vec<[f64; 4]> = u
            .chunks_exact(32)
            .map(|c| {
                std::array::from_fn(|i| {
                    f64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]))
                })
            })
            .collect();
        let sim = &self.sim;
        let log = py.detach(|| {
            let mut sim = locked(sim);
            let mut log = Log::with_capacity(cmds.len());
            for c in &cmds {
                let s = sim.sample().map_err(|e| e.to_string())?;
                let t = sim.step(*c).map_err(|e| e.to_string())?;
                log.push(&s.zeta, &t, s.flags, c);
            }
            Ok::<_, String>(log)
        });
        log.map_err(plant_err)?.into_dict(py)
    }

    /// Closed loop with the reference controller for n ticks, without the GIL.
    fn run_reference<'py>(
        &self,
        py: Python<'py>,
        controller: &ReferenceController,
        n: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (sim, ctrl) = (&self.sim, &controller.ctrl);
        let log = py.detach(|| {
            let (mut sim, mut ctrl) = (locked(sim), locked(ctrl));
            let mut log = Log::with_capacity(n as usize);
            for _ in 0..n {
                let s = sim.sample().map_err(|e| e.to_string())?;
                let (u, _) = ctrl.0.step(s.seq, &s.zeta);
                ctrl.1 = s.seq + 1;
                let t = sim.step(u).map_err(|e| e.to_string())?;
                log.push(&s.zeta, &t, s.flags, &u);
            }
            Ok::<_, String>(log)
        });
        log.map_err(plant_err)?.into_dict(py)
    }

    /// Closed loop with a Python callable f(seq, zeta) -> u for n ticks.
    fn run_callable<'py>(
        &self,
        py: Python<'py>,
        f: &Bound<'py, PyAny>,
        n: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mut log = Log::with_capacity(n as usize);
        for _ in 0..n {
            let s = locked(&self.sim).sample().map_err(plant_err)?;
            let u: [f64; 4] = f.call1((s.seq, s.zeta.to_vec()))?.extract().map_err(|e| {
                PyValueError::new_err(format!("the controller must return 4 numbers: {e}"))
            })?;
            let t = locked(&self.sim).step(u).map_err(plant_err)?;
            log.push(&s.zeta, &t, s.flags, &u);
        }
        log.into_dict(py)
    }
}

/// Columns of a run.
struct Log {
    zeta: Vec<f64>,
    q: Vec<f64>,
    q_dot: Vec<f64>,
    u: Vec<f64>,
    u_applied: Vec<f64>,
    flags: Vec<u32>,
}

impl Log {
    fn with_capacity(n: usize) -> Self {
        Log {
            zeta: Vec::with_capacity(6 * n),
            q: Vec::with_capacity(5 * n),
            q_dot: Vec::with_capacity(5 * n),
            u: Vec::with_capacity(4 * n),
            u_applied: Vec::with_capacity(4 * n),
            flags: Vec::with_capacity(n),
        }
    }

    fn push(
        &mut self,
        zeta: &[f64; 6],
        t: &levsim_record::messages::TruthSample,
        flags: u32,
        u: &[f64; 4],
    ) {
        self.zeta.extend_from_slice(zeta);
        self.q.extend_from_slice(&t.q);
        self.q_dot.extend_from_slice(&t.q_dot);
        self.u.extend_from_slice(u);
        self.u_applied.extend_from_slice(&t.u_applied_v);
        self.flags.push(flags);
    }

    fn into_dict(self, py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("zeta", f64_bytes(py, &self.zeta))?;
        d.set_item("q", f64_bytes(py, &self.q))?;
        d.set_item("q_dot", f64_bytes(py, &self.q_dot))?;
        d.set_item("u", f64_bytes(py, &self.u))?;
        d.set_item("u_applied", f64_bytes(py, &self.u_applied))?;
        d.set_item("flags", u32_bytes(py, &self.flags))?;
        Ok(d)
    }
}

/// A controller file (the reference loops or a state-space law) stepping in Rust.
#[pyclass(frozen)]
struct ReferenceController {
    /// The controller and the next seq.
    ctrl: Mutex<(RustController, u64)>,
}

#[pymethods]
impl ReferenceController {
    #[new]
    #[pyo3(signature = (config=None, plant_config=None, plant_overrides=None, config_json=None))]
    fn new(
        config: Option<&str>,
        plant_config: Option<&str>,
        plant_overrides: Option<&str>,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = match (config, config_json) {
            (Some(t), _) => {
                ControllerConfig::from_toml_str(t, "controller config").map_err(value_err)?
            }
            (None, Some(j)) => {
                ControllerConfig::from_json_str(j, "controller config").map_err(value_err)?
            }
            (None, None) => ControllerConfig::default(),
        };
        let p = params(plant_config, plant_overrides)?;
        let sys = CoupledSystem::new(&p).map_err(value_err)?;
        cfg.check_sampling(sys.ts).map_err(value_err)?;
        let (trim, taps) = controller_setup(&sys, cfg.feedthrough.model_taps);
        let taps = match &cfg.feedthrough.taps_file {
            Some(f) => levsim_control::feedthrough::FirTaps::load(std::path::Path::new(f))
                .map_err(|e| PyOSError::new_err(e.to_string()))?,
            None => taps,
        };
        Ok(ReferenceController {
            ctrl: Mutex::new((
                RustController::new(&cfg, trim, &taps).map_err(value_err)?,
                0,
            )),
        })
    }

    /// ζ[k] → u[k] (total DAC voltages) for the next seq.
    fn step(&self, zeta: [f64; 6]) -> [f64; 4] {
        let mut c = locked(&self.ctrl);
        let seq = c.1;
        c.1 += 1;
        c.0.step(seq, &zeta).0
    }

    /// The same, for the controller called as f(seq, zeta).
    fn __call__(&self, seq: u64, zeta: [f64; 6]) -> [f64; 4] {
        let mut c = locked(&self.ctrl);
        c.1 = seq + 1;
        c.0.step(seq, &zeta).0
    }
}

/// A recording's topics as columns: {topic: {field: (bytes, dtype, shape)}}. Truncated
/// files read as far as they are complete.
#[pyfunction]
#[pyo3(signature = (path, topics=None))]
fn read_recording<'py>(
    py: Python<'py>,
    path: &str,
    topics: Option<Vec<String>>,
) -> PyResult<(Bound<'py, PyDict>, Option<String>, Option<String>)> {
    let p = std::path::PathBuf::from(path);
    let rec = py
        .detach(|| levsim_record::reader::read_recording(&p))
        .map_err(|e| PyOSError::new_err(e.to_string()))?;
    let want = |t: &str| topics.as_ref().is_none_or(|l| l.iter().any(|x| x == t));
    let out = PyDict::new(py);
    macro_rules! topic {
        ($name:literal, $v:expr) => {
            if want($name) {
                out.set_item($name, columns(py, &$v)?)?;
            }
        };
    }
    topic!("zeta", rec.zeta);
    topic!("u", rec.u);
    topic!("truth", rec.truth);
    topic!("controller", rec.controller);
    topic!("status", rec.status);
    topic!("events", rec.events);
    Ok((out, rec.truncation_notice(), rec.damage_notice()))
}

/// Column-wise: each field of the messages as (little-endian bytes, dtype, shape).
fn columns<'py, T: Columnar>(py: Python<'py>, msgs: &[T]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n = msgs.len();
    for (key, col) in T::columns(msgs) {
        match col {
            Column::F64s { width, values } => {
                d.set_item(key, (f64_bytes(py, &values), "<f8", (n, width)))?;
            }
            Column::U64(values) => {
                let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                d.set_item(key, (PyBytes::new(py, &bytes), "<u8", (n,)))?;
            }
        }
    }
    Ok(d)
}

#[pymodule]
fn _levsim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(model_json, m)?)?;
    m.add_function(wrap_pyfunction!(read_recording, m)?)?;
    m.add_function(wrap_pyfunction!(identify_closed_loop_json, m)?)?;
    m.add_class::<Plant>()?;
    m.add_class::<ReferenceController>()?;
    Ok(())
}
