#!/usr/bin/env bash
# Build times of a levsim checkout (docs/performance.md, "Build times"): `cargo build
# --release` from scratch in its own target directory, then after touching each FILE.
# usage: scripts/build_times.sh CHECKOUT FILE...   (FILE relative to CHECKOUT)
set -u
dir=$1; shift
cd "$dir"
target="$dir/target-build-times"
rm -rf "$target"
t() {
  local s e
  s=$(date +%s.%N)
  CARGO_TARGET_DIR=$target cargo build --release -q
  e=$(date +%s.%N)
  python3 -c "print(f'{$e - $s:.1f} s')"
}
echo "from scratch: $(t)"
for f in "$@"; do
  touch "$f"
  echo "after touching $f: $(t)"
done
