//! Presentation of the model analysis: the readable summary and the export file.
use super::{Analysis, ModelReport};
use levsim_base::numerics::matrix_rows as nested;
use levsim_control::closed_loop::MimoController;
use levsim_control::decoupling::{M, N};
use levsim_model::system::CoupledSystem;
use serde_json::{json, Value};
use std::fmt::Write;

/// The `--export` document: everything needed to design a controller elsewhere, and the
/// controller's law `k` discretized (u = K y, negative feedback included).
pub fn export(a: &Analysis, sys: &CoupledSystem, k: &MimoController) -> Value {
    json!({
        "k_a": nested(&k.a),
        "k_b": nested(&k.b),
        "k_c": nested(&k.c),
        "k_d": nested(&k.d),
        "ts": a.plant.ts,
        "phi": nested(&a.plant.phi),
        "gamma": nested(&a.plant.gamma),
        "c": nested(&a.plant.c),
        "phi_ft": nested(&a.ft.phi),
        "gamma_ft": nested(&a.ft.gamma),
        "c_ft": nested(&a.ft.c),
        "state_labels": a.plant.labels,
        "state_labels_ft": a.ft.labels,
        "u_bar": sys.setup.u_bar_v,
        "zeta_trim": sys.setup.zeta_trim_v,
        "m": M,
        "n": N,
        "notes": "delta[k+1] = phi delta[k] + gamma (u[k] - u_bar); zeta[k] = c delta[k] + zeta_trim. \
                  States in SI units (m, rad, m/s, rad/s, C, A, V). The *_ft model is the feedthrough \
                  P_ft: the disk frozen, mechanical states removed. k_*: the controller's law (the reference \
                  loops of Fig. 8 by default) as one discrete system x_k[k+1] = k_a x_k + k_b y, out = k_c x_k + k_d y; \
                  k_input says what y is (decoupled: v = M (zeta - zeta_trim - feedthrough); zeta: zeta - zeta_trim - feedthrough), \
                  k_output what out is (decoupled: u = u_bar + N out; dac: u = u_bar + out).",
        "k_input": k.input,
        "k_output": k.output,
    })
}

/// The readable summary of `levsim model`, section by section.
pub fn summary(r: &ModelReport) -> String {
    let mut s = String::new();
    for section in [
        summary_header,
        summary_setup,
        summary_eigenvalues,
        summary_scale_factors,
        summary_feedthrough,
        summary_decoupled,
        summary_reference_loop,
    ] {
        section(&mut s, r);
    }
    s
}

/// The title line and the state count.
fn summary_header(w: &mut String, r: &ModelReport) {
    let _ = writeln!(
        w,
        "levsim model — carrier-level linearization, {} Magnus steps per carrier period",
        r.magnus_steps_per_carrier
    );
    let st = &r.states;
    let _ = writeln!(
        w,
        "states: {} = {} mechanical + {} smoothing + {} electrical + {} anti-alias",
        st.total, st.mechanical, st.smoothing, st.electrical, st.anti_alias
    );
}

/// The trim and the setup computed from the parameters.
fn summary_setup(w: &mut String, r: &ModelReport) {
    let _ = writeln!(w, "\ntrim and setup");
    let _ = writeln!(
        w,
        "  u_bar              {:.4} V on every channel",
        r.u_bar_v
    );
    let _ = writeln!(w, "  C at null          {:.2} pF", r.c_null_pf);
    let _ = writeln!(
        w,
        "  zeta at null       {:?} V",
        r.zeta_trim_v.map(|v| (v * 1e4).round() / 1e4)
    );
    let _ = writeln!(
        w,
        "  electrode ampl.    top {:.1} V, bottom {:.1} V",
        r.electrode_amplitude_v[0], r.electrode_amplitude_v[1]
    );
    let _ = writeln!(
        w,
        "  I_src A,B / C      {:.4}{:+.4}j mA / {:.5}{:+.5}j mA",
        r.i_src_ma[0][0], r.i_src_ma[0][1], r.i_src_ma[2][0], r.i_src_ma[2][1]
    );
    let _ = writeln!(
        w,
        "  phi_u              {:?} rad",
        r.phi_u_rad.map(|v| (v * 1e4).round() / 1e4)
    );
    let _ = writeln!(
        w,
        "  phi_s              {:?} rad",
        r.phi_s_rad.map(|v| (v * 1e4).round() / 1e4)
    );
    let _ = writeln!(
        w,
        "  demod gains G      {:?}",
        r.demod_gains.map(|v| (v * 1e4).round() / 1e4)
    );
}

/// The slowest eigenvalues, the unstable and the lightly damped ones.
fn summary_eigenvalues(w: &mut String, r: &ModelReport) {
    let _ = writeln!(
        w,
        "\neigenvalues (continuous-time equivalents of Φ, slowest 11; {} in all)",
        r.eigen_labels.len()
    );
    for e in r.eigen_labels.iter().take(11) {
        let _ = writeln!(
            w,
            "  {:>12.4} {:+12.4}j rad/s   {:>8.4} Hz  ζ={:>7.4}  {} ({})",
            e.re,
            e.im,
            e.freq_hz(),
            e.damping(),
            e.label,
            e.block
        );
    }
    let _ = writeln!(
        w,
        "  unstable: {:?} rad/s ({})",
        r.unstable_rad_s
            .iter()
            .map(|v| (v * 1e4).round() / 1e4)
            .collect::<Vec<_>>(),
        r.unstable_labels.join(", ")
    );
    for l in &r.lightly_damped {
        let _ = writeln!(
            w,
            "  lightly damped: {:.4} Hz, damping {:.4} ({})",
            l.freq_hz, l.damping, l.label
        );
    }
}

/// The scale factors of the kinematic and decoupled plant.
fn summary_scale_factors(w: &mut String, r: &ModelReport) {
    let sf = &r.scale_factors;
    let _ = writeln!(w, "\nscale factors (kinematic / decoupled plant at 1 Hz)");
    let _ = writeln!(
        w,
        "  z {:.3} µm/V   theta {:.4} mrad/V   phi {:.4} mrad/V   x {:.3} mm/V   y {:.3} mm/V",
        sf.z_um_per_v, sf.theta_mrad_per_v, sf.phi_mrad_per_v, sf.x_mm_per_v, sf.y_mm_per_v
    );
}

/// The feedthrough P_ft.
fn summary_feedthrough(w: &mut String, r: &ModelReport) {
    let _ = writeln!(w, "\nfeedthrough P_ft (disk frozen)");
    let _ = writeln!(w, "  DC zeta_k/u_k      {:.4}", r.feedthrough_dc[0][0]);
    let fr: Vec<String> = r
        .feedthrough_db_vs_hz
        .iter()
        .map(|(f, db)| format!("{f} Hz {db:.1} dB"))
        .collect();
    let _ = writeln!(w, "  |zeta1/u1|         {}", fr.join(", "));
    let _ = writeln!(
        w,
        "  first taps z1/u1   {:?}",
        r.first_taps_zeta1_u1
            .iter()
            .map(|v| format!("{v:.3e}"))
            .collect::<Vec<_>>()
    );
}

/// The decoupled plant at 1 Hz and its pattern.
fn summary_decoupled(w: &mut String, r: &ModelReport) {
    let _ = writeln!(w, "\ndecoupled plant |M P N − M P_ft N| at 1 Hz (rows vz vphi vtheta vx vy; cols uz uphi utheta)");
    for row in &r.decoupled_plant_1hz_abs {
        let _ = writeln!(
            w,
            "  {}",
            row.iter()
                .map(|v| format!("{v:>10.3e}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let _ = writeln!(
        w,
        "  largest off-pattern entry: {:.2e} of its row",
        r.decoupled_offpattern_max_rel
    );
    let _ = writeln!(
        w,
        "  vphi/uphi low-frequency slope: {:.3} (double zero → 2)",
        r.tilt_low_freq_slope
    );
}

/// The reference controller: the closed-loop spectral radius and the gain intervals.
fn summary_reference_loop(w: &mut String, r: &ModelReport) {
    let _ = writeln!(w, "\nreference controller (Tustin, 5 kHz)");
    let _ = writeln!(
        w,
        "  closed-loop spectral radius {:.7} ({})",
        r.closed_loop_spectral_radius,
        if r.closed_loop_spectral_radius < 1.0 {
            "stable"
        } else {
            "UNSTABLE"
        }
    );
    let gi = &r.gain_intervals;
    for (name, v) in [
        ("K_z", gi.k_z),
        ("K_tilt", gi.k_tilt),
        ("lateral G_x=-G_y", gi.lateral),
    ] {
        match v {
            Some([lo, hi]) => {
                let _ = writeln!(w, "  {name:<18} stable for {lo:.4} … {hi:.4}");
            }
            None => {
                let _ = writeln!(w, "  {name:<18} not computed or nominal unstable");
            }
        }
    }
}
