/* Checks test vectors written by Python (tests/firmware_iface/test_c_codec.py)
 * against the generated C codec and cl_e2e helpers: decode to the same
 * values, re-encode to the same bytes, CRC and counter rules equal. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cableloop_can.h"
#include "cl_e2e.h"

static int failures = 0;
static int checked = 0;

#define CHECK(cond, ...) do { checked++; if (!(cond)) { failures++; \
    fprintf(stderr, "line %d: ", lineno); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

static int hexbytes(const char *hex, uint8_t *out)
{
    int n = 0;
    while (hex[0] && hex[1]) {
        unsigned v;
        if (sscanf(hex, "%2x", &v) != 1) return -1;
        out[n++] = (uint8_t)v;
        hex += 2;
    }
    return n;
}

static int near(double a, double b, double scale) { return fabs(a - b) <= scale * 0.5 + 1e-12; }

int main(int argc, char **argv)
{
    char line[512];
    int lineno = 0;
    FILE *f;
    if (argc != 2) { fprintf(stderr, "usage: %s VECTORS\n", argv[0]); return 2; }
    f = fopen(argv[1], "r");
    if (!f) { perror(argv[1]); return 2; }
    {   /* CRC-8/SAE-J1850 check value */
        const uint8_t check[] = "123456789";
        CHECK(cl_crc8(check, 9) == 0x4B, "crc8 check value %02x", cl_crc8(check, 9));
    }
    while (fgets(line, sizeof line, f)) {
        char kind[16], hex[40];
        uint8_t in[8], out[8];
        int n;
        lineno++;
        if (sscanf(line, "%15s", kind) != 1) continue;
        if (strcmp(kind, "CMD") == 0 || strcmp(kind, "SAT") == 0) {
            int counter, m[3];
            double fr[3];
            struct cableloop_can_cmd_t s;
            sscanf(line, "%*s %39s %d %d %d %d %lf %lf %lf", hex, &counter, &m[0], &m[1], &m[2], &fr[0], &fr[1], &fr[2]);
            n = hexbytes(hex, in);
            CHECK(n == CABLELOOP_CAN_CMD_LENGTH, "CMD length %d", n);
            CHECK(cl_frame_crc_ok(CABLELOOP_CAN_CMD_FRAME_ID, in, (size_t)n), "CMD crc");
            cableloop_can_cmd_unpack(&s, in, (size_t)n);
            if (strcmp(kind, "SAT") == 0) {
                bool c0, c1, c2;
                fr[0] = cl_saturate(fr[0], -160.0, 160.0, &c0);
                fr[1] = cl_saturate(fr[1], -160.0, 160.0, &c1);
                fr[2] = cl_saturate(fr[2], -160.0, 160.0, &c2);
                CHECK(c0 || c1 || c2, "SAT line without an out-of-range value");
            }
            CHECK(s.counter == counter && s.mode1 == m[0] && s.mode2 == m[1] && s.mode3 == m[2], "CMD ints");
            CHECK(near(cableloop_can_cmd_force1_decode(s.force1), fr[0], 0.01), "Force1 %g vs %g",
                  cableloop_can_cmd_force1_decode(s.force1), fr[0]);
            CHECK(near(cableloop_can_cmd_force2_decode(s.force2), fr[1], 0.01), "Force2");
            CHECK(near(cableloop_can_cmd_force3_decode(s.force3), fr[2], 0.01), "Force3");
            memset(&s, 0, sizeof s);
            s.counter = (uint8_t)counter; s.mode1 = (uint8_t)m[0]; s.mode2 = (uint8_t)m[1]; s.mode3 = (uint8_t)m[2];
            s.force1 = cableloop_can_cmd_force1_encode(fr[0]);
            s.force2 = cableloop_can_cmd_force2_encode(fr[1]);
            s.force3 = cableloop_can_cmd_force3_encode(fr[2]);
            CHECK(cableloop_can_cmd_force1_is_in_range(s.force1), "Force1 range");
            cableloop_can_cmd_pack(out, &s, sizeof out);
            cl_frame_seal(CABLELOOP_CAN_CMD_FRAME_ID, out, CABLELOOP_CAN_CMD_LENGTH);
            CHECK(memcmp(in, out, CABLELOOP_CAN_CMD_LENGTH) == 0, "CMD bytes differ");
        } else if (strcmp(kind, "FB") == 0) {
            int node, counter;
            double pos, defl;
            struct cableloop_can_fb1_t s;
            uint16_t id;
            sscanf(line, "%*s %d %39s %d %lf %lf", &node, hex, &counter, &pos, &defl);
            id = (uint16_t)(0x100 + node);
            n = hexbytes(hex, in);
            CHECK(n == CABLELOOP_CAN_FB1_LENGTH, "FB length");
            CHECK(cl_frame_crc_ok(id, in, (size_t)n), "FB crc");
            cableloop_can_fb1_unpack(&s, in, (size_t)n); /* FB1..3 share one layout */
            CHECK(s.counter == counter, "FB counter");
            CHECK(near(cableloop_can_fb1_position_decode(s.position), pos, 1e-6), "Position %.9g vs %.9g",
                  cableloop_can_fb1_position_decode(s.position), pos);
            CHECK(near(cableloop_can_fb1_deflection_decode(s.deflection), defl, 4e-6), "Deflection");
            memset(&s, 0, sizeof s);
            s.counter = (uint8_t)counter;
            s.position = cableloop_can_fb1_position_encode(pos);
            s.deflection = cableloop_can_fb1_deflection_encode(defl);
            cableloop_can_fb1_pack(out, &s, sizeof out);
            cl_frame_seal(id, out, CABLELOOP_CAN_FB1_LENGTH);
            CHECK(memcmp(in, out, CABLELOOP_CAN_FB1_LENGTH) == 0, "FB bytes differ");
        } else if (strcmp(kind, "STATUS") == 0) {
            int node, counter, state, fault, rejects;
            double force, vel;
            struct cableloop_can_status1_t s;
            uint16_t id;
            sscanf(line, "%*s %d %39s %d %d %d %lf %lf %d", &node, hex, &counter, &state, &fault, &force, &vel, &rejects);
            id = (uint16_t)(0x700 + node);
            n = hexbytes(hex, in);
            CHECK(cl_frame_crc_ok(id, in, (size_t)n), "STATUS crc");
            cableloop_can_status1_unpack(&s, in, (size_t)n);
            CHECK(s.counter == counter && s.state == state && s.fault == fault && s.rejects == rejects, "STATUS ints");
            CHECK(near(cableloop_can_status1_force_decode(s.force), force, 0.01), "STATUS force");
            CHECK(near(cableloop_can_status1_velocity_decode(s.velocity), vel, 1e-4), "STATUS velocity");
            memset(&s, 0, sizeof s);
            s.counter = (uint8_t)counter; s.state = (uint8_t)state; s.fault = (uint8_t)fault; s.rejects = (uint8_t)rejects;
            s.force = cableloop_can_status1_force_encode(force);
            s.velocity = cableloop_can_status1_velocity_encode(vel);
            cableloop_can_status1_pack(out, &s, sizeof out);
            cl_frame_seal(id, out, CABLELOOP_CAN_STATUS1_LENGTH);
            CHECK(memcmp(in, out, CABLELOOP_CAN_STATUS1_LENGTH) == 0, "STATUS bytes differ");
        } else if (strcmp(kind, "CTRL") == 0) {
            int counter, command, node;
            struct cableloop_can_node_ctrl_t s;
            sscanf(line, "%*s %39s %d %d %d", hex, &counter, &command, &node);
            n = hexbytes(hex, in);
            CHECK(cl_frame_crc_ok(CABLELOOP_CAN_NODE_CTRL_FRAME_ID, in, (size_t)n), "CTRL crc");
            cableloop_can_node_ctrl_unpack(&s, in, (size_t)n);
            CHECK(s.counter == counter && s.command == command && s.node == node, "CTRL ints");
            cableloop_can_node_ctrl_pack(out, &s, sizeof out);
            cl_frame_seal(CABLELOOP_CAN_NODE_CTRL_FRAME_ID, out, CABLELOOP_CAN_NODE_CTRL_LENGTH);
            CHECK(memcmp(in, out, CABLELOOP_CAN_NODE_CTRL_LENGTH) == 0, "CTRL bytes differ");
        } else if (strcmp(kind, "ESTOP") == 0) {
            int counter, reason;
            struct cableloop_can_estop_t s;
            sscanf(line, "%*s %39s %d %d", hex, &counter, &reason);
            n = hexbytes(hex, in);
            CHECK(cl_frame_crc_ok(CABLELOOP_CAN_ESTOP_FRAME_ID, in, (size_t)n), "ESTOP crc");
            cableloop_can_estop_unpack(&s, in, (size_t)n);
            CHECK(s.counter == counter && s.reason == reason, "ESTOP ints");
        } else if (strcmp(kind, "BADCRC") == 0) {
            unsigned id;
            sscanf(line, "%*s %x %39s", &id, hex);
            n = hexbytes(hex, in);
            CHECK(!cl_frame_crc_ok((uint16_t)id, in, (size_t)n), "corrupted frame passed CRC");
        } else if (strcmp(kind, "CNT") == 0) {
            /* CNT resync c r c r ... : counter sequence and expected results */
            cl_counter_t c;
            int resync, off, pos = 0, cv, rv;
            sscanf(line, "%*s %d%n", &resync, &off);
            pos = off;
            cl_counter_init(&c, (uint8_t)resync);
            while (sscanf(line + pos, "%d %d%n", &cv, &rv, &off) == 2) {
                int got = (int)cl_counter_check(&c, (uint8_t)cv);
                CHECK(got == rv, "counter %d: got %d expected %d", cv, got, rv);
                pos += off;
            }
        }
    }
    fclose(f);
    printf("%d checks, %d failures\n", checked, failures);
    return failures ? 1 : 0;
}
