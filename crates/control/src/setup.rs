//! What a controller takes from the plant model: the trim (ū, ζ_trim) and the feedthrough
//! canceller's taps, the Markov parameters of the frozen-disk model P_ft (eq. (14)). Shared
//! by `levsim-controller`, the in-process loop and the time-domain robustness study.
use crate::controller::PlantTrim;
use crate::feedthrough::FirTaps;
use levsim_model::linearize::{carrier_sampled, markov_parameters};
use levsim_model::system::CoupledSystem;

/// The trim of `sys` and `n_taps` model feedthrough taps.
pub fn controller_setup(sys: &CoupledSystem, n_taps: usize) -> (PlantTrim, FirTaps) {
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let ft = carrier_sampled(sys, steps, true);
    let taps = FirTaps::from_matrices(
        sys.ts,
        &markov_parameters(&ft, n_taps),
        "model P_ft (Markov parameters)",
    );
    (
        PlantTrim {
            u_bar_v: sys.setup.u_bar_v,
            zeta_trim_v: sys.setup.zeta_trim_v,
            ts: sys.ts,
        },
        taps,
    )
}
