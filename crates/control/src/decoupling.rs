//! The decoupling transformations of Fig. 6 (README, "The reference controller").

/// M (5×6): v_z = ¼(ζ1+ζ2+ζ3+ζ4), v_φ = ½(ζ1−ζ3), v_θ = ½(ζ4−ζ2), v_x = ζ5, v_y = ζ6.
pub const M: [[f64; 6]; 5] = [
    [0.25, 0.25, 0.25, 0.25, 0.0, 0.0],
    [0.5, 0.0, -0.5, 0.0, 0.0, 0.0],
    [0.0, -0.5, 0.0, 0.5, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
];

/// N (4×3): u = [u_z+u_φ, u_z−u_θ, u_z−u_φ, u_z+u_θ].
pub const N: [[f64; 3]; 4] = [
    [1.0, 1.0, 0.0],
    [1.0, 0.0, -1.0],
    [1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
];

/// Names of the decoupled outputs and inputs.
pub const V_NAMES: [&str; 5] = ["z", "phi", "theta", "x", "y"];
pub const U_NAMES: [&str; 3] = ["z", "phi", "theta"];

/// v = M ζ.
pub fn decouple(zeta: &[f64; 6]) -> [f64; 5] {
    std::array::from_fn(|r| (0..6).map(|c| M[r][c] * zeta[c]).sum())
}

/// u = N [u_z, u_φ, u_θ].
pub fn recouple(u3: &[f64; 3]) -> [f64; 4] {
    std::array::from_fn(|r| (0..3).map(|c| N[r][c] * u3[c]).sum())
}

/// M as an nalgebra matrix.
pub fn m_matrix() -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(5, 6, |i, j| M[i][j])
}

/// N as an nalgebra matrix.
pub fn n_matrix() -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(4, 3, |i, j| N[i][j])
}
