//! The feedthrough canceller H_fwd: a MIMO FIR filter of Markov parameters H_i (6×4),
//! i ≥ 1, driven by the total applied input u (without trim): ft[k] = Σ H_i u[k−i].
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::Path;

/// A set of FIR taps as written by `levsim identify` (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FirTaps {
    /// Sample period (s).
    pub ts: f64,
    /// taps[i] is H_{i+1}, 6 rows × 4 columns (V/V).
    pub taps: Vec<[[f64; 4]; 6]>,
    /// Where the taps came from ("model P_ft", "identified: …").
    #[serde(default)]
    pub source: String,
}

impl FirTaps {
    /// Taps from matrices H_1..H_n.
    pub fn from_matrices(ts: f64, h: &[nalgebra::DMatrix<f64>], source: &str) -> Self {
        let taps = h
            .iter()
            .map(|m| std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])))
            .collect();
        Self {
            ts,
            taps,
            source: source.into(),
        }
    }

    /// Load and check a taps file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read taps file {}: {e}", path.display()))?;
        let t: FirTaps = serde_json::from_str(&text)
            .map_err(|e| format!("taps file {}: {e}", path.display()))?;
        if t.taps.is_empty() || t.taps.iter().flatten().flatten().any(|v| !v.is_finite()) {
            return Err(format!(
                "taps file {}: taps must be non-empty and finite",
                path.display()
            ));
        }
        Ok(t)
    }
}

/// The running FIR with its input history.
#[derive(Debug, Clone)]
pub struct FeedthroughFilter {
    taps: Vec<[[f64; 4]; 6]>,
    /// history[0] = u[k−1], history[1] = u[k−2], …
    history: VecDeque<[f64; 4]>,
}

impl FeedthroughFilter {
    pub fn new(taps: &FirTaps) -> Self {
        let n = taps.taps.len();
        Self {
            taps: taps.taps.clone(),
            history: std::iter::repeat_n([0.0; 4], n).collect(),
        }
    }

    /// ft[k] = Σ_{i≥1} H_i u[k−i] (V).
    pub fn estimate(&self) -> [f64; 6] {
        let mut ft = [0.0; 6];
        for (h, u) in self.taps.iter().zip(&self.history) {
            for r in 0..6 {
                ft[r] += h[r][0] * u[0] + h[r][1] * u[1] + h[r][2] * u[2] + h[r][3] * u[3];
            }
        }
        ft
    }

    /// Record the input applied at this sample.
    pub fn push(&mut self, u: [f64; 4]) {
        self.history.pop_back();
        self.history.push_front(u);
    }

    pub fn len(&self) -> usize {
        self.taps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.taps.is_empty()
    }
}
