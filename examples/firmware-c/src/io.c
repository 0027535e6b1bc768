/* Semihosting (ARM semihosting v2 through `bkpt 0xAB`, as QEMU implements it with
 * -semihosting-config enable=on,target=native) and exact number formatting.
 *
 * The float formatting reproduces Rust's `{:.Ne}` / `{:.N}` of an f32 digit for digit, so
 * that the RESULT lines of this firmware and of the Rust firmware can be compared as text:
 * the float's exact decimal expansion (m * 2^e written out with a decimal big number, at most
 * 113 digits for an f32) rounded half to even at the requested digit, which is what Rust's
 * exact formatting (core::num::flt2dec, Grisu with the Dragon4 fallback) prints. */
#include "io.h"

enum { SYS_WRITE0 = 0x04, SYS_EXIT_EXTENDED = 0x20 };
/* ADP_Stopped_ApplicationExit: the reason code of SYS_EXIT(_EXTENDED). */
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u

static uint32_t semihost(uint32_t op, const void *arg) {
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void sh_write0(const char *s) { (void)semihost(SYS_WRITE0, s); }

void sh_exit(uint32_t code) {
    const uint32_t block[2] = {ADP_STOPPED_APPLICATION_EXIT, code};
    (void)semihost(SYS_EXIT_EXTENDED, block);
    for (;;) __asm__ volatile("bkpt 0");
}

static void line_ch(Line *l, char c) {
    if (l->n + 1 < LINE_MAX) l->buf[l->n++] = c;
}

void line_str(Line *l, const char *s) {
    while (*s) line_ch(l, *s++);
}

void line_u64(Line *l, uint64_t v) {
    char d[20];
    int n = 0;
    do {
        d[n++] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v);
    while (n) line_ch(l, d[--n]);
}

void line_milli(Line *l, uint64_t v) {
    line_u64(l, v / 1000u);
    line_ch(l, '.');
    uint32_t f = (uint32_t)(v % 1000u);
    line_ch(l, (char)('0' + (int)(f / 100u)));
    line_ch(l, (char)('0' + (int)(f / 10u % 10u)));
    line_ch(l, (char)('0' + (int)(f % 10u)));
}

void line_end(Line *l) {
    l->buf[l->n < LINE_MAX - 1 ? l->n : LINE_MAX - 2] = '\n';
    l->buf[(l->n < LINE_MAX - 1 ? l->n : LINE_MAX - 2) + 1] = '\0';
    sh_write0(l->buf);
    l->n = 0;
}

/* The exact decimal value of a finite, non-negative float: value = D * 10^exp10 with D the
 * integer of the digits d[0..n) (most significant first). An f32 is m * 2^e with m < 2^24 and
 * -149 <= e <= 104: m * 5^-e (e < 0, at most 8 + 105 digits) or m * 2^e (at most 39 digits). */
#define DEC_MAX 128
typedef struct Dec {
    uint8_t d[DEC_MAX];
    int n;
    int exp10;
} Dec;

static void dec_of(float v, Dec *x) {
    uint32_t bits;
    __builtin_memcpy(&bits, &v, sizeof bits);
    uint32_t field = (bits >> 23) & 0xFFu, m = bits & 0x7FFFFFu;
    int e2;
    if (field == 0) {
        e2 = -149;
    } else {
        m |= 0x800000u;
        e2 = (int)field - 150;
    }
    uint8_t le[DEC_MAX]; /* little-endian decimal digits */
    int n = 0;
    do {
        le[n++] = (uint8_t)(m % 10u);
        m /= 10u;
    } while (m);
    int times = e2 >= 0 ? e2 : -e2;
    uint32_t mul = e2 >= 0 ? 2u : 5u;
    for (int k = 0; k < times; k++) {
        uint32_t carry = 0;
        for (int i = 0; i < n; i++) {
            uint32_t p = le[i] * mul + carry;
            le[i] = (uint8_t)(p % 10u);
            carry = p / 10u;
        }
        while (carry && n < DEC_MAX) {
            le[n++] = (uint8_t)(carry % 10u);
            carry /= 10u;
        }
    }
    while (n > 1 && le[n - 1] == 0) n--;
    x->n = n;
    for (int i = 0; i < n; i++) x->d[i] = le[n - 1 - i];
    x->exp10 = e2 >= 0 ? 0 : e2;
}

/* Rounds `x` to its first `k` digits (k >= 0), half to even; pads with zeros when k > n.
 * Returns 1 if rounding up carried into a new leading digit (then x has k + 1 digits,
 * "100...0"). */
static int dec_round(Dec *x, int k) {
    if (k >= x->n) {
        while (x->n < k && x->n < DEC_MAX) {
            x->d[x->n++] = 0;
            x->exp10--;
        }
        return 0;
    }
    int up;
    uint8_t first = x->d[k];
    if (first != 5) {
        up = first > 5;
    } else {
        int rest = 0;
        for (int i = k + 1; i < x->n; i++) rest |= x->d[i];
        up = rest ? 1 : (k > 0 && (x->d[k - 1] & 1u));
    }
    x->exp10 += x->n - k;
    x->n = k;
    if (!up) {
        if (k == 0) {
            x->d[0] = 0;
            x->n = 1;
        }
        return 0;
    }
    int i = k - 1;
    while (i >= 0 && x->d[i] == 9) x->d[i--] = 0;
    if (i >= 0) {
        x->d[i]++;
        return 0;
    }
    for (int j = x->n; j > 0; j--) x->d[j] = x->d[j - 1];
    x->d[0] = 1;
    x->n++;
    return 1;
}

/* Sign, NaN and infinities; returns 1 if v was written. */
static int special(Line *l, float *v) {
    uint32_t bits;
    __builtin_memcpy(&bits, v, sizeof bits);
    if ((bits & 0x7F800000u) == 0x7F800000u && (bits & 0x7FFFFFu)) {
        line_str(l, "NaN");
        return 1;
    }
    if (bits >> 31) {
        line_ch(l, '-');
        bits &= 0x7FFFFFFFu;
        __builtin_memcpy(v, &bits, sizeof bits);
    }
    if (bits == 0x7F800000u) {
        line_str(l, "inf");
        return 1;
    }
    return 0;
}

void line_exp(Line *l, float v, int prec) {
    if (special(l, &v)) return;
    Dec x;
    dec_of(v, &x);
    int p = prec + 1;
    if (dec_round(&x, p)) { /* "100..0" with p + 1 digits: drop a zero */
        x.n--;
        x.exp10++;
    }
    line_ch(l, (char)('0' + x.d[0]));
    if (prec > 0) line_ch(l, '.');
    for (int i = 1; i < p; i++) line_ch(l, (char)('0' + x.d[i]));
    line_ch(l, 'e');
    int e = x.exp10 + p - 1;
    if (v == 0.0f) e = 0;
    if (e < 0) {
        line_ch(l, '-');
        e = -e;
    }
    line_u64(l, (uint64_t)e);
}

void line_fixed(Line *l, float v, int prec) {
    if (special(l, &v)) return;
    Dec x;
    dec_of(v, &x);
    /* keep the digits down to 10^-prec */
    int k = x.n + x.exp10 + prec;
    if (k < 0) {
        x.n = 1;
        x.d[0] = 0;
        x.exp10 = -prec;
    } else {
        dec_round(&x, k);
        if (x.exp10 > -prec) { /* rounded to zero digits: "0" at 10^-prec */
            x.exp10 = -prec;
        }
    }
    /* digit i has the power 10^(exp10 + n - 1 - i); print from max(top, 0) down to -prec */
    int top = x.exp10 + x.n - 1;
    for (int pw = top > 0 ? top : 0; pw >= -prec; pw--) {
        int i = x.n - 1 - (pw - x.exp10);
        line_ch(l, (char)('0' + ((i >= 0 && i < x.n) ? x.d[i] : 0)));
        if (pw == 0 && prec > 0) line_ch(l, '.');
    }
}
