//! Small numerical building blocks: finite-difference Jacobians in scaled coordinates,
//! the 4th-order Magnus integrator, zero-order-hold discretization, eigenvectors.
use nalgebra::{Complex, DMatrix, DVector};

/// Jacobian of f at x0 in scaled coordinates: J_s = S⁻¹ (∂f/∂x) S with S = diag(scales).
///
/// Central differences with a step of `rel_step` scale units; exact up to rounding for the
/// polynomial right-hand sides of this model (error O(step²) otherwise).
pub fn scaled_jacobian(
    f: &mut dyn FnMut(&[f64], &mut [f64]),
    x0: &[f64],
    scales: &[f64],
    rel_step: f64,
) -> DMatrix<f64> {
    let n = x0.len();
    let mut j = DMatrix::zeros(n, n);
    let mut x = x0.to_vec();
    let mut fp = vec![0.0; n];
    let mut fm = vec![0.0; n];
    for c in 0..n {
        let h = rel_step * scales[c];
        x[c] = x0[c] + h;
        f(&x, &mut fp);
        x[c] = x0[c] - h;
        f(&x, &mut fm);
        x[c] = x0[c];
        for r in 0..n {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * rel_step) / scales[r];
        }
    }
    j
}

/// One 4th-order Magnus step (two Gauss points): Ω = h/2 (A1 + A2) + √3/12 h² [A2, A1].
pub fn magnus4_step(a1: &DMatrix<f64>, a2: &DMatrix<f64>, h: f64) -> DMatrix<f64> {
    let comm = a2 * a1 - a1 * a2;
    let omega = (a1 + a2) * (h / 2.0) + comm * (3f64.sqrt() / 12.0 * h * h);
    omega.exp()
}

/// The Gauss nodes (fractions of a step) of the 4th-order Magnus scheme.
pub fn magnus4_nodes() -> [f64; 2] {
    let d = 3f64.sqrt() / 6.0;
    [0.5 - d, 0.5 + d]
}

/// Zero-order-hold discretization: exp([[A, B], [0, 0]] T) = [[Φ, Γ], [0, I]].
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// A matrix as its rows (the nested-array form of the export files and controller files).
pub fn matrix_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect()
}

/// Eigenvalues of a real square matrix; NaN for a matrix with a non-finite entry or whose
/// QR iteration does not converge in 1000·n steps at any of the deflation tolerances tried.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = a.nrows();
    // nalgebra's unbounded QR iteration never ends on a non-finite matrix
    if a.iter().any(|v| !v.is_finite()) {
        return vec![Complex::new(f64::NAN, f64::NAN); n];
    }
    // Deflating only at |h_{i+1,i}| ≤ ε (|h_ii| + |h_{i+1,i+1}|) with ε the machine epsilon
    // can stall (nalgebra's Francis iteration has no exceptional shifts): a few closed loops
    // of 171 states drawn by `levsim robust` never converge there and do at a looser one, which
    // moves an eigenvalue by about ε·‖A‖, far below any stability question asked.
    for eps in [f64::EPSILON, 1e-14, 1e-12] {
        if let Some(s) = nalgebra::Schur::try_new(a.clone(), eps, 1000 * n.max(1)) {
            return s.complex_eigenvalues().iter().copied().collect();
        }
    }
    vec![Complex::new(f64::NAN, f64::NAN); n]
}

/// A unit eigenvector for eigenvalue `mu` by inverse iteration.
pub fn eigenvector(a: &DMatrix<f64>, mu: Complex<f64>) -> DVector<Complex<f64>> {
    let n = a.nrows();
    let shift = mu + Complex::new(1e-10 * (1.0 + mu.norm()), 1e-10 * (1.0 + mu.norm()));
    let m = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(a[(i, j)], 0.0)
            - if i == j {
                shift
            } else {
                Complex::new(0.0, 0.0)
            }
    });
    let lu = m.lu();
    let mut v = DVector::from_fn(n, |i, _| Complex::new(1.0 + (i as f64 * 0.37).sin(), 0.0));
    for _ in 0..3 {
        if let Some(w) = lu.solve(&v) {
            let nrm = w.norm();
            if nrm > 0.0 && nrm.is_finite() {
                v = w / Complex::new(nrm, 0.0);
            }
        }
    }
    v
}

/// Continuous-time equivalent λ = ln(μ)/T of a discrete eigenvalue; modes that decay
/// below the floating-point range are reported at ln(1e-300)/T.
pub fn continuous_equivalent(mu: Complex<f64>, t: f64) -> Complex<f64> {
    let r = mu.norm().max(1e-300);
    Complex::new(r.ln() / t, mu.im.atan2(mu.re) / t)
}

/// Spectral radius max |λ|; ∞ when the eigenvalues cannot be computed.
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    let e = eigenvalues(a);
    if e.iter().any(|l| l.re.is_nan() || l.im.is_nan()) {
        // not computable (a non-finite matrix, or no convergence): never "stable"
        return f64::INFINITY;
    }
    e.iter().map(|l| l.norm()).fold(0.0, f64::max)
}

/// zI − Φ is singular at z = e^{jωT}: Φ has an eigenvalue on the unit circle at this
/// frequency, where the response is unbounded.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the frequency response at {omega_rad_s} rad/s is unbounded: zI − Φ is singular there (a pole on the unit circle)")]
pub struct SingularResponse {
    pub omega_rad_s: f64,
    /// The response's outputs and inputs.
    pub rows: usize,
    pub cols: usize,
}

impl SingularResponse {
    /// The response at the pole, every entry an unbounded (∞ + 0j) gain: what a loop
    /// analysis on a frequency grid uses there, so a margin through it comes out as 0.
    pub fn unbounded(self) -> DMatrix<Complex<f64>> {
        DMatrix::from_element(self.rows, self.cols, Complex::new(f64::INFINITY, 0.0))
    }
}

/// Frequency response C (zI − Φ)⁻¹ Γ at z = e^{jωT}; an error where zI − Φ is singular.
pub fn discrete_response(
    phi: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    c: &DMatrix<f64>,
    omega_rad_s: f64,
    t: f64,
) -> Result<DMatrix<Complex<f64>>, SingularResponse> {
    let n = phi.nrows();
    let z = Complex::from_polar(1.0, omega_rad_s * t);
    let m = DMatrix::from_fn(n, n, |i, j| {
        (if i == j { z } else { Complex::new(0.0, 0.0) }) - Complex::new(phi[(i, j)], 0.0)
    });
    let g = gamma.map(|v| Complex::new(v, 0.0));
    let x = m.lu().solve(&g).ok_or(SingularResponse {
        omega_rad_s,
        rows: c.nrows(),
        cols: gamma.ncols(),
    })?;
    Ok(c.map(|v| Complex::new(v, 0.0)) * x)
}

/// The CPU has AVX: the per-tick kernels (sampled engine, FIR canceller) then run an AVX
/// build of the same loop. Check once and keep the answer in the struct that uses it.
pub fn avx_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_matrix_has_no_spectral_radius_rather_than_a_hang() {
        let mut a = DMatrix::<f64>::identity(4, 4) * 0.5;
        assert_eq!(spectral_radius(&a), 0.5);
        a[(1, 2)] = f64::NAN;
        assert_eq!(spectral_radius(&a), f64::INFINITY);
        assert!(eigenvalues(&a).iter().all(|l| l.re.is_nan()));
    }

    #[test]
    fn a_pole_on_the_unit_circle_is_an_error_not_zeros() {
        // an integrator: Φ = 1 has its pole at z = 1, i.e. at ω = 0
        let one = DMatrix::from_element(1, 1, 1.0);
        let e = discrete_response(&one, &one, &one, 0.0, 2e-4).unwrap_err();
        assert_eq!((e.rows, e.cols), (1, 1));
        assert!(e.unbounded()[(0, 0)].re.is_infinite());
        // away from the pole: 1 / (z − 1)
        let w = 2.0 * std::f64::consts::PI * 100.0;
        let r = discrete_response(&one, &one, &one, w, 2e-4).unwrap()[(0, 0)];
        let z = Complex::from_polar(1.0, w * 2e-4);
        assert!((r - 1.0 / (z - 1.0)).norm() < 1e-12);
    }

    #[test]
    fn magnus_is_exact_for_constant_matrices_and_zoh_matches_scalar() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -4.0, -0.4]);
        let e = magnus4_step(&a, &a, 0.1);
        let d = &e - (&a * 0.1).exp();
        assert!(d.norm() < 1e-14);
        let (phi, gam) = zoh(
            &DMatrix::from_element(1, 1, -2.0),
            &DMatrix::from_element(1, 1, 1.0),
            0.5,
        );
        assert!((phi[(0, 0)] - (-1.0f64).exp()).abs() < 1e-14);
        assert!((gam[(0, 0)] - (1.0 - (-1.0f64).exp()) / 2.0).abs() < 1e-14);
    }

    #[test]
    fn magnus_converges_at_fourth_order_on_a_time_varying_system() {
        // ẋ = A(t) x with A(t) = [[0, 1], [−(1 + 0.5 cos t), −0.1]] over one period
        let a = |t: f64| DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -(1.0 + 0.5 * t.cos()), -0.1]);
        let run = |n: usize| {
            let h = 2.0 * std::f64::consts::PI / n as f64;
            let [c1, c2] = magnus4_nodes();
            let mut th = DMatrix::identity(2, 2);
            for i in 0..n {
                let t = i as f64 * h;
                th = magnus4_step(&a(t + c1 * h), &a(t + c2 * h), h) * th;
            }
            th
        };
        let r = run(512);
        let e1 = (run(16) - &r).norm();
        let e2 = (run(32) - &r).norm();
        assert!(e1 / e2 > 12.0, "ratio {}", e1 / e2);
    }
}
