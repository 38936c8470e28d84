//! The tunable structure of `levsim tune`: the reference loops of Fig. 8 (eqs. 14–16) with
//! their gains, corners, notch and tilt zero/pole free, φ and θ sharing their parameters
//! (the disk is symmetric) and G_y = −G_x. Every parameter but the tilt pole is positive and
//! tuned on a log scale; the tilt pole is free in sign, or with `stable` strictly in the left
//! half plane, so every controller pole is stable by construction. With `lateral`, a lead/lag
//! C(s) = (p/z)(s + z)/(s + p) in the lateral loops (unit DC gain, so G_x stays the DC gain)
//! is tuned too: the tilt loops then see v_x and v_φ through different dynamics, which a
//! stable controller needs (the tilt channel alone has a double zero at s = 0 between its
//! unstable pole and infinity).
use std::f64::consts::PI;

use levsim_control::config::{ControllerConfig, Loops};
use levsim_control::lti::{Factor, TransferFunction};
use serde::Serialize;

/// Names of the parameters, in vector order.
pub const PARAMETER_NAMES: [&str; 10] = [
    "k_z",
    "z_corner_rad_s",
    "k_tilt",
    "tilt_corner_rad_s",
    "notch_rad_s",
    "notch_zero_damping",
    "notch_pole_damping",
    "tilt_zero_rad_s",
    "tilt_pole_rad_s",
    "g_x",
];

/// The structure's parameters in physical units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopParameters {
    /// G_z = k_z · w/(s + w), w = `z_corner_rad_s` (eq. 14).
    pub k_z: f64,
    pub z_corner_rad_s: f64,
    /// G_φ = G_θ = k_tilt · w_t/(s + w_t) · (s² + 2ζ_n ω_n s + ω_n²)/(s² + 2ζ_d ω_n s + ω_n²)
    /// · (s + a)/(s − p) (eq. 15; the paper's p = +3 makes the controller unstable).
    pub k_tilt: f64,
    pub tilt_corner_rad_s: f64,
    pub notch_rad_s: f64,
    pub notch_zero_damping: f64,
    pub notch_pole_damping: f64,
    pub tilt_zero_rad_s: f64,
    /// p of (s − p): positive is the paper's unstable pole.
    pub tilt_pole_rad_s: f64,
    /// G_x = −G_y (eq. 16).
    pub g_x: f64,
    /// The lateral compensator's zero and pole (rad/s), if it has one.
    pub lateral: Option<[f64; 2]>,
}

impl LoopParameters {
    /// The parameters of the reference loops' form; `None` if `loops` are not of it.
    pub fn of(loops: &Loops) -> Option<Self> {
        let (z, t) = (&loops.g_z, &loops.g_phi);
        if loops.g_theta != *t || loops.g_y != -loops.g_x {
            return None;
        }
        let [lag] = z.factors.as_slice() else {
            return None;
        };
        let [lead, notch, pair] = t.factors.as_slice() else {
            return None;
        };
        let first_order = |f: &Factor| f.num.len() == 1 && f.den.len() == 2 && f.den[0] == 1.0;
        if !first_order(lag) || !first_order(lead) || notch.num.len() != 3 || notch.den.len() != 3 {
            return None;
        }
        let lateral = if loops.lateral.is_unity() {
            None
        } else {
            let [f] = loops.lateral.factors.as_slice() else {
                return None;
            };
            if f.num.len() != 2 || f.den.len() != 2 || f.num[0] != 1.0 || f.den[0] != 1.0 {
                return None;
            }
            Some([f.num[1], f.den[1]])
        };
        let wn2 = notch.den[2];
        let wn = wn2.sqrt();
        Some(Self {
            k_z: z.gain * lag.num[0] / lag.den[1],
            z_corner_rad_s: lag.den[1],
            k_tilt: t.gain * lead.num[0] / lead.den[1],
            tilt_corner_rad_s: lead.den[1],
            notch_rad_s: wn,
            notch_zero_damping: notch.num[1] / (2.0 * wn),
            notch_pole_damping: notch.den[1] / (2.0 * wn),
            tilt_zero_rad_s: pair.num[1],
            tilt_pole_rad_s: -pair.den[1],
            g_x: loops.g_x,
            lateral,
        })
    }

    /// The loops these parameters describe.
    pub fn loops(&self) -> Loops {
        let first = |w: f64| Factor {
            num: vec![w],
            den: vec![1.0, w],
        };
        let wn = self.notch_rad_s;
        let tilt = TransferFunction {
            gain: self.k_tilt,
            factors: vec![
                first(self.tilt_corner_rad_s),
                Factor {
                    num: vec![1.0, 2.0 * self.notch_zero_damping * wn, wn * wn],
                    den: vec![1.0, 2.0 * self.notch_pole_damping * wn, wn * wn],
                },
                Factor {
                    num: vec![1.0, self.tilt_zero_rad_s],
                    den: vec![1.0, -self.tilt_pole_rad_s],
                },
            ],
        };
        Loops {
            g_z: TransferFunction {
                gain: self.k_z,
                factors: vec![first(self.z_corner_rad_s)],
            },
            g_phi: tilt.clone(),
            g_theta: tilt,
            g_x: self.g_x,
            g_y: -self.g_x,
            lateral: match self.lateral {
                None => TransferFunction::gain(1.0),
                Some([z, p]) => TransferFunction {
                    gain: p / z,
                    factors: vec![Factor {
                        num: vec![1.0, z],
                        den: vec![1.0, p],
                    }],
                },
            },
        }
    }

    /// The controller file `base` with these loops.
    pub fn controller(&self, base: &ControllerConfig) -> ControllerConfig {
        ControllerConfig {
            loops: self.loops(),
            state_space: None,
            ..base.clone()
        }
    }

    fn values(&self) -> Vec<f64> {
        let mut v = vec![
            self.k_z,
            self.z_corner_rad_s,
            self.k_tilt,
            self.tilt_corner_rad_s,
            self.notch_rad_s,
            self.notch_zero_damping,
            self.notch_pole_damping,
            self.tilt_zero_rad_s,
            self.tilt_pole_rad_s,
            self.g_x,
        ];
        v.extend(self.lateral.into_iter().flatten());
        v
    }

    fn from_values(v: &[f64]) -> Self {
        let at = |i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        Self {
            k_z: at(0),
            z_corner_rad_s: at(1),
            k_tilt: at(2),
            tilt_corner_rad_s: at(3),
            notch_rad_s: at(4),
            notch_zero_damping: at(5),
            notch_pole_damping: at(6),
            tilt_zero_rad_s: at(7),
            tilt_pole_rad_s: at(8),
            g_x: at(9),
            lateral: (v.len() >= 12).then(|| [at(10), at(11)]),
        }
    }
}

/// The map between the optimizer's vector θ and the parameters: ln of each positive
/// parameter; the tilt pole p as p/3 (free) or ln(−p) (`stable`); with `lateral` two more,
/// the lateral compensator's ln z and ln p.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Coordinates {
    pub stable: bool,
    pub lateral: bool,
}

/// Index of the tilt pole in θ.
const POLE: usize = 8;

/// Where a lateral compensator starts when the given loops have none: a lead with its zero
/// at 0.5 rad/s and its pole at 5 rad/s, around the lateral crossover (0.36 Hz).
const LATERAL_START: [f64; 2] = [0.5, 5.0];

impl Coordinates {
    /// θ of `p` (with `stable`, an unstable tilt pole is mirrored into the left half plane;
    /// with `lateral`, loops without a compensator start from [`LATERAL_START`]).
    pub fn theta(&self, p: &LoopParameters) -> Vec<f64> {
        let mut p = *p;
        p.lateral = match (self.lateral, p.lateral) {
            (false, _) => None,
            (true, None) => Some(LATERAL_START),
            (true, l) => l,
        };
        p.values()
            .iter()
            .enumerate()
            .map(|(i, &v)| match (i, self.stable) {
                (POLE, false) => v / 3.0,
                (POLE, true) => (v.abs().max(1e-3)).ln(),
                _ => v.abs().max(1e-12).ln(),
            })
            .collect()
    }

    /// The parameters of θ.
    pub fn parameters(&self, theta: &[f64]) -> LoopParameters {
        let v: Vec<f64> = theta
            .iter()
            .enumerate()
            .map(|(i, &t)| match (i, self.stable) {
                (POLE, false) => 3.0 * t,
                (POLE, true) => -t.exp(),
                _ => t.exp(),
            })
            .collect();
        LoopParameters::from_values(&v)
    }
}

/// The reference tilt compensator's parameters, for checks.
pub fn reference_parameters() -> LoopParameters {
    LoopParameters {
        k_z: 4.0,
        z_corner_rad_s: 200.0 * PI,
        k_tilt: 5.0,
        tilt_corner_rad_s: 14.0 * PI,
        notch_rad_s: 0.4 * PI,
        notch_zero_damping: 0.1,
        notch_pole_damping: 1.0,
        tilt_zero_rad_s: 3.0,
        tilt_pole_rad_s: 3.0,
        g_x: 1.0,
        lateral: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    #[test]
    fn the_reference_loops_are_the_reference_parameters_and_back() {
        let p = LoopParameters::of(&Loops::default()).expect("the reference form");
        let r = reference_parameters();
        for (a, b) in p.values().iter().zip(r.values()) {
            assert!((a - b).abs() <= 1e-12 * b.abs(), "{a} vs {b}");
        }
        let l = p.loops();
        for w in [0.1, 1.0, 30.0, 900.0] {
            let s = Complex::new(0.0, w);
            for (x, y) in [
                (&l.g_z, &Loops::default().g_z),
                (&l.g_phi, &Loops::default().g_phi),
            ] {
                assert!((x.response(s) - y.response(s)).norm() <= 1e-12 * y.response(s).norm());
            }
        }
        let free = Coordinates {
            stable: false,
            lateral: false,
        };
        let back = free.parameters(&free.theta(&p));
        for (a, b) in back.values().iter().zip(p.values()) {
            assert!((a - b).abs() <= 1e-12 * b.abs());
        }
        let stable = Coordinates {
            stable: true,
            lateral: true,
        };
        let mirrored = stable.parameters(&stable.theta(&p));
        assert!((mirrored.tilt_pole_rad_s + 3.0).abs() < 1e-12);
        let lead = mirrored.lateral.expect("a lateral compensator");
        assert!((lead[0] - 0.5).abs() < 1e-12 && (lead[1] - 5.0).abs() < 1e-12);
        // the compensator survives the trip through the loops
        assert_eq!(
            LoopParameters::of(&mirrored.loops()).unwrap().lateral,
            Some(lead)
        );
        let c = mirrored.loops().lateral;
        assert!(
            (c.response(Complex::new(0.0, 0.0)).re - 1.0).abs() < 1e-12,
            "unit DC gain"
        );
    }
}
