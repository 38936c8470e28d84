//! Whether a stable controller can stabilize the plant at all: the parity interlacing
//! property (Youla, Bongiorno & Lu, "Single-loop feedback stabilization of linear
//! multivariable dynamical plants", Automatica 10, 1974). In discrete time the unstable
//! region is |z| ≥ 1; on its real part, [1, +∞] joined through ∞ to [−∞, −1], the plant is
//! strongly stabilizable iff between every two real blocking zeros (z where the whole
//! transfer matrix vanishes) lies an even number of real poles.
//!
//! The sampled plant from u1–u4 to ζ1–ζ6, feedthrough included, is strictly proper (a
//! blocking zero at ∞). Its finite real blocking zeros are searched on a log grid of
//! |z| − 1 from 1e-9 to 1e9 on both half lines: a blocking zero needs every entry to vanish,
//! so the candidates are the sign changes of one entry at which it is small, kept where all
//! entries are small together.
use nalgebra::DMatrix;
use serde::Serialize;

use levsim_base::numerics::eigenvalues;
use levsim_model::linearize::SampledModel;

/// What the check found.
#[derive(Debug, Clone, Serialize)]
pub struct Interlacing {
    /// Finite real blocking zeros with |z| ≥ 1 (z = ∞ is always one).
    pub blocking_zeros: Vec<f64>,
    /// Real poles with |z| ≥ 1.
    pub unstable_real_poles: Vec<f64>,
    /// Between every pair of adjacent real blocking zeros (∞ included), an even number of
    /// real poles.
    pub satisfied: bool,
}

/// P(z) = C (zI − Φ)⁻¹ Γ at real z, or `None` at a pole.
fn response(p: &SampledModel, z: f64) -> Option<DMatrix<f64>> {
    let n = p.phi.nrows();
    let m = DMatrix::identity(n, n) * z - &p.phi;
    m.lu().solve(&p.gamma).map(|x| &p.c * x)
}

/// The largest |entry| of a matrix.
fn peak(m: &DMatrix<f64>) -> f64 {
    m.iter().map(|v| v.abs()).fold(0.0, f64::max)
}

/// The parity interlacing check of the sampled plant `p`.
pub fn parity_interlacing(p: &SampledModel) -> Interlacing {
    let mut zeros = Vec::new();
    for sign in [1.0, -1.0] {
        let zs: Vec<f64> = (0..=4000)
            .map(|k| sign * (1.0 + 10f64.powf(-9.0 + 18.0 * k as f64 / 4000.0)))
            .collect();
        let rs: Vec<Option<DMatrix<f64>>> = zs.iter().map(|&z| response(p, z)).collect();
        let typical = rs
            .iter()
            .flatten()
            .map(peak)
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        for k in 0..zs.len() - 1 {
            let (Some(a), Some(b)) = (&rs[k], &rs[k + 1]) else {
                continue;
            };
            // a zero of every entry: all entries small on both sides, and the (0, 0) entry
            // changes sign
            let small = |m: &DMatrix<f64>| peak(m) < 1e-6 * typical;
            if a[(0, 0)].signum() != b[(0, 0)].signum() && small(a) && small(b) {
                zeros.push(0.5 * (zs[k] + zs[k + 1]));
            }
        }
    }
    let poles: Vec<f64> = eigenvalues(&p.phi)
        .iter()
        .filter(|l| l.im.abs() <= 1e-12 * l.norm().max(1.0) && l.re.abs() >= 1.0)
        .map(|l| l.re)
        .collect();
    // the real unstable set in order, from 1 up through ∞ and from −∞ up to −1: positions
    // on one line with ∞ at 0 (a blocking zero) after mapping z ↦ −1/z
    let pos = |z: f64| -1.0 / z;
    let mut cuts: Vec<f64> = zeros.iter().map(|&z| pos(z)).collect();
    cuts.push(0.0);
    cuts.sort_by(f64::total_cmp);
    let satisfied = cuts.windows(2).all(|w| {
        poles
            .iter()
            .filter(|&&z| (w[0]..w[1]).contains(&pos(z)))
            .count()
            % 2
            == 0
    });
    Interlacing {
        blocking_zeros: zeros,
        unstable_real_poles: poles,
        satisfied,
    }
}
