/*
 * Bounded random driver for the C node logic, built with ASan/UBSan by
 * tests/firmware_iface/test_c_node.py: random and well-formed-then-damaged frames
 * through the driver layer (cl_node_handle / cl_node_service) over a fake HAL,
 * checking the protocol's invariants after every step; then a directed run of
 * the safe state's braking profile. Exit 0 and one summary line, or 1 and the
 * broken invariant.
 *
 * usage: node_fuzz ITERATIONS SEED
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cableloop_can.h"
#include "cl_node.h"

static uint64_t rng_state;

static uint32_t rnd(void)
{ /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 2685821657736338717ULL) >> 32);
}

typedef struct {
    uint64_t now;
    double x, v, a, force;
    int braked;
    unsigned sent, bad_sent;
    double ref_x, ref_v, ref_a;
    unsigned servo_calls;
} fake_t;

static uint64_t hal_now(void *c) { return ((fake_t *)c)->now; }
static double hal_enc(void *c) { return ((fake_t *)c)->x; }
static double hal_spring(void *c) { (void)c; return 0.001 * (double)(rnd() % 100) - 0.05; }
static double hal_vel(void *c) { return ((fake_t *)c)->v; }
static double hal_acc(void *c) { return ((fake_t *)c)->a; }
static double hal_force(void *c) { return ((fake_t *)c)->force; }
static void hal_set_force(void *c, double fm) { ((fake_t *)c)->force = fm; }
static void hal_servo(void *c, double x, double v, double a)
{
    fake_t *f = (fake_t *)c;
    f->ref_x = x;
    f->ref_v = v;
    f->ref_a = a;
    f->servo_calls++;
}
static void hal_brake(void *c, bool on) { ((fake_t *)c)->braked = on; }
static bool hal_send(void *c, const cl_frame_t *fr)
{
    fake_t *f = (fake_t *)c;
    f->sent++;
    if (fr->len > 8u || !cl_frame_crc_ok((uint16_t)fr->id, fr->data, fr->len)) f->bad_sent++;
    return true;
}

static int fail(const char *what, unsigned long i)
{
    fprintf(stderr, "invariant broken at step %lu: %s\n", i, what);
    return 1;
}

/* A well-formed controller frame with a running counter (CMD, NODE_CTRL or ESTOP). */
static void good_frame(cl_frame_t *f, uint8_t *counter)
{
    unsigned kind = rnd() % 10u;
    memset(f, 0, sizeof(*f));
    *counter = (uint8_t)((*counter + 1u) & 0x0Fu);
    if (kind < 7u) {
        struct cableloop_can_cmd_t m;
        memset(&m, 0, sizeof(m));
        m.counter = *counter;
        m.mode1 = (uint8_t)(rnd() % 3u);
        m.mode2 = (uint8_t)(rnd() % 3u);
        m.mode3 = (uint8_t)(rnd() % 3u);
        m.force1 = (int16_t)((int)(rnd() % 32001u) - 16000);
        m.force2 = (int16_t)((int)(rnd() % 32001u) - 16000);
        m.force3 = (int16_t)((int)(rnd() % 32001u) - 16000);
        f->id = CABLELOOP_CAN_CMD_FRAME_ID;
        f->len = 8u;
        (void)cableloop_can_cmd_pack(f->data, &m, 8u);
    } else if (kind < 9u) {
        struct cableloop_can_node_ctrl_t m;
        m.crc = 0u;
        m.counter = *counter;
        m.command = (uint8_t)(1u + rnd() % 3u);
        m.node = (uint8_t)(rnd() % 4u);
        f->id = CABLELOOP_CAN_NODE_CTRL_FRAME_ID;
        f->len = 4u;
        (void)cableloop_can_node_ctrl_pack(f->data, &m, 4u);
    } else {
        struct cableloop_can_estop_t m;
        m.crc = 0u;
        m.counter = *counter;
        m.reason = (uint8_t)(rnd() % 16u);
        f->id = CABLELOOP_CAN_ESTOP_FRAME_ID;
        f->len = 2u;
        (void)cableloop_can_estop_pack(f->data, &m, 2u);
    }
    cl_frame_seal((uint16_t)f->id, f->data, f->len);
}

static void damage(cl_frame_t *f)
{
    unsigned how = rnd() % 8u;
    if (how == 0u && f->len > 0u) f->data[rnd() % f->len] ^= (uint8_t)(1u << (rnd() % 8u));
    else if (how == 1u) f->len = (uint8_t)(rnd() % (CL_FRAME_MAX_DATA + 1u));
    else if (how == 2u) f->flags = (uint8_t)(rnd() & 0x0Fu);
    else if (how == 3u) f->id = rnd() & 0x1FFFFFFFu;
}

static const cl_hal_t *make_hal(fake_t *fake, cl_hal_t *hal)
{
    hal->ctx = fake;
    hal->now_us = hal_now;
    hal->read_encoder = hal_enc;
    hal->read_spring = hal_spring;
    hal->read_velocity = hal_vel;
    hal->read_acceleration = hal_acc;
    hal->measured_force = hal_force;
    hal->set_force = hal_set_force;
    hal->servo_position = hal_servo;
    hal->brake = hal_brake;
    hal->send = hal_send;
    return hal;
}

static int fuzz(unsigned long iterations)
{
    cl_node_driver_t d[3];
    cl_node_t bank[3];
    fake_t fake;
    cl_hal_t hal;
    cl_node_config_t cfg = {1u, 50000u, 50000u, 12.0, 0.05};
    uint8_t counter = 0u;
    unsigned long i, enabled_steps = 0, force_steps = 0, faults = 0;
    unsigned k;
    memset(&fake, 0, sizeof(fake));
    make_hal(&fake, &hal);
    for (k = 0; k < 3u; k++) {
        cfg.node = (uint8_t)(k + 1u);
        if (cl_driver_init(&d[k], &cfg) != CL_NODE_OK || cl_node_init(&bank[k], &cfg) != CL_NODE_OK)
            return fail("init", 0);
        cl_node_boot(&d[k].node);
        cl_node_boot(&bank[k]);
    }
    cfg.node = 0u;
    if (cl_node_init(&bank[0], &cfg) != CL_NODE_EINVAL) return fail("node 0 accepted", 0);
    cfg.node = 1u;
    (void)cl_node_init(&bank[0], &cfg);
    cl_node_boot(&bank[0]);
    for (i = 0; i < iterations; i++) {
        cl_frame_t f;
        unsigned r = rnd() % 100u;
        fake.now += rnd() % 4u == 0u ? (uint64_t)(rnd() % 80000u) : (uint64_t)(rnd() % 1500u);
        fake.x = 0.4 * sin((double)fake.now * 1e-6);
        fake.v = 0.4 * cos((double)fake.now * 1e-6);
        fake.a = -fake.x;
        if (r < 60u) {
            good_frame(&f, &counter);
            if (rnd() % 5u == 0u) damage(&f);
        } else if (r < 75u) {
            memset(&f, 0, sizeof(f));
            f.id = rnd() % 4u ? (rnd() & 0x7FFu) : (uint32_t)(0x100u + rnd() % 4u);
            f.len = (uint8_t)(rnd() % (CL_FRAME_MAX_DATA + 1u));
            f.flags = (uint8_t)(rnd() % 8u == 0u ? rnd() & 0x0Fu : 0u);
            for (k = 0; k < f.len; k++) f.data[k] = (uint8_t)rnd();
        } else if (r < 78u) {
            cl_node_raise_fault(&d[rnd() % 3u].node, (cl_fault_t)(1u + rnd() % 7u));
            continue;
        } else {
            for (k = 0; k < 3u; k++) cl_node_service(&d[k], &hal);
            cl_bank_tick(bank, 3u, fake.now);
            (void)cl_bank_status_due(bank, 3u, fake.now);
            continue;
        }
        for (k = 0; k < 3u; k++) cl_node_handle(&d[k], &hal, &f);
        (void)cl_bank_on_frame(bank, 3u, f.id, f.flags, f.data, f.len, fake.now);
        for (k = 0; k < 3u; k++) {
            const cl_node_t *n = &d[k].node;
            if (n->state > CL_STATE_FAULT) return fail("state out of range", i);
            if (n->fault > CL_FAULT_E2E) return fail("fault out of range", i);
            if (n->mode > CL_MODE_HOLD) return fail("mode out of range", i);
            if (n->state != CL_STATE_ENABLED && (n->mode != CL_MODE_DISABLED || n->force_setpoint != 0.0))
                return fail("a setpoint outside ENABLED", i);
            if (!(fabs(n->force_setpoint) <= 160.0)) return fail("setpoint outside the DBC range", i);
            if ((n->state == CL_STATE_FAULT) != (n->fault != CL_FAULT_NONE)) return fail("FAULT without a fault", i);
            if (f.id == CABLELOOP_CAN_ESTOP_FRAME_ID && !(f.flags & (CL_FRAME_EXTENDED | CL_FRAME_ERROR)) &&
                n->state != CL_STATE_FAULT)
                return fail("an ESTOP not obeyed", i);
            enabled_steps += n->state == CL_STATE_ENABLED;
            force_steps += cl_node_applies_force(n);
            faults += n->state == CL_STATE_FAULT;
        }
        if (fake.bad_sent) return fail("a frame sent with a bad CRC or length", i);
    }
    printf("fuzz: %lu steps, %u frames sent, node-steps enabled %lu, in force %lu, in fault %lu\n", iterations,
           fake.sent, enabled_steps, force_steps, faults);
    if (force_steps == 0u || faults == 0u) return fail("the run never reached force mode or a fault", i);
    return 0;
}

/* Enabled in force mode at 0.6 m/s, then an ESTOP: the reference brakes with bounded jerk and
 * acceleration to rest, then the brake engages. */
static int braking(void)
{
    cl_node_driver_t d;
    fake_t fake;
    cl_hal_t hal;
    cl_frame_t f;
    cl_node_config_t cfg = {1u, 50000u, 50000u, 12.0, 0.05};
    struct cableloop_can_node_ctrl_t ctrl = {0u, 1u, 1u, 0u};
    struct cableloop_can_cmd_t cmd;
    struct cableloop_can_estop_t estop = {0u, 1u, 0u};
    double prev_a = 0.0, jerk = cfg.safe_decel / cfg.safe_ramp;
    unsigned ms;
    memset(&fake, 0, sizeof(fake));
    memset(&cmd, 0, sizeof(cmd));
    make_hal(&fake, &hal);
    (void)cl_driver_init(&d, &cfg);
    cl_node_boot(&d.node);
    memset(&f, 0, sizeof(f));
    f.id = CABLELOOP_CAN_NODE_CTRL_FRAME_ID;
    f.len = 4u;
    (void)cableloop_can_node_ctrl_pack(f.data, &ctrl, 4u);
    cl_frame_seal((uint16_t)f.id, f.data, f.len);
    cl_node_handle(&d, &hal, &f);
    cmd.counter = 1u;
    cmd.mode1 = 1u;
    cmd.force1 = 1000;
    f.id = CABLELOOP_CAN_CMD_FRAME_ID;
    f.len = 8u;
    (void)cableloop_can_cmd_pack(f.data, &cmd, 8u);
    cl_frame_seal((uint16_t)f.id, f.data, f.len);
    fake.now = 1000u;
    fake.v = 0.6;
    cl_node_handle(&d, &hal, &f);
    if (!cl_node_applies_force(&d.node) || fake.force != 10.0 || fake.braked) return fail("force mode", 0);
    f.id = CABLELOOP_CAN_ESTOP_FRAME_ID;
    f.len = 2u;
    (void)cableloop_can_estop_pack(f.data, &estop, 2u);
    cl_frame_seal((uint16_t)f.id, f.data, f.len);
    fake.now = 2000u;
    cl_node_handle(&d, &hal, &f);
    for (ms = 0; ms < 300u && !fake.braked; ms++) {
        fake.now += 1000u;
        cl_node_service(&d, &hal);
        if (fabs(fake.ref_a) > cfg.safe_decel * (1.0 + 1e-9)) return fail("braking beyond safe_decel", ms);
        /* bounded jerk; the step onto rest drops what is left of a: three jerk steps at most */
        if (fabs(fake.ref_a - prev_a) > jerk * 1e-3 * (fake.braked ? 3.0 : 1.0 + 1e-9)) {
            fprintf(stderr, "a %g -> %g\n", prev_a, fake.ref_a);
            return fail("a jerk beyond decel/ramp", ms);
        }
        if (fake.ref_v < 0.0) return fail("the reference reversed", ms);
        prev_a = fake.ref_a;
    }
    /* rest after v0/decel + 1.5 ramp at most (the jerk-limited start and the eased end) */
    if (!fake.braked || ms > (unsigned)(1e3 * (0.6 / cfg.safe_decel + 1.5 * cfg.safe_ramp)))
        return fail("not at rest and braked in time", ms);
    printf("braking: from 0.6 m/s to rest in %u ms, %u servo steps, stopped %.4f m on\n", ms, fake.servo_calls,
           fake.ref_x);
    return 0;
}

int main(int argc, char **argv)
{
    unsigned long iterations = argc > 1 ? strtoul(argv[1], NULL, 10) : 100000ul;
    rng_state = argc > 2 ? strtoull(argv[2], NULL, 10) * 2654435761ULL + 1ULL : 88172645463325252ULL;
    if (fuzz(iterations) != 0) return 1;
    return braking();
}
