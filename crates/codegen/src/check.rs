//! The word-length analysis (`levsim codegen --check`): for each realization and precision,
//! what rounding the coefficients does to the law's poles, to the closed loop's poles and to
//! the disk margins (against the f64 law as levsim-controller runs it), and what the
//! arithmetic does to the pulse experiment, run in this process with the executor in that
//! precision on the plant (the lockstep plant, bit for bit). The default realization is the
//! first, in the order of fewest operations, whose f32 margins stay within 1 % of f64.
use levsim_analysis::margins::{multi_loop, Grid, LoopModel, Side};
use levsim_control::closed_loop::{closed_loop_matrix, MimoController};
use levsim_engine::{EngineKind, Initial};
use levsim_model::linearize::{carrier_sampled, SampledModel};
use levsim_model::params::Params;
use levsim_record::messages::FLAG_LEVITATION_LOST;
use levsim_sim::plant_sim::PlantSim;
use nalgebra::{Complex, DMatrix};
use rayon::prelude::*;

use super::exec::Exec;
use super::plan::Plan;
use super::real::{Precision, Real};
use super::realization::Realization;

/// The largest relative change of either disk margin in f32 a default realization may show.
pub const DEFAULT_MARGIN_TOLERANCE: f64 = 0.01;

/// What rounding the coefficients to one precision does to the loop (linear analysis).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Rounding {
    pub realization: Realization,
    pub precision: Precision,
    /// The law's poles: the largest |z| and the worst distance of a pole from its f64 place.
    pub law_radius: f64,
    pub law_pole_shift: f64,
    /// The closed loop's spectral radius (< 1: stable) and its worst pole displacement.
    pub closed_loop_radius: f64,
    pub closed_loop_pole_shift: f64,
    /// Multi-loop disk margins at the plant input and output (all channels at once; `None`
    /// when the closed loop is unstable) and their change relative to f64.
    pub input_margin: Option<f64>,
    pub output_margin: Option<f64>,
    pub margin_change: Option<f64>,
}

/// Where in q = [x, y, z, θ, φ] the peaks z, φ, θ, x, y are.
pub const PEAK_AXES: [usize; 5] = [2, 4, 3, 0, 1];

/// The pulse experiment with the executor in one precision.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Flight {
    pub realization: Realization,
    pub precision: Precision,
    /// Levitation held to the end; otherwise when it was lost (s).
    pub levitated: bool,
    pub lost_at_s: Option<f64>,
    /// Largest |z|, |φ|, |θ|, |x|, |y| over the run (m, rad).
    pub peaks: [f64; 5],
    /// Largest relative difference of a peak from the f64 flight of the same realization.
    pub peak_change: Option<f64>,
    /// Largest |command − f64 command| over the run, relative to the largest |command| (V/V).
    pub command_deviation: Option<f64>,
    /// Ranges for a fixed-point design.
    pub ranges: Ranges,
}

/// The largest magnitudes over a flight: of each block's states, and of the signals (V).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Ranges {
    pub states: Vec<(String, f64)>,
    /// ζ as sampled (offsets included), ζ − ζ_trim − ft, v = M(…), u − ū.
    pub zeta_v: f64,
    pub cleaned_v: f64,
    pub decoupled_v: f64,
    pub command_v: f64,
}

impl Ranges {
    fn take<R: Real>(&mut self, zeta: &[f64; 6], exec: &Exec<R>) {
        for (name, m) in exec.state_magnitudes() {
            match self.states.iter_mut().find(|(n, _)| n == name) {
                Some((_, v)) => *v = v.max(m),
                None => self.states.push((name.to_string(), m)),
            }
        }
        let [d, v, u] = exec.signal_magnitudes();
        self.zeta_v = zeta.iter().fold(self.zeta_v, |m, z| m.max(z.abs()));
        self.cleaned_v = self.cleaned_v.max(d);
        self.decoupled_v = self.decoupled_v.max(v);
        self.command_v = self.command_v.max(u);
    }
}

/// The whole analysis.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub engine: String,
    pub duration_s: f64,
    pub rounding: Vec<Rounding>,
    pub flights: Vec<Flight>,
    /// The realization `levsim codegen` writes without `--realization`.
    pub default_realization: Option<Realization>,
}

/// The realizations a controller file can take, in the order of fewest operations.
pub fn candidates(state_space: bool) -> Vec<Realization> {
    let order = [
        Realization::Sos,
        Realization::Delta,
        Realization::Ss,
        Realization::Direct,
    ];
    order
        .into_iter()
        .filter(|r| !state_space || r.fits_state_space())
        .collect()
}

/// The eigenvalues of A.
fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    if a.nrows() == 0 {
        return vec![];
    }
    a.complex_eigenvalues().iter().copied().collect()
}

/// The worst distance from each pole of `want` to the nearest unused one of `got`.
fn worst_shift(want: &[Complex<f64>], got: &[Complex<f64>]) -> f64 {
    let mut used = vec![false; got.len()];
    let mut worst = 0.0f64;
    for w in want {
        let best = (0..got.len())
            .filter(|&j| !used[j])
            .min_by(|&i, &j| (got[i] - w).norm().total_cmp(&(got[j] - w).norm()));
        match best {
            Some(j) => {
                used[j] = true;
                worst = worst.max((got[j] - w).norm());
            }
            None => return f64::INFINITY,
        }
    }
    worst
}

/// The closed loop's eigenvalues, in the plant's scaled states (as `closed_loop_radius`).
fn closed_loop_poles(
    plant: &SampledModel,
    ft: &SampledModel,
    k: &MimoController,
) -> Vec<Complex<f64>> {
    let a = closed_loop_matrix(plant, ft, k);
    let mut s = plant.scales.clone();
    s.extend_from_slice(&ft.scales);
    s.extend(std::iter::repeat_n(1.0, k.a.nrows()));
    eigenvalues(&DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| {
        a[(i, j)] * s[j] / s[i]
    }))
}

/// The sampled plant and its feedthrough model, the loop analyses' plant.
pub struct LoopPlant {
    pub plant: SampledModel,
    pub ft: SampledModel,
}

impl LoopPlant {
    pub fn new(sys: &levsim_model::system::CoupledSystem) -> Self {
        let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
        Self {
            plant: carrier_sampled(sys, steps, false),
            ft: carrier_sampled(sys, steps, true),
        }
    }
}

struct Reference {
    law_poles: Vec<Complex<f64>>,
    loop_poles: Vec<Complex<f64>>,
    margins: [f64; 2],
}

/// Points of the check's frequency grid: a quarter of `levsim margins`' (the maxima are
/// refined by golden section all the same), as the check computes margins for up to 13 laws.
pub const CHECK_GRID_POINTS: usize = 300;

/// The multi-loop disk margins [input, output] (balanced disks, `levsim margins`' grid).
fn multi_loop_margins(lp: &LoopPlant, k: &MimoController) -> [f64; 2] {
    let lm = LoopModel::new(&lp.plant, &lp.ft, k);
    let grid = Grid {
        points: CHECK_GRID_POINTS,
        ..Grid::default()
    };
    let omegas = grid.omegas(lp.plant.ts);
    [Side::Input, Side::Output].map(|side| multi_loop(&lm, side, 0.0, &omegas).disk_margin)
}

/// What rounding `plan`'s coefficients to `p` does, against `reference` (the f64 `ss` law).
fn rounding(
    lp: &LoopPlant,
    plan: &Plan,
    p: Precision,
    reference: &Reference,
    cancels: bool,
) -> Rounding {
    let k = plan.law.rounded(p).to_mimo(cancels);
    let law_poles = eigenvalues(&k.a);
    let loop_poles = closed_loop_poles(&lp.plant, &lp.ft, &k);
    let radius = loop_poles.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let m = (radius < 1.0).then(|| multi_loop_margins(lp, &k));
    Rounding {
        realization: plan.realization,
        precision: p,
        law_radius: law_poles.iter().map(|z| z.norm()).fold(0.0, f64::max),
        law_pole_shift: worst_shift(&reference.law_poles, &law_poles),
        closed_loop_radius: radius,
        closed_loop_pole_shift: worst_shift(&reference.loop_poles, &loop_poles),
        input_margin: m.map(|m| m[0]),
        output_margin: m.map(|m| m[1]),
        margin_change: m.map(|m| {
            (0..2)
                .map(|i| (m[i] / reference.margins[i] - 1.0).abs())
                .fold(0.0, f64::max)
        }),
    }
}

/// The plant and run of the flights.
pub struct Experiment<'a> {
    pub params: &'a Params,
    pub engine: EngineKind,
    pub duration_s: f64,
}

/// One flight: the pulse experiment with the executor in `R`; the commands are returned for
/// the comparison with f64.
pub fn fly<R: Real>(e: &Experiment, plan: &Plan) -> Result<(Flight, Vec<[f64; 4]>), String> {
    let mut sim =
        PlantSim::new(e.params, e.engine, &Initial::default(), None).map_err(|x| x.to_string())?;
    let ticks = (e.duration_s / sim.ts_s()).round() as u64;
    let mut exec = Exec::<R>::new(plan);
    let mut peaks = [0.0f64; 5];
    let mut ranges = Ranges::default();
    let mut lost_at_s = None;
    let mut commands = Vec::with_capacity(ticks as usize);
    for _ in 0..ticks {
        let s = sim.sample().map_err(|x| x.to_string())?;
        if s.flags & FLAG_LEVITATION_LOST != 0 && lost_at_s.is_none() {
            lost_at_s = Some(s.seq as f64 * sim.ts_s());
        }
        let (u, _) = exec.answer(s.seq, &s.zeta.map(R::from_f64));
        let u = u.map(R::to_f64);
        commands.push(u);
        ranges.take(&s.zeta, &exec);
        let truth = sim.step(u).map_err(|x| x.to_string())?;
        for (p, i) in peaks.iter_mut().zip(PEAK_AXES) {
            *p = p.max(truth.q[i].abs());
        }
    }
    let flight = Flight {
        realization: plan.realization,
        precision: if std::mem::size_of::<R>() == 4 {
            Precision::F32
        } else {
            Precision::F64
        },
        levitated: lost_at_s.is_none(),
        lost_at_s,
        peaks,
        peak_change: None,
        command_deviation: None,
        ranges,
    };
    Ok((flight, commands))
}

/// A peak below this (m or rad, 0.01 µm or µrad) is an axis the run did not excite.
pub const EXCITED_PEAK: f64 = 1e-8;

/// The f32 flight compared with the f64 flight of the same realization.
fn compare(f32_flight: &mut Flight, f64_flight: &Flight, u32s: &[[f64; 4]], u64s: &[[f64; 4]]) {
    // (an axis no pulse of the run excited peaks at rounding noise: not compared)
    f32_flight.peak_change = Some(
        (0..5)
            .filter(|&i| f64_flight.peaks[i] > EXCITED_PEAK)
            .map(|i| (f32_flight.peaks[i] / f64_flight.peaks[i] - 1.0).abs())
            .fold(0.0, f64::max),
    );
    let scale = u64s.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let dev = u32s
        .iter()
        .flatten()
        .zip(u64s.iter().flatten())
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    f32_flight.command_deviation = Some(dev / scale);
}

/// The plans of a controller in every candidate realization (f64 coefficients).
pub type Plans = Vec<Plan>;

impl Reference {
    fn new(lp: &LoopPlant, reference_plan: &Plan, cancels: bool) -> Self {
        let k = reference_plan.law.to_mimo(cancels);
        Self {
            law_poles: eigenvalues(&k.a),
            loop_poles: closed_loop_poles(&lp.plant, &lp.ft, &k),
            margins: multi_loop_margins(lp, &k),
        }
    }
}

/// The default realization alone: the f32 rows of the plans in order, up to the first that
/// passes (what `levsim codegen` computes without `--realization`).
pub fn default_realization(
    lp: &LoopPlant,
    reference_plan: &Plan,
    plans: &[Plan],
    cancels: bool,
) -> Option<Realization> {
    let reference = Reference::new(lp, reference_plan, cancels);
    plans
        .iter()
        .map(|plan| rounding(lp, plan, Precision::F32, &reference, cancels))
        .find(|r| choose(std::slice::from_ref(r)).is_some())
        .map(|r| r.realization)
}

/// Rounding rows for every plan and precision, against the f64 `ss` law.
pub fn roundings(
    lp: &LoopPlant,
    reference_plan: &Plan,
    plans: &[Plan],
    cancels: bool,
) -> Vec<Rounding> {
    let reference = Reference::new(lp, reference_plan, cancels);
    let jobs: Vec<(&Plan, Precision)> = plans
        .iter()
        .flat_map(|plan| [Precision::F64, Precision::F32, Precision::Q31].map(|p| (plan, p)))
        .collect();
    jobs.par_iter()
        .map(|(plan, p)| rounding(lp, plan, *p, &reference, cancels))
        .collect()
}

/// The default realization: the first plan (fewest operations first) whose f32 closed loop
/// is stable with both margins within [`DEFAULT_MARGIN_TOLERANCE`] of f64.
pub fn choose(rows: &[Rounding]) -> Option<Realization> {
    rows.iter()
        .find(|r| {
            r.precision == Precision::F32
                && r.closed_loop_radius < 1.0
                && r.margin_change
                    .is_some_and(|c| c <= DEFAULT_MARGIN_TOLERANCE)
        })
        .map(|r| r.realization)
}

/// The flights of every plan in f64 and f32.
pub fn flights(e: &Experiment, plans: &[Plan]) -> Result<Vec<Flight>, String> {
    let pairs: Vec<Result<[Flight; 2], String>> = plans
        .par_iter()
        .map(|plan| {
            let (f64_flight, u64s) = fly::<f64>(e, plan)?;
            let (mut f32_flight, u32s) = fly::<f32>(e, plan)?;
            compare(&mut f32_flight, &f64_flight, &u32s, &u64s);
            Ok([f64_flight, f32_flight])
        })
        .collect();
    let mut out = Vec::new();
    for p in pairs {
        out.extend(p?);
    }
    Ok(out)
}

/// Everything: the rounding rows, the flights and the default.
pub fn check(
    lp: &LoopPlant,
    e: &Experiment,
    reference_plan: &Plan,
    plans: &[Plan],
    cancels: bool,
) -> Result<Check, String> {
    let rounding = roundings(lp, reference_plan, plans, cancels);
    Ok(Check {
        engine: format!("{:?}", e.engine).to_lowercase(),
        duration_s: e.duration_s,
        default_realization: choose(&rounding),
        flights: flights(e, plans)?,
        rounding,
    })
}
