//! Disk kinematics at the electrodes and the parallel-plate elastances (eqs. 1–2).
//!
//! q = [x, y, z, θ, φ] (m, m, m, rad, rad). Elastances S = 1/C (1/F) are linear in q for
//! the primary electrodes, so the electrical model stays linear in the charges.
use super::params::Params;

pub const X: usize = 0;
pub const Y: usize = 1;
pub const Z: usize = 2;
pub const THETA: usize = 3;
pub const PHI: usize = 4;
/// Names of the generalized coordinates, in order.
pub const COORD_NAMES: [&str; 5] = ["x", "y", "z", "theta", "phi"];

/// Geometry constants derived once from the parameters.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    /// Null gap h (m).
    pub gap_m: f64,
    /// Centroid radius r0 (m).
    pub r0_m: f64,
    /// Disk radius R (m), where the lateral electrodes sit.
    pub radius_m: f64,
    /// εA = C0·h of a primary electrode (F·m).
    pub eps_a: f64,
    /// ε_l·w_l of a lateral element (F).
    pub eps_w_lateral: f64,
    /// Radial overlap a_l of a lateral electrode at null (m).
    pub overlap_m: f64,
}

impl Geometry {
    pub fn new(p: &Params) -> Self {
        Self {
            gap_m: p.electrodes.gap_m,
            r0_m: p.electrodes.r0_m,
            radius_m: p.disk.radius_m,
            eps_a: p.eps_a_f_m(),
            eps_w_lateral: p.eps_lateral_f_m() * p.electrodes.lateral_width_m,
            overlap_m: p.electrodes.lateral_overlap_m,
        }
    }

    /// Height of the disk's centre plane at the inertial point (X, Y) (m), small angles.
    pub fn local_height_m(&self, q: &[f64; 5], at_x: f64, at_y: f64) -> f64 {
        q[Z] - (at_x - q[X]) * q[PHI] + (at_y - q[Y]) * q[THETA]
    }

    // eq. (1): heights of the disk at the primary electrode centroids.
    pub fn centroid_heights_m(&self, q: &[f64; 5]) -> [f64; 4] {
        let r0 = self.r0_m;
        let (x, y, z, th, ph) = (q[X], q[Y], q[Z], q[THETA], q[PHI]);
        [
            z + (r0 + x) * ph - y * th,
            z - (r0 + y) * th + x * ph,
            z - (r0 - x) * ph - y * th,
            z + (r0 - y) * th + x * ph,
        ]
    }

    // eq. (2) as elastances: S_k = (h − z_k)/εA (top), S_1k = (h + z_k)/εA (bottom).
    /// Returns, per group, [S_top,a, S_bot,a, S_top,b, S_bot,b] (1/F): group A = pairs 1,2,
    /// group B = pairs 3,4, group C = lateral pairs (E5, E15), (E6, E16).
    pub fn group_elastances(&self, q: &[f64; 5]) -> [[f64; 4]; 3] {
        let zk = self.centroid_heights_m(q);
        let h = self.gap_m;
        let top = |k: usize| (h - zk[k]) / self.eps_a;
        let bot = |k: usize| (h + zk[k]) / self.eps_a;
        let lat = self.lateral_elastances(q);
        [
            [top(0), bot(0), top(1), bot(1)],
            [top(2), bot(2), top(3), bot(3)],
            lat,
        ]
    }

    /// The largest relative change of any elastance between the positions `from` and `q`
    /// (how far a linearization made at `from` has drifted).
    pub fn elastance_drift(&self, q: &[f64; 5], from: &[f64; 5]) -> f64 {
        let (a, b) = (self.group_elastances(q), self.group_elastances(from));
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .map(|(x, y)| ((x - y) / y).abs())
            .fold(0.0, f64::max)
    }

    /// Lateral elastances [S5, S15, S6, S16] (1/F): a top and a bottom element in parallel,
    /// S = (h² − z_l²)/(2h·ε_l·w_l·(a_l ± x)) with z_l the local disk height (README, "The model").
    pub fn lateral_elastances(&self, q: &[f64; 5]) -> [f64; 4] {
        let h = self.gap_m;
        let r = self.radius_m;
        let s =
            |zl: f64, overlap: f64| (h * h - zl * zl) / (2.0 * h * self.eps_w_lateral * overlap);
        let a = self.overlap_m;
        [
            s(self.local_height_m(q, r, 0.0), a + q[X]),
            s(self.local_height_m(q, -r, 0.0), a - q[X]),
            s(self.local_height_m(q, 0.0, r), a + q[Y]),
            s(self.local_height_m(q, 0.0, -r), a - q[Y]),
        ]
    }

    /// Capacitance of a primary electrode (F) at null.
    pub fn c_null_f(&self) -> f64 {
        self.eps_a / self.gap_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroids_match_local_height_formula() {
        let g = Geometry::new(&Params::default());
        let q = [1e-4, -2e-4, 3e-6, 1e-4, -2e-4];
        let zk = g.centroid_heights_m(&q);
        let r0 = g.r0_m;
        let at = [(-r0, 0.0), (0.0, -r0), (r0, 0.0), (0.0, r0)];
        for k in 0..4 {
            let direct = g.local_height_m(&q, at[k].0, at[k].1);
            assert!((zk[k] - direct).abs() < 1e-18, "k={k}");
        }
    }

    #[test]
    fn elastances_at_null_are_symmetric() {
        let g = Geometry::new(&Params::default());
        let s = g.group_elastances(&[0.0; 5]);
        let s0 = 1.0 / 77e-12;
        for v in &s[0] {
            assert!((v / s0 - 1.0).abs() < 1e-12);
        }
        assert_eq!(s[2][0], s[2][1]);
        // moving +x brings more overlap to E5 (lower elastance) and less to E15
        let sx = g.lateral_elastances(&[1e-5, 0.0, 0.0, 0.0, 0.0]);
        assert!(sx[0] < s[2][0] && sx[1] > s[2][1]);
    }
}
