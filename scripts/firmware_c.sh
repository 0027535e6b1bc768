#!/usr/bin/env bash
# C firmware (issue 22, examples/firmware-c): builds the C static library of bindings/c for
# thumbv7em-none-eabihf (cargo profile firmware-c), compiles the C firmware against it with
# arm-none-eabi-gcc, runs it under QEMU mps2-an386 with -icount shift=0, and checks it against
# the Rust firmware (examples/firmware, built and run here too): each RESULT line's figures
# (all but the instruction counts) equal to the Rust firmware's f32 line to the printed
# digits, the instruction budgets of
# scripts/firmware.sh, flash (.text + .rodata + .data) <= 96 KiB and peak stack <= 16 KiB per
# image. Installs what it needs. Exits non-zero on any failure.
# Report: target/firmware-c-report.txt
#
# Images (as the Rust firmware's, examples/firmware/README.md "Images"): one library build
# and one firmware per image, each held to the budgets on its own.
#
# Environment: IMM_MACHINE (the machine file, absolute or relative to the repository root,
# default machines/default.toml: the C firmware's plant, period and exported designs come from
# `imm-sim design IMM_MACHINE --emit c`, and the Rust firmware's build.rs reads the same file;
# the script exports it, resolved, to both), QEMU_TIMEOUT (s, default 120), CARGO_TARGET_DIR
# (as cargo: the library, the C build in <dir>/firmware-c-build, the host imm-sim; the Rust
# firmware uses it too, as scripts/firmware.sh does, default examples/firmware/target).
set -euo pipefail
START=$(date +%s)
cd "$(dirname "$0")/.."
ROOT=$(pwd)
FWC=$ROOT/examples/firmware-c
FW=$ROOT/examples/firmware
TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
LIB_OUT=$TARGET_DIR/thumbv7em-none-eabihf/firmware-c/libimm_control_c.a
BUILD=$TARGET_DIR/firmware-c-build
RUST_ELF=${CARGO_TARGET_DIR:-$FW/target}/thumbv7em-none-eabihf/release/imm-firmware
REPORT=$ROOT/target/firmware-c-report.txt
QEMU_TIMEOUT=${QEMU_TIMEOUT:-120}
# The machine, resolved as examples/firmware/build.rs resolves it, exported to its build.
MACHINE=${IMM_MACHINE:-machines/default.toml}
case "$MACHINE" in /*) ;; *) MACHINE=$ROOT/$MACHINE ;; esac
[ -f "$MACHINE" ] || { echo "IMM_MACHINE: no machine file $MACHINE" >&2; exit 2; }
export IMM_MACHINE=$MACHINE

# name | cargo features of imm-control-c (besides panic-handler) | C defines (policies) | the
# Rust firmware's image of the same policies (its cargo arguments).
# The image constrained is built with `robust` alone (the robust design from stored
# constants), not `robust-design`: imm_init (which frozen_gain goes through) links every
# design it can make on the target, and with `robust-design` that includes the robust design
# (the filter's DARE, ConstrainedTracker::new), which an image loading exported constants does
# not need.
IMAGES=(
    "main|paper|-DFW_GAIN -DFW_PAPER|"
    "constrained|robust|-DFW_GAIN -DFW_ROBUST|--no-default-features --features constrained"
    "cycle|cycle|-DFW_GAIN -DFW_CYCLE|--no-default-features --features cycle"
)

# Budgets of scripts/firmware.sh (issue 7).
BUDGET_EVERY_TICK=120000 # instructions per controller tick
BUDGET_WARM=25000        # warm; the frozen gain is held to the same budget
BUDGET_CONSTRAINED=60000
BUDGET_CYCLE=60000
BUDGET_FLASH=$((96 * 1024))
BUDGET_STACK=$((16 * 1024))

# Every figure of every RESULT line but the instruction counts (rmse_v, ticks, sat, are_fail
# and the cycle's switchover_y, hold_rmse, hold_overshoot) must equal the Rust firmware's f32
# line to the printed digits: the C firmware runs the same IEEE-754 operations in the same
# order through the library (the cycle's velocity error over stroke through
# imm_reference_time_at_stroke, the library's VelocityProfile::time_at_stroke).

# The C firmware's flags: the library's ABI (eabihf: floats in FPU registers, single-precision
# FPU of the M4F), IMM_TARGET_NONE (imm_real = float), no host library (the Rust library
# provides memcpy/memset, libgcc the 64-bit division), no FMA contraction (the same IEEE
# operations as the Rust firmware), sqrtf as the VSQRT instruction (-fno-math-errno).
ARCH=(-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16)
CFLAGS=("${ARCH[@]}" -DIMM_TARGET_NONE -O2 -std=c11 -ffreestanding -ffp-contract=off
    -fno-math-errno -ffunction-sections -fdata-sections -Wall -Wextra -Wdouble-promotion
    -Werror -I"$ROOT/bindings/c/include" -I"$BUILD")
LDFLAGS=("${ARCH[@]}" -nostdlib -T "$FWC/mps2_an386.ld" -Wl,--gc-sections -Wl,-z,noexecstack)
QEMU=(qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic
    -semihosting-config enable=on,target=native -icount shift=0,align=off,sleep=off -kernel)

kib() { awk -v b="$1" 'BEGIN { printf "%.1f", b / 1024 }'; }
step() { printf '\n==> %s\n' "$*"; }
FAILS=()
fail() { FAILS+=("$*"); printf 'FAIL: %s\n' "$*"; }

step "toolchain"
rustup target add thumbv7em-none-eabihf
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
APT_UPDATED=""
apt_install() {
    [ -n "$APT_UPDATED" ] || { $SUDO apt-get update; APT_UPDATED=1; }
    $SUDO apt-get install -y "$@"
}
# The compiler without its recommended newlib (the firmware links no C library).
command -v arm-none-eabi-gcc >/dev/null || apt_install --no-install-recommends gcc-arm-none-eabi
# QEMU and binutils as scripts/firmware.sh installs them.
if ! command -v qemu-system-arm >/dev/null || ! command -v arm-none-eabi-size >/dev/null; then
    apt_install qemu-system-arm binutils-arm-none-eabi
fi
arm-none-eabi-gcc --version | head -n 1
qemu-system-arm --version | head -n 1

mkdir -p "$BUILD" "$(dirname "$REPORT")"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
RESULTS=$TMP/results # "<image> RESULT policy=..." of every C image
RUST_RESULTS=$TMP/rust # "<image> RESULT policy=..." of every Rust image
: >"$RESULTS"
: >"$RUST_RESULTS"
REPORT_IMAGES=$TMP/report
: >"$REPORT_IMAGES"
IMG_SUMMARY=()

step "exported design constants (imm-sim design ${MACHINE#"$ROOT"/} --emit c)"
# The same build as scripts/python_tests.sh (cargo build --release -p imm-sim), so that
# scripts/test.sh compiles it once.
cargo build --release -p imm-sim
"$TARGET_DIR/release/imm-sim" design "$MACHINE" --emit c >"$BUILD/design.h"
wc -l "$BUILD/design.h"

# run_qemu ELF OUT: runs the firmware, prints its output, returns its exit status.
run_qemu() {
    local rc=0
    timeout "$QEMU_TIMEOUT" "${QEMU[@]}" "$1" </dev/null >"$2" 2>&1 || rc=$?
    cat "$2"
    return "$rc"
}

# c_image NAME FEATURES DEFINES: library, firmware, run, size, budgets.
c_image() {
    local name=$1 features=$2 defines=$3 out=$TMP/c-$1.out elf=$BUILD/imm-firmware-c-$1.elf
    local lib=$BUILD/libimm_control_c-$1.a rc=0
    step "image $name: C library (cargo rustc -p imm-control-c --crate-type staticlib --profile firmware-c --features panic-handler,$features)"
    # `cargo rustc --crate-type staticlib`: cargo applies the profile's LTO only to a build
    # whose crate types all support it (the package also declares an rlib).
    # shellcheck disable=SC2086 # features are one word
    cargo rustc -p imm-control-c --lib --crate-type staticlib --profile firmware-c \
        --target thumbv7em-none-eabihf --no-default-features --features "panic-handler${features:+,$features}"
    cp "$LIB_OUT" "$lib"

    step "image $name: C firmware (arm-none-eabi-gcc ${defines})"
    local objs=()
    for src in startup io main; do
        # shellcheck disable=SC2086 # the defines are words
        arm-none-eabi-gcc "${CFLAGS[@]}" $defines -c "$FWC/src/$src.c" -o "$BUILD/$name-$src.o"
        objs+=("$BUILD/$name-$src.o")
    done
    arm-none-eabi-gcc "${LDFLAGS[@]}" -Wl,-Map="$BUILD/imm-firmware-c-$name.map" -o "$elf" \
        "${objs[@]}" "$lib" -lgcc

    step "image $name: run under QEMU (timeout ${QEMU_TIMEOUT} s)"
    run_qemu "$elf" "$out" || rc=$?
    if [ "$rc" = 124 ]; then
        fail "C $name: firmware timed out after ${QEMU_TIMEOUT} s"
    elif [ "$rc" != 0 ]; then
        fail "C $name: firmware exit status $rc (check mask of src/main.c CHECK_*; 102 = fault)"
    fi
    grep '^RESULT ' "$out" | sed "s/^/$name /" >>"$RESULTS" || true

    step "image $name: size (arm-none-eabi-size -A)"
    local SIZES TEXT RODATA DATA BSS VT PEAK FLASH CCODE RAM SIZE_REPORT
    SIZES=$(arm-none-eabi-size -A "$elf")
    sec() { awk -v s="$1" '$1==s {print $2; f=1} END {if (!f) print 0}' <<<"$SIZES"; }
    TEXT=$(sec .text); RODATA=$(sec .rodata); DATA=$(sec .data); BSS=$(sec .bss)
    VT=$(sec .vector_table)
    PEAK=$(awk -F'peak_bytes=' '/^STACK /{print $2}' "$out")
    PEAK=${PEAK:-0}
    FLASH=$((TEXT + RODATA + DATA))
    # The C code's share: the symbols the three C objects define, at their linked sizes (the
    # vector table, the first 64 bytes, is outside the flash figure).
    CCODE=$(arm-none-eabi-nm -S "$elf" | awk -v list="$(arm-none-eabi-nm --defined-only "${objs[@]}" |
        awk 'NF == 3 {print $3}' | sort -u | tr '\n' ' ')" '
        BEGIN { n = split(list, a, " "); for (i = 1; i <= n; i++) c[a[i]] = 1 }
        function hex(s,   i, v) { v = 0; s = tolower(s)
            for (i = 1; i <= length(s); i++) v = v * 16 + index("0123456789abcdef", substr(s, i, 1)) - 1
            return v }
        NF == 4 && $3 ~ /^[tTrRdD]$/ && ($4 in c) && hex($1) >= 64 { z += hex($2) }
        END { print z + 0 }')
    RAM=$((DATA + BSS + PEAK))
    SIZE_REPORT=$(
        printf '%s\n' "$SIZES" | awk 'NR<=2 || $1 ~ /^\.(vector_table|text|rodata|data|bss)$/'
        printf 'flash = .text + .rodata + .data = %d + %d + %d = %d bytes (%s KiB; + .vector_table %d); of it the C objects (code, the exported design constants) %d bytes, the library (controller, plant, compiler builtins) %d bytes\n' \
            "$TEXT" "$RODATA" "$DATA" "$FLASH" "$(kib "$FLASH")" "$VT" "$CCODE" "$((FLASH - CCODE))"
        printf 'RAM   = .data + .bss + peak stack = %d + %d + %d = %d bytes (%s KiB; .bss holds the controller buffer, MEM_BYTES of src/main.c)\n' \
            "$DATA" "$BSS" "$PEAK" "$RAM" "$(kib "$RAM")"
    )
    printf '%s\n' "$SIZE_REPORT"
    {
        echo "## C image $name (library features panic-handler,$features; $defines): output (exit status $rc)"
        cat "$out"
        echo
        echo "## C image $name: size"
        printf '%s\n' "$SIZE_REPORT"
        echo
    } >>"$REPORT_IMAGES"

    [ "$FLASH" -le "$BUDGET_FLASH" ] || fail "C $name: flash $FLASH bytes > $BUDGET_FLASH"
    [ "$PEAK" -gt 0 ] || fail "C $name: no peak stack reported"
    [ "$PEAK" -le "$BUDGET_STACK" ] || fail "C $name: peak stack $PEAK bytes > $BUDGET_STACK"
    IMG_SUMMARY+=("$(printf 'C image %-11s flash %d B (%s KiB, budget %d; C objects %d B)  peak stack %d B (budget %d)  RAM %d B' \
        "$name" "$FLASH" "$(kib "$FLASH")" "$BUDGET_FLASH" "$CCODE" "$PEAK" "$BUDGET_STACK" "$RAM")")
}

# rust_image NAME ARGS: the Rust firmware's image (as scripts/firmware.sh builds it), its
# RESULT lines.
rust_image() {
    local name=$1 args=$2 out=$TMP/rust-$1.out rc=0
    step "Rust firmware image $name (cd examples/firmware && cargo build --release $args)"
    # shellcheck disable=SC2086 # the arguments are words
    (cd "$FW" && cargo build --release $args)
    run_qemu "$RUST_ELF" "$out" >/dev/null || rc=$?
    [ "$rc" = 0 ] || fail "Rust $name: firmware exit status $rc"
    grep '^RESULT ' "$out" | sed "s/^/$name /" | tee -a "$RUST_RESULTS" || true
}

for img in "${IMAGES[@]}"; do
    IFS='|' read -r name features defines _ <<<"$img"
    c_image "$name" "$features" "$defines"
done
for img in "${IMAGES[@]}"; do
    IFS='|' read -r name _ _ rargs <<<"$img"
    rust_image "$name" "$rargs"
done

step "checks"
kv() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<"$2"; }
SUMMARY=()
NRES=0
while read -r img line; do
    [ -n "$line" ] || continue
    NRES=$((NRES + 1))
    pol=$(kv policy " $line"); rmse=$(kv rmse_v "$line"); insn=$(kv insn_per_tick "$line")
    ticks=$(kv ticks "$line"); sat=$(kv sat "$line"); af=$(kv are_fail "$line")
    # the Rust firmware's line of the same policy in the same image
    rust_line=$(awk -v i="$img" -v p="$pol" '$1 == i && $3 == "policy=" p {sub(/^[^ ]+ /, ""); print; exit}' "$RUST_RESULTS")
    rrmse=$(kv rmse_v "$rust_line"); rinsn=$(kv insn_per_tick "$rust_line")
    verdict="equal"
    if [ -z "$rust_line" ]; then
        fail "$pol ($img): no RESULT line of the Rust firmware"
        verdict="no Rust line"
    elif [ "$pol" = cycle ]; then
        for f in rmse_v ticks sat are_fail switchover_y hold_rmse hold_overshoot; do
            if [ "$(kv $f "$line")" != "$(kv $f "$rust_line")" ]; then
                fail "cycle ($img): $f $(kv $f "$line"), the Rust firmware's $(kv $f "$rust_line")"
                verdict="DIFFERENT"
            fi
        done
        [ "$verdict" = DIFFERENT ] || verdict="equal; ticks, sat, are_fail, switchover_y, hold_rmse, hold_overshoot equal"
    else
        for f in rmse_v ticks sat are_fail; do
            if [ "$(kv $f "$line")" != "$(kv $f "$rust_line")" ]; then
                fail "$pol ($img): $f $(kv $f "$line"), the Rust firmware's f32 line $(kv $f "$rust_line")"
                verdict="DIFFERENT"
            fi
        done
    fi
    case "$pol" in
        every_tick) budget=$BUDGET_EVERY_TICK ;;
        constrained) budget=$BUDGET_CONSTRAINED ;;
        cycle) budget=$BUDGET_CYCLE ;;
        *) budget=$BUDGET_WARM ;;
    esac
    [ "$insn" -le "$budget" ] || fail "$pol ($img): $insn instructions per tick > budget $budget"
    SUMMARY+=("$(printf '%-12s %-11s rmse_v C %s  Rust %s  (%s)  ticks %s  insn/tick C %s (budget %s), Rust %s  sat %s  are_fail %s' \
        "$pol" "$img" "$rmse" "${rrmse:-?}" "$verdict" "$ticks" "$insn" "$budget" "${rinsn:-?}" "$sat" "$af")")
done <"$RESULTS"
[ "$NRES" -gt 0 ] || fail "no RESULT line from the C firmware"
while read -r img line; do
    pol=$(kv policy " $line")
    grep -q " RESULT policy=$pol " "$RESULTS" ||
        SUMMARY+=("$(printf '%-12s %-11s Rust only (the C API has no such design)' "$pol" "$img")")
done < <(awk '!seen[$3]++' "$RUST_RESULTS")

ELAPSED=$(($(date +%s) - START))
{
    echo "# imm-firmware-c report ($(date -u +%Y-%m-%dT%H:%M:%SZ)), written by scripts/firmware_c.sh in ${ELAPSED} s"
    echo
    echo "Machine: ${MACHINE#"$ROOT"/} (IMM_MACHINE; C: design.h of imm-sim design, Rust: build.rs)"
    echo
    cat "$REPORT_IMAGES"
    echo "## Rust firmware RESULT lines (examples/firmware, the same images)"
    cat "$RUST_RESULTS"
    echo
    echo "## summary"
    printf '%s\n' "${SUMMARY[@]}" "${IMG_SUMMARY[@]}"
    if [ ${#FAILS[@]} -eq 0 ]; then echo "all C firmware checks passed"; else printf 'FAIL: %s\n' "${FAILS[@]}"; fi
} >"$REPORT"

step "summary (full report: ${REPORT#"$ROOT"/}; ${ELAPSED} s)"
printf '%s\n' "${SUMMARY[@]}" "${IMG_SUMMARY[@]}"
if [ ${#FAILS[@]} -ne 0 ]; then
    printf 'FAIL: %s\n' "${FAILS[@]}"
    exit 1
fi
echo "all C firmware checks passed"
