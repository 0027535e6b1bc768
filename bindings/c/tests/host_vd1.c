/* vd1 closed loop through the C API: the paper's every-tick design (IMM_DESIGN_PAPER_EVERY_TICK),
 * a tick every ts = 0.5 ms, the plant advanced by the library's RK4 in 5 steps of 0.1 ms per
 * tick (imm_plant_step), starting on the flat reference at t = 0. Prints the velocity RMSE
 * (m/s, sampled at every tick before the update, as imm-sim's metrics) and the tick count.
 * Compiled and run by tests/host_c.rs; the minimal example of bindings/c/README.md.
 * Arguments (optional): the design, 0..4 (IMM_DESIGN_*; IMM_DESIGN_GAIN with the default gain of
 * imm_config_default), and the number of ticks (default: the ticks covering the profile).
 * Built with -DIMM_DESIGN_FILE='"design.h"' (a file written by `imm-sim design MACHINE --emit c`),
 * the design argument "stored" runs the robust design from its IMM_ROBUST_DESIGN through
 * imm_init_robust_stored (the pressure limit IMM_ROBUST_P_MAX if the machine has one). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "imm_control.h"
#ifdef IMM_DESIGN_FILE
#include IMM_DESIGN_FILE
#endif

/* Controller memory: static, aligned; imm_controller_size() must fit. */
#define MEM_BYTES 65536
static _Alignas(16) unsigned char mem[MEM_BYTES];

int main(int argc, char **argv) {
    ImmConfig cfg;
    if (imm_config_default(&cfg) != IMM_OK) return 10;
    int stored = argc > 1 && strcmp(argv[1], "stored") == 0;
    if (argc > 1 && !stored) cfg.design = (uint32_t)atoi(argv[1]);
    size_t size = imm_controller_size(), align = imm_controller_align();
    if (size > sizeof mem || align > 16) {
        fprintf(stderr, "controller needs %zu bytes aligned to %zu\n", size, align);
        return 11;
    }
    int32_t bad = -1;
    ImmStatus st;
    if (stored) {
#if defined(IMM_DESIGN_FILE) && IMM_HAS_ROBUST
        cfg.design = IMM_DESIGN_ROBUST;
#if IMM_ROBUST_HAS_P_MAX
        cfg.p_max = IMM_ROBUST_P_MAX;
#endif
        st = imm_init_robust_stored(mem, sizeof mem, &cfg, &IMM_ROBUST_DESIGN, &bad);
#else
        fprintf(stderr, "built without a robust design file\n");
        return 18;
#endif
    } else {
        st = imm_init(mem, sizeof mem, &cfg, &bad);
    }
    if (st != IMM_OK) {
        fprintf(stderr, "imm_init: status %d field %d\n", (int)st, (int)bad);
        return 12;
    }
    imm_real duration, x[4];
    if (imm_reference_duration(&cfg, &duration) != IMM_OK) return 13;
    if (imm_reference_state(&cfg, 0.0, x) != IMM_OK) return 14;
    const uint32_t substeps = 5;
    const imm_real h = cfg.ts / (imm_real)substeps;
    /* ticks at t = k ts covering [0, duration) */
    unsigned long ticks = (unsigned long)ceil(duration / cfg.ts - 1e-9);
    if (argc > 2) ticks = strtoul(argv[2], NULL, 10);
    if (ticks == 0) return 17;
    double sq = 0.0;
    unsigned long saturated = 0;
    for (unsigned long k = 0; k < ticks; k++) {
        imm_real t = (imm_real)k * cfg.ts;
        ImmOutput out;
        if (imm_tick(mem, x, t, &out) != IMM_OK) return 15;
        double e = x[3] - out.x_ref[3];
        sq += e * e;
        if (out.status & (IMM_STATUS_SATURATED_LOW | IMM_STATUS_SATURATED_HIGH)) saturated++;
        if (imm_plant_step(&cfg, x, out.u, h, substeps) != IMM_OK) return 16;
    }
    printf("version=%s design=%u size=%zu align=%zu\n", imm_version(), (unsigned)cfg.design,
           size, align);
    printf("RESULT rmse_v=%.17e ticks=%lu saturated=%lu\n", sqrt(sq / (double)ticks), ticks,
           saturated);
    return 0;
}
