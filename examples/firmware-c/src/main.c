/* imm-control C firmware for a Cortex-M4F (QEMU mps2-an386, semihosting, -icount shift=0):
 * the vd1 closed loop of the Rust firmware (examples/firmware/src/scenario.rs) through the C
 * API (bindings/c/include/imm_control.h), in f32 (imm_real = float, IMM_TARGET_NONE).
 *
 * Scenario (as scenario.rs): the machine of design.h (written at build time by `imm-sim design
 * MACHINE --emit c`, MACHINE the IMM_MACHINE of the Rust firmware's build, default
 * machines/default.toml): its plant IMM_PLANT, drive limits IMM_PLANT_U_MIN/_MAX and control
 * period TS = IMM_TS (0.5 ms for the default machine), in controller and simulated plant, and
 * its paper design's [controller] settings IMM_PAPER_DESIGN (ImmConfig::paper);
 * profile vd1, the plant advanced by the library's own RK4 (imm_plant_step: SUBSTEPS = TS / H
 * steps of H = 0.1 ms per tick, zero-order hold), TICKS = 1.82 s / TS ticks (3640 at 0.5 ms),
 * starting on the flat reference at rest (imm_reference_state at t = 0).
 * At tick k (t = TS * k) the controller sees the exact state; the errors x - x_d against the
 * tick's reference state (ImmOutput::x_ref) are sampled there, before the command is applied.
 * RMSE = sqrt(sum of squares / TICKS), the sums compensated (Kahan) in f32, as scenario.rs.
 * Compiled with -ffp-contract=off: the same IEEE-754 operations in the same order as the Rust
 * firmware, so every RESULT line's figures agree with its f32 lines to the printed digits.
 *
 * Policies (per image: the script defines FW_GAIN, FW_PAPER, FW_ROBUST, FW_CYCLE for those the
 * image's library was built with):
 *   frozen_gain  IMM_DESIGN_GAIN with the Rust firmware's FROZEN_GAIN_SI
 *   every_tick   IMM_DESIGN_PAPER_EVERY_TICK, designed on the target by imm_init with the
 *                machine's weights (IMM_PAPER_DESIGN), as the Rust firmware's build.rs
 *   warm         IMM_DESIGN_PAPER_WARM, designed on the target by imm_init
 *   constrained  IMM_DESIGN_ROBUST loaded by imm_init_robust_stored from the exported constants
 *                IMM_ROBUST_DESIGN of design.h (with its sensors and pressure limit):
 *                nothing is designed on the target
 *   cycle        IMM_DESIGN_CYCLE loaded by imm_init_cycle_stored from IMM_CYCLE_DESIGN of
 *                design.h: the plate cycle of examples/firmware/src/cycle.rs
 *                (imm_cycle_config_default) on the injection plant (imm_injection_plant_step:
 *                SUBSTEPS RK4 steps of TS / SUBSTEPS per tick), from rest until IMM_PHASE_DONE
 * The images constrained and cycle need a machine with controller.design = "robust".
 *
 * Cost: under -icount shift=0 one SysTick tick (25 MHz) is exactly 40 guest instructions;
 * every imm_tick and imm_plant_step call is bracketed by two reads of the free-running SysTick
 * counter and the averages over all calls, minus the cost of an empty bracket, are printed.
 *
 * Exit status: 0 or the bitmask CHECK_* (as the Rust firmware's src/main.rs); 102 a fault. */
#include <stdint.h>
#include "imm_control.h"
#include "io.h"
#include "design.h"
#if (defined(FW_ROBUST) && !IMM_HAS_ROBUST) || (defined(FW_CYCLE) && !IMM_HAS_CYCLE)
#error "design.h has no stored robust design: the images constrained and cycle need a machine with controller.design = \"robust\""
#endif

#if !defined(FW_GAIN) && !defined(FW_PAPER) && !defined(FW_ROBUST) && !defined(FW_CYCLE)
#error "define the policies of the image: FW_GAIN, FW_PAPER, FW_ROBUST and/or FW_CYCLE"
#endif

/* The output line (static: not on the measured stack). */
static Line out_line;

/* --- scenario (examples/firmware/src/scenario.rs) ------------------------------------- */

/* RK4 step [s], converted from the double literal as the Rust firmware converts it
 * (T::of_f64), and the controller period [s] of the machine (design.h, f32). */
#define H ((float)1e-4)
#define TS IMM_TS
/* RK4 steps per controller period and controller ticks of the run (0 .. 1.82 s; vd1 lasts
 * 1.8207 s), rounded as the Rust firmware's Timing::for_period does in double (constant
 * expressions: no double arithmetic at run time). */
#define SUBSTEPS ((uint32_t)(IMM_TS_F64 / 1e-4 + 0.5))
#define TICKS ((uint32_t)(1.82 / IMM_TS_F64 + 0.5))

/* The Rust firmware's frozen-gain baseline FROZEN_GAIN_SI, the SI gain of the default design
 * at 100 mm/s (docs/model.md section 6): V/(rad/s), V/Pa, V/m, V/(m/s). */
static const float FROZEN_GAIN_SI[4] = {(float)0.0475, (float)2.30e-5, (float)30.0, (float)174.0};

/* --- internal checks (the Rust firmware's CHECK_*) ------------------------------------- */
#define CHECK_NONFINITE (1u << 0)
#define CHECK_RMSE (1u << 1)
#define CHECK_END_POSITION (1u << 2)
#define CHECK_CONTROLLER_FAIL (1u << 3)
#define CHECK_SETUP (1u << 4)
/* The injection cycle did not reach IMM_PHASE_DONE within CYCLE_MAX_TICKS. */
#define CHECK_CYCLE_DONE (1u << 5)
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

/* Bytes of stack in use at the call site (from the top of the stack to the caller's sp). */
static __attribute__((noinline)) uint32_t stack_depth(void) {
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return (uint32_t)((uintptr_t)&__stack_top - sp);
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

/* The machine's configuration: imm_config_default with the plant, drive limits, control
 * period and paper design settings of design.h. */
static ImmStatus machine_config(ImmConfig *cfg) {
    ImmStatus st = imm_config_default(cfg);
    if (st != IMM_OK) return st;
    cfg->plant = IMM_PLANT;
    cfg->u_min = IMM_PLANT_U_MIN;
    cfg->u_max = IMM_PLANT_U_MAX;
    cfg->ts = IMM_PLANT_TS;
    cfg->paper = IMM_PAPER_DESIGN;
    return IMM_OK;
}

/* --- policies ----------------------------------------------------------------------------- */

typedef struct Policy {
    const char *name;
    uint32_t design;
    /* the robust design's constants to load (imm_init_robust_stored), or none (imm_init) */
    const ImmRobustDesign *stored;
} Policy;

static const Policy POLICIES[] = {
#ifdef FW_GAIN
    {"frozen_gain", IMM_DESIGN_GAIN, 0},
#endif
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
#define MEM_BYTES 4096u
static _Alignas(16) unsigned char mem[MEM_BYTES];

typedef struct Result {
    Stats s;
    uint64_t ctrl_milli;
} Result;
static Result results[N_POLICIES];

static void print_policy(const Policy *p, const Stats *s, uint64_t init_insn,
                         uint32_t stack_init, uint32_t stack_call, uint32_t stack_run,
                         uint64_t ovh) {
    line_str(&out_line, "policy ");
    line_str(&out_line, p->name);
    line_str(&out_line, ":");
    line_end(&out_line);
    line_str(&out_line, "  velocity RMSE ");
    line_exp(&out_line, s->rmse_v, 6);
    line_str(&out_line, " m/s (max |e_v| ");
    line_exp(&out_line, s->max_ev, 3);
    line_str(&out_line, " m/s), position RMSE ");
    line_exp(&out_line, s->rmse_y, 3);
    line_str(&out_line, " m, pressure RMSE ");
    line_exp(&out_line, s->rmse_p, 3);
    line_str(&out_line, " Pa");
    line_end(&out_line);
    line_str(&out_line, "  ticks ");
    line_u64(&out_line, s->ticks);
    line_str(&out_line, ", saturated ");
    line_u64(&out_line, s->sat);
    line_str(&out_line, ", controller failures ");
    line_u64(&out_line, s->fail);
    line_str(&out_line, ", non-finite ");
    line_u64(&out_line, s->nonfinite);
    line_end(&out_line);
    line_str(&out_line, "  end: y = ");
    line_fixed(&out_line, s->x_end[2], 6);
    line_str(&out_line, " m (ref ");
    line_fixed(&out_line, s->xd_end[2], 6);
    line_str(&out_line, "), v = ");
    line_exp(&out_line, s->x_end[3], 3);
    line_str(&out_line, " m/s (ref ");
    line_exp(&out_line, s->xd_end[3], 3);
    line_str(&out_line, ")");
    line_end(&out_line);
    line_str(&out_line, p->stored ? "  [meas] imm_init_robust_stored: " : "  [meas] imm_init: ");
    line_u64(&out_line, init_insn);
    line_str(&out_line, " insn; imm_tick: ");
    line_milli(&out_line, meter_milli(&s->ctrl, ovh));
    line_str(&out_line, " insn/tick (");
    line_u64(&out_line, s->ctrl.calls);
    line_str(&out_line, " calls), worst tick ");
    line_u64(&out_line, meter_max(&s->ctrl, ovh));
    line_str(&out_line, " insn");
    line_end(&out_line);
    line_str(&out_line, "  [meas] imm_plant_step (5 RK4 steps and the plant's validation): ");
    line_milli(&out_line, meter_milli(&s->plant, ovh));
    line_str(&out_line, " insn/call (");
    line_u64(&out_line, s->plant.calls);
    line_str(&out_line, " calls)");
    line_end(&out_line);
    line_str(&out_line, "  [stack] peak of the initialisation ");
    line_u64(&out_line, stack_init);
    line_str(&out_line, " bytes (the call itself ");
    line_u64(&out_line, stack_call);
    line_str(&out_line, "), of the closed loop ");
    line_u64(&out_line, stack_run);
    line_str(&out_line, " bytes (from the top of the stack)");
    line_end(&out_line);
}

/* --- the injection cycle (examples/firmware/src/cycle.rs) -------------------------------- */
#ifdef FW_CYCLE

/* Longest run: 3 s of ticks (the plate cycle is done after about 1.9 s), rounded as
 * Timing::for_period. */
#define CYCLE_MAX_TICKS ((uint32_t)(3.0 / IMM_TS_F64 + 0.5))
/* Hold ticks this long into their stage count for the hold RMSE [s]. */
#define HOLD_SETTLE ((float)0.05)
/* The fill velocity target (fill velocity RMSE <= 1 mm/s) and switchover target
 * (within 0.1 mm of the set stroke) [m/s, m]. */
#define CYCLE_RMSE_V_TARGET 1e-3f
#define CYCLE_SWITCHOVER_TARGET 1e-4f

typedef struct CycleStats {
    uint32_t ticks, fill_ticks, limited, sat, fail, nonfinite, done;
    float rmse_v, max_ev, switchover_y, switchover_t, peak_fill_pressure, hold_rmse_rel,
        hold_overshoot;
    Meter ctrl, plant;
    uint32_t bad_status;
} CycleStats;

/* The filling profile's velocity [m/s] where its position is the stroke y [m] (cycle.rs:
 * `profile.sample(profile.time_at_stroke(y)).y[1]`), through the C API: the profile as a
 * stage-table reference (`ref`), its time at the stroke (imm_reference_time_at_stroke, the
 * library's VelocityProfile::time_at_stroke), the velocity of the reference state there
 * (imm_reference_state: x_d[3] is the profile's velocity). */
static float profile_velocity_at_stroke(const ImmConfig *ref, float y) {
    float t, x[4];
    if (imm_reference_time_at_stroke(ref, y, &t) != IMM_OK ||
        imm_reference_state(ref, t, x) != IMM_OK)
        return __builtin_nanf("");
    return x[3];
}

/* The cycle's closed loop of cycle.rs through imm_tick and imm_injection_plant_step. */
static void run_cycle(void *mem, const ImmConfig *cfg, const ImmCycleConfig *cc, CycleStats *s) {
    *s = (CycleStats){0};
    float nan = __builtin_nanf("");
    s->max_ev = 0.0f;
    s->peak_fill_pressure = s->hold_overshoot = nan;
    s->switchover_y = s->switchover_t = nan;
    float p_sw = nan;
    ImmConfig ref = *cfg;
    ref.reference = IMM_REFERENCE_STAGES;
    ref.n_stages = cc->n_stages;
    for (int i = 0; i < IMM_MAX_STAGES; i++) ref.stages[i] = cc->stages[i];
    ref.blend = cc->blend;
    ref.stop = 0;
    float t0_ref; /* the reference is valid: its time at stroke 0 */
    float x[IMM_INJECTION_PLANT_STATES];
    if (imm_reference_time_at_stroke(&ref, 0.0f, &t0_ref) != IMM_OK ||
        imm_injection_plant_state_len() != IMM_INJECTION_PLANT_STATES ||
        imm_injection_plant_rest_state(cfg, cc, 0.0f, x, IMM_INJECTION_PLANT_STATES) != IMM_OK) {
        s->bad_status = 1;
        return;
    }
    Kahan sv = {0}, sh = {0};
    uint32_t nf = 0, nh = 0, phase_prev = IMM_PHASE_FILL;
    const float hold_blend = cc->hold_blend;
    for (uint32_t k = 0; k < CYCLE_MAX_TICKS; k++) {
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
        s->ticks++;
        int ok = finite(out.u);
        for (int i = 0; i < IMM_INJECTION_PLANT_STATES; i++) ok = ok && finite(x[i]);
        s->nonfinite += !ok;
        s->sat += (out.status & (IMM_STATUS_SATURATED_LOW | IMM_STATUS_SATURATED_HIGH)) != 0;
        s->fail += (out.status & (IMM_STATUS_MEASUREMENT_FAULT | IMM_STATUS_SOLVER_FALLBACK)) != 0;
        if (out.phase == IMM_PHASE_HOLD && phase_prev == IMM_PHASE_FILL) {
            /* the switchover tick, the first hold tick: the stroke and pressure seen */
            s->switchover_y = x[2];
            s->switchover_t = t;
            p_sw = x[1];
        }
        phase_prev = out.phase;
        if (out.phase == IMM_PHASE_FILL) {
            if (!(x[1] <= s->peak_fill_pressure)) s->peak_fill_pressure = x[1];
            if (out.status & IMM_STATUS_PRESSURE_LIMITED) {
                s->limited++;
            } else {
                float e = x[3] - profile_velocity_at_stroke(&ref, x[2]);
                kahan_add(&sv, e * e);
                nf++;
                if (!(__builtin_fabsf(e) <= s->max_ev)) s->max_ev = __builtin_fabsf(e);
            }
        } else if (out.phase == IMM_PHASE_HOLD) {
            /* the holding stage at th into the hold, its setpoint ps */
            float th = t - s->switchover_t, tb = 0.0f;
            uint32_t i = 0;
            while (i + 1 < cc->n_hold && th >= tb + cc->hold[i].duration) {
                tb += cc->hold[i].duration;
                i++;
            }
            float ps = cc->hold[i].pressure;
            float e = (x[1] - ps) / ps;
            float before = i == 0 ? p_sw : cc->hold[i - 1].pressure;
            /* overshoot: rising stages, a falling one once its blend is over */
            if ((ps >= before || th >= tb + hold_blend) && !(e <= s->hold_overshoot))
                s->hold_overshoot = e;
            if (th >= tb + HOLD_SETTLE) {
                kahan_add(&sh, e * e);
                nh++;
            }
        } else {
            s->done = out.phase == IMM_PHASE_DONE;
            break;
        }
        t0 = systick();
        st = imm_injection_plant_step(cfg, cc, x, IMM_INJECTION_PLANT_STATES, out.u,
                                      TS / (float)SUBSTEPS, SUBSTEPS);
        t1 = systick();
        meter_add(&s->plant, elapsed(t0, t1));
        if (st != IMM_OK) {
            s->bad_status = (uint32_t)st;
            return;
        }
    }
    s->fill_ticks = nf + s->limited;
    s->rmse_v = nf ? __builtin_sqrtf(sv.sum / (float)nf) : nan;
    s->hold_rmse_rel = nh ? __builtin_sqrtf(sh.sum / (float)nh) : nan;
}

static uint32_t check_cycle(const CycleStats *s, float switchover_stroke) {
    uint32_t m = 0;
    if (s->nonfinite > 0) m |= CHECK_NONFINITE;
    if (!(s->rmse_v <= CYCLE_RMSE_V_TARGET)) m |= CHECK_RMSE;
    if (!(__builtin_fabsf(s->switchover_y - switchover_stroke) <= CYCLE_SWITCHOVER_TARGET))
        m |= CHECK_END_POSITION;
    if (s->fail > 0) m |= CHECK_CONTROLLER_FAIL;
    if (s->bad_status) m |= CHECK_SETUP;
    if (!s->done) m |= CHECK_CYCLE_DONE;
    return m;
}

static CycleStats cycle_stats;
static uint64_t cycle_ctrl_milli, cycle_worst;

/* The cycle: set up from the exported constants, run, printed. Returns the check mask. */
static uint32_t cycle_policy(uint64_t ovh, uint32_t *peak) {
    /* static, as a drive keeps its configuration: not on the measured stack */
    static ImmConfig cfg;
    static ImmCycleConfig cc;
    if (machine_config(&cfg) != IMM_OK || imm_cycle_config_default(&cc) != IMM_OK)
        return CHECK_SETUP;
    cfg.design = IMM_DESIGN_CYCLE;
    cfg.plant.fl = 0.0f; /* the melt is the load */
    /* the fill's sensors and pressure limit: those the stored design was made for */
    cfg.sensor_mask = IMM_CYCLE_DESIGN.fill.sensor_mask;
#ifdef IMM_ROBUST_P_MAX
    cfg.p_max = IMM_ROBUST_P_MAX;
#endif
    stack_repaint();
    int32_t bad = -1;
    uint32_t depth = stack_depth();
    uint32_t t0 = systick();
    ImmStatus st = imm_init_cycle_stored(mem, sizeof mem, &cfg, &cc, &IMM_CYCLE_DESIGN, &bad);
    uint32_t t1 = systick();
    uint32_t stack_init = stack_peak();
    if (st != IMM_OK) {
        line_str(&out_line, "imm_init_cycle_stored failed: status ");
        line_u64(&out_line, (uint64_t)st);
        line_str(&out_line, ", field ");
        line_u64(&out_line, (uint64_t)(uint32_t)bad);
        line_end(&out_line);
        return CHECK_SETUP;
    }
    stack_repaint();
    CycleStats *s = &cycle_stats;
    run_cycle(mem, &cfg, &cc, s);
    uint32_t stack_run = stack_peak();
    if (stack_init > *peak) *peak = stack_init;
    if (stack_run > *peak) *peak = stack_run;
    cycle_ctrl_milli = meter_milli(&s->ctrl, ovh);
    cycle_worst = meter_max(&s->ctrl, ovh);
    line_str(&out_line, "policy cycle (plate: 60 mm/s x 40 mm, 30 mm/s x 25 mm, switchover at 62 mm, "
                 "hold 3 MPa x 0.5 s):");
    line_end(&out_line);
    line_str(&out_line, "  fill velocity RMSE over stroke ");
    line_exp(&out_line, s->rmse_v, 6);
    line_str(&out_line, " m/s (max |e_v| ");
    line_exp(&out_line, s->max_ev, 3);
    line_str(&out_line, " m/s) over ");
    line_u64(&out_line, s->fill_ticks);
    line_str(&out_line, " fill ticks (");
    line_u64(&out_line, s->limited);
    line_str(&out_line, " pressure-limited excluded)");
    line_end(&out_line);
    line_str(&out_line, "  switchover at y = ");
    line_fixed(&out_line, s->switchover_y, 6);
    line_str(&out_line, " m, t = ");
    line_fixed(&out_line, s->switchover_t, 4);
    line_str(&out_line, " s; peak fill pressure ");
    line_exp(&out_line, s->peak_fill_pressure, 4);
    line_str(&out_line, " Pa; hold RMSE ");
    line_exp(&out_line, s->hold_rmse_rel, 3);
    line_str(&out_line, " of the setpoint (from 50 ms), overshoot ");
    line_exp(&out_line, s->hold_overshoot, 3);
    line_end(&out_line);
    line_str(&out_line, "  ticks ");
    line_u64(&out_line, s->ticks);
    line_str(&out_line, s->done ? " (done true)" : " (done false)");
    line_str(&out_line, ", at a drive limit ");
    line_u64(&out_line, s->sat);
    line_str(&out_line, ", failures ");
    line_u64(&out_line, s->fail);
    line_str(&out_line, ", non-finite ");
    line_u64(&out_line, s->nonfinite);
    line_end(&out_line);
    line_str(&out_line, "  [meas] imm_init_cycle_stored: ");
    line_u64(&out_line, (uint64_t)elapsed(t0, t1) * INSN_PER_SYSTICK);
    line_str(&out_line, " insn; imm_tick: ");
    line_milli(&out_line, cycle_ctrl_milli);
    line_str(&out_line, " insn/tick (");
    line_u64(&out_line, s->ctrl.calls);
    line_str(&out_line, " calls), worst tick ");
    line_u64(&out_line, cycle_worst);
    line_str(&out_line, " insn");
    line_end(&out_line);
    line_str(&out_line, "  [meas] imm_injection_plant_step (5 RK4 steps and the plant's validation): ");
    line_milli(&out_line, meter_milli(&s->plant, ovh));
    line_str(&out_line, " insn/call (");
    line_u64(&out_line, s->plant.calls);
    line_str(&out_line, " calls)");
    line_end(&out_line);
    line_str(&out_line, "  [stack] peak of the initialisation ");
    line_u64(&out_line, stack_init);
    line_str(&out_line, " bytes (the call itself ");
    line_u64(&out_line, stack_init - depth);
    line_str(&out_line, "), of the cycle ");
    line_u64(&out_line, stack_run);
    line_str(&out_line, " bytes");
    line_end(&out_line);
    if (s->bad_status) {
        line_str(&out_line, "  imm_tick / imm_injection_plant_step failed: status ");
        line_u64(&out_line, s->bad_status);
        line_end(&out_line);
    }
    return check_cycle(s, cc.switchover_stroke);
}

static void cycle_result(void) {
    const CycleStats *s = &cycle_stats;
    line_str(&out_line, "RESULT policy=cycle rmse_v=");
    line_exp(&out_line, s->rmse_v, 6);
    line_str(&out_line, " ticks=");
    line_u64(&out_line, s->ticks);
    line_str(&out_line, " insn_per_tick=");
    line_u64(&out_line, (cycle_ctrl_milli + 500u) / 1000u);
    line_str(&out_line, " sat=");
    line_u64(&out_line, s->sat);
    line_str(&out_line, " are_fail=");
    line_u64(&out_line, s->fail);
    line_str(&out_line, " worst_insn=");
    line_u64(&out_line, cycle_worst);
    line_str(&out_line, " switchover_y=");
    line_exp(&out_line, s->switchover_y, 6);
    line_str(&out_line, " hold_rmse=");
    line_exp(&out_line, s->hold_rmse_rel, 3);
    line_str(&out_line, " hold_overshoot=");
    line_exp(&out_line, s->hold_overshoot, 3);
    line_end(&out_line);
}
#endif

int main(void) {
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 0x5u; /* processor clock, counter enabled, no interrupt */

    line_str(&out_line, "imm-firmware-c: vd1 closed loop in f32 through the C API (imm-control-c ");
    line_str(&out_line, imm_version());
    line_str(&out_line, ") on mps2-an386");
    line_end(&out_line);
    uint32_t size = (uint32_t)imm_controller_size(), align = (uint32_t)imm_controller_align();
    line_str(&out_line, "controller memory: imm_controller_size ");
    line_u64(&out_line, size);
    line_str(&out_line, " B, align ");
    line_u64(&out_line, align);
    line_str(&out_line, " (static buffer ");
    line_u64(&out_line, MEM_BYTES);
    line_str(&out_line, " B)");
    line_end(&out_line);
    if (size > MEM_BYTES || align > 16u) {
        sh_write0("controller memory buffer too small\n");
        return (int)CHECK_SETUP;
    }
    uint64_t ovh = overhead_milli();
    line_str(&out_line, "[meas] empty measurement: ");
    line_milli(&out_line, ovh);
    line_str(&out_line, " insn (subtracted below); 40 insn per SysTick tick");
    line_end(&out_line);

    uint32_t fail = 0, peak = stack_peak();
    for (uint32_t i = 0; i < N_POLICIES; i++) {
        const Policy *p = &POLICIES[i];
        stack_repaint();
        static ImmConfig cfg;
        if (machine_config(&cfg) != IMM_OK) return (int)CHECK_SETUP;
        cfg.design = p->design;
        for (int j = 0; j < 4; j++) cfg.gain[j] = FROZEN_GAIN_SI[j];
        if (p->stored) {
            /* the sensors and pressure limit the stored design was made for */
            cfg.sensor_mask = p->stored->sensor_mask;
#ifdef IMM_ROBUST_P_MAX
            cfg.p_max = IMM_ROBUST_P_MAX;
#endif
        }
        int32_t bad = -1;
        uint32_t depth = stack_depth();
        uint32_t t0 = systick();
        ImmStatus st = p->stored ? imm_init_robust_stored(mem, sizeof mem, &cfg, p->stored, &bad)
                                 : imm_init(mem, sizeof mem, &cfg, &bad);
        uint32_t t1 = systick();
        uint64_t init_insn = (uint64_t)elapsed(t0, t1) * INSN_PER_SYSTICK;
        if (st != IMM_OK) {
            line_str(&out_line, "imm_init failed for ");
            line_str(&out_line, p->name);
            line_str(&out_line, ": status ");
            line_u64(&out_line, (uint64_t)st);
            line_str(&out_line, ", field ");
            line_u64(&out_line, (uint64_t)(uint32_t)bad);
            line_end(&out_line);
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
        print_policy(p, s, init_insn, stack_init, stack_init - depth, stack_run, ovh);
        if (s->bad_status) {
            line_str(&out_line, "  imm_tick / imm_plant_step failed: status ");
            line_u64(&out_line, s->bad_status);
            line_end(&out_line);
        }
        fail |= check(s);
    }

#ifdef FW_CYCLE
    fail |= cycle_policy(ovh, &peak);
#endif

    line_str(&out_line, "[stack] whole-run peak ");
    line_u64(&out_line, peak);
    line_str(&out_line, " bytes (paint)");
    line_end(&out_line);
    for (uint32_t i = 0; i < N_POLICIES; i++) {
        const Stats *s = &results[i].s;
        line_str(&out_line, "RESULT policy=");
        line_str(&out_line, POLICIES[i].name);
        line_str(&out_line, " rmse_v=");
        line_exp(&out_line, s->rmse_v, 6);
        line_str(&out_line, " ticks=");
        line_u64(&out_line, s->ticks);
        line_str(&out_line, " insn_per_tick=");
        line_u64(&out_line, (results[i].ctrl_milli + 500u) / 1000u);
        line_str(&out_line, " sat=");
        line_u64(&out_line, s->sat);
        line_str(&out_line, " are_fail=");
        line_u64(&out_line, s->fail);
        line_end(&out_line);
    }
#ifdef FW_CYCLE
    cycle_result();
#endif
    line_str(&out_line, "STACK peak_bytes=");
    line_u64(&out_line, peak);
    line_end(&out_line);
    line_str(&out_line, "imm-firmware-c: done, check mask = ");
    line_u64(&out_line, fail);
    line_end(&out_line);
    return (int)fail;
}
