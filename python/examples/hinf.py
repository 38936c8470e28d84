"""Full-order H∞ and LQG controllers from levsim's model, with python-control and slycot, beside
the fixed-structure designs of `levsim tune` (README, "Designing a controller").

The design model is the plant the controller sees: P̃ = M (P − P_ft) N, from the decoupled
inputs [u_z, u_φ, u_θ] to the decoupled outputs [v_z, v_φ, v_θ, v_x, v_y] (eq. 13, the
canceller modelled by P_ft), sampled at 5 kHz with u[k] computed from ζ[k] and held for one
period, exactly as `levsim margins` analyses it.

Sampling and the one-sample hold. python-control's `hinfsyn` is continuous-time only, so the
synthesis runs in the w-plane: the sampled plant is mapped by the inverse bilinear transform
z = (1 + sT/2)/(1 − sT/2), which carries the unit disk onto the left half-plane and the unit
circle onto the imaginary axis (ω_w = (2/T) tan(ωT/2)). Nothing is approximated: the zero-order
hold, the computation of u[k] from ζ[k] and every fast electrical mode are already in the
sampled plant, the w-plane plant has the same frequency response point by point (warped), and
the controller designed there, mapped back by the same transform, is the discrete controller
whose loop with the sampled plant has exactly the w-plane loop's stability and H∞ norms.

What it computes:
- **Designs.** A mixed-sensitivity H∞ controller: minimize the norm from input and output
  disturbances [d_i; v_o d_o] to [w_i (u_p − d_i/2), w_o (y − d_o/2), W_u u], whose diagonal
  blocks are the disk-margin functions S_i − I/2 and S_o − I/2 and whose last row bounds the
  control effort K S_o above 200 Hz; then balanced truncation of the controller; and an LQG
  (discrete Kalman filter and state feedback on the design model) beside it. Each is written
  as a levsim controller file ([state_space], discrete at the plant's period) and checked on
  the full-order sampled plant.
- **Bounds.** The optimal γ bounds that criterion from below for every stabilizing
  controller, fixed-structure or full-order (--compare evaluates other controller files on
  it). It is not a bound on levsim's multi-loop margins (a μ problem with diagonal
  perturbations, not an H∞ norm); --side-optima gives each side's best unstructured disk
  margin alone, a regularized problem whose value is achievable, so it shows what the
  full-order problem leaves within reach.

    python3 python/examples/hinf.py [--out-dir DIR] [--order 16] [--check target/release/levsim]
                                    [--compare FILE ...] [--side-optima] [--json FILE]

With --check, each written controller is also run through `levsim margins` and a lockstep
pulse experiment on the carrier engine (`levsim run --lockstep`), and the results printed.
"""
import argparse
import json
import os
import subprocess
import warnings

import numpy as np
import scipy.linalg as sl

import control
import levsim
import slycot

warnings.simplefilter("ignore", FutureWarning)
warnings.simplefilter("ignore", slycot.exceptions.SlycotResultWarning)

EFFORT_FROM_HZ = 200.0


# --- the plant ---------------------------------------------------------------------------
def seen_plant(e):
    """P̃ = M (P − P_ft) N as a discrete (A, B, C) on [δ, δ_f], diagonally balanced (the states
    are in SI units, charges of 1e-12 C beside volts; unbalanced, even its frequency response
    loses digits)."""
    a = sl.block_diag(e["phi"], e["phi_ft"])
    b = np.vstack([e["gamma"], e["gamma_ft"]]) @ e["n"]
    c = e["m"] @ np.hstack([e["c"], -e["c_ft"]])
    _, (s, _) = sl.matrix_balance(a, permute=False, separate=True)
    return a * (1 / s)[:, None] * s[None, :], b / s[:, None], c * s[None, :]


def to_w_plane(a, b, c, d, ts):
    """The inverse bilinear transform: the continuous system G_w with G_w(s) = G(z) at
    s = (2/ts)(z − 1)/(z + 1), in the realization that keeps B and C balanced."""
    n = a.shape[0]
    f = np.linalg.inv(np.eye(n) + a)
    return ((2 / ts) * (a - np.eye(n)) @ f, 2 * f @ b / np.sqrt(ts), 2 * c @ f / np.sqrt(ts), d - c @ f @ b)


def from_w_plane(a, b, c, d, ts):
    """The bilinear transform (Tustin), the inverse of `to_w_plane`."""
    n = a.shape[0]
    e = np.linalg.inv(np.eye(n) - a * ts / 2)
    return e @ (np.eye(n) + a * ts / 2), np.sqrt(ts) * e @ b, np.sqrt(ts) * c @ e, d + ts / 2 * c @ e @ b


def design_model(e):
    """The w-plane plant reduced to a minimal realization (balanced truncation keeps every
    unstable mode and drops only stable states below its tolerance), and its relative error
    against the full one over the whole band."""
    ts = e["ts"]
    a, b, c = seen_plant(e)
    full = control.ss(*to_w_plane(a, b, c, np.zeros((5, 3)), ts))
    reduced = control.balred(full, full.nstates, method="truncate")
    w = np.logspace(-4, np.log10(2 / ts * np.tan(0.999 * np.pi / 2)), 600)
    f, fr = full.frequency_response(w).frdata, reduced.frequency_response(w).frdata
    err = np.max(np.abs(f - fr)) / np.max(np.abs(f))
    return full, reduced, err


# --- H∞ synthesis ------------------------------------------------------------------------
def generalized(g, c1, d11, d12, b1, d21):
    """The generalized plant [z; y] = P [w; u] around G: x' = A x + B1 w + B u,
    z = C1 x + D11 w + D12 u, y0 = C x + D21 w, i.e. the measurement y = y0 + D_G u with its
    direct term taken out (a loop shift): the controller K0 designed for y0 becomes
    K = K0 (I + D_G K0)⁻¹ on y (`unshift`)."""
    ny, nu = g.D.shape
    return control.ss(
        g.A,
        np.hstack([b1, g.B]),
        np.vstack([c1, g.C]),
        np.block([[d11, d12], [d21, np.zeros((ny, nu))]]),
    )


def unshift(k0, d22):
    """K = K0 (I + D22 K0)⁻¹ for a plant with y = y0 + D22 u (the loop shift undone)."""
    ny = d22.shape[0]
    m = np.linalg.inv(np.eye(ny) + d22 @ k0.D)
    return control.ss(
        k0.A - k0.B @ m @ d22 @ k0.C,
        k0.B @ m,
        k0.C - k0.D @ m @ d22 @ k0.C,
        k0.D @ m,
    )


def hinf_at(p, ny, nu, gamma):
    """A γ-suboptimal controller (slycot SB10AD, job 4), or None if none exists at γ."""
    n, m, q = p.A.shape[0], p.B.shape[1], p.C.shape[0]
    try:
        out = slycot.sb10ad(n, m, q, nu, ny, gamma, p.A, p.B, p.C, p.D, job=4)
    except (ValueError, ArithmeticError, slycot.exceptions.SlycotError):
        return None
    return control.ss(*out[1:5])


def hinf_optimal(p, ny, nu, hi=1e4, rel=1e-4):
    """The optimal γ by bisection (python-control's `hinfsyn` asks SB10AD to scan down from
    γ = 1e100, which does not finish here), and a controller at γ_opt (1 + rel)."""
    k = hinf_at(p, ny, nu, hi)
    if k is None:
        raise RuntimeError(f"no stabilizing H∞ controller even at γ = {hi:g}")
    lo = 0.0
    while hi - lo > rel * hi:
        mid = 0.5 * (lo + hi) if lo > 0 else hi / 4
        km = hinf_at(p, ny, nu, mid)
        if km is None:
            lo = mid
        else:
            hi, k = mid, km
    return hi, k


def side_optimum(g, side, eps):
    """min over stabilizing K of ‖S − I/2‖∞ at one side alone, with no effort limit: the
    best unstructured disk margin is 1/that. The problem is singular (no measurement noise at
    the input side, no control penalty at the output side); disturbances and a control
    penalty of size ε regularize it, and also limit the gain, so the value depends on ε."""
    ny, nu = g.D.shape
    n = g.nstates
    if side == "input":
        # w = [d_i; ε d_o], z = u_p − d_i/2 = u + d_i/2
        b1 = np.hstack([g.B, np.zeros((n, ny))])
        c1, d11, d12 = np.zeros((nu, n)), np.hstack([0.5 * np.eye(nu), np.zeros((nu, ny))]), np.eye(nu)
        d21 = np.hstack([g.D, eps * np.eye(ny)])
    else:
        # w = [d_o; ε d_i], z = [y − d_o/2; ε u]
        b1 = np.hstack([np.zeros((n, ny)), eps * g.B])
        c1 = np.vstack([g.C, np.zeros((nu, n))])
        d11 = np.vstack([np.hstack([0.5 * np.eye(ny), eps * g.D]), np.zeros((nu, ny + nu))])
        d12 = np.vstack([g.D, eps * np.eye(nu)])
        d21 = np.hstack([np.eye(ny), eps * g.D])
    gamma, _ = hinf_optimal(generalized(g, c1, d11, d12, b1, d21), ny, nu, rel=1e-3)
    return gamma


def mixed_sensitivity(g, w_in, w_out, k_u, ts, v_o=1.0):
    """The generalized plant of the design: w = [d_i; w_o] with d_o = v_o w_o, z = [w_in (u_p − d_i/2);
    w_out (y − d_o/2); W_u u] with u_p = u + d_i, y = G u_p + d_o and W_u(s) = k_u s/(s + ω_c),
    a high-pass at the warped 200 Hz. Its closed loop is
        [w_in (S_i − I/2)   w_in v_o S_i K    ]
        [w_out G S_i        w_out v_o (S_o − I/2)]
        [W_u (S_i − I)      W_u v_o S_i K     ]
    so ‖·‖∞ ≤ γ guarantees ‖S_i − I/2‖ ≤ γ/w_in, ‖S_o − I/2‖ ≤ γ/(w_out v_o) (unstructured
    disk margins w_in/γ and w_out v_o/γ) and σ̄(K S_o) ≤ γ/(v_o |W_u|) (the effort bounded
    where it is measured); v_o trades the two cross terms against each other."""
    ny, nu = g.D.shape
    n = g.nstates
    wc = 2 / ts * np.tan(np.pi * EFFORT_FROM_HZ * ts)
    # W_u: x_u' = −ω_c x_u + u, z_u = k_u (u − ω_c x_u), one state per input
    a = sl.block_diag(g.A, -wc * np.eye(nu))
    b2 = np.vstack([g.B, np.eye(nu)])
    b1 = np.vstack([np.hstack([g.B, np.zeros((n, ny))]), np.zeros((nu, nu + ny))])
    cy = np.hstack([g.C, np.zeros((ny, nu))])
    c1 = np.vstack([
        np.zeros((nu, n + nu)),
        w_out * cy,
        np.hstack([np.zeros((nu, n)), -k_u * wc * np.eye(nu)]),
    ])
    d11 = np.vstack([
        np.hstack([w_in * 0.5 * np.eye(nu), np.zeros((nu, ny))]),
        np.hstack([w_out * g.D, w_out * 0.5 * np.eye(ny)]),
        np.zeros((nu, nu + ny)),
    ])
    d12 = np.vstack([w_in * np.eye(nu), w_out * g.D, k_u * np.eye(nu)])
    d21 = np.hstack([g.D, np.eye(ny)])
    # d_o scaled by v_o
    scale = np.concatenate([np.ones(nu), v_o * np.ones(ny)])
    b1, d11, d21 = b1 * scale, d11 * scale, d21 * scale
    p = control.ss(a, np.hstack([b1, b2]), np.vstack([c1, cy]),
                   np.block([[d11, d12], [d21, np.zeros((ny, nu))]]))
    return p


def hinf_design(g, w_in, w_out, k_u, ts, v_o=1.0, slack=1.05):
    """The H∞-optimal γ of the weighted problem, and a controller at slack·γ_opt (the
    optimal one is ill-conditioned), as the discrete controller u = K v (positive feedback,
    levsim's convention)."""
    ny, nu = g.D.shape
    p = mixed_sensitivity(g, w_in, w_out, k_u, ts, v_o)
    gamma, _ = hinf_optimal(p, ny, nu)
    k0 = hinf_at(p, ny, nu, slack * gamma)
    return gamma, unshift(k0, g.D)


def reduce_controller(k_w, order):
    """Balanced truncation of the w-plane controller (its unstable part, if any, kept whole).
    Done before the bilinear map back: python-control's `balred` takes a discrete system's
    stability boundary to be |z| = 0."""
    if order >= k_w.nstates:
        return k_w
    return control.balred(k_w, order, method="truncate")


# --- judging a discrete controller on the full sampled plant -----------------------------
class Loop:
    """The discrete controller (a, b, c, d), u = K v, closed on the full sampled P̃."""

    def __init__(self, e, k):
        self.ts = e["ts"]
        self.plant = seen_plant(e)
        self.k = k

    def radius(self):
        """Spectral radius of the closed loop x⁺ = Φ x + Γ u, u = C_k x_k + D_k v."""
        (a, b, c), (ak, bk, ck, dk) = self.plant, self.k
        top = np.hstack([a + b @ dk @ c, b @ ck])
        bot = np.hstack([bk @ c, ak])
        return float(np.max(np.abs(np.linalg.eigvals(np.vstack([top, bot])))))

    def at(self, omega):
        """P̃ and K at e^{jωT}."""
        z = np.exp(1j * omega * self.ts)
        (a, b, c), (ak, bk, ck, dk) = self.plant, self.k
        p = c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b)
        k = dk + (ck @ np.linalg.solve(z * np.eye(ak.shape[0]) - ak, bk) if ak.size else 0)
        return p, k

    def figures(self, points=400):
        """Unstructured disk margins 1/‖S − I/2‖∞ at the input and the output, and the
        effort max σ̄(K S_o) at and above 200 Hz."""
        nyq = np.pi / self.ts
        worst_in = worst_out = effort = 0.0
        for w in np.logspace(np.log10(2 * np.pi * 1e-4), np.log10(0.999 * nyq), points):
            p, k = self.at(w)
            s_in = np.linalg.inv(np.eye(3) - k @ p)
            s_out = np.linalg.inv(np.eye(5) - p @ k)
            worst_in = max(worst_in, np.linalg.norm(s_in - 0.5 * np.eye(3), 2))
            worst_out = max(worst_out, np.linalg.norm(s_out - 0.5 * np.eye(5), 2))
            if w >= 2 * np.pi * EFFORT_FROM_HZ:
                effort = max(effort, np.linalg.norm(k @ s_out, 2))
        return {"input_unstructured": 1 / worst_in, "output_unstructured": 1 / worst_out, "effort": effort}

    def criterion(self, w_in, w_out, k_u, v_o, points=400):
        """‖T_zw‖∞ of the design's weighted closed loop (`mixed_sensitivity`) with this
        controller, on the frequency grid: the number γ_opt bounds from below for every
        stabilizing controller, fixed-structure or full-order."""
        wc = 2 / self.ts * np.tan(np.pi * EFFORT_FROM_HZ * self.ts)
        worst = 0.0
        for w in np.logspace(np.log10(2 * np.pi * 1e-4), np.log10(0.999 * np.pi / self.ts), points):
            p, k = self.at(w)
            s = 1j * 2 / self.ts * np.tan(w * self.ts / 2)
            wu = k_u * s / (s + wc)
            s_in = np.linalg.inv(np.eye(3) - k @ p)
            s_out = np.linalg.inv(np.eye(5) - p @ k)
            t = np.block([
                [w_in * (s_in - 0.5 * np.eye(3)), v_o * w_in * s_in @ k],
                [w_out * p @ s_in, v_o * w_out * (s_out - 0.5 * np.eye(5))],
                [wu * (s_in - np.eye(3)), v_o * wu * s_in @ k],
            ])
            worst = max(worst, np.linalg.norm(t, 2))
        return worst


# --- LQG ---------------------------------------------------------------------------------
def lqg(g_w, ts, q_out, r_u, w_process, v_meas):
    """A discrete LQG controller on the design model mapped back to z: state feedback
    minimizing Σ vᵀ Q v + r uᵀu, a Kalman filter with process noise at the plant input and
    white measurement noise, in predictor form (u[k] from x̂[k|k−1], so it needs no D term)."""
    a, b, c, d = from_w_plane(g_w.A, g_w.B, g_w.C, g_w.D, ts)
    n = a.shape[0]
    # the design model is balanced, so a small multiple of I weights every state alike
    q = c.T @ np.diag(q_out) @ c + 1e-9 * np.eye(n)
    r = r_u * np.eye(b.shape[1])
    x = sl.solve_discrete_are(a, b, 0.5 * (q + q.T), r)
    kf = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    # the Kalman filter is the dual problem (predictor gain L = A P Cᵀ (C P Cᵀ + V)⁻¹)
    w, v = w_process * b @ b.T + 1e-12 * np.eye(n), v_meas * np.eye(c.shape[0])
    pp = sl.solve_discrete_are(a.T, c.T, w, v)
    lf = a @ pp @ c.T @ np.linalg.inv(c @ pp @ c.T + v)
    # u = −K x̂, x̂⁺ = A x̂ + B u + L (v − C x̂ − D u)
    ak = a - b @ kf - lf @ c + lf @ d @ kf
    return ak, lf, -kf, np.zeros((b.shape[1], c.shape[0]))


# --- the controller file -----------------------------------------------------------------
def rows(m):
    return "[" + ",\n     ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in m) + "]"


def write_controller(path, k, ts, header):
    """A levsim controller file: the law as [state_space], discrete at ts, from the decoupled
    outputs to the decoupled inputs, the canceller and everything else at their defaults
    (docs/writing-your-own-controller.md)."""
    a, b, c, d = k
    poles = np.abs(np.linalg.eigvals(a)).max() if a.size else 0.0
    with open(path, "w", encoding="utf-8") as f:
        for line in header:
            f.write(f"# {line}\n")
        f.write(f"# {a.shape[0]} states, largest pole |z| = {poles:.9f} "
                f"({'stable' if poles < 1 else 'unstable'})\n")
        f.write("dac_limit_v = 10.0\n\n[state_space]\n")
        f.write('input = "decoupled"\noutput = "decoupled"\ndomain = "discrete"\n')
        f.write(f"ts_s = {ts!r}\n")
        for name, m in zip("abcd", (a, b, c, d)):
            f.write(f"{name} = {rows(m)}\n")
    return poles


# --- checks in levsim ----------------------------------------------------------------------
def check(levsim_bin, path):
    """`levsim margins` and a lockstep pulse experiment on the carrier engine."""
    m = json.loads(subprocess.run([levsim_bin, "margins", "--controller-config", path, "--json"],
                                  check=True, capture_output=True, text=True).stdout)
    out = {"input_margin": m["input"]["multi_loop"]["disk_margin"],
           "output_margin": m["output"]["multi_loop"]["disk_margin"],
           "spectral_radius": m["spectral_radius"]}
    run = subprocess.run([levsim_bin, "run", "--engine", "carrier", "--lockstep", "--no-record",
                          "--controller-config", path, "--json"],
                         check=True, capture_output=True, text=True)
    out["run"] = json.loads(run.stdout)
    return out


def exported(levsim_bin, path):
    """Any controller file as its discrete (A, B, C, D), through `levsim controller export`."""
    import tempfile
    import tomllib

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "k.toml")
        subprocess.run([levsim_bin, "controller", "export", "--controller-config", path, "-o", out],
                       check=True, capture_output=True)
        with open(out, "rb") as f:
            ss = tomllib.load(f)["state_space"]
    return tuple(np.array(ss[x], dtype=float).reshape(len(ss[x]), -1) for x in "abcd")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=".", help="where the controller files are written")
    ap.add_argument("--order", type=int, default=16, help="states kept by balanced truncation")
    ap.add_argument("--w-in", type=float, default=1.0, help="weight of S_i − I/2")
    ap.add_argument("--w-out", type=float, default=10.0, help="weight of S_o − I/2")
    ap.add_argument("--v-out", type=float, default=0.1, help="size of the output disturbance d_o")
    ap.add_argument("--k-u", type=float, default=0.03, help="high-frequency gain of W_u")
    ap.add_argument("--compare", nargs="*", default=[], metavar="FILE",
                    help="controller files (with --check) judged on the same H∞ criterion")
    ap.add_argument("--json", metavar="FILE", help="also the figures printed, as JSON")
    ap.add_argument("--side-optima", action="store_true",
                    help="also each side's best unstructured disk margin alone, for several ε")
    ap.add_argument("--check", metavar="LEVSIM", help="run the files through this levsim binary")
    args = ap.parse_args()

    model = levsim.Model()
    e = model.export()
    ts = e["ts"]
    full, g, err = design_model(e)
    print(f"design model: P̃ = M (P − P_ft) N, {full.nstates} states, minimal {g.nstates} "
          f"(relative error {err:.1e} over the band), in the w-plane")

    if args.side_optima:
        for side in ("input", "output"):
            values = []
            for eps in (1.0, 0.1, 0.03, 0.01):
                try:
                    values.append(f"ε {eps}: {1 / side_optimum(g, side, eps):.3f}")
                except RuntimeError:
                    values.append(f"ε {eps}: no solution (numerically)")
            print(f"best unstructured disk margin at the {side} alone, any controller: " + "; ".join(values))

    reference = Loop(e, (e["k_a"], e["k_b"], e["k_c"], e["k_d"]))
    ref = reference.figures()
    weights = (args.w_in, args.w_out, args.k_u, args.v_out)
    gamma, k_w = hinf_design(g, *weights[:3], ts, v_o=args.v_out)
    print(f"H∞: weights w_in {args.w_in}, w_out {args.w_out}, k_u {args.k_u}, v_out {args.v_out}; "
          f"optimal γ {gamma:.4f} (no stabilizing controller does better); "
          f"controller of {k_w.nstates} states")
    report = {"gamma_opt": gamma, "criterion": {"reference": reference.criterion(*weights)}, "designs": {}}
    for path in args.compare if args.check else []:
        report["criterion"][path] = Loop(e, exported(args.check, path)).criterion(*weights)
    for name, value in report["criterion"].items():
        print(f"    on the same criterion: {name} {value:.4f}")

    designs = {}
    for name, k_c in (("hinf-full", k_w), ("hinf", reduce_controller(k_w, args.order))):
        designs[name] = from_w_plane(k_c.A, k_c.B, k_c.C, k_c.D, ts)
    designs["lqg"] = lqg(g, ts, q_out=[1.0, 1.0, 1.0, 0.3, 0.3], r_u=1e-3, w_process=1e-2, v_meas=1e-4)

    os.makedirs(args.out_dir, exist_ok=True)
    command = (f"python3 python/examples/hinf.py --order {args.order} --w-in {args.w_in} --w-out {args.w_out} "
               f"--v-out {args.v_out} --k-u {args.k_u}")
    for name, k in designs.items():
        loop = Loop(e, k)
        radius, fig, crit = loop.radius(), loop.figures(), loop.criterion(*weights)
        summary = (f"closed-loop spectral radius {radius:.7f}; unstructured disk margins input "
                   f"{fig['input_unstructured']:.3f}, output {fig['output_unstructured']:.3f}; "
                   f"σ̄(K S_o) above 200 Hz {fig['effort'] / ref['effort']:.2f} × the reference's; "
                   f"H∞ criterion {crit:.4f} (optimum {gamma:.4f})")
        max_pole = float(np.abs(np.linalg.eigvals(k[0])).max())
        report["designs"][name] = {"states": k[0].shape[0], "max_pole": max_pole, "radius": radius,
                                   "criterion": crit, "effort_ratio": fig["effort"] / ref["effort"], **fig}
        print(f"{name}: {k[0].shape[0]} states, max |pole| {max_pole:.7f}; {summary}")
        if radius >= 1.0:
            raise SystemExit(f"{name}: the closed loop on the full sampled plant is unstable")
        if name == "hinf-full":
            continue  # the reduced controller is the one written
        path = os.path.join(args.out_dir, f"controller-{name}.toml")
        write_controller(path, k, ts, [f"{command} ({name}): u = K v, discrete at the plant's period", summary])
        print(f"    → {path}")
        report["designs"][name]["file"] = path
        if args.check:
            c = check(args.check, path)
            report["designs"][name]["check"] = c
            print(f"    levsim margins: input {c['input_margin']:.3f}, all outputs {c['output_margin']:.3f}; "
                  f"lockstep carrier run: peaks " + ", ".join(
                      f"{q} {c['run'][q]['peak']:.3g}" for q in ("z_um", "theta_urad", "phi_urad", "x_um", "y_um"))
                  + f"; touched: {c['run']['touched']}")

    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
