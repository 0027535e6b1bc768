/* imm-control C firmware for a Cortex-M4F (QEMU mps2-an386, semihosting, -icount shift=0):
 * the vd1 closed loop of the Rust firmware (examples/firmware/src/scenario.rs) through the C
 * API (bindings/c/include/imm_control.h), in f32 (imm_real = float, IMM_TARGET_NONE).
 *
 * Scenario (as scenario.rs): the default plant (imm_config_default: ImmParams::default()),
 * profile vd1, a controller tick every TS = 0.5 ms, the plant advanced by the library's own RK4
 * (imm_plant_step: SUBSTEPS = 5 steps of H = 0.1 ms per tick, zero-order hold), TICKS = 3640
 * ticks (0 .. 1.82 s), starting on the flat reference at rest (imm_reference_state at t = 0).
 * At tick k (t = TS * k) the controller sees the exact state; the errors x - x_d against the
 * tick's reference state (ImmOutput::x_ref) are sampled there, before the command is applied.
 * RMSE = sqrt(sum of squares / TICKS), the sums compensated (Kahan) in f32, as scenario.rs.
 * Compiled with -ffp-contract=off: the same IEEE-754 operations in the same order as the Rust
 * firmware, so the velocity RMSE agrees with its f32 line to the printed digits.
 *
 * Policies (per image: the script defines FW_PAPER, FW_ROBUST for the designs the image's
 * library was built with):
 *   frozen_gain  IMM_DESIGN_GAIN with the Rust firmware's FROZEN_GAIN_SI (every image)
 *   every_tick   IMM_DESIGN_PAPER_EVERY_TICK, designed on the target by imm_init
 *   warm         IMM_DESIGN_PAPER_WARM, designed on the target by imm_init
 *   constrained  IMM_DESIGN_ROBUST loaded by imm_init_robust_stored from the exported constants
 *                IMM_ROBUST_DESIGN of design.h (written at build time by `imm-sim design
 *                machines/default.toml --emit c`): nothing is designed on the target
 *
 * Cost: under -icount shift=0 one SysTick tick (25 MHz) is exactly 40 guest instructions;
 * every imm_tick and imm_plant_step call is bracketed by two reads of the free-running SysTick
 * counter and the averages over all calls, minus the cost of an empty bracket, are printed.
 *
 * Exit status: 0 or the bitmask CHECK_* (as the Rust firmware's src/main.rs); 102 a fault. */
#include <stdint.h>
#include "imm_control.h"
#include "io.h"
#ifdef FW_ROBUST
#include "design.h"
#endif

#if !defined(FW_PAPER) && !defined(FW_ROBUST)
#error "define the designs of the image: FW_PAPER and/or FW_ROBUST"
#endif

/* --- scenario (examples/firmware/src/scenario.rs) ------------------------------------- */

/* Controller ticks of the run (0 .. 1.82 s; vd1 lasts 1.8207 s). */
#define TICKS 3640u
/* RK4 steps per controller period. */
#define SUBSTEPS 5u
/* RK4 step [s] and controller period [s], converted from the double literals as the Rust
 * firmware converts them (T::of_f64). */
#define H ((float)1e-4)
#define TS ((float)5e-4)

/* The Rust firmware's frozen-gain baseline FROZEN_GAIN_SI, the SI gain of the default design
 * at 100 mm/s (docs/model.md section 6): V/(rad/s), V/Pa, V/m, V/(m/s). */
static const float FROZEN_GAIN_SI[4] = {(float)0.0475, (float)2.30e-5, (float)30.0, (float)174.0};

/* --- internal checks (the Rust firmware's CHECK_*) ------------------------------------- */
#define CHECK_NONFINITE (1u << 0)
#define CHECK_RMSE (1u << 1)
#define CHECK_END_POSITION (1u << 2)
#define CHECK_CONTROLLER_FAIL (1u << 3)
#define CHECK_SETUP (1u << 4)
/* A velocity RMSE above 5 mm/s means the loop diverged. */
#define RMSE_V_SANE 5e-3f
/* 1 mm of the 75.2 mm stroke. */
#define END_POS_SANE 1e-3f

/* --- SysTick instruction counting -------------------------------------------------------- */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
/* Guest instructions per SysTick tick under -icount shift=0 (1 ns per instruction, 25 MHz). */
#define INSN_PER_SYSTICK 40u

static inline uint32_t systick(void) { return SYST_CVR; }
/* SysTick ticks between two reads of the 24-bit down counter. */
static inline uint32_t elapsed(uint32_t t0, uint32_t t1) { return (t0 - t1) & 0x00FFFFFFu; }

typedef struct Meter {
    uint64_t ticks;
    uint32_t calls;
    uint32_t max;
} Meter;

static void meter_add(Meter *m, uint32_t e) {
    m->ticks += e;
    m->calls++;
    if (e > m->max) m->max = e;
}
/* Average instructions per call x 1000, minus the empty-bracket overhead ovh (x 1000). */
static uint64_t meter_milli(const Meter *m, uint64_t ovh) {
    if (m->calls == 0) return 0;
    uint64_t v = m->ticks * INSN_PER_SYSTICK * 1000u / m->calls;
    return v > ovh ? v - ovh : 0;
}
/* The most expensive call's instructions (to the 40 of one SysTick tick), minus ovh. */
static uint64_t meter_max(const Meter *m, uint64_t ovh) {
    uint64_t v = (uint64_t)m->max * INSN_PER_SYSTICK;
    return v > ovh / 1000u ? v - ovh / 1000u : 0;
}

/* Average cost of an empty bracket (two SysTick reads), instructions x 1000, 4096 times. */
static uint64_t overhead_milli(void) {
    uint64_t sum = 0;
    for (uint32_t i = 0; i < 4096u; i++) {
        uint32_t t0 = systick();
        __asm__ volatile("" ::: "memory");
        uint32_t t1 = systick();
        sum += elapsed(t0, t1);
    }
    return sum * INSN_PER_SYSTICK * 1000u / 4096u;
}

/* --- stack painting ------------------------------------------------------------------------ */
extern uint32_t __stack_limit, __stack_top;
#define PAINT 0xCCCCCCCCu
/* Bytes left untouched below the caller's stack pointer when repainting. */
#define PAINT_MARGIN 64u

/* Peak stack since the last paint: the lowest word that is no longer PAINT. */
static uint32_t stack_peak(void) {
    const volatile uint32_t *p = &__stack_limit;
    while (p < &__stack_top && *p == PAINT) p++;
    return (uint32_t)((uintptr_t)&__stack_top - (uintptr_t)p);
}

/* Paints the free stack again (below the current stack pointer), so that the next stack_peak
 * is the peak of what runs in between (measured from the top of the stack, main's frame
 * included). */
static __attribute__((noinline)) void stack_repaint(void) {
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    volatile uint32_t *p = &__stack_limit;
    volatile uint32_t *end = (volatile uint32_t *)((sp - PAINT_MARGIN) & ~(uintptr_t)3u);
    while (p < end) *p++ = PAINT;
}

/* --- the closed loop ---------------------------------------------------------------------- */

typedef struct Kahan {
    float sum, comp;
} Kahan;
static void kahan_add(Kahan *k, float v) {
    float y = v - k->comp;
    float t = k->sum + y;
    k->comp = (t - k->sum) - y;
    k->sum = t;
}

typedef struct Stats {
    uint32_t ticks, sat, fail, nonfinite;
    float rmse_v, rmse_y, rmse_p, max_ev;
    float x_end[4], xd_end[4];
    Meter ctrl, plant;
    uint32_t bad_status; /* first non-OK status of imm_tick / imm_plant_step */
} Stats;

static int finite(float v) { return __builtin_isfinite(v); }

/* The vd1 closed loop of scenario.rs through imm_tick and imm_plant_step. */
static void run(void *mem, const ImmConfig *cfg, Stats *s) {
    float x[4];
    *s = (Stats){0};
    if (imm_reference_state(cfg, 0.0f, x) != IMM_OK) {
        s->bad_status = 1;
        return;
    }
    Kahan sv = {0}, sy = {0}, sp = {0};
    float xd[4] = {x[0], x[1], x[2], x[3]};
    for (uint32_t k = 0; k < TICKS; k++) {
        /* k < 2^24: exact in f32 */
        float t = TS * (float)k;
        ImmOutput out;
        uint32_t t0 = systick();
        ImmStatus st = imm_tick(mem, x, t, &out);
        uint32_t t1 = systick();
        meter_add(&s->ctrl, elapsed(t0, t1));
        if (st != IMM_OK) {
            s->bad_status = (uint32_t)st;
            return;
        }
        float e[4];
        int ok = finite(out.u) && finite(out.u_ff);
        for (int i = 0; i < 4; i++) {
            e[i] = x[i] - out.x_ref[i];
            ok = ok && finite(e[i]);
        }
        s->nonfinite += !ok;
        kahan_add(&sv, e[3] * e[3]);
        kahan_add(&sy, e[2] * e[2]);
        kahan_add(&sp, e[1] * e[1]);
        float ev = __builtin_fabsf(e[3]);
        if (!(ev <= s->max_ev)) s->max_ev = ev;
        s->sat += (out.status & (IMM_STATUS_SATURATED_LOW | IMM_STATUS_SATURATED_HIGH)) != 0;
        s->fail += (out.status & (IMM_STATUS_MEASUREMENT_FAULT | IMM_STATUS_RICCATI_FALLBACK |
                                  IMM_STATUS_SOLVER_FALLBACK)) != 0;
        for (int i = 0; i < 4; i++) xd[i] = out.x_ref[i];
        t0 = systick();
        st = imm_plant_step(cfg, x, out.u, H, SUBSTEPS);
        t1 = systick();
        meter_add(&s->plant, elapsed(t0, t1));
        if (st != IMM_OK) {
            s->bad_status = (uint32_t)st;
            return;
        }
    }
    float n = (float)TICKS;
    s->ticks = TICKS;
    s->rmse_v = __builtin_sqrtf(sv.sum / n);
    s->rmse_y = __builtin_sqrtf(sy.sum / n);
    s->rmse_p = __builtin_sqrtf(sp.sum / n);
    for (int i = 0; i < 4; i++) {
        s->x_end[i] = x[i];
        s->xd_end[i] = xd[i];
    }
}

static uint32_t check(const Stats *s) {
    uint32_t m = 0;
    if (s->nonfinite > 0) m |= CHECK_NONFINITE;
    if (!(s->rmse_v <= RMSE_V_SANE)) m |= CHECK_RMSE;
    if (!(__builtin_fabsf(s->x_end[2] - s->xd_end[2]) <= END_POS_SANE)) m |= CHECK_END_POSITION;
    if (s->fail > 0) m |= CHECK_CONTROLLER_FAIL;
    if (s->bad_status) m |= CHECK_SETUP;
    return m;
}

/* --- policies ----------------------------------------------------------------------------- */

typedef struct Policy {
    const char *name;
    uint32_t design;
    /* the robust design's constants to load (imm_init_robust_stored), or none (imm_init) */
    const ImmRobustDesign *stored;
} Policy;

static const Policy POLICIES[] = {
    {"frozen_gain", IMM_DESIGN_GAIN, 0},
#ifdef FW_PAPER
    {"every_tick", IMM_DESIGN_PAPER_EVERY_TICK, 0},
    {"warm", IMM_DESIGN_PAPER_WARM, 0},
#endif
#ifdef FW_ROBUST
    {"constrained", IMM_DESIGN_ROBUST, &IMM_ROBUST_DESIGN},
#endif
};
#define N_POLICIES (sizeof POLICIES / sizeof POLICIES[0])

/* Controller memory: static, aligned to 16 (checked against imm_controller_align). */
#define MEM_BYTES 8192u
static _Alignas(16) unsigned char mem[MEM_BYTES];

typedef struct Result {
    Stats s;
    uint64_t ctrl_milli;
} Result;
static Result results[N_POLICIES];

static void print_policy(const Policy *p, const Stats *s, uint64_t init_insn,
                         uint32_t stack_init, uint32_t stack_run, uint64_t ovh) {
    Line l = {0};
    line_str(&l, "policy ");
    line_str(&l, p->name);
    line_str(&l, ":");
    line_end(&l);
    line_str(&l, "  velocity RMSE ");
    line_exp(&l, s->rmse_v, 6);
    line_str(&l, " m/s (max |e_v| ");
    line_exp(&l, s->max_ev, 3);
    line_str(&l, " m/s), position RMSE ");
    line_exp(&l, s->rmse_y, 3);
    line_str(&l, " m, pressure RMSE ");
    line_exp(&l, s->rmse_p, 3);
    line_str(&l, " Pa");
    line_end(&l);
    line_str(&l, "  ticks ");
    line_u64(&l, s->ticks);
    line_str(&l, ", saturated ");
    line_u64(&l, s->sat);
    line_str(&l, ", controller failures ");
    line_u64(&l, s->fail);
    line_str(&l, ", non-finite ");
    line_u64(&l, s->nonfinite);
    line_end(&l);
    line_str(&l, "  end: y = ");
    line_fixed(&l, s->x_end[2], 6);
    line_str(&l, " m (ref ");
    line_fixed(&l, s->xd_end[2], 6);
    line_str(&l, "), v = ");
    line_exp(&l, s->x_end[3], 3);
    line_str(&l, " m/s (ref ");
    line_exp(&l, s->xd_end[3], 3);
    line_str(&l, ")");
    line_end(&l);
    line_str(&l, p->stored ? "  [meas] imm_init_robust_stored: " : "  [meas] imm_init: ");
    line_u64(&l, init_insn);
    line_str(&l, " insn; imm_tick: ");
    line_milli(&l, meter_milli(&s->ctrl, ovh));
    line_str(&l, " insn/tick (");
    line_u64(&l, s->ctrl.calls);
    line_str(&l, " calls), worst tick ");
    line_u64(&l, meter_max(&s->ctrl, ovh));
    line_str(&l, " insn");
    line_end(&l);
    line_str(&l, "  [meas] imm_plant_step (5 RK4 steps and the plant's validation): ");
    line_milli(&l, meter_milli(&s->plant, ovh));
    line_str(&l, " insn/call (");
    line_u64(&l, s->plant.calls);
    line_str(&l, " calls)");
    line_end(&l);
    line_str(&l, "  [stack] peak of the initialisation ");
    line_u64(&l, stack_init);
    line_str(&l, " bytes, of the closed loop ");
    line_u64(&l, stack_run);
    line_str(&l, " bytes (from the top of the stack, main's frame included)");
    line_end(&l);
}

int main(void) {
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 0x5u; /* processor clock, counter enabled, no interrupt */

    Line l = {0};
    line_str(&l, "imm-firmware-c: vd1 closed loop in f32 through the C API (imm-control-c ");
    line_str(&l, imm_version());
    line_str(&l, ") on mps2-an386");
    line_end(&l);
    uint32_t size = (uint32_t)imm_controller_size(), align = (uint32_t)imm_controller_align();
    line_str(&l, "controller memory: imm_controller_size ");
    line_u64(&l, size);
    line_str(&l, " B, align ");
    line_u64(&l, align);
    line_str(&l, " (static buffer ");
    line_u64(&l, MEM_BYTES);
    line_str(&l, " B)");
    line_end(&l);
    if (size > MEM_BYTES || align > 16u) {
        sh_write0("controller memory buffer too small\n");
        return (int)CHECK_SETUP;
    }
    uint64_t ovh = overhead_milli();
    line_str(&l, "[meas] empty measurement: ");
    line_milli(&l, ovh);
    line_str(&l, " insn (subtracted below); 40 insn per SysTick tick");
    line_end(&l);

    uint32_t fail = 0, peak = stack_peak();
    for (uint32_t i = 0; i < N_POLICIES; i++) {
        const Policy *p = &POLICIES[i];
        stack_repaint();
        ImmConfig cfg;
        if (imm_config_default(&cfg) != IMM_OK) return (int)CHECK_SETUP;
        cfg.design = p->design;
        cfg.ts = TS;
        for (int j = 0; j < 4; j++) cfg.gain[j] = FROZEN_GAIN_SI[j];
        int32_t bad = -1;
        uint32_t t0 = systick();
        ImmStatus st = p->stored ? imm_init_robust_stored(mem, sizeof mem, &cfg, p->stored, &bad)
                                 : imm_init(mem, sizeof mem, &cfg, &bad);
        uint32_t t1 = systick();
        uint64_t init_insn = (uint64_t)elapsed(t0, t1) * INSN_PER_SYSTICK;
        if (st != IMM_OK) {
            line_str(&l, "imm_init failed for ");
            line_str(&l, p->name);
            line_str(&l, ": status ");
            line_u64(&l, (uint64_t)st);
            line_str(&l, ", field ");
            line_u64(&l, (uint64_t)(uint32_t)bad);
            line_end(&l);
            return (int)CHECK_SETUP;
        }
        uint32_t stack_init = stack_peak();
        stack_repaint();
        Stats *s = &results[i].s;
        run(mem, &cfg, s);
        uint32_t stack_run = stack_peak();
        if (stack_init > peak) peak = stack_init;
        if (stack_run > peak) peak = stack_run;
        results[i].ctrl_milli = meter_milli(&s->ctrl, ovh);
        print_policy(p, s, init_insn, stack_init, stack_run, ovh);
        if (s->bad_status) {
            line_str(&l, "  imm_tick / imm_plant_step failed: status ");
            line_u64(&l, s->bad_status);
            line_end(&l);
        }
        fail |= check(s);
    }

    line_str(&l, "[stack] whole-run peak ");
    line_u64(&l, peak);
    line_str(&l, " bytes (paint)");
    line_end(&l);
    for (uint32_t i = 0; i < N_POLICIES; i++) {
        const Stats *s = &results[i].s;
        line_str(&l, "RESULT policy=");
        line_str(&l, POLICIES[i].name);
        line_str(&l, " rmse_v=");
        line_exp(&l, s->rmse_v, 6);
        line_str(&l, " ticks=");
        line_u64(&l, s->ticks);
        line_str(&l, " insn_per_tick=");
        line_u64(&l, (results[i].ctrl_milli + 500u) / 1000u);
        line_str(&l, " sat=");
        line_u64(&l, s->sat);
        line_str(&l, " are_fail=");
        line_u64(&l, s->fail);
        line_end(&l);
    }
    line_str(&l, "STACK peak_bytes=");
    line_u64(&l, peak);
    line_end(&l);
    line_str(&l, "imm-firmware-c: done, check mask = ");
    line_u64(&l, fail);
    line_end(&l);
    return (int)fail;
}
