//! Contact with the electrode plates: the disk may come no closer than
//! `clearance_m` to either plate at any electrode centroid or at the rim (8 points,
//! z ± R·tilt). A violated constraint is resolved by projection (no penetration) and a
//! normal impulse with restitution e; lateral motion in contact is braked by Coulomb
//! friction μ·(normal impulse). Used by the carrier and averaged engines after every
//! mechanical sub-step; the sampled (linear) engine has no contact.
use levsim_model::geometry::{Geometry, PHI, THETA, X, Y, Z};
use levsim_model::system::CoupledSystem;

pub use levsim_model::contact::{Contact, DEFAULT_CLEARANCE_M};

/// The contact solver of one engine.
#[derive(Debug, Clone)]
pub struct ContactModel {
    cfg: Contact,
    geo: Geometry,
    /// |local height| ≤ limit = h − clearance.
    pub limit_m: f64,
    points: Vec<(f64, f64)>,
    /// The largest |x| or |y| of any point (m).
    reach_m: f64,
    inv_mass: [f64; 5],
}

impl ContactModel {
    pub fn new(sys: &CoupledSystem) -> Self {
        let cfg = sys.params.contact;
        let (r0, r) = (sys.geo.r0_m, sys.geo.radius_m);
        let mut points = vec![(-r0, 0.0), (0.0, -r0), (r0, 0.0), (0.0, r0)];
        for i in 0..8 {
            let a = i as f64 * std::f64::consts::FRAC_PI_4;
            points.push((r * a.cos(), r * a.sin()));
        }
        let m = &sys.mech;
        let reach_m = points
            .iter()
            .fold(0.0f64, |a, &(px, py)| a.max(px.abs()).max(py.abs()));
        Self {
            cfg,
            geo: sys.geo,
            limit_m: sys.geo.gap_m - cfg.clearance_m,
            points,
            reach_m,
            inv_mass: [
                1.0 / m.mass_kg,
                1.0 / m.mass_kg,
                1.0 / m.mass_kg,
                1.0 / m.j_xy_kg_m2,
                1.0 / m.j_xy_kg_m2,
            ],
        }
    }

    /// z of the disk resting flat on the bottom plate (m).
    pub fn rest_z_m(&self) -> f64 {
        -self.limit_m
    }

    /// Every point's |height| is below the limit by more than `tol`, from a bound on all of
    /// them at once: then no constraint acts and `enforce` has nothing to do. False for a
    /// non-finite q, which the full check handles.
    fn clear_of_both_plates(&self, q: &[f64; 5], tol: f64) -> bool {
        let bound_m = q[Z].abs()
            + (self.reach_m + q[X].abs()) * q[PHI].abs()
            + (self.reach_m + q[Y].abs()) * q[THETA].abs();
        bound_m < self.limit_m - tol
    }

    /// Enforce the constraints on (q, q̇); returns whether the disk touches a plate.
    pub fn enforce(&self, q: &mut [f64; 5], v: &mut [f64; 5]) -> bool {
        if !self.cfg.enabled {
            return false;
        }
        let tol = 1e-12;
        if self.clear_of_both_plates(q, tol) {
            return false;
        }
        let mut touching = false;
        let mut normal_impulse = 0.0;
        // A deep violation (a disk started or pushed through a plate) first moves out along
        // the plate normal until its lowest (highest) point sits on the stops: the
        // sequential projection below, alone, leaves the disk lifted well above the stops
        // when the violation is large (−134 µm → −52 µm for 70 µm stops).
        let heights = self
            .points
            .iter()
            .map(|&(px, py)| self.geo.local_height_m(q, px, py));
        let (lo, hi) = heights.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), h| {
            (lo.min(h), hi.max(h))
        });
        let fits = hi - lo <= 2.0 * self.limit_m;
        if fits && lo < -self.limit_m {
            q[Z] += -self.limit_m - lo;
        } else if fits && hi > self.limit_m {
            q[Z] -= hi - self.limit_m;
        }
        for _pass in 0..30 {
            let mut active = false;
            for &(px, py) in &self.points {
                let hp = self.geo.local_height_m(q, px, py);
                let (c, s) = if hp < -self.limit_m + tol {
                    (hp + self.limit_m, 1.0)
                } else if hp > self.limit_m - tol {
                    (self.limit_m - hp, -1.0)
                } else {
                    continue;
                };
                touching = true;
                // n = s·∂h_p/∂q
                let mut n = [0.0; 5];
                n[X] = s * q[PHI];
                n[Y] = -s * q[THETA];
                n[Z] = s;
                n[THETA] = s * (py - q[Y]);
                n[PHI] = -s * (px - q[X]);
                let w: f64 = (0..5).map(|i| n[i] * n[i] * self.inv_mass[i]).sum();
                if c < 0.0 {
                    active = true;
                    for i in 0..5 {
                        q[i] -= c / w * self.inv_mass[i] * n[i];
                    }
                }
                let vn: f64 = (0..5).map(|i| n[i] * v[i]).sum();
                if vn < 0.0 {
                    active = true;
                    let j = -(1.0 + self.cfg.restitution) * vn / w;
                    normal_impulse += j;
                    for i in 0..5 {
                        v[i] += j * self.inv_mass[i] * n[i];
                    }
                }
            }
            if !active {
                break;
            }
        }
        if touching && self.cfg.friction > 0.0 {
            let speed = v[X].hypot(v[Y]);
            if speed > 0.0 {
                let dv = (self.cfg.friction * normal_impulse * self.inv_mass[X]).min(speed);
                v[X] -= dv * v[X] / speed;
                v[Y] -= dv * v[Y] / speed;
            }
        }
        touching
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_model::params::Params;

    #[test]
    fn no_penetration_and_restitution() {
        let sys = CoupledSystem::new(&Params::default()).unwrap();
        let c = ContactModel::new(&sys);
        let mut q = [0.0, 0.0, -sys.geo.gap_m, 0.0, 0.0];
        let mut v = [1e-3, 0.0, -1e-2, 0.0, 0.0];
        assert!(c.enforce(&mut q, &mut v));
        // no point below the limit, and a flat disk from deep below rests on the stops
        for &(px, py) in &c.points {
            assert!(sys.geo.local_height_m(&q, px, py) >= -c.limit_m - 1e-12);
        }
        assert!(q[Z] - c.rest_z_m() < 1e-9, "{}", q[Z]);
        assert!(v[Z] > 0.0 && v[Z] < 1e-2, "bounce {}", v[Z]);
        assert!(v[X] < 1e-3 && v[X] >= 0.0);
        // a tilted disk: the rim touches first
        let mut q = [0.0, 0.0, -100e-6, 0.0, 1e-3];
        let mut v = [0.0; 5];
        assert!(c.enforce(&mut q, &mut v));
        let rim = sys.geo.local_height_m(&q, sys.geo.radius_m, 0.0);
        assert!(rim >= -c.limit_m - 1e-12 && rim.is_finite(), "{rim}");
        // the bound of the fast path is sound: when it says clear, every point is
        let limit = c.limit_m;
        let mut clear = 0;
        for k in 0..2000 {
            let f = |a: f64| ((k as f64 * a).sin() * 1e4).fract();
            let q = [
                f(1.1) * 1e-3,
                f(1.7) * 1e-3,
                f(2.3) * limit,
                f(2.9) * limit / sys.geo.radius_m,
                f(3.7) * limit / sys.geo.radius_m,
            ];
            if c.clear_of_both_plates(&q, 1e-12) {
                clear += 1;
                for &(px, py) in &c.points {
                    assert!(sys.geo.local_height_m(&q, px, py).abs() < limit - 1e-12);
                }
            }
        }
        assert!(
            clear > 100 && clear < 1900,
            "{clear} of 2000 clear: both cases tried"
        );
        // free flight is untouched
        let mut q = [0.0; 5];
        let mut v = [0.0, 0.0, 1.0, 0.0, 0.0];
        assert!(!c.enforce(&mut q, &mut v));
        assert_eq!(v[Z], 1.0);
    }
}
