#!/usr/bin/env bash
# Regenerates recordings/example-pulse.mcap: the paper's pulse experiment (6 s, lockstep,
# sampled engine, reference controller), with ζ and u at full rate and truth/telemetry on
# 250 Hz /viz channels so the file stays under 5 MB. It stays in JSON (readable as text, and
# the test that older JSON recordings still read); --recorder-arg=--zstd-level=3 is the level
# it was first written with.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bins
target/release/levsim run --lockstep --duration 6 --instance example-$$ \
  --record recordings/example-pulse.mcap --encoding json --recorder-arg=--zstd-level=3 \
  --recorder-arg=--viz-rate-hz=250 --recorder-arg=--exclude=truth,controller
target/release/levsim info recordings/example-pulse.mcap
