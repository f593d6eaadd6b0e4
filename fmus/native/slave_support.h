/*
 * What every native model shares: the C twins of fmus/slave_support.py's parameter checks and
 * instant tolerance, and Python's repr of a float, an int and a string (the messages name values
 * as the Python slaves' f-strings do, {value!r}).
 */
#ifndef ROBOTRACK_NATIVE_SLAVE_SUPPORT_H
#define ROBOTRACK_NATIVE_SLAVE_SUPPORT_H

#include <stddef.h>

#include "model.h"

#define LB_IN 0.1129848290276167 /* N.m per lb.in (SPEC section 2) */
#define INCH 0.0254              /* m */
#define MIL (1e-3 * INCH)        /* m */

/* repr(x) of a Python float: the shortest digits that read back to x, laid out as Python does
   (fixed point for exponents -4 .. 15, else d.ddde+XX; "inf", "nan", "-0.0"). */
const char *repr_float(double x, char *out, size_t size);

/* repr(n) of a Python int. */
const char *repr_int(long long n, char *out, size_t size);

/* repr(s) of a Python str: quoted with ' (or " if s holds ' and no "), backslash escapes. */
const char *repr_str(const char *s, char *out, size_t size);

/* check_parameter: add a problem if value is not a finite number in range (>= minimum when
   inclusive, else > minimum; and < below when below is finite). */
void check_parameter(Problems *problems, const char *name, double value, double minimum, int inclusive,
                     double below);

/* check_choice: add a problem if value is not one of the n choices. */
void check_choice(Problems *problems, const char *name, const char *value, const char *const choices[], size_t n);

/* instant_tolerance(sample_time, a, b): 1e-9 sample times or 64 units in the last place of the
   larger of |a|, |b|, whichever is more. */
double instant_tolerance(double sample_time, double a, double b);

#endif
