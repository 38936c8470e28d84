//! The PRBS and the stepped sine drive the same closed-loop estimator as the multisine
//! (docs/identification.md): an in-process lockstep loop on the sampled engine, no noise,
//! the estimate against the model at every excited line.
use levsim::analysis::frf::{estimate, FrfLayout, IdTick};
use levsim::analysis::plant_id::InputBasis;
use levsim::analysis::plant_id_compare::model_plant;
use levsim::control::config::ControllerConfig;
use levsim::control::excitation::{Excitation, Signal};
use levsim::engine::{build, EngineKind, Initial};
use levsim::model::linearize::carrier_sampled;
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::sim::in_process::default_controller;

/// The lines up to 1 kHz excited to at least 1 % of the largest, and the largest
/// ‖P̂ − P‖/‖P‖ there, of a closed-loop run with `ex`. (Near its spectral nulls, here
/// 2.5 kHz for a 4-sample chip, a PRBS line is barely excited and the error grows: 5.7 % at
/// 2.48 kHz, where the excitation is 1.02 % of the largest.)
fn worst_line_error(ex: Excitation) -> (usize, f64) {
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let cfg = ControllerConfig {
        disturbance: levsim::control::config::Disturbance::none(),
        excitation: ex,
        ..ControllerConfig::default()
    };
    cfg.validate().unwrap();
    cfg.check_sampling(sys.ts).unwrap();
    let plan = levsim::control::excitation::ExcitationPlan::new(&cfg.excitation, sys.ts);
    let mut engine = build(EngineKind::Sampled, &sys, &Initial::default());
    let mut ctrl = default_controller(&sys, &cfg).expect("controller");
    let mut ticks = vec![];
    for k in 0..plan.end_sample() + 1 {
        let out = engine.output();
        let (u, tel) = ctrl.step(k, &out.zeta);
        engine.step(&u);
        ticks.push(IdTick {
            seq: k,
            zeta_v: out.zeta,
            input_v: InputBasis::Decoupled.input_of(&u),
            r_v: tel.excitation_v,
            block: tel.excitation_block,
            period: tel.excitation_period,
            settling: tel.flags & levsim::control::controller::TELEMETRY_EXCITATION_SETTLING != 0,
            valid: true,
        });
    }
    let layout = FrfLayout {
        inputs: 3,
        r_channels: [true, true, true, false],
    };
    let est = estimate(&ticks, &layout, sys.ts).expect("an estimate");
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let model = carrier_sampled(&sys, steps, false);
    // lines with less than 1 % of the largest excitation are flagged unreliable (a PRBS
    // spectrum has nulls at multiples of the chip rate); the rest must hold
    let worst = est
        .lines
        .iter()
        .filter(|l| l.excitation_rel >= 0.01 && l.freq_hz <= 1000.0)
        .map(|l| {
            let p = model_plant(
                &model,
                InputBasis::Decoupled,
                2.0 * std::f64::consts::PI * l.freq_hz,
            );
            (&l.p - &p).singular_values().max() / p.singular_values().max()
        })
        .fold(0.0, f64::max);
    let excited = est
        .lines
        .iter()
        .filter(|l| l.excitation_rel >= 0.01 && l.freq_hz <= 1000.0)
        .count();
    (excited, worst)
}

#[test]
fn a_prbs_identifies_the_plant_at_its_lines() {
    // 2^12 − 1 chips of 4 samples: a 3.3 s period, lines every 0.31 Hz up to 2.5 kHz
    let (lines, worst) = worst_line_error(Excitation {
        enabled: true,
        signal: Signal::Prbs,
        prbs_order: 12,
        prbs_clock: 4,
        amplitude_v: 0.01,
        periods: 2,
        settle_periods: 14,
        start_s: 0.5,
        ..Excitation::default()
    });
    println!("PRBS: {lines} lines, worst relative error {worst:.2e}");
    assert!(lines > 3000, "{lines}");
    assert!(worst < 0.01, "{worst}");
}

#[test]
fn a_stepped_sine_identifies_the_plant_line_by_line() {
    let (lines, worst) = worst_line_error(Excitation {
        enabled: true,
        signal: Signal::SteppedSine,
        pattern: levsim::control::excitation::Pattern::OneAtATime,
        period_samples: 5000,
        f_min_hz: 2.0,
        f_max_hz: 200.0,
        lines: 4,
        amplitude_v: 0.01,
        periods: 2,
        settle_periods: 2,
        start_s: 0.5,
        ..Excitation::default()
    });
    println!("stepped sine: {lines} lines, worst relative error {worst:.2e}");
    assert_eq!(lines, 4);
    assert!(worst < 0.01, "{worst}");
}
