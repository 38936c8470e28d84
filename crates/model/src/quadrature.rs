//! Gauss–Legendre quadrature for the model's tests: an integration independent of the
//! closed forms it checks.
#![cfg(test)]
use crate::sector::Sector;
use std::f64::consts::PI;

/// P_n(x) and P_n'(x) by the three-term recurrence.
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on the Legendre polynomial).
pub(crate) fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            for _ in 0..100 {
                let (p, dp) = legendre(n, x);
                x -= p / dp;
                if (p / dp).abs() < 1e-16 {
                    break;
                }
            }
            let dp = legendre(n, x).1;
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// ∫∫_sector f(X, Y) dA by a tensor Gauss rule in (r, ψ): independent of the closed forms.
pub(crate) fn integrate(s: &Sector, f: impl Fn(f64, f64) -> f64) -> f64 {
    let rule = gauss_legendre(48);
    let (rm, rh) = ((s.outer_m + s.inner_m) / 2.0, (s.outer_m - s.inner_m) / 2.0);
    let (pm, ph) = (s.direction_rad, s.half_span_rad);
    let mut sum = 0.0;
    for &(u, wu) in &rule {
        let r = rm + rh * u;
        for &(v, wv) in &rule {
            let psi = pm + ph * v;
            sum += wu * wv * r * f(r * psi.cos(), r * psi.sin());
        }
    }
    sum * rh * ph
}
