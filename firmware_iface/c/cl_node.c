/*
 * cableloop actuator-node protocol logic: see cl_node.h and PROTOCOL.md.
 * Every rule here has its twin in firmware_iface/node.py (the reference the
 * differential test compares against).
 */
#include "cl_node.h"

#include <math.h>
#include <string.h>

#include "cableloop_can.h"

#define ESTOP_ID CABLELOOP_CAN_ESTOP_FRAME_ID
#define CMD_ID CABLELOOP_CAN_CMD_FRAME_ID
#define NODE_CTRL_ID CABLELOOP_CAN_NODE_CTRL_FRAME_ID
#define FB_BASE 0x100u
#define STATUS_BASE 0x700u
#define CTRL_ENABLE 1u
#define CTRL_DISABLE 2u
#define CTRL_CLEAR_FAULT 3u
#define COUNTER_RESYNC 3u

typedef enum { EV_BOOTED, EV_ENABLE, EV_DISABLE, EV_CLEAR_FAULT, EV_FAULT, EV_ESTOP } event_t;

/* PROTOCOL.md, Node state machine: (state, event) -> next state; pairs not listed keep the state. */
static cl_state_t next_state(cl_state_t s, event_t ev)
{
    switch (s) {
    case CL_STATE_BOOT:
        if (ev == EV_BOOTED) return CL_STATE_READY;
        if (ev == EV_FAULT || ev == EV_ESTOP) return CL_STATE_FAULT;
        break;
    case CL_STATE_READY:
        if (ev == EV_ENABLE) return CL_STATE_ENABLED;
        if (ev == EV_FAULT || ev == EV_ESTOP) return CL_STATE_FAULT;
        break;
    case CL_STATE_ENABLED:
        if (ev == EV_DISABLE) return CL_STATE_READY;
        if (ev == EV_FAULT || ev == EV_ESTOP) return CL_STATE_FAULT;
        break;
    case CL_STATE_FAULT:
        if (ev == EV_CLEAR_FAULT) return CL_STATE_READY;
        break;
    }
    return s;
}

static void event(cl_node_t *n, event_t ev, cl_fault_t fault)
{
    cl_state_t cur = (cl_state_t)n->state;
    cl_state_t nxt = next_state(cur, ev);
    if (nxt == CL_STATE_FAULT && cur != CL_STATE_FAULT) {
        n->fault = (uint8_t)fault;
    }
    if (ev == EV_CLEAR_FAULT && nxt == CL_STATE_READY) {
        n->fault = CL_FAULT_NONE;
    }
    if (nxt != cur) {
        n->state = (uint8_t)nxt;
        n->state_changed = 1u;
        if (nxt != CL_STATE_ENABLED) {
            n->mode = CL_MODE_DISABLED;
            n->force_setpoint = 0.0;
        }
    }
}

int cl_node_init(cl_node_t *n, const cl_node_config_t *cfg)
{
    if (n == NULL || cfg == NULL || cfg->node < 1u || cfg->node > CL_MAX_NODES || cfg->command_timeout_us == 0u ||
        !(cfg->safe_decel > 0.0) || !(cfg->safe_ramp > 0.0)) {
        return CL_NODE_EINVAL;
    }
    memset(n, 0, sizeof(*n));
    n->cfg = *cfg;
    n->state = CL_STATE_BOOT;
    n->fault = CL_FAULT_NONE;
    n->mode = CL_MODE_DISABLED;
    n->state_changed = 1u;
    cl_counter_init(&n->cmd_counter, COUNTER_RESYNC);
    cl_counter_init(&n->ctrl_counter, COUNTER_RESYNC);
    return CL_NODE_OK;
}

void cl_node_boot(cl_node_t *n) { event(n, EV_BOOTED, CL_FAULT_NONE); }

void cl_node_raise_fault(cl_node_t *n, cl_fault_t fault) { event(n, EV_FAULT, fault); }

static bool is_controller_id(uint32_t id) { return id == ESTOP_ID || id == CMD_ID || id == NODE_CTRL_ID; }

static bool is_e2e_reason(int r)
{
    return r == CL_REJECT_CRC || r == CL_REJECT_DLC || r == CL_REJECT_RANGE || r == CL_REJECT_REPEATED ||
           r == CL_REJECT_OUT_OF_ORDER;
}

static void reject(cl_node_t *n, int reason, uint32_t id)
{
    n->rejects[reason]++;
    if (is_e2e_reason(reason) && is_controller_id(id)) {
        n->e2e_rejects++;
    }
}

/* Decoded content of the frames a node acts on. */
typedef struct {
    uint8_t counter;
    uint8_t modes[3];
    double forces[3];
    uint8_t command, node;
} parsed_t;

/* The checks of frames.parse, in its order: error frame, remote, extended or unknown id, DLC,
 * CRC, then each signal's DBC range. Returns -1 if valid, else the reject reason. */
static int parse(const cl_frame_t *f, parsed_t *p)
{
    uint32_t id = f->id;
    size_t expected;
    if (f->flags & CL_FRAME_ERROR) return CL_REJECT_ERROR_FRAME;
    if (f->flags & CL_FRAME_REMOTE) return CL_REJECT_REMOTE;
    if (f->flags & CL_FRAME_EXTENDED) return CL_REJECT_UNKNOWN_ID;
    if (id == ESTOP_ID) expected = CABLELOOP_CAN_ESTOP_LENGTH;
    else if (id == CMD_ID) expected = CABLELOOP_CAN_CMD_LENGTH;
    else if (id == NODE_CTRL_ID) expected = CABLELOOP_CAN_NODE_CTRL_LENGTH;
    else if (id > FB_BASE && id <= FB_BASE + CL_MAX_NODES) expected = CABLELOOP_CAN_FB1_LENGTH;
    else if (id > STATUS_BASE && id <= STATUS_BASE + CL_MAX_NODES) expected = CABLELOOP_CAN_STATUS1_LENGTH;
    else return CL_REJECT_UNKNOWN_ID;
    if (f->len != expected) return CL_REJECT_DLC;
    if (!cl_frame_crc_ok((uint16_t)id, f->data, f->len)) return CL_REJECT_CRC;
    if (id == ESTOP_ID) {
        struct cableloop_can_estop_t m;
        (void)cableloop_can_estop_unpack(&m, f->data, f->len);
        p->counter = m.counter;
    } else if (id == CMD_ID) {
        struct cableloop_can_cmd_t m;
        (void)cableloop_can_cmd_unpack(&m, f->data, f->len);
        p->counter = m.counter;
        if (!cableloop_can_cmd_mode1_is_in_range(m.mode1)) return CL_REJECT_RANGE;
        if (!cableloop_can_cmd_mode2_is_in_range(m.mode2)) return CL_REJECT_RANGE;
        if (!cableloop_can_cmd_mode3_is_in_range(m.mode3)) return CL_REJECT_RANGE;
        p->modes[0] = m.mode1;
        p->modes[1] = m.mode2;
        p->modes[2] = m.mode3;
        p->forces[0] = cableloop_can_cmd_force1_decode(m.force1);
        p->forces[1] = cableloop_can_cmd_force2_decode(m.force2);
        p->forces[2] = cableloop_can_cmd_force3_decode(m.force3);
        if (!cableloop_can_cmd_force1_is_in_phys_range(p->forces[0])) return CL_REJECT_RANGE;
        if (!cableloop_can_cmd_force2_is_in_phys_range(p->forces[1])) return CL_REJECT_RANGE;
        if (!cableloop_can_cmd_force3_is_in_phys_range(p->forces[2])) return CL_REJECT_RANGE;
    } else if (id == NODE_CTRL_ID) {
        struct cableloop_can_node_ctrl_t m;
        (void)cableloop_can_node_ctrl_unpack(&m, f->data, f->len);
        p->counter = m.counter;
        if (!cableloop_can_node_ctrl_command_is_in_range(m.command)) return CL_REJECT_RANGE;
        if (!cableloop_can_node_ctrl_node_is_in_range(m.node)) return CL_REJECT_RANGE;
        p->command = m.command;
        p->node = m.node;
    } else if (id > FB_BASE && id <= FB_BASE + CL_MAX_NODES) { /* another node's: checked, not acted on */
        struct cableloop_can_fb1_t m;
        (void)cableloop_can_fb1_unpack(&m, f->data, f->len);
        if (!cableloop_can_fb1_position_is_in_phys_range(cableloop_can_fb1_position_decode(m.position)))
            return CL_REJECT_RANGE;
        if (!cableloop_can_fb1_deflection_is_in_phys_range(cableloop_can_fb1_deflection_decode(m.deflection)))
            return CL_REJECT_RANGE;
    } else {
        struct cableloop_can_status1_t m;
        (void)cableloop_can_status1_unpack(&m, f->data, f->len);
        if (!cableloop_can_status1_state_is_in_range(m.state)) return CL_REJECT_RANGE;
        if (!cableloop_can_status1_fault_is_in_range(m.fault)) return CL_REJECT_RANGE;
        if (!cableloop_can_status1_force_is_in_phys_range(cableloop_can_status1_force_decode(m.force)))
            return CL_REJECT_RANGE;
        if (!cableloop_can_status1_velocity_is_in_phys_range(cableloop_can_status1_velocity_decode(m.velocity)))
            return CL_REJECT_RANGE;
    }
    return -1;
}

static int counter_reason(cl_counter_result_t r)
{
    return r == CL_COUNTER_REPEATED ? CL_REJECT_REPEATED : CL_REJECT_OUT_OF_ORDER;
}

bool cl_node_on_frame(cl_node_t *n, const cl_frame_t *f, uint64_t now_us)
{
    parsed_t p;
    int bad;
    cl_counter_result_t c;
    memset(&p, 0, sizeof(p));
    bad = parse(f, &p);
    /* ESTOP is obeyed whatever its content (a doubt is a stop); a failed one is counted too */
    if (f->id == ESTOP_ID && !(f->flags & CL_FRAME_EXTENDED) && !(f->flags & CL_FRAME_ERROR)) {
        if (bad >= 0) reject(n, bad, f->id);
        event(n, EV_ESTOP, CL_FAULT_ESTOP);
        return false;
    }
    if (bad >= 0) {
        reject(n, bad, f->id);
        return false;
    }
    if (f->id == CMD_ID) {
        c = cl_counter_check(&n->cmd_counter, p.counter);
        if (c != CL_COUNTER_OK) {
            reject(n, counter_reason(c), f->id);
            return false;
        }
        n->last_cmd_us = now_us;
        n->has_last_cmd = 1u;
        n->sync_counter = p.counter; /* FBn echoes it */
        if (n->state == CL_STATE_ENABLED) {
            n->mode = p.modes[n->cfg.node - 1u];
            n->force_setpoint = p.forces[n->cfg.node - 1u];
        }
        return true;
    }
    if (f->id == NODE_CTRL_ID && (p.node == 0u || p.node == n->cfg.node)) {
        c = cl_counter_check(&n->ctrl_counter, p.counter);
        if (c != CL_COUNTER_OK) {
            reject(n, counter_reason(c), f->id);
            return false;
        }
        if (p.command == CTRL_ENABLE && n->state == CL_STATE_READY) {
            n->last_cmd_us = now_us; /* the watchdog starts at enable */
            n->has_last_cmd = 1u;
            event(n, EV_ENABLE, CL_FAULT_NONE);
        } else if (p.command == CTRL_DISABLE) {
            event(n, EV_DISABLE, CL_FAULT_NONE);
        } else if (p.command == CTRL_CLEAR_FAULT) {
            event(n, EV_CLEAR_FAULT, CL_FAULT_NONE);
        }
    }
    return false; /* other nodes' FB/STATUS, NODE_CTRL for another node */
}

void cl_node_tick(cl_node_t *n, uint64_t now_us)
{
    if (n->state == CL_STATE_ENABLED &&
        (!n->has_last_cmd || (now_us > n->last_cmd_us && now_us - n->last_cmd_us > n->cfg.command_timeout_us))) {
        event(n, EV_FAULT, CL_FAULT_COMMAND_TIMEOUT);
    }
}

bool cl_node_applies_force(const cl_node_t *n)
{
    return n->state == CL_STATE_ENABLED && n->mode == CL_MODE_FORCE;
}

/* Raw value of a physical one, rounded half to even like the Python codec (frames.packer). */
static double raw_of(double value, double scale) { return nearbyint(value / scale); }

int cl_node_feedback(const cl_node_t *n, double position, double deflection, cl_frame_t *out)
{
    struct cableloop_can_fb1_t m;
    uint32_t id = FB_BASE + n->cfg.node;
    if (!cableloop_can_fb1_position_is_in_phys_range(position) ||
        !cableloop_can_fb1_deflection_is_in_phys_range(deflection)) {
        return CL_NODE_EINVAL;
    }
    m.crc = 0u;
    m.counter = (uint8_t)(n->sync_counter & 0x0Fu);
    m.position = (int32_t)raw_of(position, 1e-06);
    m.deflection = (int16_t)raw_of(deflection, 4e-06);
    memset(out, 0, sizeof(*out));
    out->id = id;
    out->len = CABLELOOP_CAN_FB1_LENGTH;
    (void)cableloop_can_fb1_pack(out->data, &m, out->len);
    cl_frame_seal((uint16_t)id, out->data, out->len);
    return CL_NODE_OK;
}

bool cl_node_status_due(const cl_node_t *n, uint64_t now_us)
{
    return n->state_changed || !n->has_last_status ||
           (now_us >= n->last_status_us && now_us - n->last_status_us >= n->cfg.status_period_us);
}

int cl_node_status(cl_node_t *n, uint64_t now_us, double force, double velocity, cl_frame_t *out)
{
    struct cableloop_can_status1_t m;
    uint32_t id = STATUS_BASE + n->cfg.node;
    if (!cableloop_can_status1_force_is_in_phys_range(force) ||
        !cableloop_can_status1_velocity_is_in_phys_range(velocity)) {
        return CL_NODE_EINVAL;
    }
    n->last_status_us = now_us;
    n->has_last_status = 1u;
    n->state_changed = 0u;
    n->status_counter = (uint8_t)((n->status_counter + 1u) & 0x0Fu);
    m.crc = 0u;
    m.counter = n->status_counter;
    m.state = n->state;
    m.fault = n->fault;
    m.force = (int16_t)raw_of(force, 0.01);
    m.velocity = (int16_t)raw_of(velocity, 0.0001);
    m.rejects = (uint8_t)(n->e2e_rejects % 256u);
    memset(out, 0, sizeof(*out));
    out->id = id;
    out->len = CABLELOOP_CAN_STATUS1_LENGTH;
    (void)cableloop_can_status1_pack(out->data, &m, out->len);
    cl_frame_seal((uint16_t)id, out->data, out->len);
    return CL_NODE_OK;
}

uint32_t cl_bank_on_frame(cl_node_t *nodes, size_t count, uint32_t id, uint8_t flags, const uint8_t *data,
                          uint8_t len, uint64_t now_us)
{
    cl_frame_t f;
    uint32_t sampled = 0u;
    size_t i;
    f.id = id;
    f.flags = flags;
    f.len = len > CL_FRAME_MAX_DATA ? (uint8_t)CL_FRAME_MAX_DATA : len;
    memset(f.data, 0, sizeof(f.data));
    if (f.len > 0u) memcpy(f.data, data, f.len);
    for (i = 0; i < count && i < 32u; i++) {
        if (cl_node_on_frame(&nodes[i], &f, now_us)) sampled |= (uint32_t)1u << i;
    }
    return sampled;
}

void cl_bank_tick(cl_node_t *nodes, size_t count, uint64_t now_us)
{
    size_t i;
    for (i = 0; i < count; i++) cl_node_tick(&nodes[i], now_us);
}

uint32_t cl_bank_status_due(const cl_node_t *nodes, size_t count, uint64_t now_us)
{
    uint32_t due = 0u;
    size_t i;
    for (i = 0; i < count && i < 32u; i++) {
        if (cl_node_status_due(&nodes[i], now_us)) due |= (uint32_t)1u << i;
    }
    return due;
}

/* --------------------------------------------------------------- safe state */
void cl_safe_start(cl_safe_profile_t *p, double x, double v, double a, double decel, double ramp)
{
    p->x = x;
    p->v = v;
    p->a = a;
    p->decel = decel;
    p->jerk = decel / ramp;
}

/* One step of the braking reference (the same arithmetic as hil_sim/plant.py _safe_reference). */
void cl_safe_step(cl_safe_profile_t *p, double dt)
{
    double v = p->v, a = p->a;
    double sgn = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : (a > 0.0 ? -1.0 : 1.0));
    double cap = sqrt(2.0 * CL_SAFE_EASE * p->jerk * fabs(v));
    double target = -sgn * (p->decel < cap ? p->decel : cap);
    double da = target - a;
    double step = p->jerk * dt;
    double a_new = a + (da > step ? step : (da < -step ? -step : da));
    double v_new = v + 0.5 * (a + a_new) * dt;
    if (v_new * v < 0.0 || (v == 0.0 && fabs(a_new) <= step)) { /* at rest */
        v_new = 0.0;
        a_new = 0.0;
    }
    p->x += 0.5 * (v + v_new) * dt;
    p->v = v_new;
    p->a = a_new;
}

bool cl_safe_at_rest(const cl_safe_profile_t *p) { return p->v == 0.0 && p->a == 0.0; }

/* ----------------------------------------------------------- driver layer */
int cl_driver_init(cl_node_driver_t *d, const cl_node_config_t *cfg)
{
    int rc;
    if (d == NULL) return CL_NODE_EINVAL;
    memset(d, 0, sizeof(*d));
    rc = cl_node_init(&d->node, cfg);
    if (rc != CL_NODE_OK) return rc;
    cl_safe_start(&d->profile, 0.0, 0.0, 0.0, cfg->safe_decel, cfg->safe_ramp);
    return CL_NODE_OK;
}

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Force in force mode; otherwise the safe profile from the motion at the instant force mode
 * ended, then the brake. */
static void outputs(cl_node_driver_t *d, const cl_hal_t *hal, uint64_t now_us)
{
    double dt = d->has_service && now_us > d->last_service_us ? (double)(now_us - d->last_service_us) * 1e-6 : 0.0;
    if (cl_node_applies_force(&d->node)) {
        if (d->braked) {
            hal->brake(hal->ctx, false);
            d->braked = 0u;
        }
        hal->set_force(hal->ctx, d->node.force_setpoint);
        d->in_force = 1u;
        return;
    }
    if (d->in_force) {
        cl_safe_start(&d->profile, hal->read_encoder(hal->ctx), hal->read_velocity(hal->ctx),
                      hal->read_acceleration(hal->ctx), d->node.cfg.safe_decel, d->node.cfg.safe_ramp);
        d->in_force = 0u;
        dt = 0.0;
    }
    if (!cl_safe_at_rest(&d->profile)) {
        cl_safe_step(&d->profile, dt);
        hal->servo_position(hal->ctx, d->profile.x, d->profile.v, d->profile.a);
    }
    if (cl_safe_at_rest(&d->profile) && !d->braked) {
        hal->brake(hal->ctx, true);
        d->braked = 1u;
    }
}

void cl_node_handle(cl_node_driver_t *d, const cl_hal_t *hal, const cl_frame_t *f)
{
    cl_frame_t out;
    uint64_t now = hal->now_us(hal->ctx);
    if (cl_node_on_frame(&d->node, f, now)) {
        if (cl_node_feedback(&d->node, hal->read_encoder(hal->ctx), hal->read_spring(hal->ctx), &out) ==
            CL_NODE_OK) {
            (void)hal->send(hal->ctx, &out);
        } else {
            cl_node_raise_fault(&d->node, CL_FAULT_SENSOR); /* a reading the wire cannot carry */
        }
    }
    outputs(d, hal, now);
}

void cl_node_service(cl_node_driver_t *d, const cl_hal_t *hal)
{
    cl_frame_t out;
    uint64_t now = hal->now_us(hal->ctx);
    cl_node_tick(&d->node, now);
    outputs(d, hal, now);
    d->last_service_us = now;
    d->has_service = 1u;
    if (cl_node_status_due(&d->node, now)) {
        double force = cl_node_applies_force(&d->node) ? hal->measured_force(hal->ctx) : 0.0;
        (void)cl_node_status(&d->node, now, clamp(force, -320.0, 320.0), clamp(hal->read_velocity(hal->ctx), -3.2, 3.2),
                             &out);
        (void)hal->send(hal->ctx, &out);
    }
}

size_t cl_node_layout(uint32_t *out, size_t cap)
{
    const uint32_t v[] = {
        (uint32_t)sizeof(cl_node_t),
        (uint32_t)offsetof(cl_node_t, cfg),
        (uint32_t)offsetof(cl_node_t, state),
        (uint32_t)offsetof(cl_node_t, fault),
        (uint32_t)offsetof(cl_node_t, mode),
        (uint32_t)offsetof(cl_node_t, sync_counter),
        (uint32_t)offsetof(cl_node_t, status_counter),
        (uint32_t)offsetof(cl_node_t, state_changed),
        (uint32_t)offsetof(cl_node_t, has_last_cmd),
        (uint32_t)offsetof(cl_node_t, has_last_status),
        (uint32_t)offsetof(cl_node_t, force_setpoint),
        (uint32_t)offsetof(cl_node_t, last_cmd_us),
        (uint32_t)offsetof(cl_node_t, last_status_us),
        (uint32_t)offsetof(cl_node_t, e2e_rejects),
        (uint32_t)offsetof(cl_node_t, rejects),
        (uint32_t)offsetof(cl_node_t, cmd_counter),
        (uint32_t)offsetof(cl_node_t, ctrl_counter),
        (uint32_t)sizeof(cl_frame_t),
    };
    size_t i, k = sizeof(v) / sizeof(v[0]);
    for (i = 0; i < k && i < cap; i++) out[i] = v[i];
    return i < k ? i : k;
}
