/* Timing floor of this machine at a fixed rate: what the controller's loop is compared with.
 *
 *   timing_baseline sleep|spin RATE_HZ SECONDS DEADLINE_FACTOR [RAW_FILE|- [PHASE]]
 *
 * sleep: clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) to each absolute deadline t0 + k*T.
 * spin:  busy-wait on clock_gettime to each deadline.
 * A deadline missed by a whole period or more (a stall) skips the slots that went by, as the
 * controller's Pacer does (controller/timing.py). Both do nothing else. Prints one JSON object: period error |period - T| percentiles (µs)
 * and deadline misses (period > DEADLINE_FACTOR * T), the same statistics the controller reports.
 * RAW_FILE: also write every period (s), one per line, in order (for pooling interleaved runs).
 * PHASE (fraction of T, default: none): deadlines at (k + PHASE)*T of CLOCK_MONOTONIC, as the
 * controller's Pacer with [control] grid_phase does (away from the kernel's tick).
 */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <math.h>

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pct(const double *s, long n, double p) {
    long i = (long)(p / 100.0 * (double)(n - 1) + 0.5);
    return s[i < 0 ? 0 : (i >= n ? n - 1 : i)];
}

int main(int argc, char **argv) {
    if (argc < 5 || argc > 7 || (strcmp(argv[1], "sleep") && strcmp(argv[1], "spin"))) {
        fprintf(stderr, "usage: %s sleep|spin RATE_HZ SECONDS DEADLINE_FACTOR [RAW_FILE|- [PHASE]]\n", argv[0]);
        return 2;
    }
    int spin = strcmp(argv[1], "spin") == 0;
    double rate = atof(argv[2]), seconds = atof(argv[3]), factor = atof(argv[4]);
    if (!(rate > 0) || !(seconds > 0) || !(factor > 1)) {
        fprintf(stderr, "RATE_HZ, SECONDS > 0 and DEADLINE_FACTOR > 1 expected\n");
        return 2;
    }
    double T = 1.0 / rate;
    long n = (long)(seconds * rate);
    double *err = malloc(sizeof(double) * (size_t)n), *per = malloc(sizeof(double) * (size_t)n);
    if (!err || !per) return 1;
    double base = now_s();
    if (argc == 7) {
        double phase = atof(argv[6]);
        if (!(phase >= 0 && phase <= 1)) {
            fprintf(stderr, "PHASE in [0, 1] expected\n");
            return 2;
        }
        base = (ceil(base / T - phase) + phase) * T; /* the first grid point from now */
        while (now_s() < base) {
        }
    }
    double last = base;
    long misses = 0;
    long slot = 0;
    for (long k = 1; k <= n; k++) {
        double deadline = base + (double)(++slot) * T, late = now_s() - deadline;
        if (late >= T) {
            long jump = (long)(late / T) + 1;
            slot += jump;
            deadline += (double)jump * T;
        }
        if (spin) {
            while (now_s() < deadline) {
            }
        } else {
            struct timespec ts;
            ts.tv_sec = (time_t)deadline;
            ts.tv_nsec = (long)((deadline - (double)ts.tv_sec) * 1e9);
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {
            }
        }
        double t = now_s(), period = t - last;
        last = t;
        per[k - 1] = period;
        err[k - 1] = (period > T ? period - T : T - period) * 1e6;
        if (period > factor * T) misses++;
    }
    if (argc >= 6 && strcmp(argv[5], "-") != 0) {
        FILE *f = fopen(argv[5], "w");
        if (!f) {
            perror(argv[5]);
            return 1;
        }
        for (long k = 0; k < n; k++) fprintf(f, "%.9e\n", per[k]);
        if (fclose(f) != 0) {
            perror(argv[5]);
            return 1;
        }
    }
    qsort(err, (size_t)n, sizeof(double), cmp);
    printf("{\"mode\": \"%s\", \"cycles\": %ld, \"period_error_p50_us\": %.3f, \"period_error_p99_us\": %.3f, "
           "\"period_error_p99_9_us\": %.3f, \"period_error_max_us\": %.3f, \"deadline_misses\": %ld}\n",
           argv[1], n, pct(err, n, 50), pct(err, n, 99), pct(err, n, 99.9), err[n - 1], misses);
    free(err);
    free(per);
    return 0;
}
