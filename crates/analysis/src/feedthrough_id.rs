//! `levsim identify`: the feedthrough FIR H_fwd from an experiment, as the paper does it.
//! The plant runs with the disk frozen, u is excited with independent PRBS sequences, and
//! the MIMO FIR ζ[k] − ζ̄ = Σ_{i=1..n} H_i u[k−i] is fitted by least squares.
use levsim_base::rng::Lfsr;
use levsim_control::feedthrough::FirTaps;
use levsim_engine::carrier::CarrierEngine;
use levsim_engine::sampled::SampledEngine;
use levsim_engine::{Engine, EngineKind, Initial};
use levsim_model::linearize::carrier_sampled;
use levsim_model::linearize::markov_parameters;
use levsim_model::system::CoupledSystem;
use nalgebra::DMatrix;

/// Settings of the identification experiment.
#[derive(Debug, Clone, Copy)]
pub struct IdentifyOptions {
    pub engine: EngineKind,
    /// FIR taps to fit.
    pub taps: usize,
    /// Samples of excitation (after a settling period of `taps` samples).
    pub samples: usize,
    /// PRBS amplitude (V) around the trim.
    pub amplitude_v: f64,
    pub seed: u64,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self {
            engine: EngineKind::Carrier,
            taps: 40,
            samples: 8000,
            amplitude_v: 0.05,
            seed: 1,
        }
    }
}

/// The fitted taps and how they compare with the model's P_ft.
#[derive(Debug, Clone, serde::Serialize)]
pub struct IdentifyReport {
    pub engine: &'static str,
    pub taps: usize,
    pub samples: usize,
    /// max_i ‖H_i − H_i,model‖_max / max_i ‖H_i,model‖_max.
    pub max_rel_tap_error: f64,
    /// DC gain ζ1/u1 of the fit and of the model.
    pub dc_fit: f64,
    pub dc_model: f64,
    /// RMS of the fit residual (V).
    pub residual_rms_v: f64,
}

/// Why the frozen-disk identification could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FirIdError {
    #[error("identify runs on the sampled or the carrier engine")]
    Engine,
    #[error("least squares failed: {0}")]
    LeastSquares(&'static str),
}

/// Run the experiment and fit H_1..H_n; returns the taps and the comparison with the model.
pub fn identify(
    sys: &CoupledSystem,
    opts: &IdentifyOptions,
) -> Result<(FirTaps, IdentifyReport), FirIdError> {
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let ft_model = carrier_sampled(sys, steps, true);
    if opts.engine == EngineKind::Averaged {
        return Err(FirIdError::Engine);
    }
    // the frozen-disk plant seen through the configured ADC, DAC and mismatch, as on the rig
    let kind = opts.engine;
    let mut engine = levsim_engine::realism::with_realism(sys, |s| -> Box<dyn Engine> {
        match kind {
            EngineKind::Sampled => Box::new(SampledEngine::new(
                s,
                carrier_sampled(s, steps, true),
                &Initial::default(),
            )),
            _ => {
                let mut e = CarrierEngine::new(s, &Initial::default());
                e.freeze_disk();
                Box::new(e)
            }
        }
    });
    let n = opts.taps;
    let total = opts.samples + n;
    // a 31-bit PRBS per DAC channel (x³¹ + x²⁸ + 1), its feedback bit per sample; the state
    // is the mirror image of a left-shifting register's seed (the sequence levsim always used)
    let mut gens: Vec<Lfsr> = (0..4)
        .map(|j| {
            let seed = (0x1234_5678
                ^ (opts.seed as u32)
                    .wrapping_mul(2_654_435_761)
                    .wrapping_add(j * 0x9E37_79B9)
                | 1)
                & 0x7fff_ffff;
            Lfsr::new(31, seed.reverse_bits() >> 1)
        })
        .collect();
    let ubar = sys.setup.u_bar_v;
    let mut u_hist: Vec<[f64; 4]> = Vec::with_capacity(total);
    let mut zeta: Vec<[f64; 6]> = Vec::with_capacity(total);
    for _ in 0..total {
        zeta.push(engine.output().zeta);
        let u: [f64; 4] = std::array::from_fn(|j| {
            if gens[j].shift().1 {
                opts.amplitude_v
            } else {
                -opts.amplitude_v
            }
        });
        engine.step(&u.map(|v| v + ubar));
        u_hist.push(u);
    }
    // regressors: [u[k−1], …, u[k−n], 1] for k = n..total
    let cols = 4 * n + 1;
    let mut phi = DMatrix::zeros(opts.samples, cols);
    let mut y = DMatrix::zeros(opts.samples, 6);
    for (row, k) in (n..total).enumerate() {
        for i in 1..=n {
            for j in 0..4 {
                phi[(row, 4 * (i - 1) + j)] = u_hist[k - i][j];
            }
        }
        phi[(row, cols - 1)] = 1.0;
        for r in 0..6 {
            y[(row, r)] = zeta[k][r];
        }
    }
    let theta = phi
        .clone()
        .svd(true, true)
        .solve(&y, 1e-12)
        .map_err(FirIdError::LeastSquares)?;
    let resid = &y - &phi * &theta;
    let residual_rms_v = (resid.iter().map(|v| v * v).sum::<f64>() / resid.len() as f64).sqrt();
    let fitted: Vec<DMatrix<f64>> = (0..n)
        .map(|i| DMatrix::from_fn(6, 4, |r, c| theta[(4 * i + c, r)]))
        .collect();
    let model = markov_parameters(&ft_model, n);
    let scale = model.iter().map(|m| m.amax()).fold(0.0, f64::max);
    let err = fitted
        .iter()
        .zip(&model)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    let dc = |h: &[DMatrix<f64>]| h.iter().map(|m| m[(0, 0)]).sum::<f64>();
    let report = IdentifyReport {
        engine: opts.engine.name(),
        taps: n,
        samples: opts.samples,
        max_rel_tap_error: err / scale,
        dc_fit: dc(&fitted),
        dc_model: dc(&model),
        residual_rms_v,
    };
    let taps = FirTaps::from_matrices(
        sys.ts,
        &fitted,
        &format!(
            "identified on the {} engine, {} PRBS samples ±{} V",
            opts.engine.name(),
            opts.samples,
            opts.amplitude_v
        ),
    );
    Ok((taps, report))
}
