/* Semihosting output and exit, and the number formatting of the firmware's report lines. */
#ifndef FW_IO_H
#define FW_IO_H

#include <stdint.h>

/* One output line, built piecewise and written by line_end (truncated at LINE_MAX - 1 bytes). */
#define LINE_MAX 512
typedef struct Line {
    char buf[LINE_MAX];
    uint32_t n;
} Line;

void line_str(Line *l, const char *s);
void line_u64(Line *l, uint64_t v);
/* v / 1000 with three decimals ("77.988"). */
void line_milli(Line *l, uint64_t v);
/* As Rust's `{:.<prec>e}` of an f32: the exact decimal value rounded half to even to prec + 1
 * significant digits, exponent without sign for >= 0 and without padding ("3.740334e-6",
 * "2.855e1", "0.000000e0"); "NaN", "inf", "-inf". */
void line_exp(Line *l, float v, int prec);
/* As Rust's `{:.<prec>}` of an f32: fixed point, exact decimal value rounded half to even. */
void line_fixed(Line *l, float v, int prec);
/* Writes the line and a newline through semihosting (SYS_WRITE0) and empties it. */
void line_end(Line *l);

/* Writes a NUL-terminated string (SYS_WRITE0). */
void sh_write0(const char *s);
/* Ends the QEMU run with `code` as its exit status (SYS_EXIT_EXTENDED). */
__attribute__((noreturn)) void sh_exit(uint32_t code);

#endif
