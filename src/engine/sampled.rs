//! The `sampled` engine: δ[k+1] = Φδ[k] + Γu[k], ζ[k] = Cδ[k] + ζ_trim (eq. 12).
use super::{Engine, EngineKind, Initial, PlantOutput};
use crate::model::linearize::SampledModel;
use crate::model::system::CoupledSystem;
use nalgebra::DVector;

pub struct SampledEngine {
    model: SampledModel,
    delta: DVector<f64>,
    next: DVector<f64>,
    u_bar: f64,
    zeta_trim: [f64; 6],
    trim_amplitude: [f64; 8],
    weight_n: f64,
    k: u64,
}

impl SampledEngine {
    pub fn new(sys: &CoupledSystem, model: SampledModel, initial: &Initial) -> Self {
        let mut delta = DVector::zeros(model.n());
        for i in 0..5 {
            if let Some(j) = model.local_index(i) {
                delta[j] = initial.q[i];
            }
            if let Some(j) = model.local_index(5 + i) {
                delta[j] = initial.q_dot[i];
            }
        }
        Self {
            next: delta.clone(),
            delta,
            u_bar: sys.setup.u_bar_v,
            zeta_trim: sys.setup.zeta_trim_v,
            trim_amplitude: sys.setup.electrode_amplitude_v,
            weight_n: sys.mech.weight_n(),
            model,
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
        self.next.gemv(1.0, &self.model.phi, &self.delta, 0.0);
        for (j, u) in u_c.iter().enumerate() {
            self.next
                .axpy(u - self.u_bar, &self.model.gamma.column(j), 1.0);
        }
        std::mem::swap(&mut self.delta, &mut self.next);
        self.k += 1;
    }

    fn output(&self) -> PlantOutput {
        let y = &self.model.c * &self.delta;
        let mut out = PlantOutput {
            zeta: std::array::from_fn(|k| y[k] + self.zeta_trim[k]),
            electrode_amplitude_v: self.trim_amplitude,
            pair_force_n: [self.weight_n / 4.0; 4],
            ..Default::default()
        };
        for i in 0..5 {
            if let Some(j) = self.model.local_index(i) {
                out.q[i] = self.delta[j];
            }
            if let Some(j) = self.model.local_index(5 + i) {
                out.q_dot[i] = self.delta[j];
            }
        }
        out
    }

    fn time_s(&self) -> f64 {
        self.k as f64 * self.model.ts
    }
}
