//! One sample of a robustness study: the plant drawn, built, trimmed and linearized, the
//! loop closed with the nominal canceller, stability, poles and the input disk margins.
use nalgebra::{Complex, DMatrix};

use super::hessenberg::HessenbergModel;
use super::margins::{mu_upper_bound, refine_max, Grid};
use super::robust::{SampleResult, StudyConfig, StudyError};
use levsim_base::numerics::{discrete_response, SingularResponse};
use levsim_control::closed_loop::{closed_loop_radius, MimoController};
use levsim_control::config::ControllerConfig;
use levsim_engine::realism::mismatched_system;
use levsim_model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_model::uncertainty::{self, Draws};

type C = Complex<f64>;

/// The nominal parts every sample shares: the canceller's P_ft, the controller, the grid.
pub struct Shared {
    base: Params,
    ft: SampledModel,
    /// The law's view of P_ft (zero without the canceller) and K on the grid.
    omegas: Vec<f64>,
    mft_n: Vec<DMatrix<C>>,
    k: Vec<DMatrix<C>>,
    km: MimoController,
    ft_carrier: Option<SampledModel>,
    /// The law at each point of the gain plane, K_z-major.
    grid: Vec<MimoController>,
}

impl Shared {
    pub fn new(
        base: &Params,
        ctrl: &ControllerConfig,
        cfg: &StudyConfig,
    ) -> Result<Self, StudyError> {
        let sys = CoupledSystem::new(base)?;
        let ft = averaged_sampled(&sys, true);
        let omegas = Grid {
            f_min_hz: 1e-5,
            points: cfg.grid_points,
        }
        .omegas(sys.ts);
        let km = MimoController::from_config(ctrl, sys.ts)?;
        let (m, n) = maps(&km);
        let mft_n = omegas
            .iter()
            .map(|&w| {
                let p = discrete_response(&ft.phi, &ft.gamma, &ft.c, w, ft.ts)
                    .unwrap_or_else(SingularResponse::unbounded);
                if km.cancels_feedthrough {
                    &m * p * &n
                } else {
                    DMatrix::zeros(m.nrows(), n.ncols())
                }
            })
            .collect();
        let k = omegas
            .iter()
            .map(|&w| {
                discrete_response(&km.a, &km.b, &km.c, w, sys.ts)
                    .unwrap_or_else(SingularResponse::unbounded)
                    + km.d.map(|v| C::new(v, 0.0))
            })
            .collect();
        let ft_carrier = (cfg.validate_every > 0).then(|| {
            carrier_sampled(
                &sys,
                sys.params.numerics.magnus_steps_per_carrier as usize,
                true,
            )
        });
        let grid = match (&cfg.gain_grid, &ctrl.state_space) {
            (None, _) => Vec::new(),
            (Some(_), Some(_)) => return Err(StudyError::GainGridNeedsLoops),
            (Some(g), None) => g
                .k_z
                .iter()
                .flat_map(|&kz| {
                    g.k_tilt.iter().map(move |&kt| {
                        let mut l = ctrl.loops.clone();
                        l.g_z.gain = kz;
                        l.g_phi.gain = kt;
                        l.g_theta.gain = kt;
                        let mut k = MimoController::new(&l, sys.ts);
                        k.cancels_feedthrough = ctrl.feedthrough.enabled;
                        k
                    })
                })
                .collect(),
        };
        Ok(Shared {
            base: base.clone(),
            ft,
            omegas,
            mft_n,
            k,
            km,
            ft_carrier,
            grid,
        })
    }

    /// (multi-loop α, its ω, loop-at-a-time α) at the input of `plant` (Γ scaled by `gain`).
    fn input_margins(&self, plant: &SampledModel, gain: &[f64; 4]) -> (f64, f64, Vec<f64>) {
        let h = HessenbergModel::new(plant, gain);
        let (m, n) = maps(&self.km);
        let nu = n.ncols();
        let mut peaks = vec![0.0f64; nu];
        let mut cands: Vec<(f64, usize, DMatrix<C>)> = Vec::with_capacity(self.omegas.len());
        for (i, &w) in self.omegas.iter().enumerate() {
            let p = &m * h.response(w) * &n - &self.mft_n[i];
            let x = DMatrix::identity(nu, nu) - &self.k[i] * p;
            let Some(s) = x.try_inverse() else {
                return (0.0, w, vec![0.0; nu]);
            };
            let sh = s - DMatrix::identity(nu, nu) * C::new(0.5, 0.0);
            for j in 0..nu {
                peaks[j] = peaks[j].max(sh[(j, j)].norm());
            }
            cands.push((sh.singular_values().max(), i, sh));
        }
        // μ ≤ σ̄: visit the frequencies by σ̄, stop when σ̄ cannot beat the best μ
        cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let (mut best, mut at) = (0.0f64, 0usize);
        for (sv, i, sh) in &cands {
            if *sv <= best {
                break;
            }
            let mu = mu_upper_bound(sh);
            if mu > best {
                best = mu;
                at = *i;
            }
        }
        // refine between the grid neighbours of the worst point (golden section on log ω)
        let mu_at = |w: f64| -> f64 {
            let mut p = &m * h.response(w) * &n;
            if self.km.cancels_feedthrough {
                p -= &m * self.ft_response(w) * &n;
            }
            let x = DMatrix::identity(nu, nu) - self.k_response(w) * p;
            x.try_inverse().map_or(f64::INFINITY, |s| {
                mu_upper_bound(&(s - DMatrix::identity(nu, nu) * C::new(0.5, 0.0)))
            })
        };
        let (w_best, mu_best) = refine_max(&mu_at, &self.omegas, at, best, 24);
        (
            1.0 / mu_best,
            w_best,
            peaks.iter().map(|p| 1.0 / p).collect(),
        )
    }

    fn ft_response(&self, w: f64) -> DMatrix<C> {
        discrete_response(&self.ft.phi, &self.ft.gamma, &self.ft.c, w, self.ft.ts)
            .unwrap_or_else(SingularResponse::unbounded)
    }

    fn k_response(&self, w: f64) -> DMatrix<C> {
        discrete_response(&self.km.a, &self.km.b, &self.km.c, w, self.ft.ts)
            .unwrap_or_else(SingularResponse::unbounded)
            + self.km.d.map(|v| C::new(v, 0.0))
    }

    pub fn evaluate(&self, index: u64, draws: Draws, with_carrier: bool) -> SampleResult {
        let mut r = SampleResult {
            index,
            draws,
            rejected: None,
            stable: false,
            spectral_radius: f64::NAN,
            disk_margin: 0.0,
            disk_margin_hz: 0.0,
            channel_disk_margins: Vec::new(),
            unstable_poles_rad_s: Vec::new(),
            carrier_check: None,
            grid_stable: Vec::new(),
            time_domain: None,
        };
        let SamplePlant { sys, gain, plant } = match sample_plant(&self.base, &r.draws) {
            Ok(s) => s,
            Err(e) => {
                r.rejected = Some(e);
                return r;
            }
        };
        r.spectral_radius = closed_loop_radius(&plant, &self.ft, &self.km);
        r.stable = r.spectral_radius < 1.0;
        r.unstable_poles_rad_s = unstable_poles(&plant);
        r.grid_stable = self
            .grid
            .iter()
            .map(|k| closed_loop_radius(&plant, &self.ft, k) < 1.0)
            .collect();
        if r.stable {
            let (a, w, ch) = self.input_margins(&plant, &[1.0; 4]);
            r.disk_margin = a;
            r.disk_margin_hz = w / (2.0 * std::f64::consts::PI);
            r.channel_disk_margins = ch;
        }
        if with_carrier {
            if let Some(ftc) = &self.ft_carrier {
                let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
                let pc = scaled_inputs(carrier_sampled(&sys, steps, false), &gain);
                let rc = closed_loop_radius(&pc, ftc, &self.km);
                let ac = if rc < 1.0 {
                    self.input_margins(&pc, &[1.0; 4]).0
                } else {
                    0.0
                };
                r.carrier_check = Some([rc, ac]);
            }
        }
        r
    }
}

/// The law's input map M (or I) and output map N (or I), complex.
fn maps(k: &MimoController) -> (DMatrix<C>, DMatrix<C>) {
    (
        k.input.map().map(|v| C::new(v, 0.0)),
        k.output.map().map(|v| C::new(v, 0.0)),
    )
}

/// One drawn plant: its system (mismatch applied) and DAC gains, and its averaged-level
/// sampled model with the gains in Γ.
pub struct SamplePlant {
    pub sys: CoupledSystem,
    pub gain: [f64; 4],
    pub plant: SampledModel,
}

/// The plant of the draws `draws` of `base`, or why it cannot be built (one line).
pub fn sample_plant(base: &Params, draws: &Draws) -> Result<SamplePlant, String> {
    let p = uncertainty::apply(base, draws);
    p.validate().map_err(|e| e.to_string())?;
    let sys = CoupledSystem::new(&p).map_err(|e| e.to_string())?;
    let mm = &p.realism.mismatch;
    let sys = if mm.is_zero() {
        sys
    } else {
        mismatched_system(&sys, mm)
    };
    let gain: [f64; 4] = std::array::from_fn(|i| 1.0 + mm.u_gain[i]);
    let plant = scaled_inputs(averaged_sampled(&sys, false), &gain);
    Ok(SamplePlant { sys, gain, plant })
}

fn scaled_inputs(mut m: SampledModel, gain: &[f64; 4]) -> SampledModel {
    for (j, g) in gain.iter().enumerate() {
        m.gamma.column_mut(j).scale_mut(*g);
    }
    m
}

fn unstable_poles(m: &SampledModel) -> Vec<f64> {
    let mut v: Vec<f64> = m
        .scaled_phi()
        .complex_eigenvalues()
        .iter()
        .filter(|l| l.norm() > 1.0)
        .map(|l| l.norm().ln() / m.ts)
        .collect();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}
