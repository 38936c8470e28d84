#!/usr/bin/env python3
"""Independent check of `levsim margins`: loop-at-a-time disk margins by a direct frequency
sweep, from `levsim model --export` alone (numpy only).

P~(z) = M C (zI - Phi)^-1 Gamma N - M C_ft (zI - Phi_ft)^-1 Gamma_ft N   (5x3)
K(z)  = k_c (zI - k_a)^-1 k_b + k_d                                    (3x5, u = K v)
Input side:  S = (I - K P~)^-1;  output side: S = (I - P~ K)^-1.
Balanced disk margin of channel j (skew 0): alpha_j = 1 / max_w |S_jj - 1/2|.

usage: disk_margin_sweep.py EXPORT.json [POINTS]  -> JSON {"input": [...], "output": [...]}
"""
import json
import sys

import numpy as np


def response(phi, gamma, c, z):
    n = phi.shape[0]
    return c @ np.linalg.solve(z * np.eye(n) - phi, gamma)


def main():
    doc = json.load(open(sys.argv[1]))
    points = int(sys.argv[2]) if len(sys.argv) > 2 else 20000
    a = {k: np.array(doc[k], dtype=float) for k in
         ["phi", "gamma", "c", "phi_ft", "gamma_ft", "c_ft", "m", "n", "k_a", "k_b", "k_c", "k_d"]}
    ts = doc["ts"]
    w = np.exp(np.linspace(np.log(2 * np.pi * 1e-5), np.log((1 - 1e-9) * np.pi / ts), points))
    peak_in = np.zeros(3)
    peak_out = np.zeros(5)
    for wk in w:
        z = np.exp(1j * wk * ts)
        p = a["m"] @ (response(a["phi"], a["gamma"], a["c"], z)
                      - response(a["phi_ft"], a["gamma_ft"], a["c_ft"], z)) @ a["n"]
        k = response(a["k_a"], a["k_b"], a["k_c"], z) + a["k_d"]
        s_in = np.linalg.inv(np.eye(3) - k @ p)
        s_out = np.linalg.inv(np.eye(5) - p @ k)
        peak_in = np.maximum(peak_in, np.abs(np.diag(s_in) - 0.5))
        peak_out = np.maximum(peak_out, np.abs(np.diag(s_out) - 0.5))
    print(json.dumps({"input": list(1 / peak_in), "output": list(1 / peak_out)}))


if __name__ == "__main__":
    main()
