//! The `[contact]` section of the plant parameters: the landing stops the carrier and
//! averaged engines stop the disk at (`engine::contact` resolves the contact).
use serde::{Deserialize, Serialize};

/// The `[contact]` section of the plant parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    /// Model contact at all (off: the disk may pass through the plates; not recommended).
    pub enabled: bool,
    /// Closest approach of the disk to a plate (landing stops, m).
    pub clearance_m: f64,
    /// Coefficient of restitution of the normal impact (0 = plastic, 1 = elastic).
    pub restitution: f64,
    /// Coulomb friction coefficient on lateral motion in contact.
    pub friction: f64,
}

/// Default landing-stop clearance (m): rest at z = −70 µm, about half the gap. The drive can
/// lift the disk off stops this far from the plate; from closer than ≈ 40 µm it cannot
/// (the bias charges' pull wins over ±10 V, docs/faults.md), so a smaller default would make
/// `--initial rest` a dead end.
pub const DEFAULT_CLEARANCE_M: f64 = 64e-6;

impl Default for Contact {
    fn default() -> Self {
        Self {
            enabled: true,
            clearance_m: DEFAULT_CLEARANCE_M,
            restitution: 0.3,
            friction: 0.3,
        }
    }
}

impl Contact {
    pub fn validate(&self, gap_m: f64) -> Result<(), (&'static str, f64, &'static str)> {
        if !(self.clearance_m.is_finite() && self.clearance_m > 0.0 && self.clearance_m < gap_m) {
            return Err((
                "contact.clearance_m",
                self.clearance_m,
                "must lie strictly between 0 and the gap",
            ));
        }
        if !(0.0..=1.0).contains(&self.restitution) {
            return Err((
                "contact.restitution",
                self.restitution,
                "must lie in [0, 1]",
            ));
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(("contact.friction", self.friction, "must be ≥ 0"));
        }
        Ok(())
    }
}
