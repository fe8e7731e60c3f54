/*
 * Example port of the cableloop node logic: one actuator node on a Linux
 * single-board computer with SocketCAN (also runs on a PC against vcan).
 *
 * What a port provides is the cl_hal_t of cl_node.h: a microsecond clock, the
 * encoder (lm), the spring sensor (delta), velocity and acceleration estimates,
 * the force output, the position servo for the safe state's braking profile,
 * the brake, and a CAN send. Everything else (state machine, watchdog, ESTOP,
 * E2E checks, FB/STATUS) is cl_node.c, unchanged.
 *
 * The hardware functions below are marked PORT: this skeleton integrates a
 * free carriage (mass CARRIAGE_MASS under the commanded force) so that it runs
 * without hardware; replace them with the drive's and the sensors' drivers.
 *
 * Build:  cc -std=c99 -O2 -I.. socketcan_node.c ../cl_node.c ../cl_e2e.c ../cableloop_can.c -lm -o node
 * Run:    ./node vcan0 1      (interface, node id 1..3; Ctrl-C stops)
 *
 * On an MCU (e.g. FDCAN on an STM32G4), the same structure: the RX interrupt
 * queues frames, the main loop calls cl_node_handle() for each and
 * cl_node_service() from a 1 kHz timer; the send hook writes the TX FIFO and
 * returns false when it is full (an FB that cannot go out in its cycle is
 * dropped, never sent late: PROTOCOL.md, End-to-end protection).
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "cl_node.h"

#define CARRIAGE_MASS 0.5 /* kg, PORT: the simulated carriage of this skeleton */

typedef struct {
    int sock;
    double x, v, a, force;     /* PORT: the carriage (here: integrated) */
    double ref_x, ref_v;       /* safe-profile reference the position servo follows */
    int servo, braked;
    uint64_t last_us;
} board_t;

static volatile sig_atomic_t stop_requested;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static uint64_t now_us(void *ctx)
{
    struct timespec ts;
    (void)ctx;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

/* PORT: read the encoder; here the integrated carriage, advanced to now. */
static void integrate(board_t *b)
{
    uint64_t t = now_us(NULL);
    double dt = b->last_us ? (double)(t - b->last_us) * 1e-6 : 0.0;
    b->last_us = t;
    if (b->braked) {
        b->v = b->a = 0.0;
    } else if (b->servo) {
        b->a = (b->ref_v - b->v) / (dt > 0.0 ? dt : 1e-3);
        b->v = b->ref_v;
        b->x = b->ref_x;
    } else {
        b->a = b->force / CARRIAGE_MASS;
        b->v += b->a * dt;
        b->x += b->v * dt;
    }
}

static double read_encoder(void *ctx) { integrate(ctx); return ((board_t *)ctx)->x; }
static double read_spring(void *ctx) { (void)ctx; return 0.0; }             /* PORT: spring sensor */
static double read_velocity(void *ctx) { return ((board_t *)ctx)->v; }      /* PORT: filtered encoder */
static double read_acceleration(void *ctx) { return ((board_t *)ctx)->a; }  /* PORT */
static double measured_force(void *ctx) { return ((board_t *)ctx)->force; } /* PORT: drive current * kt */

static void set_force(void *ctx, double fm) /* PORT: drive's force (current) command */
{
    board_t *b = ctx;
    integrate(b);
    b->force = fm;
    b->servo = 0;
}

static void servo_position(void *ctx, double x, double v, double a) /* PORT: position servo */
{
    board_t *b = ctx;
    (void)a;
    integrate(b);
    b->ref_x = x;
    b->ref_v = v;
    b->servo = 1;
}

static void brake(void *ctx, bool engage) /* PORT: brake / position hold */
{
    board_t *b = ctx;
    integrate(b);
    b->braked = engage;
}

static bool send_frame(void *ctx, const cl_frame_t *f)
{
    struct can_frame out;
    board_t *b = ctx;
    memset(&out, 0, sizeof(out));
    out.can_id = f->id;
    out.can_dlc = f->len;
    memcpy(out.data, f->data, f->len);
    /* non-blocking: a full TX queue drops the frame rather than sending it late */
    return send(b->sock, &out, sizeof(out), MSG_DONTWAIT) == (ssize_t)sizeof(out);
}

static int open_can(const char *ifname)
{
    struct sockaddr_can addr;
    unsigned index = if_nametoindex(ifname);
    int s;
    if (index == 0u) return -1;
    s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) return -1;
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)index;
    if (bind(s, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        close(s);
        return -1;
    }
    return s;
}

int main(int argc, char **argv)
{
    board_t board;
    cl_node_driver_t drv;
    cl_hal_t hal;
    cl_node_config_t cfg = {1u, 50000u, 50000u, 12.0, 0.05}; /* [can] command_timeout, status_period, ... */
    uint64_t next_service;
    if (argc != 3 || atoi(argv[2]) < 1 || atoi(argv[2]) > (int)CL_MAX_NODES) {
        fprintf(stderr, "usage: %s CAN_INTERFACE NODE_ID(1..3)\n", argv[0]);
        return 2;
    }
    memset(&board, 0, sizeof(board));
    board.sock = open_can(argv[1]);
    if (board.sock < 0) {
        fprintf(stderr, "%s: %s\n", argv[1], strerror(errno));
        return 1;
    }
    cfg.node = (uint8_t)atoi(argv[2]);
    hal.ctx = &board;
    hal.now_us = now_us;
    hal.read_encoder = read_encoder;
    hal.read_spring = read_spring;
    hal.read_velocity = read_velocity;
    hal.read_acceleration = read_acceleration;
    hal.measured_force = measured_force;
    hal.set_force = set_force;
    hal.servo_position = servo_position;
    hal.brake = brake;
    hal.send = send_frame;
    if (cl_driver_init(&drv, &cfg) != CL_NODE_OK) return 2;
    cl_node_boot(&drv.node); /* PORT: after the drive's self-test passed */
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    next_service = now_us(NULL);
    while (!stop_requested) {
        struct pollfd pfd = {board.sock, POLLIN, 0};
        uint64_t t = now_us(NULL);
        int wait_ms = t >= next_service ? 0 : (int)((next_service - t + 999u) / 1000u); /* no busy wait */
        if (poll(&pfd, 1, wait_ms) > 0 && (pfd.revents & POLLIN)) {
            struct can_frame in;
            if (recv(board.sock, &in, sizeof(in), 0) == (ssize_t)sizeof(in)) {
                cl_frame_t f;
                memset(&f, 0, sizeof(f));
                f.id = in.can_id & CAN_EFF_MASK;
                f.flags = (uint8_t)(((in.can_id & CAN_EFF_FLAG) ? CL_FRAME_EXTENDED : 0u) |
                                    ((in.can_id & CAN_RTR_FLAG) ? CL_FRAME_REMOTE : 0u) |
                                    ((in.can_id & CAN_ERR_FLAG) ? CL_FRAME_ERROR : 0u));
                f.len = in.can_dlc > 8u ? 8u : in.can_dlc;
                memcpy(f.data, in.data, f.len);
                cl_node_handle(&drv, &hal, &f);
            }
        }
        if (now_us(NULL) >= next_service) {
            cl_node_service(&drv, &hal);
            next_service += 1000u; /* 1 kHz */
        }
    }
    close(board.sock);
    return 0;
}
