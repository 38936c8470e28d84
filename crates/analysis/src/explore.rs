//! `levsim explore`: a grid or a list of designs over plant TOML keys (and layout files), each
//! checked, its reference gains' stability intervals found, retuned by the rule of
//! [`super::explore_retune`] and checked again (docs/design-space.md). Shards and their merge
//! as in `levsim robust`.
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::design::{self, DesignChecks};
use super::explore_retune::{scale_frequency, Poles, RetuneRule, Retuned};
use super::robust::Shard;
use levsim_control::closed_loop::{with_gain, GainKind, MimoController};
use levsim_control::config::ControllerConfig;
use levsim_model::param_keys::{set_all, ParamKey};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;

/// The axis whose values are TOML files merged over the base plant file.
pub const LAYOUT_AXIS: &str = "layout";

/// One value of an axis: a number for a TOML key, a file for `layout`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum AxisValue {
    Number(f64),
    File(String),
}

/// One swept key and its values.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<AxisValue>,
    /// Log-spaced (charts draw it on a log axis).
    pub log: bool,
}

/// Why a sweep cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ExploreError {
    #[error("--sweep: {0}")]
    Spec(String),
    #[error(transparent)]
    Param(#[from] levsim_model::params::ParamError),
    #[error("the base design: {0}")]
    Base(String),
    #[error("nothing to merge")]
    NothingToMerge,
    #[error("the parts are shards of different sweeps")]
    DifferentSweeps,
    #[error("design {index} is {what} among the parts")]
    Shard { index: u64, what: &'static str },
}

/// Parse `key=A:B:N[:log],key=v1|v2,layout=FILE|FILE` into axes (`read` gives a layout file's
/// text, which the sweep keeps so a shard's result is self-contained).
pub fn parse_axes(
    spec: &str,
    overlays: &mut BTreeMap<String, String>,
    read: &dyn Fn(&str) -> Result<String, String>,
) -> Result<Vec<Axis>, ExploreError> {
    let bad = |m: String| ExploreError::Spec(m);
    let mut axes = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (key, values) = part
            .split_once('=')
            .ok_or_else(|| bad(format!("`{part}`: expected KEY=A:B:N or KEY=v1|v2")))?;
        let key = key.trim();
        if key == LAYOUT_AXIS {
            let mut files = Vec::new();
            for f in values.split('|').map(str::trim) {
                overlays.insert(f.to_string(), read(f).map_err(bad)?);
                files.push(AxisValue::File(f.to_string()));
            }
            axes.push(Axis {
                key: key.to_string(),
                values: files,
                log: false,
            });
            continue;
        }
        ParamKey::parse(key).map_err(|e| bad(e.to_string()))?;
        axes.push(number_axis(key, values).map_err(bad)?);
    }
    if axes.is_empty() {
        return Err(bad("no axis given".into()));
    }
    Ok(axes)
}

fn number_axis(key: &str, values: &str) -> Result<Axis, String> {
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{key}: `{t}` is not a number"))
    };
    let fields: Vec<&str> = values.split(':').collect();
    let (values, log) = match fields.as_slice() {
        [a, b, n] | [a, b, n, _] => {
            let log = fields.get(3).map(|s| s.trim()) == Some("log");
            if fields.len() == 4 && !log {
                return Err(format!("{key}: the fourth field may only be `log`"));
            }
            let (a, b) = (num(a)?, num(b)?);
            let n: usize = n
                .trim()
                .parse()
                .ok()
                .filter(|&n| (1..=10_000).contains(&n))
                .ok_or_else(|| format!("{key}: N = `{n}` must be a whole number in [1, 10000]"))?;
            if log && (a <= 0.0 || b <= 0.0) {
                return Err(format!("{key}: a log axis needs positive ends"));
            }
            let at = |i: usize| {
                let f = if n == 1 {
                    0.0
                } else {
                    i as f64 / (n - 1) as f64
                };
                if log {
                    (a.ln() + f * (b.ln() - a.ln())).exp()
                } else {
                    a + f * (b - a)
                }
            };
            ((0..n).map(|i| AxisValue::Number(at(i))).collect(), log)
        }
        [list] => (
            list.split('|')
                .map(|t| num(t).map(AxisValue::Number))
                .collect::<Result<_, _>>()?,
            false,
        ),
        _ => return Err(format!("{key}: expected A:B:N, A:B:N:log or v1|v2|…")),
    };
    Ok(Axis {
        key: key.to_string(),
        values,
        log,
    })
}

/// Everything a sweep depends on: shards of one sweep carry equal configs.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ExploreConfig {
    pub axes: Vec<Axis>,
    /// Pair the axes' values (a list of designs) instead of their grid.
    pub zip: bool,
    /// The base plant file as given (empty: the defaults) and the controller file.
    pub plant_toml: String,
    pub controller_toml: String,
    /// The layout files' texts by name.
    pub overlays: BTreeMap<String, String>,
    pub rule: Option<RetuneRule>,
}

impl ExploreConfig {
    /// Number of designs: the grid's size, or the common length of zipped axes.
    pub fn count(&self) -> Result<u64, ExploreError> {
        let lens: Vec<u64> = self.axes.iter().map(|a| a.values.len() as u64).collect();
        if self.zip {
            let n = lens[0];
            if lens.iter().any(|&l| l != n) {
                return Err(ExploreError::Spec(format!(
                    "--zip needs axes of equal length, got {lens:?}"
                )));
            }
            Ok(n)
        } else {
            Ok(lens.iter().product())
        }
    }

    /// The axis values of design `index` (the last axis varies fastest).
    pub fn values(&self, index: u64) -> Vec<AxisValue> {
        if self.zip {
            return self
                .axes
                .iter()
                .map(|a| a.values[index as usize].clone())
                .collect();
        }
        let mut rest = index;
        let mut out = vec![AxisValue::Number(0.0); self.axes.len()];
        for (i, a) in self.axes.iter().enumerate().rev() {
            let n = a.values.len() as u64;
            out[i] = a.values[(rest % n) as usize].clone();
            rest /= n;
        }
        out
    }

    /// The plant of design `values`: the base file, the layout files over it, then the keys.
    pub fn params(&self, values: &[AxisValue]) -> Result<Params, String> {
        let mut tree: toml::Table = toml::from_str(&self.plant_toml).map_err(|e| e.to_string())?;
        for (axis, v) in self.axes.iter().zip(values) {
            if let (LAYOUT_AXIS, AxisValue::File(f)) = (axis.key.as_str(), v) {
                let text = self.overlays.get(f).ok_or(format!("{f}: not read"))?;
                let over: toml::Table = toml::from_str(text).map_err(|e| format!("{f}: {e}"))?;
                merge_tables(&mut tree, over);
            }
        }
        let text = toml::to_string(&tree).map_err(|e| e.to_string())?;
        let p = Params::from_toml_str(&text, "the design").map_err(|e| e.to_string())?;
        let mut keys = Vec::new();
        for (axis, v) in self.axes.iter().zip(values) {
            if let AxisValue::Number(x) = v {
                keys.push((ParamKey::parse(&axis.key).map_err(|e| e.to_string())?, *x));
            }
        }
        set_all(&p, &keys).map_err(|e| e.to_string())
    }
}

/// `over`'s tables merged into `base` key by key, its values replacing `base`'s.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// One design's result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DesignResult {
    pub index: u64,
    pub values: Vec<AxisValue>,
    /// Why the design could not be evaluated (e.g. a parameter out of range).
    pub error: Option<String>,
    /// The controller file's closed loop on this design (below 1: stable).
    pub reference_spectral_radius: Option<f64>,
    /// The fastest unstable z and tilt poles (rad/s).
    pub poles: Option<Poles>,
    /// The reference structure retuned (`None`: not a reference-structure controller, or no
    /// stable gains found).
    pub retuned: Option<Retuned>,
    /// The design checks with the retuned controller (the file's when there is none).
    pub checks: Option<DesignChecks>,
}

/// A sweep's result: its config and the designs of its shard (all without a shard).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ExploreResult {
    pub config: ExploreConfig,
    pub shard: Option<Shard>,
    pub designs: Vec<DesignResult>,
}

/// The controller file with the retuned gains.
pub fn retuned_controller(ctrl: &ControllerConfig, r: &Retuned) -> ControllerConfig {
    let mut c = ctrl.clone();
    let scaled = levsim_control::config::Loops {
        g_z: scale_frequency(&ctrl.loops.g_z, r.alpha_z),
        g_phi: scale_frequency(&ctrl.loops.g_phi, r.alpha_tilt),
        g_theta: scale_frequency(&ctrl.loops.g_theta, r.alpha_tilt),
        ..ctrl.loops.clone()
    };
    c.loops = with_gain(
        &with_gain(
            &with_gain(&scaled, GainKind::Vertical, r.k_z),
            GainKind::Tilt,
            r.k_tilt,
        ),
        GainKind::Lateral,
        r.g_x,
    );
    c
}

/// The base design's retuning rule (`None` for a controller that is not the reference
/// structure).
pub fn base_rule(
    base: &Params,
    ctrl: &ControllerConfig,
) -> Result<Option<RetuneRule>, ExploreError> {
    if ctrl.state_space.is_some() {
        return Ok(None);
    }
    let sys = CoupledSystem::new(base)?;
    let k =
        MimoController::from_config(ctrl, sys.ts).map_err(|e| ExploreError::Base(e.to_string()))?;
    let a = super::analyse(&sys, &k, None, false);
    let poles = Poles::of(&a.report.unstable_labels, &a.report.unstable_rad_s);
    Ok(Some(RetuneRule::from_base(
        &a.plant,
        &a.ft,
        &ctrl.loops,
        poles,
    )))
}

fn evaluate(cfg: &ExploreConfig, ctrl: &ControllerConfig, index: u64) -> DesignResult {
    let values = cfg.values(index);
    let mut r = DesignResult {
        index,
        values: values.clone(),
        error: None,
        reference_spectral_radius: None,
        poles: None,
        retuned: None,
        checks: None,
    };
    if let Err(e) = evaluate_into(cfg, ctrl, &values, &mut r) {
        r.error = Some(e);
    }
    r
}

fn evaluate_into(
    cfg: &ExploreConfig,
    ctrl: &ControllerConfig,
    values: &[AxisValue],
    r: &mut DesignResult,
) -> Result<(), String> {
    let params = cfg.params(values)?;
    let sys = CoupledSystem::new(&params).map_err(|e| e.to_string())?;
    let k_ref = MimoController::from_config(ctrl, sys.ts).map_err(|e| e.to_string())?;
    let a = super::analyse(&sys, &k_ref, None, false);
    r.reference_spectral_radius = Some(a.report.closed_loop_spectral_radius);
    let poles = Poles::of(&a.report.unstable_labels, &a.report.unstable_rad_s);
    r.poles = Some(poles);
    r.retuned = cfg
        .rule
        .and_then(|rule| rule.retune(&a.plant, &a.ft, &ctrl.loops, &poles));
    let k = match &r.retuned {
        Some(t) => MimoController::from_config(&retuned_controller(ctrl, t), sys.ts)
            .map_err(|e| e.to_string())?,
        None => k_ref,
    };
    r.checks = Some(design::checks(&sys, &a, &k, ctrl.disturbance.width_s));
    Ok(())
}

/// Run the designs of `shard` (all without one) on every core; `tick` after each.
pub fn run(
    cfg: &ExploreConfig,
    ctrl: &ControllerConfig,
    shard: Option<Shard>,
    tick: &(dyn Fn() + Sync),
) -> Result<ExploreResult, ExploreError> {
    let n = cfg.count()?;
    check_keys(cfg)?;
    let mine: Vec<u64> = (0..n)
        .filter(|i| shard.is_none_or(|s| i % s.n == s.k - 1))
        .collect();
    let designs = mine
        .par_iter()
        .map(|&i| {
            let d = evaluate(cfg, ctrl, i);
            tick();
            d
        })
        .collect();
    Ok(ExploreResult {
        config: cfg.clone(),
        shard,
        designs,
    })
}

/// Every numeric axis names a continuous parameter of the first design's plant (its layout
/// files applied), so a misspelt key fails the sweep at once instead of every design.
fn check_keys(cfg: &ExploreConfig) -> Result<(), ExploreError> {
    let layouts = ExploreConfig {
        axes: cfg
            .axes
            .iter()
            .filter(|a| a.key == LAYOUT_AXIS)
            .cloned()
            .collect(),
        ..cfg.clone()
    };
    let files: Vec<AxisValue> = layouts.axes.iter().map(|a| a.values[0].clone()).collect();
    let base = layouts.params(&files).map_err(ExploreError::Base)?;
    for a in cfg.axes.iter().filter(|a| a.key != LAYOUT_AXIS) {
        let spec = |e: levsim_model::param_keys::KeyError| ExploreError::Spec(e.to_string());
        ParamKey::parse(&a.key)
            .map_err(spec)?
            .value_in(&base)
            .map_err(spec)?;
    }
    Ok(())
}

/// Join the shards of one sweep into the result of one run.
pub fn merge(parts: Vec<ExploreResult>) -> Result<ExploreResult, ExploreError> {
    let cfg = parts
        .first()
        .ok_or(ExploreError::NothingToMerge)?
        .config
        .clone();
    let mut designs = Vec::new();
    for p in parts {
        if p.config != cfg {
            return Err(ExploreError::DifferentSweeps);
        }
        designs.extend(p.designs);
    }
    designs.sort_by_key(|d| d.index);
    let n = cfg.count()?;
    for want in 0..n {
        match designs.get(want as usize) {
            Some(d) if d.index == want => {}
            Some(d) if d.index < want => {
                return Err(ExploreError::Shard {
                    index: d.index,
                    what: "duplicated",
                })
            }
            _ => {
                return Err(ExploreError::Shard {
                    index: want,
                    what: "missing",
                })
            }
        }
    }
    if designs.len() as u64 != n {
        return Err(ExploreError::Shard {
            index: n,
            what: "duplicated",
        });
    }
    Ok(ExploreResult {
        config: cfg,
        shard: None,
        designs,
    })
}
