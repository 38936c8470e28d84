//! Rigid-disk mechanics: generalized forces by virtual work on eq. (1) and the paper's
//! Lagrange equations with squeeze-film damping.
use super::geometry::{PHI, THETA, X, Y, Z};
use super::params::Params;

/// Mass, inertia and damping of the disk.
#[derive(Debug, Clone, Copy)]
pub struct Mechanics {
    pub mass_kg: f64,
    pub j_xy_kg_m2: f64,
    pub j_z_kg_m2: f64,
    pub c_z_n_s_m: f64,
    pub c_tilt_n_m_s: f64,
    pub gravity_m_s2: f64,
    pub r0_m: f64,
}

impl Mechanics {
    pub fn new(p: &Params) -> Self {
        Self {
            mass_kg: p.mass_kg(),
            j_xy_kg_m2: p.j_xy_kg_m2(),
            j_z_kg_m2: p.j_z_kg_m2(),
            c_z_n_s_m: p.electrodes.damping_z_n_s_m,
            c_tilt_n_m_s: p.electrodes.damping_tilt_n_m_s,
            gravity_m_s2: p.disk.gravity_m_s2,
            r0_m: p.electrodes.r0_m,
        }
    }

    /// Weight m·g (N).
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }

    // Generalized forces from the pair forces ΔF_k = F_k − F_1k (virtual work on eq. 1).
    /// Returns [Q_x, Q_y, Q_z, Q_θ, Q_φ] (N, N, N, N·m, N·m); gravity included in Q_z.
    pub fn generalized_forces(&self, q: &[f64; 5], pair_force_n: &[f64; 4]) -> [f64; 5] {
        let [d1, d2, d3, d4] = *pair_force_n;
        let sf = d1 + d2 + d3 + d4;
        let (x, y, r0) = (q[X], q[Y], self.r0_m);
        [
            q[PHI] * sf,
            -q[THETA] * sf,
            sf - self.weight_n(),
            -y * d1 - (r0 + y) * d2 - y * d3 + (r0 - y) * d4,
            (r0 + x) * d1 + x * d2 - (r0 - x) * d3 + x * d4,
        ]
    }

    // The paper's Lagrange equations (Sec. IV), solved for q̈.
    /// Accelerations q̈ (m/s², rad/s²) from q, q̇ and the pair forces.
    pub fn accelerations(&self, q: &[f64; 5], qd: &[f64; 5], pair_force_n: &[f64; 4]) -> [f64; 5] {
        let gf = self.generalized_forces(q, pair_force_n);
        let (jxy, jz) = (self.j_xy_kg_m2, self.j_z_kg_m2);
        let ph = q[PHI];
        let (s2, c) = ((2.0 * ph).sin(), ph.cos());
        let j_theta = jxy * c * c + jz * (1.0 - c * c);
        [
            gf[X] / self.mass_kg,
            gf[Y] / self.mass_kg,
            (gf[Z] - self.c_z_n_s_m * qd[Z]) / self.mass_kg,
            (gf[THETA] - self.c_tilt_n_m_s * qd[THETA] - qd[PHI] * s2 * (jz - jxy) * qd[THETA])
                / j_theta,
            (gf[PHI] - self.c_tilt_n_m_s * qd[PHI] - 0.5 * s2 * (jxy - jz) * qd[THETA].powi(2))
                / jxy,
        ]
    }
}
