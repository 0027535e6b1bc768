#!/usr/bin/env bash
# Flash (text) of the C library per design set for the Cortex-M4F: for each cargo feature set
# (the arguments, e.g. `robust,robust-design`; default: the sets of bindings/c/README.md's
# table) the static library is built for thumbv7em-none-eabihf with the root Cargo.toml's
# profile firmware-c (fat LTO, one codegen unit, panic abort; `cargo rustc --crate-type
# staticlib`, the only way cargo applies LTO to this package, and the build
# scripts/firmware_c.sh links into the C firmware; the script prints the archive's Rust
# objects besides compiler_builtins: 1, the LTO module) and linked alone by rust-lld with --gc-sections,
# keeping every exported imm_* function (-u), entry imm_tick. Prints per set the linked sizes
# (llvm-size, Berkeley format: text includes read-only data), the size of imm_tick and
# imm_init (llvm-nm), and the f32 controller memory imm_controller_size() (its constant, read
# from the disassembly). Used for the table of bindings/c/README.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
target_dir=${CARGO_TARGET_DIR:-target}
lld=$(ls "$(rustc --print sysroot)"/lib/rustlib/*/bin/rust-lld | head -n 1)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
sets=("$@")
if [ $# -eq 0 ]; then
    sets=("paper,robust,robust-design,cycle" "paper" "robust" "robust,robust-design" "cycle" "")
fi
for set in "${sets[@]}"; do
    cargo rustc -q -p imm-control-c --lib --crate-type staticlib --profile firmware-c \
        --target thumbv7em-none-eabihf --no-default-features \
        --features "panic-handler${set:+,$set}"
    cp "$target_dir/thumbv7em-none-eabihf/firmware-c/libimm_control_c.a" "$tmp/lib.a"
    # Rust objects besides compiler_builtins: 1 with LTO (one per crate and codegen unit without)
    members=$(llvm-ar t "$tmp/lib.a" | grep rcgu | grep -vc '^compiler_builtins' || true)
    mapfile -t syms < <(llvm-nm --defined-only "$tmp/lib.a" 2>/dev/null \
        | awk '$2 == "T" && $3 ~ /^imm_/ { print $3 }' | sort -u)
    args=()
    for s in "${syms[@]}"; do args+=(-u "$s"); done
    "$lld" -flavor gnu --gc-sections -e imm_tick "${args[@]}" "$tmp/lib.a" -o "$tmp/out.elf"
    echo "== features: ${set:-(none: IMM_DESIGN_GAIN only)}; ${#syms[@]} imm_* functions kept; Rust objects in the archive besides compiler_builtins: $members"
    llvm-size "$tmp/out.elf" | tail -n 1 | awk '{ printf "text %s B, data %s B, bss %s B\n", $1, $2, $3 }'
    llvm-nm --print-size --size-sort --radix=d "$tmp/out.elf" \
        | awk '$4 == "imm_tick" || $4 == "imm_init" { printf "%s %d B\n", $4, $2 }'
    llvm-objdump -d --disassemble-symbols=imm_controller_size "$tmp/out.elf" \
        | grep -E 'mov.*#' | sed 's/^/imm_controller_size: /'
done
