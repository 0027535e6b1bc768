/* The injection cycle through the C API: the Rust firmware's plate cycle (imm_cycle_config_default)
 * on the default axis with FL = 0 at ts = 0.5 ms, the injection plant (imm_injection_plant_*) from
 * rest at y = 0, 5 RK4 steps of ts / 5 per tick, the four axis states measured exactly, until the
 * controller reports IMM_PHASE_DONE (at most 6000 ticks). Prints the ticks, the first holding tick,
 * the RMS of the command, the hydraulic pressure at the end and the RMS of the pressure error to
 * the holding reference over the holding ticks. Compiled and run by tests/host_c.rs.
 * Argument (optional): "stored" loads IMM_CYCLE_DESIGN of the file named by -DIMM_DESIGN_FILE
 * (written by `imm-sim design MACHINE --emit c`; the machine's pressure limit if it has one)
 * through imm_init_cycle_stored; otherwise imm_init_cycle designs on the target. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "imm_control.h"
#ifdef IMM_DESIGN_FILE
#include IMM_DESIGN_FILE
#endif

static _Alignas(16) unsigned char mem[65536];

int main(int argc, char **argv) {
    ImmConfig cfg;
    ImmCycleConfig cc;
    if (imm_config_default(&cfg) != IMM_OK || imm_cycle_config_default(&cc) != IMM_OK) return 10;
    cfg.design = IMM_DESIGN_CYCLE;
    cfg.plant.fl = 0.0;
    if (imm_controller_size() > sizeof mem || imm_controller_align() > 16) return 11;
    int32_t bad = -1;
    ImmStatus st;
    if (argc > 1 && strcmp(argv[1], "stored") == 0) {
#if defined(IMM_DESIGN_FILE) && IMM_HAS_CYCLE
#if IMM_ROBUST_HAS_P_MAX
        cfg.p_max = IMM_ROBUST_P_MAX;
#endif
        st = imm_init_cycle_stored(mem, sizeof mem, &cfg, &cc, &IMM_CYCLE_DESIGN, &bad);
#else
        fprintf(stderr, "built without a design file with the cycle\n");
        return 18;
#endif
    } else {
        st = imm_init_cycle(mem, sizeof mem, &cfg, &cc, &bad);
    }
    if (st != IMM_OK) {
        fprintf(stderr, "init: status %d field %d\n", (int)st, (int)bad);
        return 12;
    }
    size_t n = imm_injection_plant_state_len();
    imm_real x[IMM_INJECTION_PLANT_STATES];
    if (n != IMM_INJECTION_PLANT_STATES) return 13;
    if (imm_injection_plant_rest_state(&cfg, &cc, 0.0, x, n) != IMM_OK) return 14;
    const uint32_t substeps = 5;
    const imm_real h = cfg.ts / (imm_real)substeps;
    double su = 0.0, sp = 0.0;
    unsigned long ticks = 0, hold_ticks = 0, first_hold = 0;
    int done = 0;
    for (unsigned long k = 0; k < 6000 && !done; k++) {
        imm_real t = cfg.ts * (imm_real)(float)k;
        ImmOutput out;
        if (imm_tick(mem, x, t, &out) != IMM_OK) return 15;
        ticks++;
        su += out.u * out.u;
        if (out.phase != IMM_PHASE_FILL && first_hold == 0) first_hold = k;
        if (out.phase == IMM_PHASE_HOLD) {
            double e = x[1] - out.x_ref[1];
            sp += e * e;
            hold_ticks++;
        }
        if (out.phase == IMM_PHASE_DONE) {
            done = 1;
            break;
        }
        if (imm_injection_plant_step(&cfg, &cc, x, n, out.u, h, substeps) != IMM_OK) return 16;
    }
    if (!done || hold_ticks == 0) return 17;
    printf("RESULT ticks=%lu first_hold=%lu u_rms=%.17e p_end=%.17e hold_rms=%.17e\n", ticks,
           first_hold, sqrt(su / (double)ticks), (double)x[1], sqrt(sp / (double)hold_ticks));
    return 0;
}
