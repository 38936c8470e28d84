//! The feedthrough canceller H_fwd: a MIMO FIR filter of Markov parameters H_i (6×4),
//! i ≥ 1, driven by the total applied input u (without trim): ft[k] = Σ H_i u[k−i].
use serde::{Deserialize, Serialize};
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
    pub fn load(path: &Path) -> Result<Self, TapsError> {
        let shown = path.display().to_string();
        let text = levsim_base::files::read_text(path, levsim_base::files::MAX_CONFIG_BYTES)
            .map_err(|source| TapsError::Read {
                path: shown.clone(),
                source,
            })?;
        let t: FirTaps = serde_json::from_str(&text).map_err(|source| TapsError::Parse {
            path: shown.clone(),
            source,
        })?;
        if t.taps.is_empty() || t.taps.iter().flatten().flatten().any(|v| !v.is_finite()) {
            return Err(TapsError::Invalid { path: shown });
        }
        Ok(t)
    }
}

/// A taps file that cannot be used, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum TapsError {
    #[error("cannot read taps file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("taps file {path}: {source}")]
    Parse {
        path: String,
        source: serde_json::Error,
    },
    #[error("taps file {path}: taps must be non-empty and finite")]
    Invalid { path: String },
}

/// The running FIR with its input history.
///
/// The history is a ring stored twice over (`window[i] = window[i + n]`), so the last n
/// inputs are always one contiguous slice, newest first, and the estimate is a straight
/// loop over taps: per tap, each of the 6 rows of H_i times u[k−i] lane by lane (one AVX
/// multiply and add per row), the 4 lanes of each row summed at the end.
#[derive(Debug, Clone)]
pub struct FeedthroughFilter {
    taps: Vec<[[f64; 4]; 6]>,
    /// u[k−1−i] at `ring[head + i]` for i < n (and `ring[i] == ring[i + n]`).
    ring: Vec<[f64; 4]>,
    head: usize,
    /// The CPU has AVX (checked once, at construction).
    avx: bool,
}

impl FeedthroughFilter {
    pub fn new(taps: &FirTaps) -> Self {
        let n = taps.taps.len();
        Self {
            taps: taps.taps.clone(),
            ring: vec![[0.0; 4]; 2 * n],
            head: 0,
            avx: levsim_base::numerics::avx_available(),
        }
    }

    /// ft[k] = Σ_{i≥1} H_i u[k−i] (V).
    pub fn estimate(&self) -> [f64; 6] {
        let history = &self.ring[self.head..self.head + self.taps.len()];
        #[cfg(target_arch = "x86_64")]
        if self.avx {
            // SAFETY: AVX was detected at construction.
            return unsafe { convolve_avx(&self.taps, history) };
        }
        convolve(&self.taps, history)
    }

    /// Record the input applied at this sample.
    pub fn push(&mut self, u: [f64; 4]) {
        let n = self.taps.len();
        if n == 0 {
            return;
        }
        self.head = if self.head == 0 { n - 1 } else { self.head - 1 };
        self.ring[self.head] = u;
        self.ring[self.head + n] = u;
    }

    pub fn len(&self) -> usize {
        self.taps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.taps.is_empty()
    }
}

/// Σ_i H_i u[k−1−i]: acc[r][c] += H_i[r][c]·u[c] per tap, then each row's 4 lanes summed
/// as (c0 + c1) + (c2 + c3). Both paths below compute exactly this (no fused multiply-add),
/// so they agree bit for bit.
fn convolve(taps: &[[[f64; 4]; 6]], history: &[[f64; 4]]) -> [f64; 6] {
    let mut acc = [[0.0f64; 4]; 6];
    for (h, u) in taps.iter().zip(history) {
        for (a, hr) in acc.iter_mut().zip(h) {
            for c in 0..4 {
                a[c] += hr[c] * u[c];
            }
        }
    }
    acc.map(|a| (a[0] + a[1]) + (a[2] + a[3]))
}

/// `convolve` with one AVX register per row (the compiler's own vectorization of it
/// transposes the loop and spends most of its time shuffling).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn convolve_avx(taps: &[[[f64; 4]; 6]], history: &[[f64; 4]]) -> [f64; 6] {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_setzero_pd(); 6];
    for (h, u) in taps.iter().zip(history) {
        let uv = _mm256_loadu_pd(u.as_ptr());
        for (a, hr) in acc.iter_mut().zip(h) {
            *a = _mm256_add_pd(*a, _mm256_mul_pd(_mm256_loadu_pd(hr.as_ptr()), uv));
        }
    }
    acc.map(|a| {
        let mut l = [0.0f64; 4];
        _mm256_storeu_pd(l.as_mut_ptr(), a);
        (l[0] + l[1]) + (l[2] + l[3])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_gives_the_convolution_sum_through_many_wraps() {
        let n = 7;
        let taps = FirTaps {
            ts: 2e-4,
            taps: (0..n)
                .map(|i| {
                    std::array::from_fn(|r| {
                        std::array::from_fn(|c| ((i * 24 + r * 4 + c) as f64 * 0.7).sin())
                    })
                })
                .collect(),
            source: "test".into(),
        };
        let mut f = FeedthroughFilter::new(&taps);
        let mut inputs: Vec<[f64; 4]> = Vec::new();
        for k in 0..40 {
            // ft[k] = Σ_{i=1..n} H_i u[k−i], u before the start = 0
            let mut want = [0.0; 6];
            for (i, h) in taps.taps.iter().enumerate() {
                if let Some(u) = inputs.len().checked_sub(i + 1).map(|j| inputs[j]) {
                    for r in 0..6 {
                        for c in 0..4 {
                            want[r] += h[r][c] * u[c];
                        }
                    }
                }
            }
            let got = f.estimate();
            for r in 0..6 {
                assert!((got[r] - want[r]).abs() < 1e-13, "k {k} row {r}");
            }
            let u = std::array::from_fn(|c| ((k * 4 + c) as f64 * 1.3).cos());
            f.push(u);
            inputs.push(u);
        }
        assert_eq!(f.len(), n);
        // the AVX path and the portable one agree bit for bit
        let history = &f.ring[f.head..f.head + n];
        let portable = convolve(&f.taps, history);
        assert_eq!(portable.map(f64::to_bits), f.estimate().map(f64::to_bits));
    }
}
