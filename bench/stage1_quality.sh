#!/usr/bin/env bash
# Stage 1 quality on synth scenes (medium difficulty): 3 seeds with 4 cameras, plus 3 and 6
# cameras. Prints one line per run; results go to docs/BENCHMARKS.md.
#   bash bench/stage1_quality.sh [preset] [outdir]
set -euo pipefail
preset=${1:-fast}
out=${2:-out/stage1_quality}
bin=target/release/unifusion
mkdir -p "$out"
run() { # name, synth args...
  local name=$1; shift
  [ -f "$out/$name/scene/scene.json" ] || $bin synth --out "$out/$name/scene" --difficulty medium "$@" > /dev/null
  /usr/bin/time -f "%e s wall" $bin align --scene "$out/$name/scene" --out "$out/$name/align" --preset "$preset" 2>&1 | sed "s/^/$name: /"
}
run seed0 --seed 0
run seed1 --seed 1
run seed2 --seed 2
run cams3 --seed 0 --cams 3 --test-cams 3
run cams6 --seed 0 --cams 6 --test-cams 6
