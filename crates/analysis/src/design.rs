//! The sanity of a design (docs/design-space.md, "Design checks"): whether the disk can be
//! lifted and held, how fast it falls off its operating point, how much the actuators can do
//! about it, and where the model's own assumptions stop holding.
use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

use super::margins::{self, Grid};
use super::{Analysis, ScaleFactors};
use levsim_control::closed_loop::{closed_loop_parts, closed_loop_radius, MimoController};
use levsim_model::layout::Layout;
use levsim_model::setup::charges;
use levsim_model::system::CoupledSystem;

/// Standard atmospheric pressure p_a (Pa): the gas in the gaps.
pub const AMBIENT_PRESSURE_PA: f64 = 101_325.0;
/// The gas viscosity μ (Pa·s) when the plant file has no layout (air, as the dampings assume).
pub const DEFAULT_VISCOSITY_PA_S: f64 = 1.8e-5;
/// Squeeze number above which the incompressible damping formula no longer holds.
pub const SQUEEZE_LIMIT: f64 = 1.0;
/// Fraction of the Nyquist rate π/ts above which an unstable pole is flagged.
pub const NYQUIST_FRACTION: f64 = 0.1;

/// The control authority: accelerations per volt at trim, inertia-normalized.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Authority {
    /// d⟨ΔF_j⟩/du_k at trim (N/V): pair j's mean force per volt of DAC channel k.
    pub force_per_volt_n: [[f64; 4]; 4],
    /// Singular values of B = diag(1/m, R/J, R/J)·L·F (m/s² per V): the accelerations of z
    /// and of the disk edge under θ and φ per volt of the four channels, largest first.
    pub singular_values_m_s2_per_v: Vec<f64>,
    /// The smallest of them: the authority of the weakest direction.
    pub sigma_min_m_s2_per_v: f64,
}

/// Everything `levsim model` checks about a design.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DesignChecks {
    pub u_bar_v: f64,
    pub dac_range_v: f64,
    /// DAC range over ū: above 1 the trim is reachable.
    pub dac_headroom: f64,
    /// Largest electrode carrier amplitude at trim (V) and the limit it is held to.
    pub electrode_peak_v: f64,
    pub voltage_limit_v: f64,
    /// RMS voltage on the four top electrodes alone that lifts the disk, √(m g h/(2 C0)) (V).
    pub lift_off_rms_v: f64,
    /// The heaviest disk the DAC's full range holds at this bias (kg).
    pub liftable_mass_kg: f64,
    pub unstable_rad_s: Vec<f64>,
    /// The fastest unstable pole over the Nyquist rate π/ts.
    pub fastest_unstable_over_nyquist: f64,
    pub scale_factors: ScaleFactors,
    /// ζ_k/u_k of the feedthrough at DC.
    pub feedthrough_dc: f64,
    pub authority: Authority,
    /// The largest pulse on u_z the loop recovers from (`None`: the loop is unstable).
    pub pulse: Option<PulseLimit>,
    /// Gain crossover of the vertical loop (Hz), if the loop has one.
    pub crossover_hz: Option<f64>,
    /// Squeeze number σ = 12 μ ω R²/(p_a h²) at that crossover (at the fastest unstable pole
    /// without one).
    pub squeeze_number: f64,
    /// With a layout: the primary electrodes' spread about their centroid along the bisector,
    /// (∫x'² dA/A − r_c²)/r_c², which the point-electrode model of eq. (1) leaves out.
    pub tilt_spread: Option<f64>,
    /// The closed loop's spectral radius with the controller (below 1: stable).
    pub spectral_radius: f64,
    /// Loop-at-a-time disk margins of the controller (input side) and the multi-loop one
    /// (0: the loop is unstable).
    pub disk_margins: Vec<f64>,
    pub multi_loop_disk_margin: f64,
    pub warnings: Vec<String>,
}

/// The frequency grid of the design checks' margins: coarser than `levsim margins`'s.
pub fn check_grid() -> Grid {
    Grid {
        f_min_hz: 1e-3,
        points: 160,
    }
}

/// The design checks of `sys` with the controller `k` (its loop gives the crossover and the
/// pulse response, for pulses `pulse_width_s` wide).
pub fn checks(
    sys: &CoupledSystem,
    a: &Analysis,
    k: &MimoController,
    pulse_width_s: f64,
) -> DesignChecks {
    let r = &a.report;
    let p = &sys.params;
    let authority = authority(sys);
    let common: f64 = authority.force_per_volt_n.iter().flatten().sum();
    let dac = p.realism.dac.range_v;
    let rho = closed_loop_radius(&a.plant, &a.ft, k);
    let margins = (rho < 1.0).then(|| margins::margins(&a.plant, &a.ft, k, 0.0, check_grid()));
    let crossover_hz = margins
        .as_ref()
        .and_then(|m| m.input.channels.first())
        .and_then(|c| c.phase_margin_hz);

    let fastest = r.unstable_rad_s.iter().copied().fold(0.0, f64::max);
    // without a crossover, the fastest unstable pole is the loop's time scale
    let omega = crossover_hz.map_or(fastest, |f| 2.0 * std::f64::consts::PI * f);
    let viscosity = p
        .layout
        .as_ref()
        .map_or(DEFAULT_VISCOSITY_PA_S, |l| l.gas_viscosity_pa_s);
    let (radius, gap) = (p.disk.radius_m, p.electrodes.gap_m);
    let mut c = DesignChecks {
        u_bar_v: r.u_bar_v,
        dac_range_v: dac,
        dac_headroom: dac / r.u_bar_v,
        electrode_peak_v: r.electrode_amplitude_v.iter().copied().fold(0.0, f64::max),
        voltage_limit_v: p.electrodes.voltage_limit_v,
        lift_off_rms_v: (sys.mech.weight_n() * gap / (2.0 * p.electrodes.c_null_f)).sqrt(),
        liftable_mass_kg: common * dac / sys.mech.gravity_m_s2,
        unstable_rad_s: r.unstable_rad_s.clone(),
        fastest_unstable_over_nyquist: fastest * sys.ts / std::f64::consts::PI,
        scale_factors: r.scale_factors.clone(),
        feedthrough_dc: r.feedthrough_dc[0][0],
        authority,
        pulse: (rho < 1.0)
            .then(|| pulse_limit(sys, a, k, pulse_width_s))
            .flatten(),
        crossover_hz,
        squeeze_number: 12.0 * viscosity * omega * radius * radius
            / (AMBIENT_PRESSURE_PA * gap * gap),
        tilt_spread: p.layout.as_ref().map(|l: &Layout| l.tilt_spread(radius)),
        spectral_radius: rho,
        disk_margins: margins.as_ref().map_or(vec![0.0; 3], |m| {
            m.input.channels.iter().map(|c| c.disk_margin).collect()
        }),
        multi_loop_disk_margin: margins.map_or(0.0, |m| m.input.multi_loop.disk_margin),
        warnings: Vec::new(),
    };
    c.warnings = warnings(&c);
    c
}

/// Pair forces per volt at trim and the inertia-normalized authority.
pub fn authority(sys: &CoupledSystem) -> Authority {
    let su = &sys.setup;
    let s0 = sys.geo.group_elastances(&[0.0; 5]);
    let zero = Complex::new(0.0, 0.0);
    let mut f = [[0.0; 4]; 4];
    for g in 0..2 {
        let trim = charges(&su.x_trim[g]);
        for side in 0..2 {
            let k = 2 * g + side;
            let mut v = [zero, zero];
            v[side] = Complex::from_polar(1.0, su.phi_u[k]);
            let unit = charges(&sys.circuit.phasor_response(&s0[g], v, zero));
            for pair in 0..2 {
                // ⟨F⟩ = |Q̂|²/(4εA): d⟨ΔF⟩ = Re(Q̂_t* dQ̂_t − Q̂_b* dQ̂_b)/(2εA)
                let (t, b) = (2 * pair, 2 * pair + 1);
                let d = trim[t].conj() * unit[t] - trim[b].conj() * unit[b];
                f[2 * g + pair][k] = d.re / (2.0 * sys.geo.eps_a);
            }
        }
    }
    let (m, j, r, r0) = (
        sys.mech.mass_kg,
        sys.mech.j_xy_kg_m2,
        sys.params.disk.radius_m,
        sys.mech.r0_m,
    );
    // generalized forces at q = 0 (virtual work on eq. 1), edge accelerations R·θ̈, R·φ̈
    #[rustfmt::skip]
    let lever = DMatrix::from_row_slice(3, 4, &[
        1.0 / m, 1.0 / m, 1.0 / m, 1.0 / m,
        0.0, -r0 * r / j, 0.0, r0 * r / j,
        r0 * r / j, 0.0, -r0 * r / j, 0.0,
    ]);
    let fm = DMatrix::from_fn(4, 4, |i, k| f[i][k]);
    let mut sv: Vec<f64> = (lever * fm).singular_values().iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    Authority {
        force_per_volt_n: f,
        sigma_min_m_s2_per_v: sv.last().copied().unwrap_or(0.0),
        singular_values_m_s2_per_v: sv,
    }
}

/// The largest vertical pulse the loop recovers from before touchdown.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PulseLimit {
    /// Width of the pulse on u_z (s), the controller file's.
    pub width_s: f64,
    /// Peak |z| (m) and the largest DAC deviation |u_k − ū| (V) per volt of pulse height, of
    /// the linear closed loop (sampled plant, canceller and law).
    pub peak_z_m_per_v: f64,
    pub peak_du_v_per_v: f64,
    /// The largest pulse height (V): the travel to the contact clearance over the peak z per
    /// volt, or the DAC's room beside ū over the peak deviation, whichever is smaller.
    pub recoverable_v: f64,
    /// Which limit binds: "touchdown" or "dac".
    pub limited_by: String,
}

/// Duration the pulse response is followed after the pulse (s).
const PULSE_FOLLOW_S: f64 = 1.5;

/// The linear closed loop's response to a unit pulse of `width_s` on u_z (the loop must be
/// stable; `None` without a z state).
pub fn pulse_limit(
    sys: &CoupledSystem,
    a: &Analysis,
    k: &MimoController,
    width_s: f64,
) -> Option<PulseLimit> {
    let parts = closed_loop_parts(&a.plant, &a.ft, k);
    let z = a.plant.labels.iter().position(|l| l == "z")?;
    let n_z = nalgebra::DVector::from_element(4, 1.0);
    let g_z = &parts.g * &n_z;
    let steps_on = (width_s / sys.ts).round() as usize;
    let steps = steps_on + (PULSE_FOLLOW_S / sys.ts) as usize;
    let mut x = nalgebra::DVector::zeros(parts.a.nrows());
    let (mut peak_z, mut peak_du) = (0.0f64, 0.0f64);
    for step in 0..steps {
        let d = if step < steps_on { 1.0 } else { 0.0 };
        let du = &parts.h_u * &x + &n_z * d;
        peak_du = peak_du.max(du.amax());
        x = &parts.a * &x + &g_z * d;
        peak_z = peak_z.max(x[z].abs());
    }
    let p = &sys.params;
    let travel = p.electrodes.gap_m - p.contact.clearance_m;
    let room = p.realism.dac.range_v - sys.setup.u_bar_v.abs();
    let (by_z, by_dac) = (travel / peak_z, room.max(0.0) / peak_du);
    Some(PulseLimit {
        width_s,
        peak_z_m_per_v: peak_z,
        peak_du_v_per_v: peak_du,
        recoverable_v: by_z.min(by_dac),
        limited_by: if by_z <= by_dac { "touchdown" } else { "dac" }.to_string(),
    })
}

/// One line per check that fails or per assumption that stops holding.
fn warnings(c: &DesignChecks) -> Vec<String> {
    let mut w = Vec::new();
    if c.dac_headroom <= 1.0 {
        w.push(format!(
            "the trim ū = {:.3} V is beyond the DAC range ±{} V: the disk cannot be held",
            c.u_bar_v, c.dac_range_v
        ));
    }
    if c.electrode_peak_v > c.voltage_limit_v {
        w.push(format!(
            "the electrodes reach {:.0} V at trim, above the {:.0} V limit",
            c.electrode_peak_v, c.voltage_limit_v
        ));
    }
    if c.fastest_unstable_over_nyquist > NYQUIST_FRACTION {
        w.push(format!(
            "the fastest unstable pole is {:.2} of the Nyquist rate π/ts: sample faster",
            c.fastest_unstable_over_nyquist
        ));
    }
    if c.squeeze_number > SQUEEZE_LIMIT {
        w.push(format!(
            "squeeze number {:.2} at the crossover: the film is compressible there and the \
             incompressible dampings overstate c",
            c.squeeze_number
        ));
    }
    if c.tilt_spread.is_some_and(|s| s > 0.25) {
        w.push(format!(
            "the electrodes' spread about their centroids is {:.2} of r_c²: the point-electrode \
             model of eq. (1) leaves out that much of their tilt second moment",
            c.tilt_spread.unwrap_or(0.0)
        ));
    }
    w
}
