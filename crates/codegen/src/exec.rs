//! The generated controller's arithmetic in Rust, generic over the precision: the same
//! operations in the same order as the emitted C (super::emit_c), so that with IEEE single
//! or double and no contraction both compute the same bits. It predicts what a board
//! computes, and it is the oracle the generated C is tested against.
use levsim_control::decoupling::{M, N};
use levsim_control::state_space::{InputSpace, OutputSpace};
use nalgebra::DMatrix;

use super::forms::Df2t;
use super::plan::{Plan, Pulse};
use super::real::Real;
use super::realization::{Chain, Law, MimoForm};

fn flat<R: Real>(m: &DMatrix<f64>) -> Vec<R> {
    // row-major, as the C arrays are written
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .map(|(i, j)| R::from_f64(m[(i, j)]))
        .collect()
}

/// A MIMO block: dense (x ← A x + B u) or increment (x ← x + E x + F u), y = C x + D u.
#[derive(Clone)]
struct Block<R> {
    increment: bool,
    n: usize,
    ni: usize,
    no: usize,
    /// A or E (n × n), B or F (n × ni), C (no × n), D (no × ni), row-major.
    a: Vec<R>,
    b: Vec<R>,
    c: Vec<R>,
    d: Vec<R>,
    x: Vec<R>,
    nx: Vec<R>,
}

impl<R: Real> Block<R> {
    fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        d: &DMatrix<f64>,
        inc: bool,
    ) -> Self {
        let n = a.nrows();
        Self {
            increment: inc,
            n,
            ni: b.ncols().max(d.ncols()),
            no: c.nrows().max(d.nrows()),
            a: flat(a),
            b: flat(b),
            c: flat(c),
            d: flat(d),
            x: vec![R::ZERO; n],
            nx: vec![R::ZERO; n],
        }
    }

    /// y = C x + D u, then the state update (the MIMO order: C x first, then D u).
    fn step(&mut self, u: &[R], y: &mut [R]) {
        let (n, ni) = (self.n, self.ni);
        for r in 0..self.no {
            let mut acc = R::ZERO;
            for j in 0..n {
                acc = acc + self.c[r * n + j] * self.x[j];
            }
            for j in 0..ni {
                acc = acc + self.d[r * ni + j] * u[j];
            }
            y[r] = acc;
        }
        self.update(u);
    }

    /// SISO: y = D u + C x (the order of `DiscreteSs::step`), then the state update.
    fn step_siso(&mut self, u: R) -> R {
        let mut y = self.d[0] * u;
        for j in 0..self.n {
            y = y + self.c[j] * self.x[j];
        }
        self.update(&[u]);
        y
    }

    fn update(&mut self, u: &[R]) {
        let (n, ni) = (self.n, self.ni);
        for i in 0..n {
            let mut acc = R::ZERO;
            for j in 0..n {
                acc = acc + self.a[i * n + j] * self.x[j];
            }
            for j in 0..ni {
                acc = acc + self.b[i * ni + j] * u[j];
            }
            self.nx[i] = if self.increment { self.x[i] + acc } else { acc };
        }
        std::mem::swap(&mut self.x, &mut self.nx);
    }

    fn reset(&mut self) {
        self.x.fill(R::ZERO);
    }
}

/// A ratio in transposed direct form II.
#[derive(Clone)]
struct Section<R> {
    b: Vec<R>,
    a: Vec<R>,
    s: Vec<R>,
}

impl<R: Real> Section<R> {
    fn new(p: &Df2t) -> Self {
        Self {
            b: p.b.iter().map(|&v| R::from_f64(v)).collect(),
            a: p.a.iter().map(|&v| R::from_f64(v)).collect(),
            s: vec![R::ZERO; p.a.len()],
        }
    }

    /// y = b0 u + s0; s_i = (b_{i+1} u − a_{i+1} y) + s_{i+1}; s_{n−1} = b_n u − a_n y.
    fn step(&mut self, u: R) -> R {
        let n = self.a.len();
        if n == 0 {
            return self.b[0] * u;
        }
        let y = self.b[0] * u + self.s[0];
        for i in 0..n - 1 {
            self.s[i] = (self.b[i + 1] * u - self.a[i] * y) + self.s[i + 1];
        }
        self.s[n - 1] = self.b[n] * u - self.a[n - 1] * y;
        y
    }
}

/// One SISO chain.
#[derive(Clone)]
enum ChainExec<R> {
    Dense(Block<R>),
    Sos(R, Vec<Section<R>>),
    Delta(R, Vec<Block<R>>),
    Direct(Section<R>),
}

impl<R: Real> ChainExec<R> {
    fn new(c: &Chain) -> Self {
        match c {
            Chain::Dense(d) => ChainExec::Dense(Block::new(&d.a, &d.b, &d.c, &d.d, false)),
            Chain::Sos { gain, sections } => ChainExec::Sos(
                R::from_f64(*gain),
                sections.iter().map(Section::new).collect(),
            ),
            Chain::Delta { gain, sections } => ChainExec::Delta(
                R::from_f64(*gain),
                sections
                    .iter()
                    .map(|s| Block::new(&s.e, &s.f, &s.c, &s.d, true))
                    .collect(),
            ),
            Chain::Direct(p) => ChainExec::Direct(Section::new(p)),
        }
    }

    /// The gain first, then the sections in order (as `tustin_cascade` composes them).
    fn step(&mut self, u: R) -> R {
        match self {
            ChainExec::Dense(b) => b.step_siso(u),
            ChainExec::Sos(g, s) => s.iter_mut().fold(*g * u, |y, s| s.step(y)),
            ChainExec::Delta(g, s) => s.iter_mut().fold(*g * u, |y, s| s.step_siso(y)),
            ChainExec::Direct(s) => s.step(u),
        }
    }

    fn reset(&mut self) {
        match self {
            ChainExec::Dense(b) => b.reset(),
            ChainExec::Sos(_, s) => s.iter_mut().for_each(|s| s.s.fill(R::ZERO)),
            ChainExec::Delta(_, s) => s.iter_mut().for_each(Block::reset),
            ChainExec::Direct(s) => s.s.fill(R::ZERO),
        }
    }

    /// The largest |state| now.
    fn max_state(&self) -> f64 {
        let m = |v: &[R]| v.iter().fold(0.0f64, |m, x| m.max(x.to_f64().abs()));
        match self {
            ChainExec::Dense(b) => m(&b.x),
            ChainExec::Sos(_, s) => s.iter().map(|s| m(&s.s)).fold(0.0, f64::max),
            ChainExec::Delta(_, s) => s.iter().map(|b| m(&b.x)).fold(0.0, f64::max),
            ChainExec::Direct(s) => m(&s.s),
        }
    }
}

// one per controller, built once: the variants' sizes do not matter
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
enum LawExec<R> {
    Loops {
        g: [ChainExec<R>; 3],
        lateral: [ChainExec<R>; 2],
        g_x: R,
        g_y: R,
    },
    StateSpace {
        k: Block<R>,
        input: InputSpace,
        output: OutputSpace,
    },
}

/// The generated controller in Rust, in precision `R`.
#[derive(Clone)]
pub struct Exec<R> {
    u_bar: R,
    zeta_trim: [R; 6],
    taps: Vec<[[R; 4]; 6]>,
    /// u[k−1−i] − ū at ring[head + i], stored twice over (as the Rust canceller).
    ring: Vec<[R; 4]>,
    head: usize,
    references: [R; 3],
    amplitude: R,
    pulses: Vec<Pulse>,
    limit: R,
    law: LawExec<R>,
    last: Option<(u64, [R; 4])>,
    /// The last step's ζ − ζ_trim − ft, v and u − ū (for the ranges of a fixed-point design).
    signals: ([R; 6], [R; 5], [R; 4]),
}

/// How a sample was answered (the return value of the C `levsim_controller_step`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// A seq already answered: the same command, no step (0).
    Repeated,
    /// Stepped (1).
    Stepped,
    /// The seq went back: a new run, the state reset, then stepped (2).
    Restarted,
}

impl<R: Real> Exec<R> {
    pub fn new(p: &Plan) -> Self {
        let r = R::from_f64;
        let law = match &p.law {
            Law::Loops {
                g,
                lateral,
                g_x,
                g_y,
            } => LawExec::Loops {
                g: [0, 1, 2].map(|i| ChainExec::new(&g[i])),
                lateral: [(); 2].map(|_| ChainExec::new(lateral)),
                g_x: r(*g_x),
                g_y: r(*g_y),
            },
            Law::StateSpace {
                form,
                input,
                output,
            } => LawExec::StateSpace {
                k: match form {
                    MimoForm::Dense(d) => Block::new(&d.a, &d.b, &d.c, &d.d, false),
                    MimoForm::Increment(i) => Block::new(&i.e, &i.f, &i.c, &i.d, true),
                },
                input: *input,
                output: *output,
            },
        };
        Self {
            u_bar: r(p.u_bar_v),
            zeta_trim: p.zeta_trim_v.map(r),
            taps: p.taps.iter().map(|h| h.map(|row| row.map(r))).collect(),
            ring: vec![[R::ZERO; 4]; 2 * p.taps.len()],
            head: 0,
            references: p.references_v.map(r),
            amplitude: r(p.pulse_amplitude_v),
            pulses: p.pulses.clone(),
            limit: r(p.dac_limit_v),
            law,
            last: None,
            signals: ([R::ZERO; 6], [R::ZERO; 5], [R::ZERO; 4]),
        }
    }

    /// Back to the state of a new run.
    pub fn reset(&mut self) {
        self.ring.fill([R::ZERO; 4]);
        self.head = 0;
        self.last = None;
        match &mut self.law {
            LawExec::Loops { g, lateral, .. } => g
                .iter_mut()
                .chain(lateral.iter_mut())
                .for_each(ChainExec::reset),
            LawExec::StateSpace { k, .. } => k.reset(),
        }
    }

    /// ζ[seq] (V) → u (V): a repeated seq is answered again, a seq that goes back restarts.
    pub fn answer(&mut self, seq: u64, zeta: &[R; 6]) -> ([R; 4], Answer) {
        let mut how = Answer::Stepped;
        if let Some((last, u)) = self.last {
            if seq == last {
                return (u, Answer::Repeated);
            }
            if seq < last {
                self.reset();
                how = Answer::Restarted;
            }
        }
        let u = self.step(seq, zeta);
        self.last = Some((seq, u));
        (u, how)
    }

    /// The largest |state| of each block of the law now, named: the loops G_z, G_φ, G_θ and
    /// the lateral compensator's x and y copies, or the state-space law K.
    pub fn state_magnitudes(&self) -> Vec<(&'static str, f64)> {
        match &self.law {
            LawExec::Loops { g, lateral, .. } => {
                ["g_z", "g_phi", "g_theta", "lateral_x", "lateral_y"]
                    .into_iter()
                    .zip(g.iter().chain(lateral.iter()).map(ChainExec::max_state))
                    .collect()
            }
            LawExec::StateSpace { k, .. } => {
                vec![("k", k.x.iter().fold(0.0f64, |m, x| m.max(x.to_f64().abs())))]
            }
        }
    }

    /// The largest |entry| of the last step's signals: [ζ − ζ_trim − ft, v, u − ū] (V).
    pub fn signal_magnitudes(&self) -> [f64; 3] {
        let m = |v: &[R]| v.iter().fold(0.0f64, |m, x| m.max(x.to_f64().abs()));
        [m(&self.signals.0), m(&self.signals.1), m(&self.signals.2)]
    }

    /// ft = Σ_i H_i (u[k−i] − ū): per tap and row the 4 products summed lane by lane, the
    /// lanes added as (c0 + c1) + (c2 + c3) at the end (the Rust canceller's order).
    fn estimate(&self) -> [R; 6] {
        let n = self.taps.len();
        let mut acc = [[R::ZERO; 4]; 6];
        for i in 0..n {
            let u = &self.ring[self.head + i];
            for r in 0..6 {
                for c in 0..4 {
                    acc[r][c] = acc[r][c] + self.taps[i][r][c] * u[c];
                }
            }
        }
        acc.map(|a| (a[0] + a[1]) + (a[2] + a[3]))
    }

    fn push(&mut self, du: [R; 4]) {
        let n = self.taps.len();
        if n == 0 {
            return;
        }
        self.head = if self.head == 0 { n - 1 } else { self.head - 1 };
        self.ring[self.head] = du;
        self.ring[self.head + n] = du;
    }

    /// One sample: offsets and feedthrough removed, M, the law, the pulses, N, ū and the
    /// DAC limit (Figs. 6 and 8).
    fn step(&mut self, seq: u64, zeta: &[R; 6]) -> [R; 4] {
        let ft = self.estimate();
        let d: [R; 6] = std::array::from_fn(|i| (zeta[i] - self.zeta_trim[i]) - ft[i]);
        // eq. (13): v = M (ζ − ζ_trim − ft)
        let v: [R; 5] = std::array::from_fn(|r| {
            (0..6).fold(R::ZERO, |acc, c| acc + R::from_f64(M[r][c]) * d[c])
        });
        let mut dist = [R::ZERO; 3];
        for p in self.pulses.iter().filter(|p| seq >= p.first && seq < p.end) {
            dist[p.channel] = dist[p.channel] + self.amplitude;
        }
        let [r_z, r_x, r_y] = self.references;
        let r5 = [r_z, R::ZERO, R::ZERO, r_x, r_y];
        let du = match &mut self.law {
            LawExec::Loops {
                g,
                lateral,
                g_x,
                g_y,
            } => {
                // Fig. 8: u_φ = G_φ(G_x C(r_x − v_x) − v_φ), u_θ = G_θ(G_y C(r_y − v_y) − v_θ)
                let r_phi = *g_x * lateral[0].step(r5[3] - v[3]);
                let r_theta = *g_y * lateral[1].step(r5[4] - v[4]);
                let out = [
                    g[0].step(r5[0] - v[0]),
                    g[1].step(r_phi - v[1]),
                    g[2].step(r_theta - v[2]),
                ];
                recouple(&std::array::from_fn(|k| out[k] + dist[k]))
            }
            LawExec::StateSpace { k, input, output } => {
                let mut y = [R::ZERO; 6];
                match input {
                    InputSpace::Decoupled => {
                        for j in 0..5 {
                            y[j] = v[j] - r5[j];
                        }
                    }
                    InputSpace::Zeta => y = d,
                }
                let mut u = [R::ZERO; 4];
                k.step(&y[..input.channels()], &mut u[..output.channels()]);
                match output {
                    OutputSpace::Decoupled => recouple(&std::array::from_fn(|j| u[j] + dist[j])),
                    OutputSpace::Dac => {
                        let extra = recouple(&dist);
                        std::array::from_fn(|j| u[j] + extra[j])
                    }
                }
            }
        };
        let lim = self.limit;
        let cmd: [R; 4] = std::array::from_fn(|i| {
            let c = self.u_bar + du[i];
            if c > lim {
                lim
            } else if c < R::ZERO - lim {
                R::ZERO - lim
            } else {
                c
            }
        });
        // the canceller is driven by what the DAC applies
        let applied = cmd.map(|c| c - self.u_bar);
        self.signals = (d, v, applied);
        self.push(applied);
        cmd
    }
}

/// eq. (13): u = N [u_z, u_φ, u_θ].
fn recouple<R: Real>(u3: &[R; 3]) -> [R; 4] {
    std::array::from_fn(|r| (0..3).fold(R::ZERO, |acc, c| acc + R::from_f64(N[r][c]) * u3[c]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realization::Realization;
    use levsim_control::config::ControllerConfig;
    use levsim_control::controller::{Controller, PlantTrim};
    use levsim_control::feedthrough::FirTaps;

    fn setup() -> (PlantTrim, FirTaps) {
        let ts = 200e-6;
        let taps = FirTaps {
            ts,
            taps: (0..12)
                .map(|i| {
                    std::array::from_fn(|r| {
                        std::array::from_fn(|c| 1e-3 * ((i * 24 + r * 4 + c) as f64).sin())
                    })
                })
                .collect(),
            source: "test".into(),
        };
        let trim = PlantTrim {
            u_bar_v: 1.77,
            zeta_trim_v: [0.1, -0.2, 0.3, 0.05, -0.02, 0.01],
            ts,
        };
        (trim, taps)
    }

    /// A ζ sequence that exercises every path (the pulses included) without a plant.
    fn zeta(k: u64) -> [f64; 6] {
        std::array::from_fn(|i| 1e-3 * ((k as f64) * 0.013 * (i + 1) as f64).sin())
    }

    /// The `ss` realization in f64 computes what the Rust controller computes, bit for bit.
    #[test]
    fn ss_in_f64_is_the_rust_controller() {
        let (trim, taps) = setup();
        let cfg = ControllerConfig::default();
        let mut rust = Controller::new(&cfg, trim.clone(), &taps).unwrap();
        let plan = Plan::new(&cfg, &trim, &taps, Realization::Ss).unwrap();
        let mut exec = Exec::<f64>::new(&plan);
        for k in 0..6000 {
            let z = zeta(k);
            let (want, _) = rust.step(k, &z);
            let (got, how) = exec.answer(k, &z);
            assert_eq!(how, Answer::Stepped);
            assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "k {k}");
        }
    }

    #[test]
    fn a_repeat_is_answered_without_stepping_and_a_lower_seq_restarts() {
        let (trim, taps) = setup();
        let plan = Plan::new(&ControllerConfig::default(), &trim, &taps, Realization::Sos).unwrap();
        let mut a = Exec::<f32>::new(&plan);
        let z = |k| zeta(k).map(|v| v as f32);
        let first: Vec<_> = (0..50).map(|k| a.answer(k, &z(k)).0).collect();
        let (u, how) = a.answer(49, &z(7));
        assert_eq!((u, how), (first[49], Answer::Repeated));
        let (u, how) = a.answer(0, &z(0));
        assert_eq!((u, how), (first[0], Answer::Restarted));
        assert_eq!(a.answer(1, &z(1)).0, first[1]);
    }
}
