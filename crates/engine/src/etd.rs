//! Exponential time differencing (Cox–Matthews ETDRK4) with a block-diagonal stiff linear
//! part: ṡ = L s + N(t, s). L holds the constant electrical dynamics at q = 0 (the stiff
//! modes near −1.3e7 s⁻¹), integrated exactly; N (carrier sources, modulation, the
//! q-dependent elastance change, forces, mechanics, filters) is treated explicitly.
use super::kernel::PanelMatrix;
use nalgebra::DMatrix;

/// The full right-hand side f(t, s) → ṡ.
pub type Rhs<'a> = dyn FnMut(f64, &[f64], &mut [f64]) + 'a;

/// φ-function weights of one stiff block for step h, side by side as each stage applies
/// them to its inputs stacked the same way, in panels (`kernel`).
#[derive(Debug, Clone)]
struct Block {
    offset: usize,
    size: usize,
    /// L, for N = f − L s.
    l: PanelMatrix,
    /// [E2 | Q]: a half step, applied to [u; N].
    half: PanelMatrix,
    /// [E | f1 | 2 f2 | f3]: the full step, applied to [u; Nu; Na + Nb; Nc].
    full: PanelMatrix,
}

/// [φ0, φ1, φ2, φ3](A) from one augmented exponential.
fn phi_functions(a: &DMatrix<f64>) -> [DMatrix<f64>; 4] {
    let n = a.nrows();
    let mut aug = DMatrix::zeros(4 * n, 4 * n);
    aug.view_mut((0, 0), (n, n)).copy_from(a);
    for k in 0..3 {
        aug.view_mut((k * n, (k + 1) * n), (n, n))
            .fill_with_identity();
    }
    let e = aug.exp();
    std::array::from_fn(|k| e.view((0, k * n), (n, n)).into_owned())
}

/// The ETDRK4 integrator for a fixed step h.
#[derive(Debug, Clone)]
pub struct Etdrk4 {
    h: f64,
    blocks: Vec<Block>,
    n: usize,
    /// Scratch vectors.
    nu: Vec<f64>,
    na: Vec<f64>,
    nb: Vec<f64>,
    nc: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    u0: Vec<f64>,
    /// A block's stage inputs stacked, and its L s.
    stacked: Vec<f64>,
    block_out: Vec<f64>,
}

impl Etdrk4 {
    /// `blocks`: (offset, L_block) pairs; states outside every block have L = 0.
    pub fn new(n: usize, h: f64, blocks: &[(usize, DMatrix<f64>)]) -> Self {
        let blocks: Vec<Block> = blocks
            .iter()
            .map(|(offset, l)| {
                let [e, p1, p2, p3] = phi_functions(&(l * h));
                let [e2, q1, _, _] = phi_functions(&(l * (h / 2.0)));
                let (f1, f2, f3) = (
                    (&p1 - &p2 * 3.0 + &p3 * 4.0) * h,
                    // 2 f2: it multiplies N_a + N_b
                    (&p2 - &p3 * 2.0) * (2.0 * h),
                    (&p3 * 4.0 - &p2) * h,
                );
                Block {
                    offset: *offset,
                    size: l.nrows(),
                    l: PanelMatrix::from_dense(l),
                    half: PanelMatrix::from_dense(&side_by_side(&[&e2, &(q1 * (h / 2.0))])),
                    full: PanelMatrix::from_dense(&side_by_side(&[&e, &f1, &f2, &f3])),
                }
            })
            .collect();
        let widest = blocks.iter().map(|b| b.size).max().unwrap_or(0);
        let z = vec![0.0; n];
        Self {
            h,
            blocks,
            n,
            nu: z.clone(),
            na: z.clone(),
            nb: z.clone(),
            nc: z.clone(),
            a: z.clone(),
            b: z.clone(),
            c: z.clone(),
            u0: z,
            // sized once: an integrator swapped in on the tick must not allocate there
            stacked: Vec::with_capacity(4 * widest),
            block_out: vec![0.0; widest],
        }
    }

    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// N(t, s) = f(t, s) − L s, written into `out`.
    fn nonlinear(&mut self, f: &mut Rhs<'_>, t: f64, s: &[f64], out: &mut [f64]) {
        f(t, s, out);
        let Self {
            blocks, block_out, ..
        } = self;
        for b in blocks.iter() {
            let (k, o) = (b.size, b.offset);
            let ls_b = &mut block_out[..k];
            b.l.mul_into(&s[o..o + k], ls_b);
            for (n, ls) in out[o..o + k].iter_mut().zip(ls_b.iter()) {
                *n -= ls;
            }
        }
    }

    /// Advance s from t to t + h; `f` is the full right-hand side.
    pub fn step(&mut self, f: &mut Rhs<'_>, t: f64, s: &mut [f64]) {
        let h = self.h;
        let n = self.n;
        let mut nu = std::mem::take(&mut self.nu);
        let mut na = std::mem::take(&mut self.na);
        let mut nb = std::mem::take(&mut self.nb);
        let mut nc = std::mem::take(&mut self.nc);
        let mut a = std::mem::take(&mut self.a);
        let mut b = std::mem::take(&mut self.b);
        let mut c = std::mem::take(&mut self.c);
        self.nonlinear(f, t, s, &mut nu);
        // a = E2 u + Q Nu
        self.combine(&mut a, s, &[&nu], Stage::Half, h / 2.0, &[1.0]);
        self.nonlinear(f, t + h / 2.0, &a, &mut na);
        self.combine(&mut b, s, &[&na], Stage::Half, h / 2.0, &[1.0]);
        self.nonlinear(f, t + h / 2.0, &b, &mut nb);
        for i in 0..n {
            nc[i] = 2.0 * nb[i] - nu[i];
        }
        self.combine(&mut c, &a, &[&nc], Stage::Half, h / 2.0, &[1.0]);
        self.nonlinear(f, t + h, &c, &mut nc);
        // u_{n+1} = E u + f1 Nu + 2 f2 (Na + Nb) + f3 Nc
        for i in 0..n {
            na[i] += nb[i];
        }
        let mut u0 = std::mem::take(&mut self.u0);
        u0.copy_from_slice(s);
        self.combine(
            s,
            &u0,
            &[&nu, &na, &nc],
            Stage::Full,
            h,
            &[1.0 / 6.0, 1.0 / 3.0, 1.0 / 6.0],
        );
        self.nu = nu;
        self.na = na;
        self.nb = nb;
        self.nc = nc;
        self.a = a;
        self.b = b;
        self.c = c;
        self.u0 = u0;
    }

    /// out = W_lin u + Σ W_k N_k, with blocks using their matrices and the other states
    /// the scalar limits (W_lin = 1, W_k = scalar_k · hs).
    fn combine(
        &mut self,
        out: &mut [f64],
        u: &[f64],
        terms: &[&[f64]],
        stage: Stage,
        hs: f64,
        scalar: &[f64],
    ) {
        for i in 0..self.n {
            let mut v = u[i];
            for (k, nk) in terms.iter().enumerate() {
                v += scalar[k.min(scalar.len() - 1)] * hs * nk[i];
            }
            out[i] = v;
        }
        let Self {
            blocks, stacked, ..
        } = self;
        for blk in blocks.iter() {
            let (k, o) = (blk.size, blk.offset);
            // the block's inputs stacked as its weights are: [u; N_1; …]
            stacked.clear();
            stacked.extend_from_slice(&u[o..o + k]);
            for nk in terms {
                stacked.extend_from_slice(&nk[o..o + k]);
            }
            let weights = match stage {
                Stage::Half => &blk.half,
                Stage::Full => &blk.full,
            };
            weights.mul_into(stacked, &mut out[o..o + k]);
        }
    }
}

/// Which weights a combination applies.
#[derive(Clone, Copy)]
enum Stage {
    /// [E2 | Q]: a, b and c.
    Half,
    /// [E | f1 | 2 f2 | f3]: the step's result.
    Full,
}

/// The matrices of `parts` (same row count) side by side.
fn side_by_side(parts: &[&DMatrix<f64>]) -> DMatrix<f64> {
    let rows = parts[0].nrows();
    let cols = parts.iter().map(|p| p.ncols()).sum();
    let mut m = DMatrix::zeros(rows, cols);
    let mut c0 = 0;
    for p in parts {
        m.view_mut((0, c0), (rows, p.ncols())).copy_from(*p);
        c0 += p.ncols();
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stiff_linear_part_with_sinusoidal_forcing_is_accurate() {
        // ẋ = −1e7 (x − cos t) + … : the solution tracks cos t quasi-statically.
        let lam = -1e7;
        let l = DMatrix::from_element(1, 1, lam);
        let mut etd = Etdrk4::new(2, 0.01, &[(0, l)]);
        let mut f = |t: f64, s: &[f64], out: &mut [f64]| {
            out[0] = lam * (s[0] - t.cos());
            out[1] = -s[1] + t.sin(); // non-stiff state, RK4 limit
        };
        let mut s = vec![1.0, 0.0];
        let mut t = 0.0;
        for _ in 0..100 {
            etd.step(&mut f, t, &mut s);
            t += 0.01;
        }
        // x = cos t + ε with ε̇ = λε + sin t, so ε → −sin t / λ
        let expect0 = t.cos() + t.sin() / 1e7;
        assert!((s[0] - expect0).abs() < 1e-8, "{} vs {}", s[0], expect0);
        // ẏ = −y + sin t, y(0) = 0: y = (sin t − cos t + e^{−t})/2
        let expect1 = (t.sin() - t.cos() + (-t).exp()) / 2.0;
        assert!((s[1] - expect1).abs() < 1e-9, "{} vs {}", s[1], expect1);
    }
}
