#!/usr/bin/env bash
# Instructions per Riccati solve (callgrind) for the benchmark's IMM case: cold (riccati/n4_f64),
# warm (riccati/n4_f64_warm, the Refiner along the stroke), warm_newton and warm_default
# (refine_care), the controller ticks of tick/every_tick_f64 and tick/warm_f64 (tick_every,
# tick_warm), riccati/n8_f64's N = 8 problem (n8), riccati/min_rho_n4's bisection for rho*
# (min_rho, instructions per bisection), and one whole vd1 every-tick run. Needs valgrind.
#   scripts/profile_riccati.sh [reps]     (default 10000 solves per mode)
set -euo pipefail
cd "$(dirname "$0")/.."
REPS=${1:-10000}
cargo build --release --example riccati_profile
BIN=${CARGO_TARGET_DIR:-target}/release/examples/riccati_profile
OUT=$(mktemp -d)
count() { valgrind --tool=callgrind --callgrind-out-file="$OUT/cg" "$BIN" "$@" 2>&1 | sed -n 's/.*Collected : //p'; }
for mode in cold warm warm_newton warm_default tick_every tick_warm n8 min_rho; do
    # The same mode with no repetition as the baseline: its set-up (the design point's cold
    # solve, the stroke's linearisations) is not counted.
    base=$(count "$mode" 0)
    total=$(count "$mode" "$REPS")
    echo "$mode: $(( (total - base) / REPS )) instructions per solve"
done
total=$(valgrind --tool=callgrind --callgrind-out-file="$OUT/vd1" "$BIN" vd1 2>&1 | sed -n 's/.*Collected : //p')
echo "vd1 every-tick run: $total instructions"
rm -rf "$OUT"
