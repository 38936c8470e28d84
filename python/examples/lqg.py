"""An LQG tilt controller designed with python-control from levsim's model, closed on the
carrier-level plant, beside the reference controller (README, "From Python").

The φ loop of the reference controller (G_φ with the lateral loop G_x around it, Fig. 8) is
replaced by one LQG regulator from [v_φ, v_x] to u_φ; z and θ keep the reference loops.
The design model is the decoupled plant the controller sees, M(P − P_ft)N from u_φ to
[v_φ, v_x], reduced to its slow modes (the fast stable ones kept as their DC gain). The
script checks the closed loop on the full 74-state model, then runs the paper's pulse
experiment on the carrier engine with both controllers and plots φ and x.

    python3 python/examples/lqg.py [--engine carrier] [--seconds 6] [--plot lqg.png]
"""
import argparse

import numpy as np
import scipy.linalg as sl

import control
import levsim

ap = argparse.ArgumentParser()
ap.add_argument("--engine", default="carrier")
ap.add_argument("--seconds", type=float, default=6.0)
ap.add_argument("--plot", default="lqg-pulse.png")
args = ap.parse_args()

model = levsim.Model()
e = model.export()
ts, M, N = e["ts"], e["m"], e["n"]

# --- the design model: u_φ → [v_φ, v_x] of M(P − P_ft)N with the z and θ loops closed ---
# (the reference loops; the φ loop's states, which the LQG replaces, are left out). With θ
# open, u_φ alone would have to stabilize the nearly repeated tilt pair (7.0034 and 6.9973
# rad/s, both φ and θ), and the gains that takes destabilize the unmodelled fast dynamics.
ka, kb, kc, kd = e["k_a"], e["k_b"], e["k_c"], e["k_d"]
other = np.flatnonzero(kb[:, 1] == 0)  # the states of G_z and G_θ (G_φ's see v_φ)
ka_o, kb_o = ka[np.ix_(other, other)], kb[other]
kc_o, kd_o = kc[np.ix_([0, 2], other)], kd[[0, 2]]
Ap = sl.block_diag(e["phi"], e["phi_ft"])
G = np.vstack([e["gamma"], e["gamma_ft"]]) @ N
Cv = M @ np.hstack([e["c"], -e["c_ft"]])
Gzt = G[:, [0, 2]]
A = np.block([[Ap + Gzt @ kd_o @ Cv, Gzt @ kc_o], [kb_o @ Cv, ka_o]])
B = np.vstack([G[:, [1]], np.zeros((len(other), 1))])
C = np.hstack([Cv[[1, 3]], np.zeros((2, len(other)))])
_, (scale, _) = sl.matrix_balance(A, permute=False, separate=True)
A, B, C = A * (1 / scale)[:, None] * scale[None, :], B / scale[:, None], C * scale[None, :]

# reduction to the slow modes that u_φ reaches and [v_φ, v_x] see (modal gains from the
# left and right eigenvectors), by an ordered real Schur form and a Sylvester equation that
# decouples them; the rest (fast and stable) only contributes its DC gain
lam, vl, vr = sl.eig(A, left=True, right=True)
s = np.log(lam.astype(complex)) / ts
gain = np.array([np.linalg.norm(C @ vr[:, i]) * abs(vl[:, i].conj() @ B[:, 0]) / abs(vl[:, i].conj() @ vr[:, i]) / abs(1 - lam[i])
                 for i in range(len(lam))])
slow = np.abs(s) < 2 * np.pi * 20
chosen = lam[slow & (gain > 1e-6 * gain[slow].max())]


def is_chosen(re, im):
    return bool(np.min(np.abs(chosen - complex(re, im))) < 1e-9)


T, Z, k = sl.schur(A, output="real", sort=is_chosen)
ZB, CZ = Z.T @ B, C @ Z
X = sl.solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
Ar, Br, Cr = T[:k, :k], ZB[:k] - X @ ZB[k:], CZ[:, :k]
A22, B2, C2 = T[k:, k:], ZB[k:], CZ[:, k:] + CZ[:, :k] @ X
D = C2 @ np.linalg.solve(np.eye(A22.shape[0]) - A22, B2)
design = control.ss(Ar, Br, Cr, D, ts)
print(f"design model: {Ar.shape[0]} states, poles (rad/s): "
      + ", ".join(f"{p:.3f}" for p in np.sort_complex(np.log(np.linalg.eigvals(Ar).astype(complex)) / ts)))

# --- LQG: penalize v_φ and v_x, a Kalman filter on [v_φ, v_x] -------------------------------
Qx = Cr.T @ np.diag([1.0, 0.3]) @ Cr
Qx = 0.5 * (Qx + Qx.T) + 1e-9 * np.eye(Ar.shape[0])
K, _, _ = control.dlqr(Ar, Br, Qx, np.array([[3e-4]]))
L, _, _ = control.dlqe(Ar, Br, Cr, np.array([[1e-2]]), np.diag([1e-6, 1e-6]))
K, L = np.asarray(K), np.asarray(L)


class Controller:
    """The reference controller in Python, with the φ loop replaced by the LQG (or not)."""

    def __init__(self, lqg: bool):
        self.lqg = lqg
        if lqg:
            # G_z and G_θ only; u_φ comes from the LQG
            self.ka, self.kb = ka_o, kb_o
            self.kc = np.vstack([kc_o[0], np.zeros(len(other)), kc_o[1]])
            self.kd = np.vstack([kd_o[0], np.zeros(5), kd_o[1]])
        else:
            self.ka, self.kb, self.kc, self.kd = ka, kb, kc, kd
        self.xk = np.zeros(self.ka.shape[0])
        self.xe = np.zeros(Ar.shape[0])
        # feedthrough FIR: the first 40 Markov parameters of P_ft
        h, g = [], e["gamma_ft"]
        for _ in range(40):
            h.append(e["c_ft"] @ g)
            g = e["phi_ft"] @ g
        self.h = np.array(h)  # (40, 6, 4)
        self.hist = np.zeros((40, 4))

    def __call__(self, seq: int, zeta: np.ndarray) -> np.ndarray:
        t = seq * ts
        v = M @ (zeta - e["zeta_trim"] - np.einsum("kij,kj->i", self.h, self.hist))
        y = self.kc @ self.xk + self.kd @ v  # [u_z, u_φ, u_θ] of the reference loops
        self.xk = self.ka @ self.xk + self.kb @ v
        u3 = np.array(y)
        if self.lqg:
            # predictor form: u_φ = −K x̂[k|k−1], x̂⁺ = Ar x̂ + Br u_φ + L(y − Cr x̂ − D u_φ)
            yv = np.array([v[1], v[3]])
            u_phi = float((-K @ self.xe)[0])
            self.xe = Ar @ self.xe + Br[:, 0] * u_phi + L @ (yv - Cr @ self.xe - D[:, 0] * u_phi)
            u3[1] = u_phi
        # the paper's pulses: 0.2 V for 50 ms on z at 0.2 s, φ at 2.2 s, θ at 4.2 s
        for start, ch in ((0.2, 0), (2.2, 1), (4.2, 2)):
            if start <= t < start + 0.05:
                u3[ch] += 0.2
        u = np.clip(e["u_bar"] + N @ u3, -10, 10)
        self.hist = np.roll(self.hist, 1, axis=0)
        self.hist[0] = u - e["u_bar"]
        return u


def closed_loop_radius(ctrl: "Controller") -> float:
    """Spectral radius of the full-order closed loop (the canceller = P_ft exactly)."""
    a_c, b_c, c_c, d_c = ctrl.ka, ctrl.kb, ctrl.kc, ctrl.kd
    if ctrl.lqg:
        # the predictor-form LQG from y = [v_φ, v_x] to u_φ, beside G_z and G_θ
        nr, nk = Ar.shape[0], a_c.shape[0]
        sel = np.zeros((2, 5))
        sel[0, 1], sel[1, 3] = 1, 1
        a_c = sl.block_diag(a_c, Ar - Br @ K - L @ Cr + L @ D @ K)
        b_c = np.vstack([b_c, L @ sel])
        c_c = np.hstack([c_c, np.zeros((3, nr))])
        c_c[1, nk:] = -K[0]
    top = np.hstack([Ap + G @ d_c @ Cv, G @ c_c])
    bot = np.hstack([b_c @ Cv, a_c])
    return max(abs(np.linalg.eigvals(np.vstack([top, bot]))))


radius = {name: closed_loop_radius(Controller(lqg)) for name, lqg in (("reference", False), ("LQG tilt", True))}
for name, r in radius.items():
    print(f"closed-loop spectral radius, {name}: {r:.7f}")
if radius["LQG tilt"] >= 1.0:
    raise SystemExit("the LQG closed loop is unstable on the full model")

ticks = int(round(args.seconds / ts))
runs = {}
for name, lqg in (("reference", False), ("LQG tilt", True)):
    plant = levsim.Plant(args.engine)
    runs[name] = plant.run(Controller(lqg), ticks)
    q = runs[name]["q"]
    du = np.abs(runs[name]["u"] - e["u_bar"]).max()
    print(f"{name}: peak |φ| {np.abs(q[:, 4]).max() * 1e6:.2f} µrad, peak |x| {np.abs(q[:, 0]).max() * 1e6:.2f} µm, "
          f"peak |u − ū| {du:.3f} V")
ref = levsim.Plant(args.engine).run(levsim.ReferenceController(), ticks)
print(f"the Python reference controller against the Rust one: max |Δφ| "
      f"{np.abs(ref['q'][:, 4] - runs['reference']['q'][:, 4]).max():.2e} rad")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed: no figure")
else:
    t = np.arange(ticks) * ts
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, r in runs.items():
        ax[0].plot(t, r["q"][:, 4] * 1e6, label=name)
        ax[1].plot(t, r["q"][:, 0] * 1e6, label=name)
    ax[0].set_ylabel("φ (µrad)")
    ax[1].set_ylabel("x (µm)")
    ax[1].set_xlabel("time (s)")
    ax[0].legend()
    ax[0].set_title(f"Pulse experiment on the {args.engine} engine: reference φ loop vs LQG")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=110)
    print(f"wrote {args.plot}")
