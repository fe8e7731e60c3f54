#include "cl_e2e.h"

static uint8_t crc_step(uint8_t crc, uint8_t byte)
{
    uint8_t c = (uint8_t)(crc ^ byte);
    int i;
    for (i = 0; i < 8; i++) {
        c = (c & 0x80u) ? (uint8_t)((uint8_t)(c << 1) ^ 0x1Du) : (uint8_t)(c << 1);
    }
    return c;
}

uint8_t cl_crc8(const uint8_t *data, size_t len)
{
    uint8_t c = 0xFFu;
    size_t i;
    for (i = 0; i < len; i++) {
        c = crc_step(c, data[i]);
    }
    return (uint8_t)(c ^ 0xFFu);
}

uint8_t cl_frame_crc(uint16_t id, const uint8_t *data, size_t len)
{
    uint8_t c = 0xFFu;
    size_t i;
    c = crc_step(c, (uint8_t)(id & 0xFFu));
    c = crc_step(c, (uint8_t)((id >> 8) & 0xFFu));
    for (i = 1; i < len; i++) {
        c = crc_step(c, data[i]);
    }
    return (uint8_t)(c ^ 0xFFu);
}

void cl_frame_seal(uint16_t id, uint8_t *data, size_t len)
{
    data[0] = cl_frame_crc(id, data, len);
}

bool cl_frame_crc_ok(uint16_t id, const uint8_t *data, size_t len)
{
    return len > 0u && data[0] == cl_frame_crc(id, data, len);
}

void cl_counter_init(cl_counter_t *c, uint8_t resync_after)
{
    c->last = 0u;
    c->has_last = 0u;
    c->rejected_in_row = 0u;
    c->resync_after = resync_after;
}

cl_counter_result_t cl_counter_check(cl_counter_t *c, uint8_t counter)
{
    uint8_t gap;
    counter &= 0x0Fu;
    if (!c->has_last) {
        c->last = counter;
        c->has_last = 1u;
        return CL_COUNTER_OK;
    }
    gap = (uint8_t)((counter - c->last) & 0x0Fu);
    if (gap != 0u && (gap <= CL_MAX_COUNTER_GAP || c->rejected_in_row >= c->resync_after)) {
        c->last = counter;
        c->rejected_in_row = 0u;
        return CL_COUNTER_OK;
    }
    if (c->rejected_in_row < 255u) {
        c->rejected_in_row++;
    }
    /* a repeat is never fresh, however often it comes (a stuck sender) */
    return gap == 0u ? CL_COUNTER_REPEATED : CL_COUNTER_OUT_OF_ORDER;
}

double cl_saturate(double v, double lo, double hi, bool *clamped)
{
    double out = v < lo ? lo : (v > hi ? hi : v);
    if (clamped != NULL) {
        *clamped = out != v;
    }
    return out;
}
