/*
 * cableloop end-to-end protection helpers for actuator-node firmware.
 * Portable C99, no allocation, no global state. Same algorithms as
 * firmware_iface/e2e.py; PROTOCOL.md describes them.
 *
 * CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected.
 * Frame CRC (byte 0 of every protected frame): over the 11-bit id as two
 * bytes (low, high) followed by data bytes 1..len-1.
 */
#ifndef CL_E2E_H
#define CL_E2E_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CL_COUNTER_MODULO 16u
#define CL_MAX_COUNTER_GAP 7u

typedef enum {
    CL_COUNTER_OK = 0,
    CL_COUNTER_REPEATED = 1,
    CL_COUNTER_OUT_OF_ORDER = 2
} cl_counter_result_t;

/* Receiver state of one rolling counter (one per sender and frame kind). */
typedef struct {
    uint8_t last;
    uint8_t has_last;
    uint8_t rejected_in_row;
    uint8_t resync_after;
} cl_counter_t;

uint8_t cl_crc8(const uint8_t *data, size_t len);
uint8_t cl_frame_crc(uint16_t id, const uint8_t *data, size_t len);
/* Write the CRC into data[0]. */
void cl_frame_seal(uint16_t id, uint8_t *data, size_t len);
bool cl_frame_crc_ok(uint16_t id, const uint8_t *data, size_t len);

void cl_counter_init(cl_counter_t *c, uint8_t resync_after);
/* Fresh if it advanced by 1..7 (mod 16); after resync_after rejections in a
 * row the next different counter starts a new sequence; a repeat never does. */
cl_counter_result_t cl_counter_check(cl_counter_t *c, uint8_t counter);

/* Clamp v to [lo, hi]; *clamped (if not NULL) tells whether it was. */
double cl_saturate(double v, double lo, double hi, bool *clamped);

#ifdef __cplusplus
}
#endif
#endif /* CL_E2E_H */
