//! The rule `levsim explore` retunes the reference structure with on every design
//! (docs/design-space.md, "Retuning"): first each loop's compensator is scaled in frequency
//! by the ratio of the design's unstable pole to the base design's (z for G_z, the tilt pole
//! for G_φ and G_θ: s → s/α moves every pole and zero by α and keeps the DC gain); then each
//! gain is put at the multiple of its lower stability edge that the controller has on the base
//! design. The lower edge is where the loop gain just overcomes the unstable pole, so the rule
//! keeps the base design's low-side gain margin; a gain that would land past its upper edge
//! goes to the log-centre of its interval instead. When no gains hold the frequency-scaled
//! compensators, the rule tries the compensators as they are.
use serde::{Deserialize, Serialize};

use levsim_control::closed_loop::{
    closed_loop_radius, gain_interval, nominal_gain, with_gain, GainKind, MimoController,
};
use levsim_control::config::Loops;
use levsim_control::lti::{Factor, TransferFunction};
use levsim_model::linearize::SampledModel;

/// The gains' multiples of their lower stability edges on the base design (`None`: the base
/// design's loop was unstable there, so the log-centre is used).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct RetuneRule {
    pub k_z_over_lower_edge: Option<f64>,
    pub k_tilt_over_lower_edge: Option<f64>,
    /// The base design's unstable poles (rad/s): the frequency scale's reference.
    pub base_poles: Poles,
}

/// A design's unstable z and tilt poles (rad/s), where it has them.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Poles {
    pub z: Option<f64>,
    pub tilt: Option<f64>,
}

impl Poles {
    /// The fastest unstable pole of each kind among labelled eigenvalues (`z`; `theta`/`phi`).
    pub fn of(labels: &[String], rates: &[f64]) -> Self {
        let fastest = |pred: &dyn Fn(&str) -> bool| {
            labels
                .iter()
                .zip(rates)
                .filter(|(l, _)| pred(l))
                .map(|(_, &r)| r)
                .reduce(f64::max)
        };
        Poles {
            z: fastest(&|l| l == "z"),
            tilt: fastest(&|l| l.contains("theta") || l.contains("phi")),
        }
    }
}

/// A gain's stability interval [lo, hi] (the others fixed), as `gain_interval` finds it.
pub type Interval = Option<[f64; 2]>;

/// The stability intervals of K_z, K_tilt and the lateral gain.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Intervals {
    pub k_z: Interval,
    pub k_tilt: Interval,
    pub lateral: Interval,
}

/// The retuned reference structure.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Retuned {
    /// The frequency scales α_z and α_tilt applied to the compensators.
    pub alpha_z: f64,
    pub alpha_tilt: f64,
    pub k_z: f64,
    pub k_tilt: f64,
    pub g_x: f64,
    pub spectral_radius: f64,
    /// Each gain's interval at the point it was retuned from (the others as they were then).
    pub intervals: Intervals,
}

/// Multiples of the nominal K_z and K_tilt searched when the nominal gains are unstable.
const SCAN_DECADES: [f64; 8] = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5];

fn stable(plant: &SampledModel, ft: &SampledModel, loops: &Loops) -> bool {
    closed_loop_radius(plant, ft, &MimoController::new(loops, plant.ts)) < 1.0
}

impl RetuneRule {
    /// The rule the reference `loops` define on the base design's models (poles `base_poles`).
    pub fn from_base(
        plant: &SampledModel,
        ft: &SampledModel,
        loops: &Loops,
        base_poles: Poles,
    ) -> Self {
        let ratio = |kind| {
            gain_interval(plant, ft, loops, kind).map(|[lo, _]| nominal_gain(loops, kind) / lo)
        };
        RetuneRule {
            k_z_over_lower_edge: ratio(GainKind::Vertical),
            k_tilt_over_lower_edge: ratio(GainKind::Tilt),
            base_poles,
        }
    }

    /// The frequency scales of a design with unstable poles `poles` ([α_z, α_tilt]; 1 where
    /// either design lacks the pole).
    pub fn alphas(&self, poles: &Poles) -> [f64; 2] {
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if a > 0.0 && b > 0.0 => a / b,
            _ => 1.0,
        };
        [
            ratio(poles.z, self.base_poles.z),
            ratio(poles.tilt, self.base_poles.tilt),
        ]
    }

    /// The reference structure `loops` retuned on a design's models with unstable poles
    /// `poles` (`None`: no stable K_z, K_tilt pair on the scan).
    pub fn retune(
        &self,
        plant: &SampledModel,
        ft: &SampledModel,
        loops: &Loops,
        poles: &Poles,
    ) -> Option<Retuned> {
        let [alpha_z, alpha_tilt] = self.alphas(poles);
        self.retune_scaled(plant, ft, loops, [alpha_z, alpha_tilt])
            .or_else(|| self.retune_scaled(plant, ft, loops, [1.0, 1.0]))
    }

    /// The gain rule on `loops` with its compensators scaled by [α_z, α_tilt].
    fn retune_scaled(
        &self,
        plant: &SampledModel,
        ft: &SampledModel,
        loops: &Loops,
        [alpha_z, alpha_tilt]: [f64; 2],
    ) -> Option<Retuned> {
        let scaled = Loops {
            g_z: scale_frequency(&loops.g_z, alpha_z),
            g_phi: scale_frequency(&loops.g_phi, alpha_tilt),
            g_theta: scale_frequency(&loops.g_theta, alpha_tilt),
            ..loops.clone()
        };
        let mut l = start_point(plant, ft, &scaled)?;
        let mut intervals = Intervals {
            k_z: None,
            k_tilt: None,
            lateral: None,
        };
        for (kind, ratio) in [
            (GainKind::Vertical, self.k_z_over_lower_edge),
            (GainKind::Tilt, self.k_tilt_over_lower_edge),
            (GainKind::Lateral, None),
        ] {
            let Some([lo, hi]) = gain_interval(plant, ft, &l, kind) else {
                continue;
            };
            let current = nominal_gain(&l, kind);
            let wanted = match ratio {
                Some(r) => r * lo,
                None => current,
            };
            let value = if wanted > lo && wanted < hi {
                wanted
            } else {
                (lo * hi).sqrt()
            };
            match kind {
                GainKind::Vertical => intervals.k_z = Some([lo, hi]),
                GainKind::Tilt => intervals.k_tilt = Some([lo, hi]),
                GainKind::Lateral => intervals.lateral = Some([lo, hi]),
            }
            let next = with_gain(&l, kind, value);
            if stable(plant, ft, &next) {
                l = next;
            }
        }
        let k = MimoController::new(&l, plant.ts);
        Some(Retuned {
            alpha_z,
            alpha_tilt,
            k_z: l.g_z.gain,
            k_tilt: l.g_phi.gain,
            g_x: l.g_x,
            spectral_radius: closed_loop_radius(plant, ft, &k),
            intervals,
        })
    }
}

/// G with its first-order factors taken to s/α: their poles and zeros moved by α, their DC
/// gains kept (n(s)/d(s), highest power first, becomes α·n(s/α) / (α·d(s/α))). Factors of
/// higher order (the tilt notch at the lateral mode) stay as they are.
pub fn scale_frequency(tf: &TransferFunction, alpha: f64) -> TransferFunction {
    let scale = |poly: &[f64], top: usize| -> Vec<f64> {
        let deg = poly.len() - 1;
        poly.iter()
            .enumerate()
            .map(|(i, c)| c * alpha.powi((top + i) as i32 - deg as i32))
            .collect()
    };
    TransferFunction {
        gain: tf.gain,
        factors: tf
            .factors
            .iter()
            .map(|f| {
                let dd = f.den.len().saturating_sub(1);
                if dd != 1 {
                    return f.clone();
                }
                Factor {
                    num: scale(&f.num, dd),
                    den: scale(&f.den, dd),
                }
            })
            .collect(),
    }
}

/// The nominal loops if stable, else the stable (K_z, K_tilt) of the scan nearest the nominal
/// on a log scale.
fn start_point(plant: &SampledModel, ft: &SampledModel, loops: &Loops) -> Option<Loops> {
    if stable(plant, ft, loops) {
        return Some(loops.clone());
    }
    let (kz, kt) = (loops.g_z.gain, loops.g_phi.gain);
    let mut cells: Vec<(f64, f64)> = SCAN_DECADES
        .iter()
        .flat_map(|&a| SCAN_DECADES.iter().map(move |&b| (a, b)))
        .collect();
    cells.sort_by(|x, y| (x.0.abs() + x.1.abs()).total_cmp(&(y.0.abs() + y.1.abs())));
    cells.into_iter().find_map(|(a, b)| {
        let l = with_gain(
            &with_gain(loops, GainKind::Vertical, kz * 10f64.powf(a)),
            GainKind::Tilt,
            kt * 10f64.powf(b),
        );
        stable(plant, ft, &l).then_some(l)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_control::config::tilt_compensator;

    #[test]
    fn frequency_scaling_moves_the_first_order_factors_and_keeps_the_notch() {
        let g = tilt_compensator(5.0);
        let h = scale_frequency(&g, 3.0);
        assert_eq!(h.gain, g.gain);
        let eval = |p: &[f64], s: f64| p.iter().fold(0.0, |acc, c| acc * s + c);
        let mut scaled = 0;
        for (a, b) in g.factors.iter().zip(&h.factors) {
            if a.den.len() != 2 {
                // the second-order notch at the lateral mode stays where it is
                assert_eq!(a, b);
                continue;
            }
            scaled += 1;
            // a first-order factor's value at s0 is the scaled one's at 3·s0 (DC kept)
            for s0 in [0.0, 0.7, 5.0] {
                let ga = eval(&a.num, s0) / eval(&a.den, s0);
                let gb = eval(&b.num, 3.0 * s0) / eval(&b.den, 3.0 * s0);
                assert!((ga - gb).abs() < 1e-12 * ga.abs().max(1.0), "{ga} vs {gb}");
            }
        }
        // the roll-off and the lead
        assert_eq!(scaled, 2);
    }
}
