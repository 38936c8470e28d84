//! What `levsim tune` maximizes: the worst multi-loop disk margins, at the plant input and at
//! the plant output, over a set of plants (the nominal and draws of the uncertainty), with
//! every plant of the set closed-loop stable and the control effort above 200 Hz bounded.
//!
//! The plants' responses P̃ = M (P − P_ft) N (eq. 13, the canceller modelled by P_ft) are
//! computed once on a frequency grid; a candidate costs its loops' responses (the Tustin map
//! evaluated exactly, G(s) at s = (2/ts)(z − 1)/(z + 1)), the sensitivities at each grid
//! point, and one closed-loop eigenvalue problem per plant. The margins use an upper bound on
//! μ cheaper than the one `levsim margins` reports (σ̄ after a few sweeps of Osborne
//! balancing), so the tuned margins are guaranteed lower bounds; the report recomputes them.
use nalgebra::{Complex, DMatrix};
use serde::Serialize;

use super::decoupled_plant;
use super::robust_sample::sample_plant;
use crate::robust::StudyResult;
use levsim_base::rng::{mix, Rng};
use levsim_control::closed_loop::{closed_loop_radius, MimoController};
use levsim_control::config::Loops;
use levsim_model::linearize::{averaged_sampled, SampledModel};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_model::uncertainty::{self, Dist, Draws};
use std::collections::BTreeMap;
use std::f64::consts::PI;

type C = Complex<f64>;

/// Frequencies at and above this are where the control effort is bounded (Hz).
pub const EFFORT_FROM_HZ: f64 = 200.0;

/// One plant of the set, its P̃ on the grid.
struct TunePlant {
    model: SampledModel,
    p: Vec<DMatrix<C>>,
}

/// The plants a design is judged on, and the grid.
pub struct PlantSet {
    plants: Vec<TunePlant>,
    /// The canceller's P_ft (nominal), as the controller runs it.
    ft: SampledModel,
    omegas: Vec<f64>,
    ts: f64,
    /// Draws that could not be built, with why.
    pub rejected: Vec<(u64, String)>,
}

/// Which plants: the nominal and draws of the parameter uncertainty, each named by its index
/// in a robustness study (sample i of `levsim robust --seed s` is drawn from `mix(s, i)`).
#[derive(Debug, Clone, Serialize)]
pub struct PlantSetSpec {
    /// Where the draws come from, e.g. "the first 20 draws of seed 1".
    pub source: String,
    /// The study's indices of the draws.
    pub indices: Vec<u64>,
    #[serde(skip)]
    pub draws: Vec<Draws>,
    pub grid_points: usize,
}

impl PlantSetSpec {
    /// The first `samples` draws of `levsim robust --seed seed` from `uncertainty`.
    pub fn first(
        samples: u64,
        seed: u64,
        uncertainty: &BTreeMap<String, Dist>,
        grid_points: usize,
    ) -> Self {
        PlantSetSpec {
            source: format!("the first {samples} draws of seed {seed}"),
            indices: (0..samples).collect(),
            draws: (0..samples)
                .map(|i| uncertainty::draw(uncertainty, &mut Rng::new(mix(seed, i))))
                .collect(),
            grid_points,
        }
    }

    /// The `n` worst samples of a robustness study (the unstable ones first, then the
    /// smallest input margins), with the draws the study recorded.
    pub fn worst_of(study: &StudyResult, n: usize, grid_points: usize) -> Self {
        let worst = study.worst_samples(n);
        PlantSetSpec {
            source: format!(
                "the {} worst of {} samples of seed {}",
                worst.len(),
                study.samples.len(),
                study.config.seed
            ),
            indices: worst.iter().map(|s| s.index).collect(),
            draws: worst.iter().map(|s| s.draws.clone()).collect(),
            grid_points,
        }
    }
}

impl PlantSet {
    pub fn new(
        base: &Params,
        spec: &PlantSetSpec,
    ) -> Result<Self, levsim_model::params::ParamError> {
        let sys = CoupledSystem::new(base)?;
        let ft = averaged_sampled(&sys, true);
        let ts = sys.ts;
        let omegas = grid(spec.grid_points, ts);
        let mut models = vec![averaged_sampled(&sys, false)];
        let mut rejected = Vec::new();
        for (&i, draws) in spec.indices.iter().zip(&spec.draws) {
            match sample_plant(base, draws) {
                Ok(s) => models.push(s.plant),
                Err(e) => rejected.push((i, e)),
            }
        }
        let plants = models
            .into_iter()
            .map(|model| TunePlant {
                p: omegas
                    .iter()
                    .map(|&w| decoupled_plant(&model, &ft, w))
                    .collect(),
                model,
            })
            .collect();
        Ok(Self {
            plants,
            ft,
            omegas,
            ts,
            rejected,
        })
    }

    /// Number of plants (the nominal first).
    pub fn len(&self) -> usize {
        self.plants.len()
    }

    pub fn is_empty(&self) -> bool {
        self.plants.is_empty()
    }

    /// The sample period (s).
    pub fn ts(&self) -> f64 {
        self.ts
    }
}

/// Log-spaced from 1 mHz to just below the Nyquist frequency (rad/s).
fn grid(points: usize, ts: f64) -> Vec<f64> {
    let lo = (2.0 * PI * 1e-3).ln();
    let hi = ((1.0 - 1e-6) * PI / ts).ln();
    let n = points.max(2);
    (0..n)
        .map(|k| (lo + (hi - lo) * k as f64 / (n - 1) as f64).exp())
        .collect()
}

/// How a design fares on a plant set.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Evaluation {
    /// Largest closed-loop spectral radius over the set (< 1: all stable).
    pub spectral_radius: f64,
    /// Worst multi-loop disk margins over the set (grid, cheap μ bound: lower bounds).
    pub input_margin: f64,
    pub output_margin: f64,
    /// max σ̄(K S_o) at and above [`EFFORT_FROM_HZ`] on the nominal plant.
    pub effort: f64,
}

/// What is maximized, from an evaluation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Goal {
    /// Margins counted as fractions of these (input, all outputs).
    pub target_input: f64,
    pub target_output: f64,
    /// Largest allowed effort (σ̄(K S_o) above 200 Hz).
    pub max_effort: f64,
    /// Largest allowed closed-loop spectral radius over the set: the slowest closed-loop mode
    /// decays no slower than this allows (e.g. the starting controller's).
    pub max_radius: f64,
}

impl Goal {
    /// min(α_in / target_in, α_out / target_out), less penalties for effort beyond its bound
    /// and for a slowest closed-loop mode slower than allowed; below −1 when a plant of the set is closed-loop unstable (graded by how far).
    pub fn objective(&self, e: &Evaluation) -> f64 {
        if e.spectral_radius >= 1.0 || e.spectral_radius.is_nan() {
            let excess = if e.spectral_radius.is_finite() {
                e.spectral_radius - 1.0
            } else {
                10.0
            };
            return -1.0 - 100.0 * excess.min(10.0);
        }
        let m = (e.input_margin / self.target_input).min(e.output_margin / self.target_output);
        // decay rates −ln ρ: a slower slowest mode than allowed is penalized like the effort
        let slow = 1.0 - e.spectral_radius.ln() / self.max_radius.ln();
        let v = m - 5.0 * (e.effort / self.max_effort - 1.0).max(0.0) - 5.0 * slow.max(0.0);
        // a response that could not be computed counts as the worst unstable design
        if v.is_finite() {
            v
        } else {
            -1.0 - 100.0 * 10.0
        }
    }
}

/// The loops' K(e^{jωts}) (3×5, negative feedback included, u = K v), from their transfer
/// functions at the Tustin image of z.
fn k_response(loops: &Loops, omega: f64, ts: f64) -> DMatrix<C> {
    let z = C::from_polar(1.0, omega * ts);
    let s = (z - 1.0) / (z + 1.0) * (2.0 / ts);
    let (gz, gp, gt, c) = (
        loops.g_z.response(s),
        loops.g_phi.response(s),
        loops.g_theta.response(s),
        loops.lateral.response(s),
    );
    let mut k = DMatrix::zeros(3, 5);
    k[(0, 0)] = -gz;
    k[(1, 1)] = -gp;
    k[(1, 3)] = -gp * c * loops.g_x;
    k[(2, 2)] = -gt;
    k[(2, 4)] = -gt * c * loops.g_y;
    k
}

/// An upper bound on μ of `m` over diagonal complex perturbations: σ̄(m), or σ̄(D m D⁻¹)
/// after three sweeps of Osborne balancing if smaller.
pub fn mu_bound_fast(m: &DMatrix<C>) -> f64 {
    let n = m.nrows();
    let plain = m.singular_values().max();
    let mut d = vec![1.0f64; n];
    for _ in 0..3 {
        for i in 0..n {
            let (mut row, mut col) = (0.0, 0.0);
            for j in (0..n).filter(|&j| j != i) {
                row += m[(i, j)].norm_sqr() * (d[i] / d[j]).powi(2);
                col += m[(j, i)].norm_sqr() * (d[j] / d[i]).powi(2);
            }
            if row > 0.0 && col > 0.0 {
                d[i] *= (col / row).powf(0.25);
            }
        }
    }
    let scaled = DMatrix::from_fn(n, n, |i, j| m[(i, j)] * (d[i] / d[j]));
    plain.min(scaled.singular_values().max())
}

/// The largest μ bound of S − ½ I over the grid, or ∞ where I + L is singular.
fn worst_mu(s: Option<DMatrix<C>>) -> f64 {
    match s {
        None => f64::INFINITY,
        Some(s) => {
            let n = s.nrows();
            mu_bound_fast(&(s - DMatrix::identity(n, n) * C::new(0.5, 0.0)))
        }
    }
}

/// A law that [`PlantSet::evaluate_controller`] cannot close on P̃.
#[derive(Debug, thiserror::Error)]
#[error("the plant set holds P̃ = M (P − P_ft) N: only a law from the decoupled outputs to the decoupled inputs behind the canceller can be judged on it")]
pub struct NotDecoupled;

impl PlantSet {
    /// The loops `loops` on every plant of the set (their response from the exact Tustin
    /// image of each factor).
    pub fn evaluate(&self, loops: &Loops) -> Evaluation {
        let ks: Vec<DMatrix<C>> = self
            .omegas
            .iter()
            .map(|&w| k_response(loops, w, self.ts))
            .collect();
        self.evaluate_responses(&MimoController::new(loops, self.ts), &ks)
    }

    /// Any law of a controller file, a state-space one included (its response from its
    /// realization), on every plant of the set.
    pub fn evaluate_controller(&self, k: &MimoController) -> Result<Evaluation, NotDecoupled> {
        if !k.is_decoupled() {
            return Err(NotDecoupled);
        }
        let ks: Vec<DMatrix<C>> = self
            .omegas
            .iter()
            .map(|&w| k.response(w, self.ts))
            .collect();
        Ok(self.evaluate_responses(k, &ks))
    }

    /// The closed-loop radius over the set, then (when every plant is stable) the margins
    /// and the effort from the law's responses `ks` on the grid.
    fn evaluate_responses(&self, km: &MimoController, ks: &[DMatrix<C>]) -> Evaluation {
        let mut radius: f64 = 0.0;
        for p in &self.plants {
            radius = radius.max(closed_loop_radius(&p.model, &self.ft, km));
            if radius >= 1.0 || radius.is_nan() {
                return Evaluation {
                    spectral_radius: radius,
                    input_margin: 0.0,
                    output_margin: 0.0,
                    effort: f64::INFINITY,
                };
            }
        }
        let (mut mu_in, mut mu_out, mut effort) = (0.0f64, 0.0f64, 0.0f64);
        for (pi, p) in self.plants.iter().enumerate() {
            for (i, (k, pt)) in ks.iter().zip(&p.p).enumerate() {
                let s_in = (DMatrix::identity(3, 3) - k * pt).try_inverse();
                let s_out = (DMatrix::identity(5, 5) - pt * k).try_inverse();
                mu_in = mu_in.max(worst_mu(s_in));
                if pi == 0 && self.omegas[i] >= 2.0 * PI * EFFORT_FROM_HZ {
                    effort = effort.max(
                        s_out
                            .as_ref()
                            .map_or(f64::INFINITY, |s| (k * s).singular_values().max()),
                    );
                }
                mu_out = mu_out.max(worst_mu(s_out));
            }
        }
        Evaluation {
            spectral_radius: radius,
            input_margin: 1.0 / mu_in,
            output_margin: 1.0 / mu_out,
            effort,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    trait SpectralRadius {
        fn eigenvalues_complex_max(&self) -> f64;
    }

    impl SpectralRadius for DMatrix<C> {
        /// ρ: the largest |λ|, from the complex Schur form.
        fn eigenvalues_complex_max(&self) -> f64 {
            self.clone()
                .schur()
                .eigenvalues()
                .map_or(f64::NAN, |e| e.iter().map(|l| l.norm()).fold(0.0, f64::max))
        }
    }

    /// ρ(M) ≤ μ(M) ≤ bound ≤ σ̄(M); on a badly scaled Hermitian matrix D A D⁻¹, whose μ is
    /// ρ(A), the balancing finds the scaling σ̄ misses.
    #[test]
    fn the_fast_mu_bound_lies_between_the_spectral_radius_and_the_largest_singular_value() {
        let mut rng = Rng::new(7);
        let rho = |m: &DMatrix<C>| m.eigenvalues_complex_max();
        for n in [3usize, 5] {
            for _ in 0..20 {
                let m = DMatrix::from_fn(n, n, |_, _| {
                    C::new(rng.normal(), rng.normal()) * (2.0 * rng.normal()).exp()
                });
                let fast = mu_bound_fast(&m);
                assert!(fast >= rho(&m) * (1.0 - 1e-9), "{fast} < ρ {}", rho(&m));
                assert!(fast <= m.singular_values().max() * (1.0 + 1e-12));
                let b = DMatrix::from_fn(n, n, |_, _| C::new(rng.normal(), rng.normal()));
                let a = &b + b.adjoint();
                let d: Vec<f64> = (0..n).map(|i| 10f64.powi(i as i32 - 2)).collect();
                let m = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * (d[i] / d[j]));
                let mu = rho(&a);
                assert!(m.singular_values().max() > 3.0 * mu, "badly scaled");
                assert!(
                    mu_bound_fast(&m) <= 1.05 * mu,
                    "{} vs μ {mu}",
                    mu_bound_fast(&m)
                );
            }
        }
    }

    #[test]
    fn the_loops_response_is_the_discretized_controllers() {
        let loops = Loops {
            lateral: levsim_control::lti::TransferFunction {
                gain: 10.0,
                factors: vec![levsim_control::lti::Factor {
                    num: vec![1.0, 0.5],
                    den: vec![1.0, 5.0],
                }],
            },
            ..Loops::default()
        };
        let ts = 200e-6;
        let km = MimoController::new(&loops, ts);
        for w in [0.3, 2.0, 100.0, 9000.0] {
            let direct = levsim_base::numerics::discrete_response(&km.a, &km.b, &km.c, w, ts)
                .unwrap()
                + km.d.map(|v| C::new(v, 0.0));
            let k = k_response(&loops, w, ts);
            assert!((&direct - &k).norm() <= 1e-9 * k.norm(), "ω = {w}");
        }
    }

    /// A law judged through its realization (as a state-space controller file is) scores
    /// what its loops score; a law that bypasses the canceller is refused.
    #[test]
    fn a_state_space_law_is_judged_like_the_loops_it_realizes() {
        let params = Params::default();
        let spec = PlantSetSpec::first(2, 3, &uncertainty::default_tolerances(), 60);
        let plants = PlantSet::new(&params, &spec).unwrap();
        let loops = Loops::default();
        let by_loops = plants.evaluate(&loops);
        let mut k = MimoController::new(&loops, plants.ts());
        let by_law = plants.evaluate_controller(&k).unwrap();
        for (a, b) in [
            (by_loops.input_margin, by_law.input_margin),
            (by_loops.output_margin, by_law.output_margin),
            (by_loops.effort, by_law.effort),
            (by_loops.spectral_radius, by_law.spectral_radius),
        ] {
            assert!(a > 0.0 && (a - b).abs() <= 1e-9 * a, "{a} vs {b}");
        }
        k.cancels_feedthrough = false;
        assert!(plants.evaluate_controller(&k).is_err());
    }
}
