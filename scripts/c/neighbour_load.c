/* A periodic CPU load like the simulator process's beside the controller: the C baselines'
 * neighbour in scripts/bench_loop.py, so the timing floor is measured with the other vCPU as
 * busy as it is during the controller's run (on this VM an idle neighbour vCPU halts, and the
 * host then treats the guest differently: measured, see README).
 *
 *   neighbour_load RATE_HZ SECONDS DUTY [PHASE]
 *
 * Each period: clock_nanosleep(TIMER_ABSTIME) to the grid point (k + PHASE)*T of
 * CLOCK_MONOTONIC (default PHASE 0), then busy for DUTY*T from the wake-up (the simulator's
 * work on a SYNC). A period that went by while stalled is skipped. Prints one JSON object:
 * the CPU share it used (process CPU time / wall time), for the benchmark to report.
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double clock_s(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void sleep_until(double t) {
    struct timespec ts;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {
    }
}

int main(int argc, char **argv) {
    if (argc < 4 || argc > 5) {
        fprintf(stderr, "usage: %s RATE_HZ SECONDS DUTY [PHASE]\n", argv[0]);
        return 2;
    }
    double rate = atof(argv[1]), seconds = atof(argv[2]), duty = atof(argv[3]);
    double phase = argc == 5 ? atof(argv[4]) : 0.0;
    if (!(rate > 0) || !(seconds > 0) || !(duty >= 0 && duty < 1) || !(phase >= 0 && phase <= 1)) {
        fprintf(stderr, "RATE_HZ > 0, SECONDS > 0, DUTY in [0, 1) and PHASE in [0, 1] expected\n");
        return 2;
    }
    double T = 1.0 / rate;
    double w0 = clock_s(CLOCK_MONOTONIC), c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
    double end = w0 + seconds;
    double k = ceil(w0 / T - phase);
    while (1) {
        double start = (k + phase) * T;
        if (start >= end) break;
        sleep_until(start);
        double busy_end = clock_s(CLOCK_MONOTONIC) + duty * T; /* from the wake: DUTY is the share */
        while (clock_s(CLOCK_MONOTONIC) < busy_end) {
        }
        double now = clock_s(CLOCK_MONOTONIC);
        k = fmax(k + 1, ceil(now / T - phase)); /* skip the grid points a stall took */
    }
    double wall = clock_s(CLOCK_MONOTONIC) - w0, cpu = clock_s(CLOCK_PROCESS_CPUTIME_ID) - c0;
    printf("{\"duty\": %.4f, \"cpu_share\": %.4f, \"wall_s\": %.3f}\n", duty, wall > 0 ? cpu / wall : 0.0, wall);
    return 0;
}
