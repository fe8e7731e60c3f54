/*
 * cableloop actuator-node protocol logic, for node firmware.
 *
 * Portable C99: no heap, no OS, no global state, fixed-size state, integer
 * time in microseconds passed in by the caller. It is the state table and the
 * rules of PROTOCOL.md (state machine, watchdog, ESTOP, counter/CRC checks,
 * fault reporting, safe state), built on the generated codec
 * (cableloop_can.[ch]) and the E2E helpers (cl_e2e.[ch]). The HIL simulator
 * runs this very code as its virtual nodes (`[sim] node_impl = "c"`), and a
 * differential test holds it equal to the Python reference
 * (firmware_iface/node.py).
 *
 * Two layers:
 *  - the pure logic (cl_node_on_frame, cl_node_tick, cl_node_feedback,
 *    cl_node_status ...): frame and time in, state and frames out;
 *  - a thin driver over a hardware abstraction (cl_hal_t: encoder, spring
 *    sensor, force, brake, clock, CAN send) that a port implements:
 *    cl_node_handle() for each received frame, cl_node_service() every 1 ms.
 *    ports/socketcan_node.c is an example port.
 */
#ifndef CL_NODE_H
#define CL_NODE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "cl_e2e.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CL_NODE_ABI_VERSION 1u
#define CL_MAX_NODES 3u
#define CL_FRAME_MAX_DATA 64u

/* cl_frame_t.flags */
#define CL_FRAME_EXTENDED 0x01u
#define CL_FRAME_REMOTE 0x02u
#define CL_FRAME_ERROR 0x04u
#define CL_FRAME_FD 0x08u

/* One CAN (FD) frame, received or to send. */
typedef struct {
    uint32_t id;
    uint8_t len;   /* data bytes (DLC as a length) */
    uint8_t flags; /* CL_FRAME_* */
    uint8_t data[CL_FRAME_MAX_DATA];
} cl_frame_t;

typedef enum { CL_STATE_BOOT = 0, CL_STATE_READY = 1, CL_STATE_ENABLED = 2, CL_STATE_FAULT = 3 } cl_state_t;

typedef enum { CL_MODE_DISABLED = 0, CL_MODE_FORCE = 1, CL_MODE_HOLD = 2 } cl_mode_t;

typedef enum {
    CL_FAULT_NONE = 0,
    CL_FAULT_OVER_FORCE = 1,
    CL_FAULT_STROKE_LIMIT = 2,
    CL_FAULT_COMMAND_TIMEOUT = 3,
    CL_FAULT_SENSOR = 4,
    CL_FAULT_BUS_ERROR = 5,
    CL_FAULT_ESTOP = 6,
    CL_FAULT_E2E = 7
} cl_fault_t;

/* Why a received frame was refused (index into cl_node_t.rejects). */
typedef enum {
    CL_REJECT_UNKNOWN_ID = 0,
    CL_REJECT_DLC = 1,
    CL_REJECT_CRC = 2,
    CL_REJECT_RANGE = 3,
    CL_REJECT_REPEATED = 4,
    CL_REJECT_OUT_OF_ORDER = 5,
    CL_REJECT_REMOTE = 6,
    CL_REJECT_ERROR_FRAME = 7,
    CL_REJECT_COUNT = 8
} cl_reject_t;

/* Node parameters ([can] of the config). */
typedef struct {
    uint8_t node;                /* 1..CL_MAX_NODES */
    uint32_t command_timeout_us; /* watchdog: ENABLED without a valid CMD this long -> FAULT */
    uint32_t status_period_us;   /* STATUSn period (and at once on every state change) */
    double safe_decel;           /* m/s^2, safe-state braking */
    double safe_ramp;            /* s, the braking builds up over this time */
} cl_node_config_t;

/* Protocol state of one node. Read the fields; change them only through the functions. */
typedef struct {
    cl_node_config_t cfg;
    uint8_t state;          /* cl_state_t */
    uint8_t fault;          /* cl_fault_t */
    uint8_t mode;           /* cl_mode_t */
    uint8_t sync_counter;   /* Counter of the last valid CMD: FBn echoes it */
    uint8_t status_counter; /* Counter of the last STATUSn sent */
    uint8_t state_changed;  /* a STATUSn is due at once */
    uint8_t has_last_cmd;
    uint8_t has_last_status;
    double force_setpoint;  /* N, fm to apply while ENABLED in force mode */
    uint64_t last_cmd_us;   /* time of the last valid CMD (or of the enable) */
    uint64_t last_status_us;
    uint32_t e2e_rejects;   /* the controller's frames refused for an E2E reason (STATUS Rejects) */
    uint32_t rejects[CL_REJECT_COUNT];
    cl_counter_t cmd_counter;
    cl_counter_t ctrl_counter;
} cl_node_t;

/* Node ids and argument checks: -EINVAL-style negative returns. */
#define CL_NODE_OK 0
#define CL_NODE_EINVAL (-22)

int cl_node_init(cl_node_t *n, const cl_node_config_t *cfg);
/* Self-test passed: BOOT -> READY. */
void cl_node_boot(cl_node_t *n);
/* A local fault (over-force, stroke, sensor, bus): FAULT at once, keeping the first cause. */
void cl_node_raise_fault(cl_node_t *n, cl_fault_t fault);
/* Handle one received frame at now_us. Returns true if it was a valid CMD (the SYNC):
 * sample encoder and spring sensor now and send cl_node_feedback(). */
bool cl_node_on_frame(cl_node_t *n, const cl_frame_t *f, uint64_t now_us);
/* Watchdog: call at least every millisecond. */
void cl_node_tick(cl_node_t *n, uint64_t now_us);
/* The actuator follows force_setpoint; otherwise it is in its safe state (braking, then hold). */
bool cl_node_applies_force(const cl_node_t *n);
/* FBn answering the last valid CMD. CL_NODE_EINVAL (nothing written) if a reading is outside
 * the DBC range. position: lm (m), deflection: delta (m). */
int cl_node_feedback(const cl_node_t *n, double position, double deflection, cl_frame_t *out);
bool cl_node_status_due(const cl_node_t *n, uint64_t now_us);
/* STATUSn (advances its Counter); force (N) and velocity (m/s) must lie in the DBC range,
 * else CL_NODE_EINVAL and nothing changes. */
int cl_node_status(cl_node_t *n, uint64_t now_us, double force, double velocity, cl_frame_t *out);

/* A bank of nodes in one array (a simulator's virtual nodes, a multi-axis board): one call per
 * frame for all. cl_bank_on_frame returns bit i set where node i sampled (a valid CMD);
 * cl_bank_status_due bit i where node i owes a STATUS. count <= 32. */
uint32_t cl_bank_on_frame(cl_node_t *nodes, size_t count, uint32_t id, uint8_t flags, const uint8_t *data,
                          uint8_t len, uint64_t now_us);
void cl_bank_tick(cl_node_t *nodes, size_t count, uint64_t now_us);
uint32_t cl_bank_status_due(const cl_node_t *nodes, size_t count, uint64_t now_us);

/* ---------------------------------------------------------------- safe state
 * The braking profile of PROTOCOL.md (Safe state): from the carriage's x, v, a at entry, the
 * reference acceleration moves at a bounded jerk (safe_decel / safe_ramp) towards
 * -sign(v)*safe_decel, eased so that v and a reach 0 together (|a| <= sqrt(2 CL_SAFE_EASE jerk |v|):
 * the ease asks for less than the jerk limit, so a stepped profile can follow it); then rest
 * (engage the brake). Run it on the position servo at 1 kHz or faster. */
#define CL_SAFE_EASE 0.8
typedef struct {
    double x, v, a;  /* reference position (m), velocity (m/s), acceleration (m/s^2) */
    double decel;    /* m/s^2 */
    double jerk;     /* m/s^3 */
} cl_safe_profile_t;

void cl_safe_start(cl_safe_profile_t *p, double x, double v, double a, double decel, double ramp);
void cl_safe_step(cl_safe_profile_t *p, double dt);
bool cl_safe_at_rest(const cl_safe_profile_t *p);

/* ------------------------------------------------------------ hardware layer
 * What a port implements. ctx is passed back unchanged. */
typedef struct {
    void *ctx;
    uint64_t (*now_us)(void *ctx);
    double (*read_encoder)(void *ctx);      /* lm, m */
    double (*read_spring)(void *ctx);       /* delta, m */
    double (*read_velocity)(void *ctx);     /* carriage velocity, m/s (filtered encoder) */
    double (*read_acceleration)(void *ctx); /* m/s^2 (filtered), to start the safe profile */
    double (*measured_force)(void *ctx);    /* N, for STATUS */
    void (*set_force)(void *ctx, double fm);
    void (*servo_position)(void *ctx, double x, double v, double a); /* safe profile reference */
    void (*brake)(void *ctx, bool engage);
    bool (*send)(void *ctx, const cl_frame_t *f); /* false: not queued (dropped, never late) */
} cl_hal_t;

/* Node + its safe profile, for the driver layer. */
typedef struct {
    cl_node_t node;
    cl_safe_profile_t profile;
    uint8_t in_force;   /* the actuator followed force_setpoint at the last output */
    uint8_t braked;
    uint64_t last_service_us;
    uint8_t has_service;
} cl_node_driver_t;

int cl_driver_init(cl_node_driver_t *d, const cl_node_config_t *cfg);
/* One received frame: the logic, then at a SYNC sample + FBn, then the outputs. */
void cl_node_handle(cl_node_driver_t *d, const cl_hal_t *hal, const cl_frame_t *f);
/* Every 1 ms: watchdog, outputs (force or the safe profile), STATUSn when due. */
void cl_node_service(cl_node_driver_t *d, const cl_hal_t *hal);

/* Layout of cl_node_t for bindings: sizeof and offsets of the fields, in declaration order.
 * Returns the number of entries written (at most cap). */
size_t cl_node_layout(uint32_t *out, size_t cap);

#ifdef __cplusplus
}
#endif
#endif /* CL_NODE_H */
