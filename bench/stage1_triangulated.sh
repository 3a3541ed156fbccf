#!/bin/bash
# Stage 1 with the triangulated reference over 3 / 4 / 6 training cameras (seed 1), fast preset
# at 1500 iterations, order_surface_share 0.5 (the fast preset) against 1 (the paper's gradient).
# Run from a scratch folder (it writes c3/, c4/, c6/ and exact.toml there); UNIFUSION names the binary.
U=${UNIFUSION:-unifusion}
printf 'order_surface_share = 1.0\n' > exact.toml
for n in 3 4 6; do
  $U synth --out c$n/scene --seed 1 --cams $n > /dev/null 2>&1
  $U prepare --scene c$n/scene --reference triangulate 2>&1 | grep -o '"points_matched":[0-9]*'
  $U align --scene c$n/scene --out c$n/half --preset fast --iters 1500 --force 2>&1 | grep '^AbsRel' | sed "s/^/cams $n share 0.5: /"
  $U align --scene c$n/scene --out c$n/exact --preset fast --iters 1500 --config exact.toml --force 2>&1 | grep '^AbsRel' | sed "s/^/cams $n share 1.0: /"
done
