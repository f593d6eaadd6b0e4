/*
 * The C twins of fmus/slave_support.py's helpers (see slave_support.h), and Python's repr.
 */
#include "slave_support.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Mirrors Python's float.__repr__ (float_repr_style "short": the 'r' format of
   PyOS_double_to_string). */
const char *repr_float(double x, char *out, size_t size) {
    if (isnan(x)) {
        snprintf(out, size, "nan");
        return out;
    }
    if (isinf(x)) {
        snprintf(out, size, x < 0 ? "-inf" : "inf");
        return out;
    }
    const char *sign = signbit(x) ? "-" : "";
    double magnitude = fabs(x);
    char digits[32] = "0";
    int exponent = 0; /* magnitude = d.ddd x 10^exponent */
    if (magnitude != 0.0) {
        char buffer[64];
        for (int precision = 1; precision <= 17; precision++) {
            snprintf(buffer, sizeof buffer, "%.*e", precision - 1, magnitude);
            if (strtod(buffer, NULL) == magnitude) break;
        }
        char *e = strchr(buffer, 'e');
        exponent = atoi(e + 1);
        size_t n = 0;
        for (const char *p = buffer; p < e; p++) {
            if (*p != '.') digits[n++] = *p;
        }
        while (n > 1 && digits[n - 1] == '0') n--; /* %.*e may pad: the shortest has no trailing 0 */
        digits[n] = '\0';
    }
    int n = (int)strlen(digits);
    int point = exponent + 1; /* digits before the decimal point */
    if (point <= -4 || point > 16) {
        char exp_text[16];
        snprintf(exp_text, sizeof exp_text, "e%c%02d", exponent < 0 ? '-' : '+', abs(exponent));
        if (n == 1) {
            snprintf(out, size, "%s%s%s", sign, digits, exp_text);
        } else {
            snprintf(out, size, "%s%c.%s%s", sign, digits[0], digits + 1, exp_text);
        }
    } else if (point <= 0) {
        snprintf(out, size, "%s0.%0*d%s", sign, -point, 0, digits);
        if (point == 0) snprintf(out, size, "%s0.%s", sign, digits);
    } else if (point >= n) {
        snprintf(out, size, "%s%s%0*d.0", sign, digits, point - n, 0);
        if (point == n) snprintf(out, size, "%s%s.0", sign, digits);
    } else {
        snprintf(out, size, "%s%.*s.%s", sign, point, digits, digits + point);
    }
    return out;
}

const char *repr_int(long long n, char *out, size_t size) {
    snprintf(out, size, "%lld", n);
    return out;
}

/* Mirrors Python's str.__repr__ for the characters a parameter holds. */
const char *repr_str(const char *s, char *out, size_t size) {
    char quote = (strchr(s, '\'') && !strchr(s, '"')) ? '"' : '\'';
    size_t j = 0;
    if (size < 3) return out;
    out[j++] = quote;
    for (const unsigned char *p = (const unsigned char *)s; *p && j + 5 < size; p++) {
        if (*p == (unsigned char)quote || *p == '\\') {
            out[j++] = '\\';
            out[j++] = (char)*p;
        } else if (*p == '\n') {
            out[j++] = '\\', out[j++] = 'n';
        } else if (*p == '\r') {
            out[j++] = '\\', out[j++] = 'r';
        } else if (*p == '\t') {
            out[j++] = '\\', out[j++] = 't';
        } else if (*p < 0x20 || *p == 0x7f) {
            j += (size_t)snprintf(out + j, size - j, "\\x%02x", *p);
        } else {
            out[j++] = (char)*p; /* UTF-8 bytes of printable characters pass as Python shows them */
        }
    }
    out[j++] = quote;
    out[j] = '\0';
    return out;
}

void add_problem(Problems *problems, const char *format, ...) {
    if (problems->count >= MAX_PROBLEMS) return;
    va_list args;
    va_start(args, format);
    vsnprintf(problems->text[problems->count++], MAX_MESSAGE, format, args);
    va_end(args);
}

/* Mirrors check_parameter of fmus/slave_support.py. */
void check_parameter(Problems *problems, const char *name, double value, double minimum, int inclusive,
                     double below) {
    const char *relation = inclusive ? ">=" : ">";
    char v[64], m[64], b[64], allowed[96];
    repr_float(value, v, sizeof v);
    repr_float(minimum, m, sizeof m);
    if (isinf(minimum) && minimum < 0) {
        snprintf(allowed, sizeof allowed, "a finite number");
    } else {
        snprintf(allowed, sizeof allowed, "a finite number %s %s", relation, m);
    }
    if (!isfinite(value)) {
        add_problem(problems, "parameter %s = %s is not a finite number: it must be %s", name, v, allowed);
    } else if ((inclusive && value < minimum) || (!inclusive && value <= minimum)) {
        add_problem(problems, "parameter %s = %s is out of range: it must be %s %s", name, v, relation, m);
    } else if (value >= below) {
        add_problem(problems, "parameter %s = %s is out of range: it must be < %s", name, v,
                    repr_float(below, b, sizeof b));
    }
}

/* Mirrors check_choice of fmus/slave_support.py. */
void check_choice(Problems *problems, const char *name, const char *value, const char *const choices[], size_t n) {
    for (size_t i = 0; i < n; i++) {
        if (strcmp(value, choices[i]) == 0) return;
    }
    char listed[MAX_MESSAGE] = "", quoted[MAX_MESSAGE], v[MAX_MESSAGE];
    for (size_t i = 0; i < n; i++) {
        size_t used = strlen(listed);
        snprintf(listed + used, sizeof listed - used, "%s%s", i ? ", " : "", repr_str(choices[i], quoted, sizeof quoted));
    }
    add_problem(problems, "parameter %s = %s is not one of %s", name, repr_str(value, v, sizeof v), listed);
}

/* Mirrors instant_tolerance of fmus/slave_support.py for two times (math.ulp of the larger). */
double instant_tolerance(double sample_time, double a, double b) {
    double largest = fmax(fabs(a), fabs(b));
    double ulp = isfinite(largest) ? nextafter(largest, INFINITY) - largest : largest;
    double tolerance = 64.0 * ulp;
    return fmax(1e-9 * sample_time, tolerance);
}
