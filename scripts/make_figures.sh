#!/usr/bin/env bash
# Regenerates the committed figures under docs/figures/ (PNG + the CSV behind each).
#
#   scripts/make_figures.sh            # model figures, and the recording figure if
#                                      # recordings/example-pulse.mcap exists
#   MAKE_EXAMPLE=1 scripts/make_figures.sh
#                                      # also writes the recording figure from an in-process
#                                      # lockstep pulse run when that file is missing
#
# Builds with `cargo build --release`; set CARGO_TARGET_DIR / CARGO_BUILD_JOBS as you like.
set -euo pipefail
cd "$(dirname "$0")/.."
out=docs/figures
mkdir -p "$out"
cargo build --release --quiet --bin levsim --example pulse_recording
target="${CARGO_TARGET_DIR:-target}/release"

"$target/levsim" model --no-gain-intervals --plots "$out" >/dev/null

rec=recordings/example-pulse.mcap
if [[ -f "$rec" ]]; then
    "$target/levsim" plot "$rec" -o "$out/fig10_pulse.png"
    # the example is a lockstep run: its turnaround is not a real-time figure
    rm -f "$out/fig10_pulse_latency.png" "$out/fig10_pulse_latency.csv"
elif [[ "${MAKE_EXAMPLE:-0}" == 1 ]]; then
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    "$target/examples/pulse_recording" "$tmp/example-pulse.mcap" 6
    "$target/levsim" plot "$tmp/example-pulse.mcap" -o "$out/fig10_pulse.png"
    # an in-process run has no /status (no real-time loop): no latency figure
    rm -f "$out/fig10_pulse_latency.png" "$out/fig10_pulse_latency.csv"
else
    echo "make_figures: $rec not found: skipping the recording figure (MAKE_EXAMPLE=1 makes one in-process)"
fi
ls -l "$out"

# the turnaround latency of a real-time run (the example recording is lockstep)
tmp_rt=$(mktemp -d)
"$target/levsim" run --duration 6 --instance figures-$$ --record "$tmp_rt/realtime.mcap" >/dev/null
"$target/levsim" plot "$tmp_rt/realtime.mcap" -o "$out/realtime_pulse.png"
rm -f "$out/realtime_pulse.csv" "$out/fig10_pulse.csv"
rm -rf "$tmp_rt"
