//! One transformer group (eq. 5, Fig. 2, README, "The model"): two pair transformers whose
//! centre taps are linked by a 1:1 coupling transformer driven by an ideal current source.
//!
//! Generalized coordinates X = [x1, x2, x3, σa, σb]: x1 = Q_top,a, x2 = Q_bot,a,
//! x3 = Q_top,b, Q_bot,b = −(x1+x2+x3) (zero total disk charge); σ̇ are the secondary
//! currents. First-order state e = [x1, x2, x3, ẋ1, ẋ2, ẋ3, σ̇a, σ̇b] (C, A).
//!
//!   M_e Ẍ + D Ẋ + K(q) X = G_v v_c − k_c L_c e_c di_src/dt
use super::params::{ParamError, Params};
use nalgebra::{Complex, SMatrix, SVector};

pub type Mat5 = SMatrix<f64, 5, 5>;
pub type Vec5 = SVector<f64, 5>;
pub type CMat5 = SMatrix<Complex<f64>, 5, 5>;
pub type CVec5 = SVector<Complex<f64>, 5>;
/// Number of first-order states of one group.
pub const GROUP_STATES: usize = 8;

/// Constant matrices of one group.
#[derive(Debug, Clone)]
pub struct GroupCircuit {
    /// Inductance matrix M_e (H).
    pub m_e: Mat5,
    /// M_e⁻¹.
    pub m_inv: Mat5,
    /// Resistance matrix D (Ω).
    pub d: Mat5,
    /// k_c·L_c: the coupling transformer's mutual inductance (H).
    pub mutual_coupling_h: f64,
    /// Control series resistor R_c (Ω).
    pub r_control_ohm: f64,
    /// Carrier ω0 (rad/s).
    pub omega0: f64,
}

impl GroupCircuit {
    /// The circuit of `p`; an error if its inductance matrix M_e cannot be inverted.
    pub fn new(p: &Params) -> Result<Self, ParamError> {
        let t = &p.transformers;
        let l1 = t.l_half_h;
        let ls = 4.0 * l1 / (t.turns_ratio * t.turns_ratio);
        let ms = t.k_secondary * (l1 * ls).sqrt();
        let lt =
            SMatrix::<f64, 3, 3>::new(l1, t.k_halves * l1, ms, t.k_halves * l1, l1, ms, ms, ms, ls);
        let rt = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::<f64, 3>::new(
            t.r_half_ohm,
            t.r_half_ohm,
            t.r_secondary_ohm,
        ));
        // j_a = E_a Ẋ = [−ẋ1, ẋ2, σ̇a], j_b = E_b Ẋ = [−ẋ3, −(ẋ1+ẋ2+ẋ3), σ̇b]
        #[rustfmt::skip]
        let ea = SMatrix::<f64, 3, 5>::new(
            -1.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 1.0, 0.0,
        );
        #[rustfmt::skip]
        let eb = SMatrix::<f64, 3, 5>::new(
            0.0, 0.0, -1.0, 0.0, 0.0,
            -1.0, -1.0, -1.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 1.0,
        );
        let ec = Vec5::new(1.0, 1.0, 0.0, 0.0, 0.0);
        let m_e = ea.transpose() * lt * ea
            + eb.transpose() * lt * eb
            + ec * ec.transpose() * t.l_coupling_h;
        let mut d = ea.transpose() * rt * ea
            + eb.transpose() * rt * eb
            + ec * ec.transpose() * t.r_coupling_ohm;
        d[(3, 3)] += t.r_control_ohm;
        d[(4, 4)] += t.r_control_ohm;
        // M_e is positive definite for couplings < 1 (model::validate checks the winding
        // matrix by Cholesky); extreme ratios of the inductances can still make it singular
        // in floating point.
        let m_inv = m_e
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))
            .ok_or_else(|| ParamError::Invalid {
                field: "transformers.l_half_h",
                value: t.l_half_h,
                reason: format!(
                    "with transformers.l_coupling_h = {} the circuit's inductance matrix M_e is singular",
                    t.l_coupling_h
                )
                .into(),
            })?;
        Ok(Self {
            m_e,
            m_inv,
            d,
            mutual_coupling_h: t.k_coupling * t.l_coupling_h,
            r_control_ohm: t.r_control_ohm,
            omega0: p.omega0_rad_s(),
        })
    }

    /// K(q) X: Tᵀ diag(S) T acting on the charges (V).
    pub fn stiffness_times(s: &[f64; 4], x: &[f64]) -> [f64; 3] {
        let qb = -(x[0] + x[1] + x[2]);
        // Tᵀ diag(S) T x = [S1 x1, S2 x2, S3 x3] − S4·Q_bot,b·(−1)… written via the charges:
        [
            s[0] * x[0] - s[3] * qb,
            s[1] * x[1] - s[3] * qb,
            s[2] * x[2] - s[3] * qb,
        ]
    }

    // eq. (5) in first-order form: ė for state e, elastances S, control voltages v_c and
    // the source-current derivative di_src/dt.
    pub fn derivative(
        &self,
        e: &[f64],
        s: &[f64; 4],
        v_c: [f64; 2],
        di_src: f64,
    ) -> [f64; GROUP_STATES] {
        let kx = Self::stiffness_times(s, e);
        let w = Vec5::new(e[3], e[4], e[5], e[6], e[7]);
        let mut rhs = -(self.d * w);
        rhs[0] -= kx[0] + self.mutual_coupling_h * di_src;
        rhs[1] -= kx[1] + self.mutual_coupling_h * di_src;
        rhs[2] -= kx[2];
        rhs[3] += v_c[0];
        rhs[4] += v_c[1];
        let acc = self.m_inv * rhs;
        [e[3], e[4], e[5], acc[0], acc[1], acc[2], acc[3], acc[4]]
    }

    /// The four electrode charges [Q_top,a, Q_bot,a, Q_top,b, Q_bot,b] (C).
    pub fn charges(e: &[f64]) -> [f64; 4] {
        [e[0], e[1], e[2], -(e[0] + e[1] + e[2])]
    }

    /// Sense voltages v_s = v_c − R_c σ̇ of the two secondaries (V).
    pub fn sense_voltages(&self, e: &[f64], v_c: [f64; 2]) -> [f64; 2] {
        [
            v_c[0] - self.r_control_ohm * e[6],
            v_c[1] - self.r_control_ohm * e[7],
        ]
    }

    /// Full 5×5 stiffness K(S) (charges block only).
    pub fn stiffness_matrix(s: &[f64; 4]) -> Mat5 {
        let mut k = Mat5::zeros();
        for i in 0..3 {
            for j in 0..3 {
                k[(i, j)] = s[3] + if i == j { s[i] } else { 0.0 };
            }
        }
        k
    }

    /// Impedance Z = −ω0² M_e + jω0 D + K(S) of the phasor steady state.
    pub fn impedance(&self, s: &[f64; 4]) -> CMat5 {
        let w = self.omega0;
        let k = Self::stiffness_matrix(s);
        CMat5::from_fn(|i, j| {
            Complex::new(-w * w * self.m_e[(i, j)] + k[(i, j)], w * self.d[(i, j)])
        })
    }

    /// Phasor steady state X̂ for control phasors v̂_c and source phasor Î_src (exact at frozen q).
    pub fn phasor_response(
        &self,
        s: &[f64; 4],
        v_c: [Complex<f64>; 2],
        i_src: Complex<f64>,
    ) -> CVec5 {
        let jw = Complex::new(0.0, self.omega0);
        let src = -jw * i_src * self.mutual_coupling_h;
        let rhs = CVec5::new(src, src, Complex::new(0.0, 0.0), v_c[0], v_c[1]);
        self.impedance(s)
            .lu()
            .solve(&rhs)
            .expect("the circuit impedance is regular")
    }

    /// The first-order phasor state ê = [X̂1..3, jω0 X̂] of a coordinate phasor.
    pub fn state_phasor(&self, x: &CVec5) -> [Complex<f64>; GROUP_STATES] {
        let jw = Complex::new(0.0, self.omega0);
        [
            x[0],
            x[1],
            x[2],
            jw * x[0],
            jw * x[1],
            jw * x[2],
            jw * x[3],
            jw * x[4],
        ]
    }
}
