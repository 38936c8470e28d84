//! `levsim identify`: the feedthrough FIR with the disk frozen (`control::identify`), or,
//! with `--closed-loop`, the plant from recordings of excited closed-loop runs
//! (`analysis::frf`, `analysis::plant_id`; docs/identification.md).
use anyhow::{bail, Context, Result};
use levsim_analysis::frf::{estimate, FrfLayout, IdTick};
use levsim_analysis::plant_id::{identify as identify_plant, IdOptions, InputBasis};
use levsim_analysis::plant_id_compare::{compare, Comparison};
use levsim_control::config::ControllerConfig;
use levsim_control::excitation::{ExcitationPlan, ExcitationSample, Point};
use levsim_control::feedthrough::FirTaps;
use levsim_control::reference::TELEMETRY_EXCITATION_SETTLING;
use levsim_engine::EngineKind;
use levsim_model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::messages::{
    ControllerTelemetry, FLAG_COMMAND_CLAMPED, FLAG_COMMAND_HELD, FLAG_LEVITATION_LOST,
    FLAG_TOUCHDOWN, FLAG_TRIM_FALLBACK,
};
use levsim_record::reader::{read_recording, Recording};
use levsim_record::ATTACH_PLANT_CONFIG;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().write_all(text.as_bytes());
}

#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// Plant parameters (TOML). With --closed-loop: the model to compare with (default: the
    /// recording's attached plant configuration).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "carrier")]
    pub engine: EngineKind,
    /// Number of FIR taps.
    #[arg(long, default_value_t = 40, value_parser = levsim_cli::u64_in(1, 10_000, "number of taps"))]
    pub taps: u64,
    /// PRBS samples.
    #[arg(long, default_value_t = 8000, value_parser = levsim_cli::u64_in(5, 10_000_000, "number of samples"))]
    pub samples: u64,
    /// PRBS amplitude (V).
    #[arg(long, default_value_t = 0.05, value_parser = levsim_cli::f64_in(0.0, true, 1.0, "number of volts"))]
    pub amplitude: f64,
    /// Where to write the taps (JSON, loaded by `levsim-controller --fir`), or with
    /// --closed-loop the identification (JSON; default id.json).
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Identify the plant from recordings of closed-loop runs with an `[excitation]`.
    #[arg(long, value_name = "REC.mcap", num_args = 1..)]
    pub closed_loop: Vec<PathBuf>,
    /// Compare with the model (of --config, else of the recording's plant configuration).
    #[arg(long)]
    pub compare_model: bool,
    /// The frozen-disk FIR (`levsim identify -o fir.json`) to remove the feedthrough.
    #[arg(long, value_name = "FIR.json")]
    pub feedthrough: Option<PathBuf>,
    /// The controller configuration whose `[excitation]` ran, for recordings whose
    /// controller published no excitation telemetry (a foreign controller).
    #[arg(long, value_name = "CONTROLLER.toml")]
    pub excitation: Option<PathBuf>,
    /// Highest line of the parametric fit (Hz).
    #[arg(long, default_value_t = 30.0, value_parser = levsim_cli::f64_in(0.0, true, 2500.0, "frequency in Hz"))]
    pub fit_max_hz: f64,
    /// Largest model order tried.
    #[arg(long, default_value_t = 20, value_parser = levsim_cli::u64_in(1, 60, "model order"))]
    pub max_order: u64,
    /// Write the figures (Fig. 5 and Fig. 7 analogues, poles) to DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
}

/// Runs `levsim identify`.
pub fn run(a: &IdentifyArgs) -> Result<()> {
    if a.closed_loop.is_empty() {
        frozen_disk(a)
    } else {
        closed_loop(a)
    }
}

fn frozen_disk(a: &IdentifyArgs) -> Result<()> {
    use levsim_analysis::feedthrough_id::{identify, IdentifyOptions};
    if a.taps == 0 || a.samples < 4 * a.taps + 1 {
        bail!(
            "--samples must exceed 4 × --taps (got {} samples for {} taps)",
            a.samples,
            a.taps
        );
    }
    let params = levsim_model::params::Params::load(a.config.as_deref())?;
    let sys = levsim_model::system::CoupledSystem::new(&params)?;
    let opts = IdentifyOptions {
        engine: a.engine,
        taps: a.taps as usize,
        samples: a.samples as usize,
        amplitude_v: a.amplitude,
        ..Default::default()
    };
    let (taps, rep) = identify(&sys, &opts).map_err(anyhow::Error::msg)?;
    let out = a
        .output
        .clone()
        .unwrap_or_else(|| PathBuf::from("fir.json"));
    std::fs::write(&out, serde_json::to_vec_pretty(&taps)?)
        .with_context(|| format!("cannot write {}", out.display()))?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&rep)?));
    } else {
        emit(&format!(
            "identified {} taps on the {} engine from {} PRBS samples; wrote {}\n  max tap error vs the model's P_ft: {:.2e} of the largest tap\n  DC ζ1/u1: fit {:.5}, model {:.5}; residual RMS {:.2e} V\n",
            rep.taps, rep.engine, rep.samples, out.display(), rep.max_rel_tap_error, rep.dc_fit, rep.dc_model, rep.residual_rms_v
        ));
    }
    Ok(())
}

/// How the samples of a recording were taken.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SampleAccounting {
    pub samples: usize,
    /// Ticks whose command was missing and held by the plant: the input is the previous one.
    pub held_reconstructed: usize,
    /// Ticks that cannot be used (trim fallback, clamped command, no command, a disturbance
    /// pulse, touchdown or lost levitation, the last sample): their periods are dropped.
    pub untrusted: usize,
}

/// The excitation of one sample and its injection point: from a plan, or from the
/// controller's telemetry.
fn excitation_of(
    seq: u64,
    tel: Option<&ControllerTelemetry>,
    plan: Option<&(ExcitationPlan, Point)>,
) -> (ExcitationSample, Option<Point>) {
    if let Some((p, point)) = plan {
        return (p.at(seq), Some(*point));
    }
    match tel {
        Some(t) => (
            ExcitationSample {
                value_v: t.excitation_v,
                block: t.excitation_block,
                period_samples: t.excitation_period,
                settling: t.flags & TELEMETRY_EXCITATION_SETTLING != 0,
            },
            Point::from_code(t.excitation_point),
        ),
        None => (ExcitationSample::default(), None),
    }
}

/// The samples of one recording as the estimator wants them: the applied input in the
/// basis of the injection point (a held command replaced by the one the plant held), the
/// excitation, and which samples cannot be trusted.
pub fn ticks_from_recording(
    rec: &Recording,
    plan: Option<&(ExcitationPlan, Point)>,
    block_offset: u32,
) -> Result<(Vec<IdTick>, Point, SampleAccounting)> {
    let mut zeta = rec.zeta.clone();
    zeta.sort_by_key(|s| s.seq);
    let cmd: HashMap<u64, [f64; 4]> = rec.u.iter().map(|c| (c.seq, c.u)).collect();
    let tel: HashMap<u64, &ControllerTelemetry> =
        rec.controller.iter().map(|t| (t.seq, t)).collect();
    let mut point = None;
    let mut acc = SampleAccounting::default();
    let mut ticks = Vec::with_capacity(zeta.len());
    let mut applied: Option<[f64; 4]> = None;
    for (i, s) in zeta.iter().enumerate() {
        let t = tel.get(&s.seq).copied();
        let (ex, at) = excitation_of(s.seq, t, plan);
        point = point.or(at);
        // the flags of the next sample tell what the plant did with this tick's command
        let next = zeta
            .get(i + 1)
            .filter(|n| n.seq == s.seq + 1)
            .map(|n| n.flags);
        let mut valid = s.flags & (FLAG_TOUCHDOWN | FLAG_LEVITATION_LOST) == 0;
        let u = match next {
            Some(f) if f & FLAG_TRIM_FALLBACK != 0 || f & FLAG_COMMAND_CLAMPED != 0 => None,
            Some(f) if f & FLAG_COMMAND_HELD != 0 => {
                acc.held_reconstructed += 1;
                applied
            }
            Some(_) => cmd.get(&s.seq).copied(),
            None => None,
        };
        if let Some(t) = t {
            valid &= t.disturbance_v.iter().all(|d| *d == 0.0);
        }
        valid &= u.is_some();
        if !valid {
            acc.untrusted += 1;
        }
        applied = u.or(applied);
        ticks.push(IdTick {
            seq: s.seq,
            zeta_v: s.zeta,
            input_v: u.unwrap_or([0.0; 4]),
            r_v: ex.value_v,
            block: ex.block + block_offset,
            period: ex.period_samples,
            settling: ex.settling,
            valid,
        });
    }
    acc.samples = ticks.len();
    let Some(point) = point else {
        bail!("no excitation in the recording: run the controller with an [excitation] section (or pass --excitation CONTROLLER.toml for a controller that publishes no telemetry)");
    };
    let basis = basis_of(point);
    for t in &mut ticks {
        t.input_v = basis.input_of(&t.input_v);
    }
    Ok((ticks, point, acc))
}

fn basis_of(point: Point) -> InputBasis {
    match point {
        Point::Dac => InputBasis::Dac,
        _ => InputBasis::Decoupled,
    }
}

/// The identification and, with `--compare-model`, the comparison, as `id.json` holds them.
#[derive(serde::Serialize)]
struct Output<'a> {
    recordings: Vec<String>,
    point: Point,
    samples: Vec<SampleAccounting>,
    #[serde(flatten)]
    id: levsim_analysis::plant_id_report::IdReport<'a>,
    comparison: Option<&'a Comparison>,
}

fn closed_loop(a: &IdentifyArgs) -> Result<()> {
    let excitation = match &a.excitation {
        Some(p) => {
            let cfg = ControllerConfig::load(Some(p))?;
            if !cfg.excitation.enabled {
                bail!("{}: [excitation] is not enabled", p.display());
            }
            // the plan's sample period is the plant's, known once a recording is read
            Some(cfg.excitation)
        }
        None => None,
    };
    let mut plan: Option<(ExcitationPlan, Point)> = None;
    let mut all = vec![];
    let mut accounts = vec![];
    let mut point: Option<Point> = None;
    let mut first: Option<Recording> = None;
    for path in &a.closed_loop {
        let rec =
            read_recording(path).with_context(|| format!("cannot read {}", path.display()))?;
        if let Some(n) = rec.truncation_notice() {
            eprintln!("{}: {n}", path.display());
        }
        if let (Some(ex), None) = (&excitation, &plan) {
            let ts = plant_params(a, Some(&rec))?
                .map(|p| p.ts_s())
                .unwrap_or_else(|| Params::default().ts_s());
            ex.check_sampling(ts)?;
            plan = Some((ExcitationPlan::new(ex, ts), ex.point));
        }
        let offset = all.iter().map(|t: &IdTick| t.block + 1).max().unwrap_or(0);
        let (ticks, p, acc) = ticks_from_recording(&rec, plan.as_ref(), offset)
            .with_context(|| path.display().to_string())?;
        if point.is_some_and(|q| basis_of(q) != basis_of(p)) {
            bail!(
                "{}: excited at {p:?}, the other recordings elsewhere; identify them separately",
                path.display()
            );
        }
        point = Some(p);
        all.extend(ticks);
        accounts.push(acc);
        first.get_or_insert(rec);
    }
    let point = point.unwrap_or(Point::Decoupled);
    let basis = basis_of(point);
    let mut r_channels = [false; 4];
    for t in &all {
        for (c, v) in t.r_v.iter().enumerate() {
            r_channels[c] |= *v != 0.0;
        }
    }
    let layout = FrfLayout {
        inputs: basis.inputs(),
        r_channels,
    };
    let params = plant_params(a, first.as_ref())?;
    let ts = params
        .as_ref()
        .map(Params::ts_s)
        .unwrap_or_else(|| Params::default().ts_s());
    let est = estimate(&all, &layout, ts)?;
    let feedthrough = match &a.feedthrough {
        Some(p) => Some(FirTaps::load(p).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let opts = IdOptions {
        basis,
        feedthrough,
        fit_max_hz: a.fit_max_hz,
        max_order: a.max_order as usize,
        ..IdOptions::default()
    };
    let id = identify_plant(est, &opts);
    let model = match (&params, a.compare_model) {
        (Some(p), true) => Some(ModelRef::new(p, recorded_engine(first.as_ref()))?),
        (None, true) => {
            bail!("the recording has no {ATTACH_PLANT_CONFIG}: pass --config PLANT.toml to compare")
        }
        _ => None,
    };
    let comparison = model
        .as_ref()
        .map(|m| compare(&id, &m.plant, &m.ft, &m.sys));
    let out = Output {
        recordings: a
            .closed_loop
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        point,
        samples: accounts,
        id: levsim_analysis::plant_id_report::IdReport::new(&id),
        comparison: comparison.as_ref(),
    };
    let path = a.output.clone().unwrap_or_else(|| PathBuf::from("id.json"));
    std::fs::write(&path, serde_json::to_vec_pretty(&out)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    } else {
        emit(&levsim_analysis::plant_id_report::summary(
            &id,
            comparison.as_ref(),
            &path,
        ));
    }
    if let Some(dir) = &a.plots {
        let lines = model.as_ref().map(|m| levsim_plot::identify::ModelLines {
            plant: &m.plant,
            ft: &m.ft,
            poles: levsim_analysis::plant_id_compare::model_poles(
                &m.plant,
                &m.sys,
                opts.fit_max_hz,
            )
            .iter()
            .map(|e| nalgebra::Complex::new(e.re, e.im))
            .collect(),
        });
        for p in levsim_plot::identify::figures(&id, lines.as_ref(), dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}

/// The recording's plant parameters: `--config`, else its attached configuration.
fn plant_params(a: &IdentifyArgs, rec: Option<&Recording>) -> Result<Option<Params>> {
    Ok(
        match (
            &a.config,
            rec.and_then(|r| r.attachment_text(ATTACH_PLANT_CONFIG)),
        ) {
            (Some(p), _) => Some(Params::load(Some(Path::new(p)))?),
            (None, Some(text)) => Some(Params::from_toml_str(text, ATTACH_PLANT_CONFIG)?),
            (None, None) => None,
        },
    )
}

/// The model an identification is compared with.
pub struct ModelRef {
    pub sys: CoupledSystem,
    pub plant: SampledModel,
    pub ft: SampledModel,
}

impl ModelRef {
    /// The linearization of the engine's formulation: the averaged engine integrates the
    /// carrier-averaged equations, the others the carrier-level ones.
    pub fn new(params: &Params, engine: EngineKind) -> Result<Self> {
        let sys = CoupledSystem::new(params)?;
        let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
        let (plant, ft) = match engine {
            EngineKind::Averaged => (averaged_sampled(&sys, false), averaged_sampled(&sys, true)),
            _ => (
                carrier_sampled(&sys, steps, false),
                carrier_sampled(&sys, steps, true),
            ),
        };
        Ok(ModelRef { plant, ft, sys })
    }
}

/// The engine a recording was made with (carrier-level when it does not say).
fn recorded_engine(rec: Option<&Recording>) -> EngineKind {
    match rec.and_then(|r| levsim_runtime::replay::recorded_meta(r, "engine")) {
        Some("averaged") => EngineKind::Averaged,
        Some("sampled") => EngineKind::Sampled,
        _ => EngineKind::Carrier,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_record::messages::{ActuatorCommand, SensorSample};

    /// Ten samples of a block with period 5; the commands are u = seq.
    fn recording(flags: &[(u64, u32)], missing_zeta: &[u64]) -> Recording {
        let mut rec = Recording::default();
        for k in 0..10u64 {
            let f = flags
                .iter()
                .find(|(s, _)| *s == k)
                .map(|(_, f)| *f)
                .unwrap_or(0);
            if !missing_zeta.contains(&k) {
                rec.zeta.push(SensorSample {
                    seq: k,
                    t_ns: k * 200_000,
                    zeta: [k as f64; 6],
                    flags: f,
                });
            }
            rec.u.push(ActuatorCommand {
                seq: k,
                u: [k as f64; 4],
            });
            rec.controller.push(ControllerTelemetry {
                seq: k,
                excitation_v: [1.0, 0.0, 0.0, 0.0],
                excitation_point: Point::Dac.code(),
                excitation_period: 5,
                ..Default::default()
            });
        }
        rec
    }

    #[test]
    fn held_commands_are_replaced_by_what_the_plant_held() {
        // ζ[4] says the command for tick 3 was missing: the plant held tick 2's
        let (t, point, acc) =
            ticks_from_recording(&recording(&[(4, FLAG_COMMAND_HELD)], &[]), None, 0).unwrap();
        assert_eq!(point, Point::Dac);
        assert_eq!(acc.held_reconstructed, 1);
        assert_eq!(t[3].input_v, [2.0; 4]);
        assert!(t[3].valid && t[4].valid);
        assert_eq!(t[4].input_v, [4.0; 4]);
        // the last sample has no successor to say what happened to its command
        assert!(!t[9].valid);
        assert_eq!(acc.untrusted, 1);
    }

    #[test]
    fn trim_fallback_clamping_and_gaps_are_not_trusted() {
        let rec = recording(&[(2, FLAG_TRIM_FALLBACK), (7, FLAG_COMMAND_CLAMPED)], &[]);
        let (t, _, _) = ticks_from_recording(&rec, None, 0).unwrap();
        assert!(!t[1].valid, "the trim was applied, not the command");
        assert!(!t[6].valid, "the command was clamped");
        assert!(t[0].valid && t[2].valid && t[5].valid);
        // a missing ζ sample: its predecessor's fate is unknown and the seq has a gap
        let (t, _, _) = ticks_from_recording(&recording(&[], &[3]), None, 0).unwrap();
        assert!(!t[2].valid);
        assert_eq!(t[3].seq, 4);
    }

    #[test]
    fn a_recording_without_excitation_says_so() {
        let mut rec = recording(&[], &[]);
        rec.controller.clear();
        let e = ticks_from_recording(&rec, None, 0).unwrap_err().to_string();
        assert!(e.contains("no excitation"), "{e}");
    }
}
