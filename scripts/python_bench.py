"""Benchmarks of the Python package (README, "From Python"): python3 scripts/python_bench.py"""
import json
import time
from pathlib import Path

import numpy as np

import levsim

EXAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "example-pulse.mcap"


def best(f, repeat=5):
    t = []
    for _ in range(repeat):
        s = time.perf_counter()
        f()
        t.append(time.perf_counter() - s)
    return min(t)


p = levsim.Plant("sampled")
u = [1.77] * 4
n = 20000
step = best(lambda: [p.step(u) for _ in range(n)], 3) / n
build = best(lambda: levsim.Plant("sampled"), 3)
plants = [levsim.Plant("sampled") for _ in range(6)]
cmds = np.full((30000, 4), 1.77)
sim = best(lambda: plants.pop().simulate(cmds), 3)
ctrl = [levsim.ReferenceController() for _ in range(3)]
ref = best(lambda: plants.pop().run(ctrl.pop(), 30000), 3)
ours = best(lambda: levsim.read_recording(EXAMPLE), 3)


def official():
    from mcap.reader import make_reader

    out = {}
    with open(EXAMPLE, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            out.setdefault(ch.topic, []).append(json.loads(msg.data))
    return out


theirs = best(official, 3)
print(f"Plant('sampled') construction (trim and linearization): {build * 1e3:.0f} ms")
print(f"Plant('sampled').step: {step * 1e6:.2f} µs per call")
print(f"Plant('sampled').simulate, 30 000 ticks: {sim * 1e3:.1f} ms")
print(f"Plant('sampled').run(ReferenceController(), 30 000): {ref * 1e3:.1f} ms")
print(f"read_recording(example, all topics): {ours * 1e3:.0f} ms; official mcap reader + json: {theirs * 1e3:.0f} ms ({theirs / ours:.1f}×)")
