//! Nothing on the tick path allocates: every engine's step (with sensor realism and
//! landing stops on), the reference controller's step and the bridge's forward path, each
//! counted by a global allocator that counts the calling thread's allocations.
#![allow(clippy::field_reassign_with_default)]
use levsim::control::config::ControllerConfig;
use levsim::engine::realism::Realism;
use levsim::engine::{EngineKind, Initial};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a thread-local Cell.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations made by this thread while `f` runs.
fn allocations(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

fn realistic_params() -> Params {
    let mut p = Params::default();
    p.realism = Realism::realistic(3);
    p.realism.delay_samples = 0.5;
    p
}

#[test]
fn no_engine_allocates_per_tick_with_realism_and_contact_on() {
    let p = realistic_params();
    let sys = CoupledSystem::new(&p).unwrap();
    for kind in [
        EngineKind::Sampled,
        EngineKind::Averaged,
        EngineKind::Carrier,
    ] {
        // the nonlinear engines from rest: lift-off drives the elastances far from the
        // centre, where the averaged engine re-linearizes its stiff part
        let initial = Initial {
            rest: kind != EngineKind::Sampled,
            ..Initial::default()
        };
        let mut e = levsim::engine::build(kind, &sys, &initial);
        let trim = sys.trim_command();
        let lift = [9.5, 9.5, 9.5, 9.5];
        for k in 0..50 {
            e.step(if k % 2 == 0 { &trim } else { &lift });
        }
        let ticks = if kind == EngineKind::Sampled {
            5000
        } else {
            400
        };
        let n = allocations(|| {
            for k in 0..ticks {
                let u = if k % 3 == 0 { &trim } else { &lift };
                e.step(u);
                std::hint::black_box(e.output());
            }
        });
        println!("{}: {n} allocations in {ticks} ticks", kind.name());
        assert_eq!(n, 0, "{} engine allocates on the tick", kind.name());
    }
}

/// Allocations of the controller of `cfg` over samples 100..30 000 (through a lift-off
/// ramp, the pulses and steady state), after 100 samples of warm-up.
fn controller_step_allocations(sys: &CoupledSystem, cfg: &ControllerConfig) -> u64 {
    let mut c = levsim::sim::in_process::default_controller(sys, cfg).expect("controller");
    let zeta = sys.setup.zeta_trim_v;
    for k in 0..100 {
        std::hint::black_box(c.step(k, &zeta));
    }
    allocations(|| {
        for k in 100..30_000 {
            std::hint::black_box(c.step(k, &zeta));
        }
    })
}

#[test]
fn the_reference_controller_step_does_not_allocate() {
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let mut cfg = ControllerConfig::default();
    cfg.liftoff.enabled = true;
    let n = controller_step_allocations(&sys, &cfg);
    assert_eq!(n, 0, "the controller step allocates");
}

#[test]
fn a_state_space_controller_step_does_not_allocate() {
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let mut reference = ControllerConfig::default();
    reference.liftoff.enabled = true;
    // the reference as a state-space law, and a DAC-driving law reading ζ
    let exported = levsim::control::export::to_state_space(&reference, sys.ts).expect("export");
    let mut raw = ControllerConfig::default();
    raw.state_space = Some(levsim::control::state_space::StateSpaceSpec {
        input: levsim::control::state_space::InputSpace::Zeta,
        output: levsim::control::state_space::OutputSpace::Dac,
        domain: levsim::control::state_space::Domain::Continuous,
        ts_s: None,
        discretization: levsim::control::state_space::Discretization::Zoh,
        prewarp_hz: None,
        a: vec![vec![-10.0, 1.0], vec![0.0, -20.0]],
        b: vec![vec![1.0; 6], vec![0.5; 6]],
        c: vec![vec![0.1, 0.2]; 4],
        d: vec![vec![0.01; 6]; 4],
    });
    for cfg in [exported, raw] {
        let n = controller_step_allocations(&sys, &cfg);
        assert_eq!(n, 0, "the state-space controller step allocates");
    }
}

#[test]
fn the_bridge_forward_path_does_not_allocate() {
    use levsim::bridge::datagram::{CommandDatagram, SensorDatagram};
    use levsim::bridge::relay::ForwardLog;
    use levsim::ipc::messages::SensorSample;
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = rx.local_addr().unwrap();
    let mut tracker = ForwardLog::default();
    let mut buf = [0u8; 256];
    let mut forward = |seq: u64, tracker: &mut ForwardLog| {
        let s = SensorSample {
            seq,
            t_ns: seq * 200_000,
            zeta: [0.1; 6],
            flags: 0,
        };
        // ζ → datagram → peer; the peer's command → checked → accepted
        let bytes = SensorDatagram::from(&s).encode();
        tracker.forwarded(seq, seq);
        tx.send_to(&bytes, to).unwrap();
        let (n, _) = rx.recv_from(&mut buf).unwrap();
        let d = SensorDatagram::decode(&buf[..n]).unwrap();
        let cmd = CommandDatagram {
            seq: d.seq,
            u: [1.77; 4],
        }
        .encode();
        let c = CommandDatagram::decode(&cmd).unwrap();
        assert!(tracker.accept(c.seq).is_ok());
    };
    for k in 0..200 {
        forward(k, &mut tracker);
    }
    let n = allocations(|| {
        for k in 200..5200 {
            forward(k, &mut tracker);
        }
    });
    assert_eq!(n, 0, "the bridge forward path allocates");
}

#[test]
fn the_averaged_engine_re_linearizes_off_the_tick_during_a_lift_off() {
    use levsim::engine::averaged::AveragedEngine;
    use levsim::engine::Engine;
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let rest = Initial {
        rest: true,
        ..Initial::default()
    };
    let mut e = AveragedEngine::new(&sys, &rest);
    let mut cfg = ControllerConfig::default();
    cfg.liftoff.enabled = true;
    cfg.disturbance = levsim::control::config::Disturbance::none();
    let mut c = levsim::sim::in_process::default_controller(&sys, &cfg).expect("controller");
    let z0 = e.output().q[2];
    let mut step = |k: u64, e: &mut AveragedEngine| {
        let (u, _) = c.step(k, &e.output().zeta);
        e.step(&u);
    };
    for k in 0..10 {
        step(k, &mut e);
    }
    // the lift-off sequence of the reference controller, from the stops to the centre
    let allocs = allocations(|| {
        for k in 10..15_000 {
            step(k, &mut e);
        }
    });
    let r = e.relinearizations();
    println!(
        "lift-off: z {:.1} → {:.4} µm, {r:?}, {allocs} allocations",
        z0 * 1e6,
        e.output().q[2] * 1e6
    );
    assert!(e.output().q[2].abs() < 0.1e-6, "lifted to the centre");
    assert!(
        r.swapped >= 3,
        "the lift-off crosses the re-linearization threshold"
    );
    assert_eq!(r.urgent, 0, "none had to be swapped in early");
    assert_eq!(allocs, 0);
}

/// A disk falling open loop from far off centre moves faster than the 25-tick delay allows:
/// the drift passes 4 %, so integrators are swapped in early (the step waits for the
/// worker) or the last one is held, and still nothing is allocated on the tick.
#[test]
fn the_averaged_engine_past_four_percent_drift_does_not_allocate() {
    use levsim::engine::averaged::AveragedEngine;
    use levsim::engine::Engine;
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let start = Initial {
        q: [0.0, 0.0, 40e-6, 0.0, 0.0],
        ..Initial::default()
    };
    let mut e = AveragedEngine::new(&sys, &start);
    let trim = sys.trim_command();
    for _ in 0..10 {
        e.step(&trim);
    }
    let mut ticks = 0;
    let allocs = allocations(|| {
        // open loop: the disk falls toward the upper plate, faster as it nears it
        while ticks < 20_000 && e.output().q[2].abs() < 120e-6 {
            e.step(&trim);
            ticks += 1;
        }
    });
    let r = e.relinearizations();
    println!(
        "fall: z {:.1} µm after {ticks} ticks, {r:?}, {allocs} allocations",
        e.output().q[2] * 1e6
    );
    assert!(
        r.urgent + r.held_ticks > 0,
        "the fall passes 4 % drift within a delay: {r:?}"
    );
    assert_eq!(allocs, 0);
}
