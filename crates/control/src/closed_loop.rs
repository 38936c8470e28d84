//! Closed-loop analysis of a controller's law on the sampled plant (Fig. 8 for the reference
//! loops): the law as one MIMO system, the closed-loop spectral radius, and the stability
//! interval of each reference loop gain.
//!
//! The feedthrough canceller is modelled by the state space of P_ft itself (the FIR H_fwd
//! with infinitely many taps); u[k] is computed from ζ[k] with no extra delay (eq. 12).
use super::config::{ControllerConfig, Loops};
use super::lti::DiscreteSs;
use super::state_space::{InputSpace, OutputSpace, StateSpaceError};
use levsim_base::numerics::{discrete_response, spectral_radius, SingularResponse};
use levsim_model::linearize::SampledModel;
use nalgebra::DMatrix;

/// A controller's law as one discrete MIMO system, u = K y, from its input space (v − r, or
/// ζ − ζ_trim) to its output space ([u_z, u_φ, u_θ], or the DAC deviations), and whether
/// the feedthrough is cancelled before it.
#[derive(Debug, Clone)]
pub struct MimoController {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    pub input: InputSpace,
    pub output: OutputSpace,
    pub cancels_feedthrough: bool,
}

/// Discretize the loops with Tustin at ts, each as the cascade of its factors' sections.
pub fn discretize_loops(loops: &Loops, ts: f64) -> [DiscreteSs; 3] {
    [&loops.g_z, &loops.g_phi, &loops.g_theta].map(|g| g.tustin_cascade(ts))
}

/// e = E v (5 → 3): e_z = −v_z, e_φ = −v_φ − G_x C v_x, e_θ = −v_θ − G_y C v_y, with C the
/// lateral compensator `lat` (one SISO system, used for x and for y).
fn error_map(lat: &DiscreteSs, g_x: f64, g_y: f64) -> DiscreteSs {
    let m = lat.a.nrows();
    let mut a = DMatrix::zeros(2 * m, 2 * m);
    let mut b = DMatrix::zeros(2 * m, 5);
    let mut c = DMatrix::zeros(3, 2 * m);
    #[rustfmt::skip]
    let d = DMatrix::from_row_slice(3, 5, &[
        -1.0, 0.0, 0.0, 0.0, 0.0,
        0.0, -1.0, 0.0, -g_x * lat.d[(0, 0)], 0.0,
        0.0, 0.0, -1.0, 0.0, -g_y * lat.d[(0, 0)],
    ]);
    for (j, g) in [g_x, g_y].into_iter().enumerate() {
        let off = j * m;
        a.view_mut((off, off), (m, m)).copy_from(&lat.a);
        b.view_mut((off, 3 + j), (m, 1)).copy_from(&lat.b);
        c.view_mut((1 + j, off), (1, m)).copy_from(&(&lat.c * -g));
    }
    DiscreteSs::new(a, b, c, d)
}

impl MimoController {
    /// Negative feedback with zero references: e_z = −v_z, e_φ = −G_x C v_x − v_φ,
    /// e_θ = −G_y C v_y − v_θ (C the lateral compensator, 1 in the paper), then the loops
    /// G_z, G_φ, G_θ on e: the error map (C's states for x, then for y) in series with the
    /// block-diagonal loops.
    pub fn new(loops: &Loops, ts: f64) -> Self {
        Self::from_sections(
            &discretize_loops(loops, ts),
            &loops.lateral.tustin_cascade(ts),
            loops.g_x,
            loops.g_y,
        )
    }

    /// [`Self::new`] from the loops already discrete: G_z, G_φ, G_θ, the lateral compensator
    /// C and the lateral gains (a realization's own coefficients, as generated code rounds
    /// them).
    pub fn from_sections(g: &[DiscreteSs; 3], lateral: &DiscreteSs, g_x: f64, g_y: f64) -> Self {
        let n: usize = g.iter().map(|s| s.a.nrows()).sum();
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 3);
        let mut c = DMatrix::zeros(3, n);
        let mut d = DMatrix::zeros(3, 3);
        let mut off = 0;
        for (i, s) in g.iter().enumerate() {
            let k = s.a.nrows();
            a.view_mut((off, off), (k, k)).copy_from(&s.a);
            b.view_mut((off, i), (k, 1)).copy_from(&s.b);
            c.view_mut((i, off), (1, k)).copy_from(&s.c);
            d[(i, i)] = s.d[(0, 0)];
            off += k;
        }
        let k = error_map(lateral, g_x, g_y).then(&DiscreteSs::new(a, b, c, d));
        Self {
            a: k.a,
            b: k.b,
            c: k.c,
            d: k.d,
            input: InputSpace::Decoupled,
            output: OutputSpace::Decoupled,
            cancels_feedthrough: true,
        }
    }

    /// The law of a controller file at the plant's period `ts`.
    pub fn from_config(cfg: &ControllerConfig, ts: f64) -> Result<Self, StateSpaceError> {
        let mut k = match &cfg.state_space {
            None => Self::new(&cfg.loops, ts),
            Some(ss) => {
                let d = ss.discretize(ts)?;
                Self {
                    a: d.a,
                    b: d.b,
                    c: d.c,
                    d: d.d,
                    input: ss.input,
                    output: ss.output,
                    cancels_feedthrough: true,
                }
            }
        };
        k.cancels_feedthrough = cfg.feedthrough.enabled;
        Ok(k)
    }

    /// The law as a stepped system (state at zero).
    pub fn discrete(&self) -> DiscreteSs {
        DiscreteSs::new(
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
        )
    }

    /// K(e^{jωts}) (outputs × inputs); unbounded entries where e^{jωts} is a pole.
    pub fn response(&self, omega_rad_s: f64, ts: f64) -> DMatrix<nalgebra::Complex<f64>> {
        discrete_response(&self.a, &self.b, &self.c, omega_rad_s, ts)
            .unwrap_or_else(SingularResponse::unbounded)
            + self.d.map(|v| nalgebra::Complex::new(v, 0.0))
    }

    /// Whether the law maps the decoupled outputs to the decoupled inputs behind the
    /// canceller, so that it closes the loop on P̃ = M (P − P_ft) N (eq. 13) as it is.
    pub fn is_decoupled(&self) -> bool {
        self.input == InputSpace::Decoupled
            && self.output == OutputSpace::Decoupled
            && self.cancels_feedthrough
    }

    /// The law's poles (eigenvalues of A).
    pub fn poles(&self) -> Vec<nalgebra::Complex<f64>> {
        self.discrete().poles()
    }

    /// The plant as the law sees it, from its outputs to its inputs, at one frequency:
    /// in_map · (P − P_ft, or P without the canceller) · out_map, given P (6×4) and P_ft (6×4).
    pub fn seen_plant(
        &self,
        p: &DMatrix<nalgebra::Complex<f64>>,
        p_ft: &DMatrix<nalgebra::Complex<f64>>,
    ) -> DMatrix<nalgebra::Complex<f64>> {
        let c = |m: DMatrix<f64>| m.map(|v| nalgebra::Complex::new(v, 0.0));
        let raw = if self.cancels_feedthrough {
            p - p_ft
        } else {
            p.clone()
        };
        c(self.input.map()) * raw * c(self.output.map())
    }
}

/// The closed-loop transition matrix on [δ, δ_f, x_k].
pub fn closed_loop_matrix(
    plant: &SampledModel,
    ft: &SampledModel,
    k: &MimoController,
) -> DMatrix<f64> {
    closed_loop_parts(plant, ft, k).a
}

/// The closed loop on x = [δ, δ_f, x_k]: x[k+1] = A x[k] + G d[k], where d (4) is a
/// disturbance added to the applied DAC input, and that input's deviation from ū,
/// u − ū = H_u x + d.
pub struct ClosedLoopParts {
    pub a: DMatrix<f64>,
    pub g: DMatrix<f64>,
    pub h_u: DMatrix<f64>,
}

/// The closed loop's matrices (see [`ClosedLoopParts`]).
pub fn closed_loop_parts(
    plant: &SampledModel,
    ft: &SampledModel,
    k: &MimoController,
) -> ClosedLoopParts {
    let (np, nf, nk) = (plant.n(), ft.n(), k.a.nrows());
    let m = k.input.map();
    let nm = k.output.map();
    let ny = m.nrows();
    // y = M (C δ − C_f δ_f) = Hv x (without the canceller: M C δ)
    let mut hv = DMatrix::zeros(ny, np + nf + nk);
    hv.view_mut((0, 0), (ny, np)).copy_from(&(&m * &plant.c));
    if k.cancels_feedthrough {
        hv.view_mut((0, np), (ny, nf)).copy_from(&(-(&m * &ft.c)));
    }
    // u = N (C_k x_k + D_k y)
    let mut hu = &nm * &k.d * &hv;
    {
        let mut v = hu.view_mut((0, np + nf), (4, nk));
        v += &nm * &k.c;
    }
    let n = np + nf + nk;
    let mut a = DMatrix::zeros(n, n);
    a.view_mut((0, 0), (np, np)).copy_from(&plant.phi);
    a.view_mut((np, np), (nf, nf)).copy_from(&ft.phi);
    a.view_mut((np + nf, np + nf), (nk, nk)).copy_from(&k.a);
    let mut g = DMatrix::zeros(n, 4);
    g.view_mut((0, 0), (np, 4)).copy_from(&plant.gamma);
    g.view_mut((np, 0), (nf, 4)).copy_from(&ft.gamma);
    a += &g * &hu;
    {
        let mut v = a.view_mut((np + nf, 0), (nk, n));
        v += &k.b * &hv;
    }
    ClosedLoopParts { a, g, h_u: hu }
}

/// The closed-loop spectral radius (scaled plant states for conditioning).
pub fn closed_loop_radius(plant: &SampledModel, ft: &SampledModel, k: &MimoController) -> f64 {
    let a = closed_loop_matrix(plant, ft, k);
    // similarity scaling with the plant's state units
    let mut s = plant.scales.clone();
    s.extend_from_slice(&ft.scales);
    s.extend(std::iter::repeat_n(1.0, k.a.nrows()));
    let scaled = DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)] * s[j] / s[i]);
    spectral_radius(&scaled)
}

/// Which gain is varied for a stability interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GainKind {
    /// K_z of G_z.
    Vertical,
    /// K_φ = K_θ of the tilt loops together.
    Tilt,
    /// G_x = −G_y.
    Lateral,
}

/// `loops` with one gain set to `value` (the tilt gain on both tilt loops, the lateral as G_x = −G_y).
pub fn with_gain(loops: &Loops, kind: GainKind, value: f64) -> Loops {
    let mut l = loops.clone();
    match kind {
        GainKind::Vertical => l.g_z.gain = value,
        GainKind::Tilt => {
            l.g_phi.gain = value;
            l.g_theta.gain = value;
        }
        GainKind::Lateral => {
            l.g_x = value;
            l.g_y = -value;
        }
    }
    l
}

/// The nominal value of a gain.
pub fn nominal_gain(loops: &Loops, kind: GainKind) -> f64 {
    match kind {
        GainKind::Vertical => loops.g_z.gain,
        GainKind::Tilt => loops.g_phi.gain,
        GainKind::Lateral => loops.g_x,
    }
}

/// The interval [lo, hi] of one gain (the others nominal) over which the closed loop is
/// asymptotically stable, containing the nominal value; `None` if the nominal is unstable.
/// Edges are located by a log scan over ×1e-3..×1e3 and refined by bisection to 0.1 %;
/// an edge at the scan limit is reported as that limit.
pub fn gain_interval(
    plant: &SampledModel,
    ft: &SampledModel,
    loops: &Loops,
    kind: GainKind,
) -> Option<[f64; 2]> {
    let k0 = nominal_gain(loops, kind);
    let stable = |k: f64| {
        let km = MimoController::new(&with_gain(loops, kind, k), plant.ts);
        closed_loop_radius(plant, ft, &km) < 1.0
    };
    if !stable(k0) {
        return None;
    }
    let mut edges = [k0, k0];
    for (side, factor) in [(0usize, 0.5f64), (1, 2.0)] {
        let mut inside = k0;
        let mut outside = None;
        for _ in 0..10 {
            let k = inside * factor;
            if stable(k) {
                inside = k;
            } else {
                outside = Some(k);
                break;
            }
        }
        edges[side] = match outside {
            None => inside,
            Some(mut out) => {
                let mut inn = inside;
                while (out / inn - 1.0).abs() > 1e-3 {
                    let mid = (inn * out).sqrt();
                    if stable(mid) {
                        inn = mid;
                    } else {
                        out = mid;
                    }
                }
                inn
            }
        };
    }
    Some(edges)
}
