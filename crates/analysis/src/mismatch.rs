//! What transduction mismatch does to the decoupled plant (docs/faults.md).
use levsim_engine::realism::{mismatched_system, Mismatch};
use levsim_model::system::CoupledSystem;

/// The cross-coupling created by mismatch in the decoupled plant P̃ = M P N − M P_ft N at
/// `freq_hz`: the largest off-pattern |P̃| entry relative to its row maximum, for the
/// nominal plant and for the plant with `m` (DAC gain errors scale Γ's columns, the
/// demodulator gain and phase errors enter the sampled model through the mismatched
/// system). The feedthrough model is the nominal one, as the controller cancels it.
pub fn mismatch_coupling(sys: &CoupledSystem, m: &Mismatch, freq_hz: f64) -> (f64, f64) {
    use super::{decoupled_plant, off_pattern_ratio};
    use levsim_model::linearize::carrier_sampled;
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let w = 2.0 * std::f64::consts::PI * freq_hz;
    let ft = carrier_sampled(sys, steps, true);
    let nominal = carrier_sampled(sys, steps, false);
    let mut mis = carrier_sampled(&mismatched_system(sys, m), steps, false);
    for j in 0..4 {
        let g = 1.0 + m.u_gain[j];
        mis.gamma.column_mut(j).scale_mut(g);
    }
    (
        off_pattern_ratio(&decoupled_plant(&nominal, &ft, w)),
        off_pattern_ratio(&decoupled_plant(&mis, &ft, w)),
    )
}

#[cfg(test)]
mod coupling_tests {
    use super::*;
    use levsim_engine::realism::Realism;
    use levsim_model::params::Params;

    #[test]
    fn mismatch_mixes_the_decoupled_plant() {
        let mut p = Params::default();
        p.numerics.magnus_steps_per_carrier = 64;
        let sys = CoupledSystem::new(&p).unwrap();
        let m = Realism::realistic(1).mismatch;
        let (nominal, mismatched) = mismatch_coupling(&sys, &m, 1.0);
        println!("off-pattern |P̃| at 1 Hz: nominal {nominal:.2e}, with 1 % / 10 mrad mismatch {mismatched:.2e}");
        assert!(
            mismatched > 10.0 * nominal.max(1e-6),
            "{nominal} {mismatched}"
        );
        assert!(mismatched < 0.5);
        // and the mismatched system's offsets differ from the nominal ones
        let ms = mismatched_system(&sys, &m);
        assert!(ms.setup.zeta_trim_v != sys.setup.zeta_trim_v);
        assert_eq!(
            sys.setup.offsets_for(&sys.setup.phi_s, &sys.setup.gains),
            sys.setup.zeta_trim_v
        );
    }
}
