#!/usr/bin/env bash
# Drive firmware (issue 7): builds examples/firmware for thumbv7em-none-eabihf, runs it under
# QEMU mps2-an386 with -icount shift=0, reports flash and RAM, compares its velocity RMSE with
# the host f64 run of the same scenario (examples/firmware_reference.rs) and checks the budgets.
# Installs what it needs. Exits non-zero on any failure. Full report: target/firmware-report.txt
#
# Three images, each built, run and held to the flash and stack budgets on its own (issue 20:
# next to the Riccati solver the constrained tracker exceeds the 96 KiB controller + plant
# budget of one image; examples/firmware/README.md, "Images"):
#   main         default features (tracker): frozen_gain, every_tick, warm, estimating
#   constrained  --no-default-features --features constrained: frozen_gain, constrained
#   cycle        --no-default-features --features cycle: frozen_gain, cycle (issue 21: the
#                injection cycle, CycleController20 on InjectionPlant until Phase::Done)
#
# Environment: IMM_MACHINE (the machine file both the firmware, at build time, and the host
# reference, at run time, read: axis, control period, designs; a relative path is resolved
# against the repository root; default machines/default.toml; examples/firmware/README.md,
# "Machine"), QEMU_TIMEOUT (s, default 120), HOST_PROFILE (cargo profile of the host
# reference, default dev), FW_FEATURES (cargo features of one firmware image instead of the
# three, added to the default features, e.g. "constrained" for every policy in one image,
# over the flash budget), FW_TARGET_DIR (below), TOL_REL, TOL_ABS, TOL_F32 (below).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
FW=$ROOT/examples/firmware
# Honours CARGO_TARGET_DIR (as cargo does) for the firmware build and the host reference;
# FW_TARGET_DIR, if set, is the firmware's own (default: CARGO_TARGET_DIR, else
# examples/firmware/target). Each image's ELF is copied next to the build's as
# imm-firmware-<image>.
FW_TARGET_DIR=${FW_TARGET_DIR:-${CARGO_TARGET_DIR:-$FW/target}}
ELF=$FW_TARGET_DIR/thumbv7em-none-eabihf/release/imm-firmware
REPORT=$ROOT/target/firmware-report.txt
QEMU_TIMEOUT=${QEMU_TIMEOUT:-120}
HOST_PROFILE=${HOST_PROFILE:-dev}
FW_FEATURES=${FW_FEATURES:-}
if [ -n "$FW_FEATURES" ]; then
    IMAGES=("custom|--features $FW_FEATURES")
else
    IMAGES=("main|" "constrained|--no-default-features --features constrained"
        "cycle|--no-default-features --features cycle")
fi
# The host reference is built as `cargo test --workspace` (scripts/test.sh) builds it, so that
# it is already compiled there (a feature set of its own would recompile faer and the rest).

# Two comparisons of rmse_v per policy (justification: examples/firmware/README.md,
# "Host comparison"):
# 1. target f32 vs host f64, |diff| <= TOL_ABS + TOL_REL * host_f64. The f32 run differs from the
#    f64 one mainly through the simulated plant: the RK4 position update adds ~1e-5 m per step
#    to y ~ 0.075 m, whose f32 ulp is 7.5e-9 m, so rounding drifts y by ~2e-5 m over 18,200
#    steps; the gain ratio K3/K4 = 30/174 turns that into ~3e-6 m/s of velocity error. Measured
#    effect on rmse_v: 2.3e-7 m/s (6.5 %) for the frozen gain. TOL_ABS = 5e-7 m/s covers the
#    plant's share with a 2x margin, TOL_REL = 5 % the controller's own f32 rounding.
#    The cycle (policy cycle) runs controller and plant in f32 against both in f64: measured
#    |diff| 1.7e-7 m/s on a fill RMSE of 1.6e-4 m/s (0.11 %), inside TOL_REL.
# 2. target f32 vs host f32, relative TOL_F32 = 1e-4: same IEEE-754 operations in the same order
#    (no fast-math, no FMA contraction), so the runs agree to the printed digits (measured:
#    identical); this is the tight check that the port (gain, timing, reference, start) is right.
TOL_REL=${TOL_REL:-0.05}
TOL_ABS=${TOL_ABS:-5e-7}
TOL_F32=${TOL_F32:-1e-4}
# Budgets of issue 7.
BUDGET_EVERY_TICK=120000  # instructions per controller tick, every-tick Riccati re-solve
BUDGET_WARM=25000         # warm policy; the frozen-gain baseline is held to the same budget
BUDGET_CONSTRAINED=60000  # constrained policy (issue 20): observer, 21 references, ADMM
BUDGET_CYCLE=60000        # cycle policy (issue 21): the constrained tick, melt model, hold loop
BUDGET_FLASH=$((96 * 1024))
BUDGET_STACK=$((16 * 1024))

kib() { awk -v b="$1" 'BEGIN { printf "%.1f", b / 1024 }'; }
step() { printf '\n==> %s\n' "$*"; }
FAILS=()
fail() { FAILS+=("$*"); printf 'FAIL: %s\n' "$*"; }

step "toolchain"
rustup target add thumbv7em-none-eabihf
if ! command -v qemu-system-arm >/dev/null || ! command -v arm-none-eabi-size >/dev/null; then
    SUDO=""
    if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
    $SUDO apt-get update
    $SUDO apt-get install -y qemu-system-arm binutils-arm-none-eabi
fi
qemu-system-arm --version | head -n 1

mkdir -p "$(dirname "$REPORT")"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
RESULTS=$TMP/results       # "<image> RESULT policy=..." of every image
: >"$RESULTS"
MACHINES=$TMP/machines     # "<image> MACHINE hash=... ts=... name=..." of every image
: >"$MACHINES"
IMG_SUMMARY=()             # one line per image: flash, controller + plant, stack, RAM
REPORT_IMAGES=$TMP/report  # firmware output and size of every image, for the report
: >"$REPORT_IMAGES"

# image NAME CARGO_ARGS: build, run, size and the image's budgets (flash, stack, exit status).
image() {
    local name=$1 args=$2 out=$TMP/fw-$1.out elf=$ELF-$1 rc
    step "image $name: build firmware (release: opt-level 3, fat LTO, 1 codegen unit, panic = abort; cargo build --release $args)"
    # shellcheck disable=SC2086 # the arguments are words
    (cd "$FW" && CARGO_TARGET_DIR="$FW_TARGET_DIR" cargo build --release $args)
    cp "$ELF" "$elf"

    step "image $name: run under QEMU (timeout ${QEMU_TIMEOUT} s)"
    set +e
    timeout "$QEMU_TIMEOUT" qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
        -semihosting-config enable=on,target=native -icount shift=0,align=off,sleep=off \
        -kernel "$elf" </dev/null >"$out" 2>&1
    rc=$?
    set -e
    cat "$out"
    if [ "$rc" = 124 ]; then
        fail "$name: firmware timed out after ${QEMU_TIMEOUT} s"
    elif [ "$rc" != 0 ]; then
        fail "$name: firmware exit status $rc (internal check mask, see src/main.rs CHECK_*; 101 = panic)"
    fi
    grep '^RESULT ' "$out" | sed "s/^/$name /" >>"$RESULTS" || true
    grep '^MACHINE ' "$out" | sed "s/^/$name /" >>"$MACHINES" || true

    step "image $name: size (arm-none-eabi-size -A)"
    local SIZES TEXT RODATA DATA BSS UNINIT VT PEAK FLASH CTRL_PLANT FMT_BYTES REST_BYTES RAM SIZE_REPORT
    SIZES=$(arm-none-eabi-size -A "$elf")
    sec() { awk -v s="$1" '$1==s {print $2; f=1} END {if (!f) print 0}' <<<"$SIZES"; }
    TEXT=$(sec .text); RODATA=$(sec .rodata); DATA=$(sec .data); BSS=$(sec .bss)
    UNINIT=$(sec .uninit); VT=$(sec .vector_table)
    PEAK=$(awk -F'peak_bytes=' '/^STACK /{print $2}' "$out")
    PEAK=${PEAK:-0}
    FLASH=$((TEXT + RODATA + DATA))
    # Flash of the controller and plant code alone (the budget of issue 7), by symbol: LTO
    # inlines the plant and the reference into the closed loop `run_with` (one function for
    # every policy, over `dyn TickController`), so that function is counted whole (it also
    # holds the few SysTick reads of the measurement; the cycle's loop `cycle_loop` likewise),
    # and so are the controller adapters
    # (`imm_firmware::tracker`, `imm_firmware::scenario`, `imm_firmware::cycle`, e.g. `<FrozenGain as
    # TickController>::update`). What LTO inlines into `main` (the constructors from stored
    # constants, with_gains / with_cache) counts as rest.
    read -r CTRL_PLANT FMT_BYTES REST_BYTES <<<"$(arm-none-eabi-nm -S -C "$elf" | awk '
        function hex(s,   i, v) { v = 0; s = tolower(s)
            for (i = 1; i <= length(s); i++) v = v * 16 + index("0123456789abcdef", substr(s, i, 1)) - 1
            return v }
        NF >= 4 && $3 ~ /^[tTrRdD]$/ {
            n = $0; sub(/^[^ ]+ [^ ]+ [^ ]+ /, "", n); z = hex($2)
            if (n ~ /^<?(imm_core|nalgebra|simba|num_traits|libm|compiler_builtins)/ ||
                n ~ /^<?imm_firmware::(run_with|cycle_loop|tracker|scenario|cycle)/ || n ~ /^__aeabi_/) cp += z
            else if (n ~ /fmt|flt2dec|bignum|semihosting|hprint|Formatter|panic|hio/) fm += z
            else ot += z }
        END { print cp + 0, fm + 0, ot + 0 }')"
    RAM=$((DATA + BSS + UNINIT + PEAK))
    SIZE_REPORT=$(
        printf '%s\n' "$SIZES" | awk 'NR<=2 || $1 ~ /^\.(vector_table|text|rodata|data|bss|uninit)$/'
        printf 'flash = .text + .rodata + .data = %d + %d + %d = %d bytes (%s KiB; + .vector_table %d)\n' \
            "$TEXT" "$RODATA" "$DATA" "$FLASH" "$(kib "$FLASH")" "$VT"
        printf 'RAM   = .data + .bss + .uninit + peak stack = %d + %d + %d + %d = %d bytes (%s KiB)\n' \
            "$DATA" "$BSS" "$UNINIT" "$PEAK" "$RAM" "$(kib "$RAM")"
        D_SYMS=$(arm-none-eabi-nm "$elf" | awk '$3 ~ /^__aeabi_(d|[a-z0-9]*2d|d2)/ || $3 ~ /^__(add|sub|mul|div)df3$/ {print $3}' | sort -u | tr '\n' ' ')
        printf 'f64 soft-float symbols linked: %s\n' "${D_SYMS:-none}"
        printf 'controller + plant code (symbols of imm_core, nalgebra, simba, num_traits, libm, the\n'
        printf '  closed loops run_with/cycle_loop, the adapters tracker/scenario/cycle, compiler builtins): %d bytes (%s KiB);\n  core::fmt and' \
            "$CTRL_PLANT" "$(kib "$CTRL_PLANT")"
        printf ' semihosting printing: %d bytes; rest (main, cortex-m-rt, vectors): %d bytes\n' "$FMT_BYTES" "$REST_BYTES"
    )
    printf '%s\n' "$SIZE_REPORT"
    {
        echo "## image $name (cargo build --release $args): firmware output (exit status $rc)"
        cat "$out"
        echo
        echo "## image $name: size"
        printf '%s\n' "$SIZE_REPORT"
        echo
    } >>"$REPORT_IMAGES"

    [ "$CTRL_PLANT" -le "$BUDGET_FLASH" ] ||
        fail "$name: controller + plant flash $CTRL_PLANT bytes > $BUDGET_FLASH"
    [ "$PEAK" -gt 0 ] || fail "$name: no peak stack reported"
    [ "$PEAK" -le "$BUDGET_STACK" ] || fail "$name: peak stack $PEAK bytes > $BUDGET_STACK"
    IMG_SUMMARY+=("$(printf 'image %-11s flash %d B (%s KiB) whole firmware, %d B (%s KiB) controller + plant (budget %d)  peak stack %d B (budget %d)  RAM %d B' \
        "$name" "$FLASH" "$(kib "$FLASH")" "$CTRL_PLANT" "$(kib "$CTRL_PLANT")" "$BUDGET_FLASH" "$PEAK" "$BUDGET_STACK" "$RAM")")
}

step "machine: ${IMM_MACHINE:-machines/default.toml} (IMM_MACHINE; relative to the repository root)"
for img in "${IMAGES[@]}"; do
    image "${img%%|*}" "${img#*|}"
done

step "host reference (cargo build --workspace --profile $HOST_PROFILE --example firmware_reference)"
# `--workspace`: the feature set `cargo test --workspace` built everything with (a `cargo run`
# of the root package alone resolves other features and rebuilds faer and the rest).
cargo build --quiet --workspace --profile "$HOST_PROFILE" --example firmware_reference
HOST_DIR=$([ "$HOST_PROFILE" = dev ] && echo debug || echo "$HOST_PROFILE")
HOST_OUT=$("${CARGO_TARGET_DIR:-$ROOT/target}/$HOST_DIR/examples/firmware_reference") ||
    fail "host reference exited with status $? (its message above)"
printf '%s\n' "$HOST_OUT"

step "checks"
kv() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<"$2"; }
SUMMARY=()
# Both programs ran the same machine: the FNV-1a hash of the machine file's bytes that each
# image's build.rs read equals the one the host reference read, and so does the digest of the
# values each read from it (build.rs's own parser, imm-sim's in the host reference).
HOST_MACHINE=$(grep '^HOST machine ' <<<"$HOST_OUT" || true)
HOST_HASH=$(kv hash " $HOST_MACHINE")
HOST_DIGEST=$(kv digest " $HOST_MACHINE")
[ -n "$HOST_HASH" ] || fail "no HOST machine line from the host reference"
while read -r img line; do
    [ -n "$line" ] || continue
    h=$(kv hash " $line")
    d=$(kv digest " $line")
    [ "$h" = "$HOST_HASH" ] ||
        fail "$img: firmware built for machine hash $h, host reference ran $HOST_HASH (IMM_MACHINE changed between the builds?)"
    [ "$d" = "$HOST_DIGEST" ] ||
        fail "$img: build.rs read the machine as digest $d, the host reference (imm-sim's parser) as $HOST_DIGEST"
done <"$MACHINES"
for img in "${IMAGES[@]}"; do
    grep -q "^${img%%|*} MACHINE " "$MACHINES" || fail "${img%%|*}: no MACHINE line from the firmware"
done
SUMMARY+=("machine $(kv name " $HOST_MACHINE") (${IMM_MACHINE:-machines/default.toml}, FNV-1a $HOST_HASH), ts $(kv ts " $HOST_MACHINE") s")
NRES=0
while read -r img line; do
    [ -n "$line" ] || continue
    NRES=$((NRES + 1))
    pol=$(kv policy " $line"); rmse=$(kv rmse_v "$line"); insn=$(kv insn_per_tick "$line")
    sat=$(kv sat "$line"); af=$(kv are_fail "$line")
    host_line=$(grep "^HOST policy=$pol precision=f64 " <<<"$HOST_OUT" || true)
    host=$(kv rmse_v "$host_line")
    host32=$(kv rmse_v "$(grep "^HOST policy=$pol precision=f32 " <<<"$HOST_OUT" || true)")
    diff=nan; tol=nan
    if [ -z "$host" ]; then
        fail "$pol: no host f64 reference line (add the policy to examples/firmware_reference.rs)"
    else
        read -r ok diff tol <<<"$(awk -v a="$rmse" -v b="$host" -v r="$TOL_REL" -v t="$TOL_ABS" \
            'BEGIN { d = a - b; if (d < 0) d = -d; tol = r * b + t; printf "%d %.3g %.3g\n", (d <= tol), d, tol }')"
        [ "$ok" = 1 ] || fail "$pol: rmse_v target $rmse vs host f64 $host differs by $diff > $tol"
    fi
    if [ -z "$host32" ]; then
        fail "$pol: no host f32 reference line"
    else
        awk -v a="$rmse" -v b="$host32" -v r="$TOL_F32" \
            'BEGIN { d = a - b; if (d < 0) d = -d; exit !(d <= r * b) }' ||
            fail "$pol: rmse_v target $rmse vs host f32 $host32 differs by more than $TOL_F32 relative"
    fi
    case "$pol" in
        every_tick) budget=$BUDGET_EVERY_TICK ;;
        constrained) budget=$BUDGET_CONSTRAINED ;;
        cycle) budget=$BUDGET_CYCLE ;;
        *) budget=$BUDGET_WARM ;;
    esac
    [ "$insn" -le "$budget" ] || fail "$pol: $insn instructions per tick > budget $budget"
    [ "$af" = 0 ] || echo "note: $pol: $af controller (Riccati) failures"
    SUMMARY+=("$(printf '%-12s %-11s rmse_v target %s  host f64 %s  host f32 %s  |diff| %s <= %s  insn/tick %s (budget %s)  sat %s  are_fail %s' \
        "$pol" "$img" "$rmse" "${host:-?}" "${host32:-?}" "$diff" "$tol" "$insn" "$budget" "$sat" "$af")")
done <"$RESULTS"
[ "$NRES" -gt 0 ] || fail "no RESULT line from the firmware"
for p in frozen_gain every_tick warm estimating constrained cycle; do
    grep -q " RESULT policy=$p " "$RESULTS" ||
        SUMMARY+=("$(printf '%-12s not run: in no image built (FW_FEATURES)' "$p")")
done

{
    echo "# imm-firmware report ($(date -u +%Y-%m-%dT%H:%M:%SZ)), written by scripts/firmware.sh"
    echo
    cat "$REPORT_IMAGES"
    echo "## host reference"
    printf '%s\n' "$HOST_OUT"
    echo
    echo "## summary"
    printf '%s\n' "${SUMMARY[@]}" "${IMG_SUMMARY[@]}"
    if [ ${#FAILS[@]} -eq 0 ]; then echo "all firmware checks passed"; else printf 'FAIL: %s\n' "${FAILS[@]}"; fi
} >"$REPORT"

step "summary (full report: ${REPORT#"$ROOT"/})"
printf '%s\n' "${SUMMARY[@]}" "${IMG_SUMMARY[@]}"
if [ ${#FAILS[@]} -ne 0 ]; then
    printf 'FAIL: %s\n' "${FAILS[@]}"
    exit 1
fi
echo "all firmware checks passed"
