#!/usr/bin/env python3
"""Recording size and Python read time per encoding (docs/recording.md, README "Performance").

For each encoding, records the paper's 6 s pulse experiment in lockstep with all topics at
5 kHz (`levsim run --lockstep --encoding E --zstd-level L`), then reads the file back:
  - with the levsim package's `read_recording` (numpy columns, decoded in Rust);
  - with the official `mcap` reader and the official decoders: `json.loads` for json, and
    `mcap_protobuf`'s DecoderFactory for protobuf (every message decoded).
Each read is timed 3 times; the median is printed. Needs `levsim` on PATH or LEVSIM_BIN, and
the Python packages levsim, mcap and mcap-protobuf-support.

usage: scripts/encoding_bench.py [--levels 3,6,9] [--engine sampled]
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

import levsim
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def official_read(path):
    factory, decoders, n = DecoderFactory(), {}, 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                json.loads(message.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                decoders[channel.id](message.data)
            n += 1
    return n


def median_time(fn, reps=3):
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", default="6")
    ap.add_argument("--engine", default="sampled")
    a = ap.parse_args()
    exe = os.environ.get("LEVSIM_BIN", "levsim")
    with tempfile.TemporaryDirectory() as d:
        for enc in ("json", "protobuf"):
            for level in a.levels.split(","):
                path = os.path.join(d, f"{enc}-{level}.mcap")
                subprocess.run(
                    [exe, "run", "--lockstep", "--engine", a.engine, "--encoding", enc,
                     f"--recorder-arg=--zstd-level={level}", "--instance",
                     f"encbench{os.getpid()}", "--record", path],
                    check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                size = os.path.getsize(path)
                ours = median_time(lambda: levsim.read_recording(path))
                theirs = median_time(lambda: official_read(path))
                print(f"{enc:<9} zstd {level:>2}: {size / 6e6:.3f} MB/s ({size} bytes for 6 s); "
                      f"levsim.read_recording {ours * 1e3:.0f} ms; "
                      f"official mcap reader + decoder {theirs * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
