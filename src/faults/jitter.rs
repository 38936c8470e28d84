//! Jitter of the disk: RMS deviation from the mean over a quiet interval.
use crate::ipc::messages::TruthSample;

/// Names and units of [`jitter`]'s entries.
pub const JITTER_NAMES: [&str; 5] = ["z_um", "theta_urad", "phi_urad", "x_um", "y_um"];

/// RMS about the mean of z, θ, φ, x, y (µm, µrad) over truth samples with
/// `from_s ≤ t < to_s`; `None` without samples.
pub fn jitter(truth: &[TruthSample], from_s: f64, to_s: f64) -> Option<[f64; 5]> {
    let order = [2usize, 3, 4, 0, 1];
    let sel: Vec<&TruthSample> = truth
        .iter()
        .filter(|t| {
            let s = t.t_ns as f64 * 1e-9;
            s >= from_s && s < to_s
        })
        .collect();
    if sel.is_empty() {
        return None;
    }
    let n = sel.len() as f64;
    Some(std::array::from_fn(|i| {
        let c = order[i];
        let mean = sel.iter().map(|t| t.q[c]).sum::<f64>() / n;
        (sel.iter().map(|t| (t.q[c] - mean).powi(2)).sum::<f64>() / n).sqrt() * 1e6
    }))
}
