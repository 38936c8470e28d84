//! Frequency responses of a sampled model at many frequencies: Φ = Q H Qᵀ once (H upper
//! Hessenberg), then C (zI − Φ)⁻¹ Γ = (C Q)(zI − H)⁻¹(Qᵀ Γ) by an O(n²) elimination per
//! column and frequency instead of an O(n³) LU.
use nalgebra::{Complex, DMatrix};

use levsim_model::linearize::SampledModel;

type C = Complex<f64>;

/// A model prepared for many frequency responses.
pub struct HessenbergModel {
    h: DMatrix<f64>,
    cq: DMatrix<f64>,
    qtb: DMatrix<f64>,
    ts: f64,
}

impl HessenbergModel {
    /// Prepares C (zI − Φ)⁻¹ Γ of `m`, with its Γ columns scaled by `input_gain`. The states
    /// are first put in their nominal units (S⁻¹ Φ S, S⁻¹ Γ, C S): in SI units the entries
    /// span some twenty orders of magnitude and the reduction would lose digits.
    pub fn new(m: &SampledModel, input_gain: &[f64]) -> Self {
        let sc = &m.scales;
        let (q, h) = m.scaled_phi().hessenberg().unpack();
        let mut gamma = DMatrix::from_fn(m.gamma.nrows(), m.gamma.ncols(), |i, j| {
            m.gamma[(i, j)] / sc[i]
        });
        let c = DMatrix::from_fn(m.c.nrows(), m.c.ncols(), |i, j| m.c[(i, j)] * sc[j]);
        for (j, g) in input_gain.iter().enumerate().take(gamma.ncols()) {
            gamma.column_mut(j).scale_mut(*g);
        }
        HessenbergModel {
            cq: c * &q,
            qtb: q.transpose() * gamma,
            h,
            ts: m.ts,
        }
    }

    /// C (e^{jωts} I − Φ)⁻¹ Γ.
    pub fn response(&self, omega: f64) -> DMatrix<C> {
        let n = self.h.nrows();
        let z = C::from_polar(1.0, omega * self.ts);
        // A = zI − H (upper Hessenberg), eliminated with pivoting between adjacent rows
        let mut a = DMatrix::from_fn(n, n, |i, j| {
            let v = C::new(-self.h[(i, j)], 0.0);
            if i == j {
                v + z
            } else {
                v
            }
        });
        let mut b = self.qtb.map(|v| C::new(v, 0.0));
        let m = b.ncols();
        for k in 0..n.saturating_sub(1) {
            if a[(k + 1, k)].norm() > a[(k, k)].norm() {
                a.swap_rows(k, k + 1);
                b.swap_rows(k, k + 1);
            }
            let piv = a[(k, k)];
            if piv.norm() == 0.0 {
                continue;
            }
            let l = a[(k + 1, k)] / piv;
            if l.norm() != 0.0 {
                for j in k..n {
                    let v = a[(k, j)];
                    a[(k + 1, j)] -= l * v;
                }
                for j in 0..m {
                    let v = b[(k, j)];
                    b[(k + 1, j)] -= l * v;
                }
            }
        }
        // back substitution
        for j in 0..m {
            for i in (0..n).rev() {
                let mut s = b[(i, j)];
                for k in i + 1..n {
                    s -= a[(i, k)] * b[(k, j)];
                }
                b[(i, j)] = if a[(i, i)].norm() > 0.0 {
                    s / a[(i, i)]
                } else {
                    C::new(f64::INFINITY, 0.0)
                };
            }
        }
        self.cq.map(|v| C::new(v, 0.0)) * b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_base::numerics::{discrete_response, SingularResponse};

    #[test]
    fn agrees_with_the_direct_solve() {
        // a random stable-ish 12-state model
        let mut rng = levsim_base::rng::Rng::new(3);
        let n = 12;
        // in "SI units": state i has the magnitude 10^(±9), as charges and positions do
        let sc: Vec<f64> = (0..n).map(|i| 10f64.powi(9 - 3 * (i as i32 % 7))).collect();
        let phi0 = DMatrix::from_fn(n, n, |_, _| 0.3 * rng.normal());
        let phi = DMatrix::from_fn(n, n, |i, j| phi0[(i, j)] * sc[i] / sc[j]);
        let gamma = DMatrix::from_fn(n, 3, |i, _| rng.normal() * sc[i]);
        let c = DMatrix::from_fn(6, n, |_, j| rng.normal() / sc[j]);
        let m = SampledModel {
            formulation: levsim_model::linearize::Formulation::Averaged,
            frozen_disk: false,
            ts: 2e-4,
            phi: phi.clone(),
            gamma: gamma.clone(),
            c: c.clone(),
            labels: vec![String::new(); n],
            scales: sc.clone(),
            indices: (0..n).collect(),
        };
        let h = HessenbergModel::new(&m, &[1.0, 2.0, 1.0]);
        let mut g2 = gamma.clone();
        g2.column_mut(1).scale_mut(2.0);
        for w in [0.1, 10.0, 1000.0, 15000.0] {
            let a = h.response(w);
            let b = discrete_response(&phi, &g2, &c, w, 2e-4)
                .unwrap_or_else(SingularResponse::unbounded);
            let err = (&a - &b).norm() / b.norm();
            assert!(err < 1e-10, "ω {w}: {err}");
        }
    }
}
