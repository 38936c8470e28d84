//! The per-tick linear algebra of the sampled engine: y = M x for a fixed matrix.
//!
//! M is stored in panels of 16 rows; each panel keeps only the columns that have a nonzero
//! in its rows. Φ of the sampled model is 45 % exact zeros in blocks (the anti-alias
//! filters feed nothing back, the lateral electrical group drives only ζ5, ζ6), so the
//! panels skip most of them, and each panel's 16 sums stay in registers across all its
//! columns instead of going through memory once per column.
//!
//! Every element is summed in the same order on every path: the panel's kept columns
//! alternately into two partial sums (so consecutive adds do not wait on each other), then
//! their sum, with separate multiply and add (no fused multiply-add). The AVX build of the
//! loop and the portable one give bit-identical results, so lockstep runs stay
//! reproducible across machines.
use levsim_base::numerics::avx_available;
use nalgebra::DMatrix;

/// Rows per panel: four AVX registers of accumulators.
const PANEL: usize = 16;

/// Rows `row0 .. row0 + rows` of M, restricted to the columns `cols`.
#[derive(Debug, Clone)]
struct Panel {
    row0: usize,
    rows: usize,
    cols: Vec<usize>,
    /// values[i][l] = M[row0 + l, cols[i]] (zero past `rows`).
    values: Vec<[f64; PANEL]>,
}

/// A fixed matrix prepared for repeated products.
#[derive(Debug, Clone)]
pub struct PanelMatrix {
    nrows: usize,
    ncols: usize,
    panels: Vec<Panel>,
    /// The CPU has AVX (checked once, at construction).
    avx: bool,
}

impl PanelMatrix {
    /// Store `m`, skipping in each panel the columns that are zero there.
    pub fn from_dense(m: &DMatrix<f64>) -> Self {
        let mut panels = Vec::new();
        for row0 in (0..m.nrows()).step_by(PANEL) {
            let rows = PANEL.min(m.nrows() - row0);
            let mut p = Panel {
                row0,
                rows,
                cols: Vec::new(),
                values: Vec::new(),
            };
            for c in 0..m.ncols() {
                let v: [f64; PANEL] =
                    std::array::from_fn(|l| if l < rows { m[(row0 + l, c)] } else { 0.0 });
                if v.iter().any(|x| *x != 0.0) {
                    p.cols.push(c);
                    p.values.push(v);
                }
            }
            panels.push(p);
        }
        Self {
            nrows: m.nrows(),
            ncols: m.ncols(),
            panels,
            avx: avx_available(),
        }
    }

    /// Multiply-adds of one product (zeros inside a kept panel column included).
    pub fn multiply_adds(&self) -> usize {
        self.panels.iter().map(|p| p.cols.len() * p.rows).sum()
    }

    /// y = M x. Panics if the lengths do not match the matrix (a programming error).
    pub fn mul_into(&self, x: &[f64], y: &mut [f64]) {
        assert!(x.len() == self.ncols && y.len() == self.nrows);
        #[cfg(target_arch = "x86_64")]
        if self.avx {
            // SAFETY: AVX was detected at construction.
            unsafe { mul_avx(&self.panels, x, y) };
            return;
        }
        mul_portable(&self.panels, x, y);
    }
}

#[inline(always)]
fn mul_body(panels: &[Panel], x: &[f64], y: &mut [f64]) {
    for p in panels {
        // two chains of sums (even and odd kept columns) so the adds do not wait on each
        // other; y = even + odd
        let mut even = [0.0f64; PANEL];
        let mut odd = [0.0f64; PANEL];
        let mut pairs = p.cols.chunks_exact(2).zip(p.values.chunks_exact(2));
        for (c, v) in &mut pairs {
            let (x0, x1) = (x[c[0]], x[c[1]]);
            for l in 0..PANEL {
                even[l] += v[0][l] * x0;
                odd[l] += v[1][l] * x1;
            }
        }
        if p.cols.len() % 2 == 1 {
            let (c, v) = (p.cols[p.cols.len() - 1], &p.values[p.cols.len() - 1]);
            for l in 0..PANEL {
                even[l] += v[l] * x[c];
            }
        }
        for l in 0..p.rows {
            y[p.row0 + l] = even[l] + odd[l];
        }
    }
}

fn mul_portable(panels: &[Panel], x: &[f64], y: &mut [f64]) {
    mul_body(panels, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn mul_avx(panels: &[Panel], x: &[f64], y: &mut [f64]) {
    mul_body(panels, x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_dense_product_bit_for_bit_on_both_paths() {
        // a block pattern like Φ's: full columns, short runs, an empty column
        // two panels and a short one; full columns, blocks, an empty column
        let (n, m_cols) = (37, 7);
        let m = DMatrix::from_fn(n, m_cols, |i, j| match j {
            0 | 1 => (i as f64 + 1.3) * (j as f64 - 0.7),
            2 if (3..6).contains(&i) => 1.0 / (i as f64 + 0.1),
            3 if i == 36 => -2.5,
            5 if i == 0 || i == 20 => 0.1 * i as f64 + 0.3,
            _ => 0.0,
        });
        let x: Vec<f64> = (0..m_cols).map(|j| (j as f64 * 0.37).sin()).collect();
        let r = PanelMatrix::from_dense(&m);
        // panel 0 (16 rows): columns 0, 1, 2, 5; panel 1: 0, 1, 5; panel 2 (5 rows): 0, 1, 3
        assert_eq!(r.multiply_adds(), 4 * 16 + 3 * 16 + 3 * 5);
        let mut y = vec![f64::NAN; n];
        r.mul_into(&x, &mut y);
        let mut y_portable = vec![f64::NAN; n];
        mul_portable(&r.panels, &x, &mut y_portable);
        for i in 0..n {
            // the reference in the same order: the panel's kept columns, alternately
            // into two sums
            let kept: Vec<usize> = (0..m_cols)
                .filter(|&j| (0..n).any(|r| r / 16 == i / 16 && m[(r, j)] != 0.0))
                .collect();
            let (mut even, mut odd) = (0.0, 0.0);
            for (t, &j) in kept.iter().enumerate() {
                if t % 2 == 0 {
                    even += m[(i, j)] * x[j];
                } else {
                    odd += m[(i, j)] * x[j];
                }
            }
            let s = even + odd;
            assert_eq!(y[i].to_bits(), s.to_bits(), "row {i}");
            assert_eq!(y_portable[i].to_bits(), s.to_bits(), "row {i}");
        }
    }
}
