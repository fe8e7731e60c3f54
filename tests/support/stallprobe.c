/* stallprobe: how late this host wakes a thread that asked to run.
 *
 * A thread wakes every PERIOD_US microseconds on an absolute CLOCK_MONOTONIC grid
 * (clock_nanosleep, ordinary scheduling like the processes under test) and records how late
 * each wake-up was. Real-time tests run it beside the processes they test, so that a safe stop
 * those processes took for a host stall is accepted only when the host did stall.
 *
 * usage: stallprobe [PERIOD_US]   runs until SIGTERM/SIGINT, then prints one JSON object:
 *   {"period_us", "seconds", "wakeups", "max_us", "over_us": {"100": n, ...}}
 * "ready" on stderr once the first wake-up is measured.
 */
#define _POSIX_C_SOURCE 200809L
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static long long ns_of(const struct timespec *t) { return (long long)t->tv_sec * 1000000000LL + t->tv_nsec; }

#define N_EDGES 9
static const long edges_us[N_EDGES] = {100, 200, 500, 1000, 2000, 3000, 10000, 50000, 100000};

int main(int argc, char **argv) {
    long period_us = argc > 1 ? atol(argv[1]) : 1000;
    if (period_us < 50 || period_us > 1000000) {
        fprintf(stderr, "stallprobe: PERIOD_US must be 50..1000000, got %s\n", argv[1]);
        return 2;
    }
    struct sigaction sa = {0};
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    long long counts[N_EDGES] = {0}, wakeups = 0, max_ns = 0;
    struct timespec now, target;
    clock_gettime(CLOCK_MONOTONIC, &target);
    long long start = ns_of(&target), next = start;
    while (!stop_requested) {
        next += period_us * 1000LL;
        target.tv_sec = (time_t)(next / 1000000000LL);
        target.tv_nsec = (long)(next % 1000000000LL);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &target, NULL) != 0 && !stop_requested) {}
        if (stop_requested) break;
        clock_gettime(CLOCK_MONOTONIC, &now);
        long long late = ns_of(&now) - next;
        if (late < 0) late = 0;
        if (wakeups++ == 0) fprintf(stderr, "ready\n");
        if (late > max_ns) max_ns = late;
        for (int i = 0; i < N_EDGES; i++) if (late > edges_us[i] * 1000LL) counts[i]++;
        if (late > period_us * 1000LL) next = ns_of(&now);  /* a stall: no burst of catch-up wakes */
    }
    clock_gettime(CLOCK_MONOTONIC, &now);
    printf("{\"period_us\": %ld, \"seconds\": %.6f, \"wakeups\": %lld, \"max_us\": %.3f, \"over_us\": {",
           period_us, (ns_of(&now) - start) / 1e9, wakeups, max_ns / 1e3);
    for (int i = 0; i < N_EDGES; i++) printf("%s\"%ld\": %lld", i ? ", " : "", edges_us[i], counts[i]);
    printf("}}\n");
    return 0;
}
