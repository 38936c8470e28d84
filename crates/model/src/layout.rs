//! `[layout]`: the electrodes as shapes, the source of the electrode constants
//! (docs/design-space.md).
//!
//! A plant file gives either the lumped electrode constants of `[electrodes]` (C0, r0, Ap,
//! the lateral width and overlap, the two dampings) or a layout, from which they follow:
//! - Ap and the centroid radius from the primary sector (all four alike, their bisectors at
//!   180°, 270°, 0° and 90° for E1…E4, as eq. 1 places them);
//! - C0 = κ_C·ε0·Ap/h (eq. 2 at null, κ_C the fringe/permittivity factor);
//! - r0 = κ_r·r_c (κ_r the lever-arm factor, see [`Layout::paper`]);
//! - the lateral width and overlap from the lateral sector at the disk edge;
//! - c_z = κ_z·3πμR⁴/h³ and c_θ = κ_θ·πμR⁶/(4h³), the incompressible squeeze film under the
//!   whole disk, both faces.
//!
//! Radii are in units of the disk radius, so a sweep over `disk.radius_m` scales the pattern
//! with the disk.
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use super::params::{Electrodes, ParamError, Params};
use super::ranges::{invalid, positive};
use super::sector::Sector;

/// Vacuum permittivity ε0 (F/m).
pub const EPS0_F_M: f64 = 8.8541878128e-12;

/// The four primary electrodes' shape (one sector, repeated at 90° steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrimarySector {
    /// Inner radius, in units of the disk radius.
    pub inner_radius_r: f64,
    /// Outer radius, in units of the disk radius.
    pub outer_radius_r: f64,
    /// Angular span of each electrode (deg), at most 90.
    pub span_deg: f64,
}

/// The lateral electrodes' overlap with the disk edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateralSector {
    /// Radial overlap with the disk at null, in units of the disk radius.
    pub overlap_r: f64,
    /// Angular span of each lateral electrode (deg).
    pub span_deg: f64,
}

/// The electrode layout and the named factors that turn shapes into the model's constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    pub primary: PrimarySector,
    pub lateral: LateralSector,
    /// κ_C: C0 = κ_C·ε0·Ap/h (fringe fields and any dielectric).
    pub fringe_factor: f64,
    /// κ_r: the model's lever arm r0 = κ_r × the primary centroid radius.
    pub lever_arm_factor: f64,
    /// κ_z: c_z = κ_z·3πμR⁴/h³.
    pub damping_z_factor: f64,
    /// κ_θ: c_θ = κ_θ·πμR⁶/(4h³).
    pub damping_tilt_factor: f64,
    /// Viscosity μ of the gas in the gaps (Pa·s).
    pub gas_viscosity_pa_s: f64,
}

/// The paper's figures the default layout is calibrated to.
mod paper {
    pub const AREA_M2: f64 = 10.3e-4;
    pub const C0_F: f64 = 77e-12;
    pub const R0_M: f64 = 16.5e-6 / 1.03e-3;
    pub const LATERAL_WIDTH_M: f64 = 15e-3;
    pub const LATERAL_OVERLAP_M: f64 = 1.5e-3;
    pub const C_Z: f64 = 353.36;
    pub const C_TILT: f64 = 0.042844;
    pub const VISCOSITY: f64 = 1.8e-5;
    pub const OUTER_R: f64 = 0.92;
    pub const SPAN_DEG: f64 = 85.0;
}

/// Squeeze-film damping of a rigid disk of radius R at gap h, incompressible, both faces:
/// [3πμR⁴/h³ (N·s/m), πμR⁶/(4h³) (N·m·s)].
pub fn squeeze_film_dampings(viscosity_pa_s: f64, radius_m: f64, gap_m: f64) -> [f64; 2] {
    let h3 = gap_m.powi(3);
    [
        3.0 * PI * viscosity_pa_s * radius_m.powi(4) / h3,
        PI * viscosity_pa_s * radius_m.powi(6) / (4.0 * h3),
    ]
}

impl Layout {
    /// The paper's disk: pie electrodes of Ap = 10.3 cm² spanning 85° out to 0.92 R (the paper
    /// gives the area and the pie shape; the span and outer radius are levsim's), the
    /// lateral electrodes of 15 mm chord and 1.5 mm overlap, and the factors that reproduce
    /// the lumped defaults exactly: κ_C = 1.1314 (C0 = 77 pF), κ_z = 1.774 and κ_θ = 1.536
    /// (the calibrated dampings), κ_r = 0.685: the paper's scale factors put the lever arm
    /// at r0 = 16.5 µm/V ÷ 1.03 mrad/V = 16.02 mm, while the centroid of a 10.3 cm² electrode
    /// inside a quadrant lies at least 21.4 mm out (23.4 mm for this pie).
    pub fn paper(disk_radius_m: f64, gap_m: f64) -> Self {
        let r = disk_radius_m;
        let beta = paper::SPAN_DEG.to_radians() / 2.0;
        let outer = paper::OUTER_R * r;
        let inner = (outer * outer - paper::AREA_M2 / beta).sqrt();
        let primary = PrimarySector {
            inner_radius_r: inner / r,
            outer_radius_r: paper::OUTER_R,
            span_deg: paper::SPAN_DEG,
        };
        // chord 2R sin β_l = w_l; overlap area β_l (R² − r_in²) = w_l a_l
        let beta_l = (paper::LATERAL_WIDTH_M / (2.0 * r)).asin();
        let r_in = (r * r - paper::LATERAL_WIDTH_M * paper::LATERAL_OVERLAP_M / beta_l).sqrt();
        let lateral = LateralSector {
            overlap_r: 1.0 - r_in / r,
            span_deg: (2.0 * beta_l).to_degrees(),
        };
        let mut layout = Layout {
            primary,
            lateral,
            fringe_factor: 1.0,
            lever_arm_factor: 1.0,
            damping_z_factor: 1.0,
            damping_tilt_factor: 1.0,
            gas_viscosity_pa_s: paper::VISCOSITY,
        };
        let raw = layout.derive(r, gap_m);
        layout.fringe_factor = paper::C0_F / raw.c_null_f;
        layout.lever_arm_factor = paper::R0_M / raw.r0_m;
        layout.damping_z_factor = paper::C_Z / raw.damping_z_n_s_m;
        layout.damping_tilt_factor = paper::C_TILT / raw.damping_tilt_n_m_s;
        layout
    }

    /// The primary electrode E1…E4 (index 0…3) as a sector of a disk of radius R (m).
    pub fn primary_sector(&self, k: usize, disk_radius_m: f64) -> Sector {
        let p = &self.primary;
        Sector {
            inner_m: p.inner_radius_r * disk_radius_m,
            outer_m: p.outer_radius_r * disk_radius_m,
            half_span_rad: p.span_deg.to_radians() / 2.0,
            direction_rad: PI + k as f64 * PI / 2.0,
        }
    }

    /// The lateral electrodes' overlap with the disk E5, E6, E15, E16 (index 0…3: +x, +y,
    /// −x, −y) as sectors.
    pub fn lateral_sector(&self, k: usize, disk_radius_m: f64) -> Sector {
        let l = &self.lateral;
        Sector {
            inner_m: (1.0 - l.overlap_r) * disk_radius_m,
            outer_m: disk_radius_m,
            half_span_rad: l.span_deg.to_radians() / 2.0,
            direction_rad: k as f64 * PI / 2.0,
        }
    }

    /// The electrode constants of `[electrodes]` this layout gives for a disk of radius R at
    /// null gap h (the gap is kept; every other derived field is set).
    pub fn derive(&self, disk_radius_m: f64, gap_m: f64) -> Electrodes {
        let primary = self.primary_sector(0, disk_radius_m);
        let lateral = self.lateral_sector(0, disk_radius_m);
        let area = primary.area_m2();
        // moving the disk by x changes the overlap by the chord per unit x
        let width = 2.0 * disk_radius_m * lateral.half_span_rad.sin();
        let [cz, ct] = squeeze_film_dampings(self.gas_viscosity_pa_s, disk_radius_m, gap_m);
        Electrodes {
            gap_m,
            // eq. (2) at null
            c_null_f: self.fringe_factor * EPS0_F_M * area / gap_m,
            r0_m: self.lever_arm_factor * primary.centroid_radius_m(),
            primary_area_m2: area,
            lateral_width_m: width,
            lateral_overlap_m: lateral.area_m2() / width,
            damping_z_n_s_m: self.damping_z_factor * cz,
            damping_tilt_n_m_s: self.damping_tilt_factor * ct,
            ..Electrodes::default()
        }
    }

    /// The primary electrode's second moment about its own centroid along its bisector,
    /// relative to A·r_c²: what the point-electrode model of eq. (1) leaves out of the tilt
    /// (docs/design-space.md, "What the lumped model keeps").
    pub fn tilt_spread(&self, disk_radius_m: f64) -> f64 {
        let s = self.primary_sector(0, disk_radius_m);
        let (a, rc) = (s.area_m2(), s.centroid_radius_m());
        (s.own_second_moments_m4()[0] / a - rc * rc) / (rc * rc)
    }

    /// Reject shapes that do not fit the disk and factors out of range, naming the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let p = &self.primary;
        positive("layout.primary.outer_radius_r", p.outer_radius_r, 1.0)?;
        if !(p.inner_radius_r.is_finite()
            && p.inner_radius_r >= 0.0
            && p.inner_radius_r < p.outer_radius_r)
        {
            return Err(invalid(
                "layout.primary.inner_radius_r",
                p.inner_radius_r,
                "must lie in [0, layout.primary.outer_radius_r)",
            ));
        }
        positive("layout.primary.span_deg", p.span_deg, 90.0)?;
        positive("layout.lateral.overlap_r", self.lateral.overlap_r, 0.5)?;
        positive("layout.lateral.span_deg", self.lateral.span_deg, 90.0)?;
        for (field, v) in [
            ("layout.fringe_factor", self.fringe_factor),
            ("layout.lever_arm_factor", self.lever_arm_factor),
            ("layout.damping_z_factor", self.damping_z_factor),
            ("layout.damping_tilt_factor", self.damping_tilt_factor),
        ] {
            positive(field, v, 1e4)?;
        }
        positive("layout.gas_viscosity_pa_s", self.gas_viscosity_pa_s, 1.0)
    }
}

/// The `[electrodes]` fields a layout sets.
pub const DERIVED_KEYS: [&str; 7] = [
    "electrodes.c_null_f",
    "electrodes.r0_m",
    "electrodes.primary_area_m2",
    "electrodes.lateral_width_m",
    "electrodes.lateral_overlap_m",
    "electrodes.damping_z_n_s_m",
    "electrodes.damping_tilt_n_m_s",
];

fn derived_values(e: &Electrodes) -> [f64; 7] {
    [
        e.c_null_f,
        e.r0_m,
        e.primary_area_m2,
        e.lateral_width_m,
        e.lateral_overlap_m,
        e.damping_z_n_s_m,
        e.damping_tilt_n_m_s,
    ]
}

impl Params {
    /// Set the electrode constants from `[layout]`, if there is one.
    pub fn apply_layout(&mut self) -> Result<(), ParamError> {
        if let Some(layout) = &self.layout {
            layout.validate()?;
            let gap = self.electrodes.gap_m;
            let derived = layout.derive(self.disk.radius_m, gap);
            self.electrodes = Electrodes {
                voltage_limit_v: self.electrodes.voltage_limit_v,
                ..derived
            };
        }
        Ok(())
    }

    /// With a layout, a derived `[electrodes]` field given in the file must be the default or
    /// what the layout gives (as in a file levsim wrote): anything else is a contradiction.
    pub(crate) fn check_layout_conflicts(&self) -> Result<(), ParamError> {
        let Some(layout) = &self.layout else {
            return Ok(());
        };
        layout.validate()?;
        let derived = derived_values(&layout.derive(self.disk.radius_m, self.electrodes.gap_m));
        let default = derived_values(&Electrodes::default());
        let given = derived_values(&self.electrodes);
        for (i, key) in DERIVED_KEYS.iter().enumerate() {
            let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
            if !same(given[i], default[i]) && !same(given[i], derived[i]) {
                return Err(invalid(
                    key,
                    given[i],
                    "follows from [layout] in this file; remove it or the layout",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_layout_gives_the_lumped_defaults() {
        let d = Electrodes::default();
        let layout = Layout::paper(41e-3, d.gap_m);
        let e = layout.derive(41e-3, d.gap_m);
        for (a, b) in derived_values(&e).iter().zip(derived_values(&d)) {
            assert!((a / b - 1.0).abs() < 1e-12, "{a} vs {b}");
        }
        assert!((layout.fringe_factor - 1.1314).abs() < 1e-4);
        assert!((layout.damping_z_factor - 1.774).abs() < 1e-3);
        assert!((layout.damping_tilt_factor - 1.536).abs() < 1e-3);
        let rc = layout.primary_sector(0, 41e-3).centroid_radius_m();
        assert!((rc - 23.38e-3).abs() < 0.05e-3, "{rc}");
        layout.validate().unwrap();
    }

    #[test]
    fn electrodes_sit_where_eq_1_puts_them() {
        let layout = Layout::paper(41e-3, 134e-6);
        let rc = layout.primary_sector(0, 41e-3).centroid_radius_m();
        let want = [(-rc, 0.0), (0.0, -rc), (rc, 0.0), (0.0, rc)];
        for (k, w) in want.iter().enumerate() {
            let [x, y] = layout.primary_sector(k, 41e-3).centroid_m();
            assert!(
                (x - w.0).abs() < 1e-15 && (y - w.1).abs() < 1e-15,
                "E{}",
                k + 1
            );
        }
    }
}
