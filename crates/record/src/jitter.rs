//! Jitter of the disk: RMS deviation from the linear trend over a quiet interval.
//!
//! The trend is removed because the mismatch's static force errors and the offset drift
//! move the disk to a slightly different equilibrium, which the slow lateral loops
//! (0.2 Hz modes) approach over many seconds; that settling is an offset, not jitter.
//! [`mean_position`] reports the offset part.
use crate::messages::TruthSample;

/// Names and units of [`jitter`]'s entries.
pub const JITTER_NAMES: [&str; 5] = ["z_um", "theta_urad", "phi_urad", "x_um", "y_um"];

const ORDER: [usize; 5] = [2, 3, 4, 0, 1];

fn window(truth: &[TruthSample], from_s: f64, to_s: f64) -> Vec<&TruthSample> {
    truth
        .iter()
        .filter(|t| {
            let s = t.t_ns as f64 * 1e-9;
            s >= from_s && s < to_s
        })
        .collect()
}

/// RMS about the least-squares line of z, θ, φ, x, y (µm, µrad) over truth samples with
/// `from_s ≤ t < to_s`; `None` with fewer than 3 samples.
pub fn jitter(truth: &[TruthSample], from_s: f64, to_s: f64) -> Option<[f64; 5]> {
    let sel = window(truth, from_s, to_s);
    if sel.len() < 3 {
        return None;
    }
    let n = sel.len() as f64;
    let ts: Vec<f64> = sel.iter().map(|t| t.t_ns as f64 * 1e-9).collect();
    let tm = ts.iter().sum::<f64>() / n;
    let stt: f64 = ts.iter().map(|t| (t - tm).powi(2)).sum();
    Some(std::array::from_fn(|i| {
        let c = ORDER[i];
        let ym = sel.iter().map(|t| t.q[c]).sum::<f64>() / n;
        let sty: f64 = sel
            .iter()
            .zip(&ts)
            .map(|(s, t)| (t - tm) * (s.q[c] - ym))
            .sum();
        let slope = sty / stt;
        let ss: f64 = sel
            .iter()
            .zip(&ts)
            .map(|(s, t)| (s.q[c] - ym - slope * (t - tm)).powi(2))
            .sum();
        (ss / n).sqrt() * 1e6
    }))
}

/// Mean z, θ, φ, x, y (µm, µrad) over the interval.
pub fn mean_position(truth: &[TruthSample], from_s: f64, to_s: f64) -> Option<[f64; 5]> {
    let sel = window(truth, from_s, to_s);
    if sel.is_empty() {
        return None;
    }
    let n = sel.len() as f64;
    Some(std::array::from_fn(|i| {
        sel.iter().map(|t| t.q[ORDER[i]]).sum::<f64>() / n * 1e6
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ramp_has_no_jitter_and_a_square_wave_has_its_amplitude() {
        let tr: Vec<TruthSample> = (0..1000u64)
            .map(|k| {
                let mut q = [0.0; 5];
                q[2] = k as f64 * 1e-9 + if k % 2 == 0 { 1e-6 } else { -1e-6 };
                q[0] = k as f64 * 1e-8;
                TruthSample {
                    seq: k,
                    t_ns: k * 200_000,
                    q,
                    ..Default::default()
                }
            })
            .collect();
        let j = jitter(&tr, 0.0, 1.0).unwrap();
        assert!((j[0] - 1.0).abs() < 1e-3, "{j:?}");
        assert!(j[3] < 1e-9);
    }
}
