//! The disk D(α, σ) of simultaneous gain and phase variations (Seiler, Packard & Gahinet,
//! IEEE CSM 2020) and the D-scaled upper bound on μ that the multi-loop disk margin uses.
use nalgebra::{Complex, DMatrix};

type C = Complex<f64>;

/// The gain range [γ_min, γ_max] and the phase (deg) of the disk D(α, σ): f = (1 + δ(1−σ)/2)
/// / (1 − δ(1+σ)/2), |δ| ≤ α.
pub fn disk_variations(alpha: f64, skew: f64) -> ([f64; 2], f64) {
    let lo = (2.0 - alpha * (1.0 - skew)) / (2.0 + alpha * (1.0 + skew));
    let hi_den = 2.0 - alpha * (1.0 + skew);
    let hi = if hi_den > 0.0 {
        (2.0 + alpha * (1.0 - skew)) / hi_den
    } else {
        f64::INFINITY
    };
    // the largest phase of the disk's points: the tangent from the origin
    let (c, r) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
    let phase = if hi.is_finite() && r < c {
        (r / c).asin().to_degrees()
    } else {
        90.0
    };
    ([lo, hi], phase)
}

/// μ of `m` over diagonal complex perturbations, bounded above by min_D σ̄(D m D⁻¹) with
/// positive diagonal D (coordinate descent on log d, golden-section per coordinate).
pub fn mu_upper_bound(m: &DMatrix<C>) -> f64 {
    let n = m.nrows();
    let sv = |logd: &[f64]| -> f64 {
        let s = DMatrix::from_fn(n, n, |i, j| m[(i, j)] * (logd[i] - logd[j]).exp());
        s.singular_values().max()
    };
    let mut d = vec![0.0; n];
    let mut best = sv(&d);
    if n == 1 {
        return best;
    }
    for _sweep in 0..8 {
        let before = best;
        for i in 1..n {
            // golden section on d_i in [d_i − 6, d_i + 6]
            let (mut a, mut b) = (d[i] - 6.0, d[i] + 6.0);
            let g = 0.618_033_988_75;
            let f = |x: f64, d: &mut Vec<f64>| {
                let keep = d[i];
                d[i] = x;
                let v = sv(d);
                d[i] = keep;
                v
            };
            for _ in 0..40 {
                let x1 = b - g * (b - a);
                let x2 = a + g * (b - a);
                if f(x1, &mut d) < f(x2, &mut d) {
                    b = x2;
                } else {
                    a = x1;
                }
            }
            let x = 0.5 * (a + b);
            let v = f(x, &mut d);
            if v < best {
                best = v;
                d[i] = x;
            }
        }
        if before - best <= 1e-9 * before {
            break;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_balanced_disk_of_alpha_gives_the_textbook_gain_and_phase() {
        // α = 0.5, σ = 0: gains [0.6, 1.667], phase ±28.07° (Seiler et al., Table 1 style)
        let (g, p) = disk_variations(0.5, 0.0);
        assert!(
            (g[0] - 0.6).abs() < 1e-12 && (g[1] - 5.0 / 3.0).abs() < 1e-12,
            "{g:?}"
        );
        assert!((p - 28.072_486_935_852_954).abs() < 1e-9, "{p}");
        // α ≥ 2 balanced: unbounded upper gain
        assert!(disk_variations(2.0, 0.0).0[1].is_infinite());
    }

    #[test]
    fn mu_bound_is_the_spectral_radius_of_a_diagonal_and_below_the_largest_singular_value() {
        let m = DMatrix::from_row_slice(
            3,
            3,
            &[
                C::new(0.5, 0.1),
                C::new(3.0, 0.0),
                C::new(0.0, 0.0),
                C::new(0.01, 0.0),
                C::new(0.2, 0.0),
                C::new(0.0, 0.0),
                C::new(0.0, 0.0),
                C::new(0.0, 0.0),
                C::new(-0.7, 0.0),
            ],
        );
        let mu = mu_upper_bound(&m);
        // an upper triangular-ish coupling is scaled away: μ → max |diag| ... bounded by
        // σ̄ and at least the largest |m_jj| (a diagonal Δ picks one channel)
        assert!(mu <= m.singular_values().max() + 1e-12);
        assert!(mu >= 0.7 - 1e-9, "{mu}");
        // μ of a rank-one matrix a bᴴ is Σ|a_i b_i|
        let a = [C::new(1.0, 0.0), C::new(0.0, 2.0), C::new(-1.0, 1.0)];
        let b = [C::new(0.5, 0.0), C::new(1.0, -1.0), C::new(0.0, 0.3)];
        let r1 = DMatrix::from_fn(3, 3, |i, j| a[i] * b[j].conj());
        let want: f64 = (0..3).map(|i| (a[i] * b[i].conj()).norm()).sum();
        let got = mu_upper_bound(&r1);
        assert!((got / want - 1.0).abs() < 1e-6, "{got} vs {want}");
    }
}
