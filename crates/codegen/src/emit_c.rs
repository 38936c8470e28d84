//! The plan as freestanding C99: one header and one source file, `<stdint.h>` only, no
//! heap, no I/O, no library calls. The arithmetic is super::exec's, operation for
//! operation; compiled with `-ffp-contract=off` (no fused multiply-add) it computes the same
//! bits as the executor in the same precision.
use levsim_control::decoupling::{M, N};
use levsim_control::state_space::{InputSpace, OutputSpace};
use nalgebra::DMatrix;
use std::fmt::Write;

use super::c_text::*;
use super::forms::Df2t;
use super::plan::Plan;
use super::realization::{Chain, Law, MimoForm};

/// The precision the generated code computes in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CType {
    Double,
    Float,
}

impl CType {
    fn name(self) -> &'static str {
        match self {
            CType::Double => "double",
            CType::Float => "float",
        }
    }

    /// A literal that parses (correctly rounded) to exactly the value this precision
    /// stores: the shortest round-trip decimal of the rounded value.
    fn lit(self, v: f64) -> String {
        match self {
            CType::Double => format!("{v:?}"),
            CType::Float => format!("{:?}f", v as f32),
        }
    }
}

/// The two generated files.
pub struct Source {
    pub header: String,
    pub source: String,
}

/// The helpers a law uses (only those are emitted: an unused static function is a warning).
#[derive(Default)]
struct Uses {
    siso: bool,
    mimo: bool,
    df2t: bool,
}

struct Emitter {
    t: CType,
    /// Constant tables.
    tables: String,
    /// One function per chain.
    chains: String,
    uses: Uses,
    /// States used so far (the offset of the next block in `x`), and the largest block.
    states: usize,
    widest: usize,
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

impl Emitter {
    /// `static const levsim_real NAME[] = {…};`, or a null pointer name for an empty table
    /// (C has no zero-length arrays).
    fn table(&mut self, name: &str, values: &[f64]) -> String {
        if values.is_empty() {
            return "(const levsim_real *)0".into();
        }
        let body: Vec<String> = values.iter().map(|&v| self.t.lit(v)).collect();
        let _ = writeln!(
            self.tables,
            "static const levsim_real {name}[{}] = {{{}}};",
            values.len(),
            body.join(", ")
        );
        name.into()
    }

    /// The call stepping a dense or increment SISO block whose states start at `x`.
    fn siso_block(&mut self, name: &str, m: [&DMatrix<f64>; 4], increment: bool) -> String {
        self.uses.siso = true;
        let n = m[0].nrows();
        let a = self.table(&format!("{name}_A"), &row_major(m[0]));
        let b = self.table(&format!("{name}_B"), &row_major(m[1]));
        let c = self.table(&format!("{name}_C"), &row_major(m[2]));
        let d = self.t.lit(m[3][(0, 0)]);
        let call = format!(
            "y = block_siso({a}, {b}, {c}, {d}, {n}, {}, &x[{}], nx, y);",
            increment as u8, self.states
        );
        self.states += n;
        self.widest = self.widest.max(n);
        call
    }

    fn section(&mut self, name: &str, p: &Df2t) -> String {
        self.uses.df2t = true;
        let n = p.a.len();
        let b = self.table(&format!("{name}_B"), &p.b);
        let a = self.table(&format!("{name}_A"), &p.a);
        let call = format!("y = df2t({b}, {a}, {n}, &x[{}], y);", self.states);
        self.states += n;
        call
    }

    /// `static levsim_real chain_NAME(levsim_real *x, levsim_real *nx, levsim_real u)`, its
    /// states at x[0…]; returns the number of states.
    fn chain(&mut self, name: &str, ch: &Chain) -> usize {
        let start = self.states;
        self.states = 0;
        let upper = name.to_uppercase();
        let mut body = Vec::new();
        match ch {
            Chain::Dense(d) => {
                body.push("levsim_real y = u;".to_string());
                body.push(self.siso_block(&upper, [&d.a, &d.b, &d.c, &d.d], false));
            }
            Chain::Sos { gain, sections } => {
                body.push(format!("levsim_real y = {} * u;", self.t.lit(*gain)));
                for (i, s) in sections.iter().enumerate() {
                    body.push(self.section(&format!("{upper}_S{i}"), s));
                }
            }
            Chain::Delta { gain, sections } => {
                body.push(format!("levsim_real y = {} * u;", self.t.lit(*gain)));
                for (i, s) in sections.iter().enumerate() {
                    body.push(self.siso_block(
                        &format!("{upper}_S{i}"),
                        [&s.e, &s.f, &s.c, &s.d],
                        true,
                    ));
                }
            }
            Chain::Direct(p) => {
                body.push("levsim_real y = u;".to_string());
                body.push(self.section(&upper, p));
            }
        }
        let n = self.states;
        self.states = start;
        // (a chain without sections reads neither)
        let _ = write!(
            self.chains,
            "static levsim_real chain_{name}(levsim_real *x, levsim_real *nx, levsim_real u)\n{{\n    {}\n    (void)x;\n    (void)nx;\n    return y;\n}}\n\n",
            body.join("\n    ")
        );
        n
    }
}

/// The law's part of the step: from v (and d) to du, through the chains or the block.
fn law_code(e: &mut Emitter, law: &Law) -> String {
    match law {
        Law::Loops {
            g,
            lateral,
            g_x,
            g_y,
        } => {
            let mut offs = Vec::new();
            let mut off = 0;
            for (name, ch) in [("g_z", &g[0]), ("g_phi", &g[1]), ("g_theta", &g[2])] {
                offs.push(off);
                off += e.chain(name, ch);
            }
            let nl = e.chain("lateral", lateral);
            e.states = off + 2 * nl;
            format!(
                r#"    /* Fig. 8: u_phi = G_phi(G_x C(r_x - v_x) - v_phi), u_theta = G_theta(G_y C(r_y - v_y) - v_theta) */
    {{
        levsim_real r_phi = {gx} * chain_lateral(&c->x[{lx}], c->nx, R5[3] - v[3]);
        levsim_real r_theta = {gy} * chain_lateral(&c->x[{ly}], c->nx, R5[4] - v[4]);
        t[0] = chain_g_z(&c->x[{o0}], c->nx, R5[0] - v[0]);
        t[1] = chain_g_phi(&c->x[{o1}], c->nx, r_phi - v[1]);
        t[2] = chain_g_theta(&c->x[{o2}], c->nx, r_theta - v[2]);
    }}
    for (i = 0; i < 3; ++i)
        t[i] = t[i] + dist[i];
    recouple(t, du);
"#,
                gx = e.t.lit(*g_x),
                gy = e.t.lit(*g_y),
                lx = off,
                ly = off + nl,
                o0 = offs[0],
                o1 = offs[1],
                o2 = offs[2],
            )
        }
        Law::StateSpace {
            form,
            input,
            output,
        } => {
            e.uses.mimo = true;
            let (m, inc) = match form {
                MimoForm::Dense(d) => ([&d.a, &d.b, &d.c, &d.d], false),
                MimoForm::Increment(i) => ([&i.e, &i.f, &i.c, &i.d], true),
            };
            let n = m[0].nrows();
            let a = e.table("K_A", &row_major(m[0]));
            let b = e.table("K_B", &row_major(m[1]));
            let cm = e.table("K_C", &row_major(m[2]));
            let d = e.table("K_D", &row_major(m[3]));
            e.states = n;
            e.widest = e.widest.max(n);
            let (ni, no) = (input.channels(), output.channels());
            let y = match input {
                InputSpace::Decoupled => {
                    "    for (i = 0; i < 5; ++i)\n        y[i] = v[i] - R5[i];\n"
                }
                InputSpace::Zeta => "    for (i = 0; i < 6; ++i)\n        y[i] = d[i];\n",
            };
            let out = match output {
                OutputSpace::Decoupled => {
                    "    for (i = 0; i < 3; ++i)\n        t[i] = k[i] + dist[i];\n    recouple(t, du);\n"
                }
                OutputSpace::Dac => {
                    "    recouple(dist, t4);\n    for (i = 0; i < 4; ++i)\n        du[i] = k[i] + t4[i];\n"
                }
            };
            format!(
                "    /* the state-space law u = K y */\n{y}    block_mimo({a}, {b}, {cm}, {d}, {n}, {ni}, {no}, {}, c->x, c->nx, y, k);\n{out}",
                inc as u8
            )
        }
    }
}

/// The two files of the controller of `plan` in precision `t`; `about` names the
/// controller file in their opening comment.
pub fn emit(plan: &Plan, t: CType, about: &str) -> Source {
    let mut e = Emitter {
        t,
        tables: String::new(),
        chains: String::new(),
        uses: Uses::default(),
        states: 0,
        widest: 0,
    };
    let law = law_code(&mut e, &plan.law);
    let taps = plan.taps.len();
    let mut tables = String::new();
    let flat_taps: Vec<f64> = plan.taps.iter().flatten().flatten().copied().collect();
    e.table("TAPS", &flat_taps);
    let lits = |v: &[f64]| v.iter().map(|&x| t.lit(x)).collect::<Vec<_>>().join(", ");
    let _ = writeln!(tables, "#define U_BAR {}", t.lit(plan.u_bar_v));
    let _ = writeln!(tables, "#define DAC_LIMIT {}", t.lit(plan.dac_limit_v));
    let _ = writeln!(
        tables,
        "static const levsim_real ZETA_TRIM[6] = {{{}}};",
        lits(&plan.zeta_trim_v)
    );
    let [r_z, r_x, r_y] = plan.references_v;
    let _ = writeln!(
        tables,
        "static const levsim_real R5[5] = {{{}}}; /* set points of v: r_z, r_phi, r_theta, r_x, r_y */",
        lits(&[r_z, 0.0, 0.0, r_x, r_y])
    );
    let m: Vec<f64> = M.iter().flatten().copied().collect();
    let nn: Vec<f64> = N.iter().flatten().copied().collect();
    let _ = writeln!(
        tables,
        "static const levsim_real M[30] = {{{}}}; /* eq. (13), 5 x 6 */",
        lits(&m)
    );
    let _ = writeln!(
        tables,
        "static const levsim_real N[12] = {{{}}}; /* eq. (13), 4 x 3 */",
        lits(&nn)
    );
    let pulses = if plan.pulses.is_empty() {
        String::new()
    } else {
        let p = &plan.pulses;
        let _ = writeln!(tables, "#define PULSES {}", p.len());
        let _ = writeln!(
            tables,
            "#define PULSE_AMPLITUDE {}",
            t.lit(plan.pulse_amplitude_v)
        );
        let list = |f: &dyn Fn(&super::plan::Pulse) -> String| {
            p.iter().map(f).collect::<Vec<_>>().join(", ")
        };
        let _ = writeln!(
            tables,
            "static const uint64_t PULSE_FIRST[PULSES] = {{{}}};",
            list(&|q| format!("UINT64_C({})", q.first))
        );
        let _ = writeln!(
            tables,
            "static const uint64_t PULSE_END[PULSES] = {{{}}};",
            list(&|q| format!("UINT64_C({})", q.end))
        );
        let _ = writeln!(
            tables,
            "static const int PULSE_CHANNEL[PULSES] = {{{}}};",
            list(&|q| q.channel.to_string())
        );
        "    /* the disturbance pulses (Sec. VI) */\n    for (i = 0; i < PULSES; ++i)\n        if (seq >= PULSE_FIRST[i] && seq < PULSE_END[i])\n            dist[PULSE_CHANNEL[i]] = dist[PULSE_CHANNEL[i]] + PULSE_AMPLITUDE;\n".to_string()
    };
    let states = e.states;
    let scratch = e.widest.max(1);
    let header = header(plan, t, about, states, scratch);
    let mut helpers = String::new();
    if e.uses.siso || e.uses.mimo {
        helpers.push_str(HELPER_UPDATE);
    }
    if e.uses.siso {
        helpers.push_str(HELPER_SISO);
    }
    if e.uses.mimo {
        helpers.push_str(HELPER_MIMO);
    }
    if e.uses.df2t {
        helpers.push_str(HELPER_DF2T);
    }
    let canceller = if taps == 0 {
        ("    for (i = 0; i < 6; ++i)\n        ft[i] = 0;\n", "")
    } else {
        ("    estimate(c, ft);\n", "    push(c, du);\n")
    };
    let fir = if taps == 0 {
        String::new()
    } else {
        FIR.replace("NTAPS", &taps.to_string())
    };
    let source = format!(
        "{banner}#include \"levsim_controller.h\"\n\n{tables}{tabs}\n{fir}{helpers}{chains}{RECOUPLE}{step_open}{canceller_est}{STEP_MIDDLE}{pulses}{law}{STEP_CLOSE_1}{canceller_push}{STEP_CLOSE_2}{API}",
        banner = banner(plan, t, about),
        tabs = e.tables,
        chains = e.chains,
        step_open = STEP_OPEN,
        canceller_est = canceller.0,
        canceller_push = canceller.1,
    );
    Source { header, source }
}

fn banner(plan: &Plan, t: CType, about: &str) -> String {
    format!(
        "/* Generated by levsim codegen from {about}: do not edit; regenerate.\n * Realization {}, precision {}, ts = {} s, {} canceller taps ({}), {} law states.\n * Freestanding C99: <stdint.h> only, no heap, no I/O, no library calls.\n * Compile with -ffp-contract=off: the arithmetic is rounded operation by operation. */\n",
        plan.realization.name(),
        t.name(),
        plan.ts_s,
        plan.taps.len(),
        plan.taps_source,
        plan.law_states(),
    )
}

fn header(plan: &Plan, t: CType, about: &str, states: usize, scratch: usize) -> String {
    let ring = (2 * plan.taps.len()).max(1);
    format!(
        r#"{banner}#ifndef LEVSIM_CONTROLLER_H
#define LEVSIM_CONTROLLER_H

#include <stdint.h>

typedef {ty} levsim_real;
#define LEVSIM_REAL_IS_FLOAT {is_float}
#define LEVSIM_CONTROLLER_TAPS {taps}
#define LEVSIM_CONTROLLER_STATES {states}
#define LEVSIM_CONTROLLER_TS_S {ts:?}

/* The whole state: the canceller's input history, the law's states, the last answer. */
typedef struct levsim_controller {{
    levsim_real ring[{ring}][4];
    int head;
    levsim_real x[{xs}];
    levsim_real nx[{scratch}];
    uint64_t last_seq;
    int have_last;
    levsim_real last_u[4];
}} levsim_controller;

/* The state of a new run. */
void levsim_controller_init(levsim_controller *c);

/* Answers zeta[seq] (V, offsets included) with u (total DAC voltages, trim included).
 * Returns 1 when the law stepped, 0 when seq repeated the last one answered (the same u
 * again, nothing stepped: a re-sent sample), 2 when seq went back (a new run: the state was
 * reset, then the law stepped). */
int levsim_controller_step(levsim_controller *c, uint64_t seq, const levsim_real zeta_v[6],
                           levsim_real u_v[4]);

#endif
"#,
        banner = banner(plan, t, about),
        ty = t.name(),
        is_float = (t == CType::Float) as u8,
        taps = plan.taps.len(),
        xs = states.max(1),
        ts = plan.ts_s,
    )
}
