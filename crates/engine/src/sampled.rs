//! The `sampled` engine: δ[k+1] = Φδ[k] + Γu[k], ζ[k] = Cδ[k] + ζ_trim (eq. 12).
//!
//! The step is one product with [Φ | Γ] stored in panels (`kernel`), and the output
//! reads the few nonzeros of C and the mechanical states directly: no allocation per tick.
use super::kernel::PanelMatrix;
use super::{Engine, EngineKind, Initial, PlantOutput};
use levsim_model::linearize::SampledModel;
use levsim_model::system::CoupledSystem;
use nalgebra::DMatrix;

pub struct SampledEngine {
    /// [Φ | Γ], n × (n + 4).
    phi_gamma: PanelMatrix,
    /// [δ; u − ū], the product's input.
    delta_u: Vec<f64>,
    next: Vec<f64>,
    /// The nonzeros of C: (ζ row, state, value).
    c_entries: Vec<(usize, usize, f64)>,
    /// Where q and q̇ live in δ (absent states read as 0).
    q_index: [Option<usize>; 10],
    u_bar: f64,
    zeta_trim: [f64; 6],
    trim_amplitude: [f64; 8],
    weight_n: f64,
    ts: f64,
    k: u64,
}

impl SampledEngine {
    pub fn new(sys: &CoupledSystem, model: SampledModel, initial: &Initial) -> Self {
        let n = model.n();
        let q_index: [Option<usize>; 10] = std::array::from_fn(|i| model.local_index(i));
        let mut delta_u = vec![0.0; n + 4];
        for (v, j) in initial.q.iter().chain(&initial.q_dot).zip(&q_index) {
            if let Some(j) = j {
                delta_u[*j] = *v;
            }
        }
        let phi_gamma = DMatrix::from_fn(n, n + 4, |i, j| {
            if j < n {
                model.phi[(i, j)]
            } else {
                model.gamma[(i, j - n)]
            }
        });
        let mut c_entries = Vec::new();
        for j in 0..n {
            for r in 0..model.c.nrows() {
                if model.c[(r, j)] != 0.0 {
                    c_entries.push((r, j, model.c[(r, j)]));
                }
            }
        }
        Self {
            phi_gamma: PanelMatrix::from_dense(&phi_gamma),
            next: vec![0.0; n],
            delta_u,
            c_entries,
            q_index,
            u_bar: sys.setup.u_bar_v,
            zeta_trim: sys.setup.zeta_trim_v,
            trim_amplitude: sys.setup.electrode_amplitude_v,
            weight_n: sys.mech.weight_n(),
            ts: model.ts,
            k: 0,
        }
    }
}

impl Engine for SampledEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Sampled
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        // δ⁺ = Φδ + Γ(u_c − ū)
        let n = self.next.len();
        for (j, u) in u_c.iter().enumerate() {
            self.delta_u[n + j] = u - self.u_bar;
        }
        self.phi_gamma.mul_into(&self.delta_u, &mut self.next);
        self.delta_u[..n].copy_from_slice(&self.next);
        self.k += 1;
    }

    fn output(&self) -> PlantOutput {
        let mut out = PlantOutput {
            zeta: self.zeta_trim,
            electrode_amplitude_v: self.trim_amplitude,
            pair_force_n: [self.weight_n / 4.0; 4],
            ..Default::default()
        };
        for &(r, j, c) in &self.c_entries {
            out.zeta[r] += c * self.delta_u[j];
        }
        for (slot, j) in out.q.iter_mut().chain(&mut out.q_dot).zip(&self.q_index) {
            if let Some(j) = j {
                *slot = self.delta_u[*j];
            }
        }
        out
    }

    fn time_s(&self) -> f64 {
        self.k as f64 * self.ts
    }
}
