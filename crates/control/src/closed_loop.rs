//! Closed-loop analysis of the reference controller on the sampled plant (Fig. 8):
//! spectral radius and the stability interval of each loop gain.
//!
//! The feedthrough canceller is modelled by the state space of P_ft itself (the FIR H_fwd
//! with infinitely many taps); u[k] is computed from ζ[k] with no extra delay (eq. 12).
use super::config::Loops;
use super::decoupling::{m_matrix, n_matrix};
use super::lti::DiscreteSs;
use levsim_base::numerics::spectral_radius;
use levsim_model::linearize::SampledModel;
use nalgebra::DMatrix;

/// The three loops as one discrete MIMO system from v (5) to [u_z, u_φ, u_θ].
#[derive(Debug, Clone)]
pub struct MimoController {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

/// Discretize the loops with Tustin at ts.
pub fn discretize_loops(loops: &Loops, ts: f64) -> [DiscreteSs; 3] {
    [&loops.g_z, &loops.g_phi, &loops.g_theta].map(|g| g.state_space().tustin(ts))
}

impl MimoController {
    /// Negative feedback with zero references: e_z = −v_z, e_φ = −G_x v_x − v_φ,
    /// e_θ = −G_y v_y − v_θ.
    pub fn new(loops: &Loops, ts: f64) -> Self {
        let g = discretize_loops(loops, ts);
        let n: usize = g.iter().map(|s| s.a.nrows()).sum();
        let mut a = DMatrix::zeros(n, n);
        let mut b3 = DMatrix::zeros(n, 3);
        let mut c = DMatrix::zeros(3, n);
        let mut d3 = DMatrix::zeros(3, 3);
        let mut off = 0;
        for (i, s) in g.iter().enumerate() {
            let k = s.a.nrows();
            a.view_mut((off, off), (k, k)).copy_from(&s.a);
            b3.view_mut((off, i), (k, 1)).copy_from(&s.b);
            c.view_mut((i, off), (1, k)).copy_from(&s.c);
            d3[(i, i)] = s.d[(0, 0)];
            off += k;
        }
        #[rustfmt::skip]
        let e = DMatrix::from_row_slice(3, 5, &[
            -1.0, 0.0, 0.0, 0.0, 0.0,
            0.0, -1.0, 0.0, -loops.g_x, 0.0,
            0.0, 0.0, -1.0, 0.0, -loops.g_y,
        ]);
        Self {
            b: b3 * &e,
            d: d3 * &e,
            a,
            c,
        }
    }
}

/// The closed-loop transition matrix on [δ, δ_f, x_k].
pub fn closed_loop_matrix(
    plant: &SampledModel,
    ft: &SampledModel,
    k: &MimoController,
) -> DMatrix<f64> {
    let (np, nf, nk) = (plant.n(), ft.n(), k.a.nrows());
    let m = m_matrix();
    let nm = n_matrix();
    // v = M (C δ − C_f δ_f) = Hv x
    let mut hv = DMatrix::zeros(5, np + nf + nk);
    hv.view_mut((0, 0), (5, np)).copy_from(&(&m * &plant.c));
    hv.view_mut((0, np), (5, nf)).copy_from(&(-(&m * &ft.c)));
    // u = N (C_k x_k + D_k v)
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
    a
}

/// The closed-loop spectral radius (scaled plant states for conditioning).
pub fn closed_loop_radius(plant: &SampledModel, ft: &SampledModel, loops: &Loops) -> f64 {
    let k = MimoController::new(loops, plant.ts);
    let a = closed_loop_matrix(plant, ft, &k);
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

fn with_gain(loops: &Loops, kind: GainKind, value: f64) -> Loops {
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
    let stable = |k: f64| closed_loop_radius(plant, ft, &with_gain(loops, kind, k)) < 1.0;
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
