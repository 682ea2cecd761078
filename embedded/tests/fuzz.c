/* Seeded fuzzer of the firmware's parser and command handling (host build, under ASan + UBSan).
 * Usage: fuzz [seed] [seconds]. Feeds random bytes, mutated valid frames and random well-formed frames
 * (valid CRC, random type and payload) to the firmware while it runs ticks, and checks invariants:
 * no sanitizer report, torques finite and within tau_max, never both grippers open, decoder total. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "../firmware/controller_defaults.h"
#include "../firmware/firmware.h"

static uint64_t g_s;
static uint32_t rnd(void)
{
    g_s ^= g_s << 13;
    g_s ^= g_s >> 7;
    g_s ^= g_s << 17;
    return (uint32_t)(g_s >> 11);
}

static bd_fw_t g_fw;

static size_t valid_frame(uint8_t *out, size_t cap)
{
    static const uint8_t types[] = {BD_MSG_HELLO, BD_MSG_HEARTBEAT, BD_MSG_CONFIG, BD_MSG_TRAJ_BEGIN, BD_MSG_TRAJ_CHUNK,
                                    BD_MSG_TRAJ_KNOTS, BD_MSG_TRAJ_PATCH, BD_MSG_TRAJ_END, BD_MSG_MOVE_TO_INITIAL, BD_MSG_START_SWING, BD_MSG_STOP,
                                    BD_MSG_GRIPPER, BD_MSG_CLEAR_FAULT};
    uint8_t body[BD_MAX_FRAME_DECODED];
    size_t n;
    if (rnd() % 4 == 0) { /* random type and length */
        body[0] = (uint8_t)rnd();
        n = 2 + rnd() % (BD_MAX_PAYLOAD + 1);
    } else {
        body[0] = types[rnd() % sizeof types];
        int pl = bd_payload_len(body[0]);
        if (pl == -2 && body[0] == BD_MSG_TRAJ_PATCH)
            pl = 4 + (int)(1 + rnd() % BD_MAX_PATCH_POINTS) * BD_PATCH_POINT_SIZE;
        else if (pl == -2 && body[0] == BD_MSG_TRAJ_KNOTS)
            pl = 3 + (int)(1 + rnd() % BD_MAX_CHUNK_KNOTS) * BD_KNOT_SIZE;
        else if (pl == -2)
            pl = 3 + (int)(1 + rnd() % 4) * BD_POINT_SIZE;
        n = 2 + (size_t)pl;
    }
    body[1] = (uint8_t)rnd();
    for (size_t i = 2; i < n; i++) body[i] = (uint8_t)(rnd() % 3 == 0 ? 0 : rnd());
    if (body[0] == BD_MSG_HELLO && n >= 3 && rnd() % 2) body[2] = BD_PROTOCOL_VERSION;
    if (body[0] == BD_MSG_TRAJ_CHUNK && n >= 5 && rnd() % 2) { /* plausible chunk: small index, count match */
        body[2] = (uint8_t)(rnd() % 8);
        body[3] = 0;
        body[4] = (uint8_t)((n - 5) / BD_POINT_SIZE);
    }
    if (body[0] == BD_MSG_TRAJ_PATCH && n >= 6 && rnd() % 2) { /* plausible patch: small index and stride, count match */
        body[2] = (uint8_t)(rnd() % 64);
        body[3] = 0;
        body[4] = (uint8_t)(rnd() % 8);
        body[5] = (uint8_t)((n - 6) / BD_PATCH_POINT_SIZE);
    }
    uint16_t crc = bd_crc16(body, n, 0xFFFF);
    body[n++] = (uint8_t)crc;
    body[n++] = (uint8_t)(crc >> 8);
    if (cap < n + n / 254 + 2) return 0;
    size_t e = bd_cobs_encode(body, n, out);
    out[e++] = 0;
    return e;
}

int main(int argc, char **argv)
{
    unsigned long seed = argc > 1 ? strtoul(argv[1], NULL, 10) : 12345;
    double seconds = argc > 2 ? atof(argv[2]) : 2.0;
    g_s = seed * 2654435761u + 1;
    bd_fw_init(&g_fw, 0, 0);
    clock_t start = clock();
    unsigned long iters = 0, frames = 0;
    uint32_t tick = 0;
    uint8_t buf[2 * BD_MAX_FRAME_ENCODED + 8], sink[256];
    int bad = 0;
    while ((double)(clock() - start) / CLOCKS_PER_SEC < seconds) {
        size_t n = 0;
        switch (rnd() % 4) {
        case 0: /* random bytes */
            n = rnd() % sizeof buf;
            for (size_t i = 0; i < n; i++) buf[i] = (uint8_t)rnd();
            break;
        case 1: /* valid frame, mutated */
            n = valid_frame(buf, sizeof buf);
            if (n) {
                size_t k = rnd() % 4;
                for (size_t i = 0; i < k; i++) buf[rnd() % n] ^= (uint8_t)(1u << (rnd() % 8));
                if (rnd() % 3 == 0) n = rnd() % (n + 1); /* truncated */
            }
            break;
        default: /* well-formed frame */
            n = valid_frame(buf, sizeof buf);
            frames++;
            break;
        }
        /* the decoder alone must accept anything */
        bd_msg_t m;
        (void)bd_decode(buf, n, &m);
        bd_fw_rx(&g_fw, buf, n);
        int ticks = (int)(rnd() % 5);
        for (int t = 0; t < ticks; t++) {
            bd_sensors_t s;
            bd_actuators_t a;
            memset(&s, 0, sizeof s);
            s.tick = tick++;
            s.motor_angle[0] = 3.14159f + (float)(rnd() % 100) * 1e-3f;
            s.motor_angle[1] = -2.0f;
            s.accel[1] = 9.81f;
            if (rnd() % 500 == 0) s.status = rnd() % 16;
            if (rnd() % 1000 == 0) s.gyro = NAN;
            bd_fw_step(&g_fw, &s, &a);
            for (int j = 0; j < 2; j++)
                if (!isfinite(a.motor_torque[j]) || fabsf(a.motor_torque[j]) > (float)BD_TAU_MAX + 1e-6f) bad = 1;
            if (!a.gripper_close[0] && !a.gripper_close[1]) bad = 2;
        }
        while (bd_fw_tx_pop(&g_fw, sink, sizeof sink) > 0) {
        }
        if (g_fw.tx_count > BD_TX_RING) bad = 3;
        if (bad) {
            fprintf(stderr, "fuzz: invariant %d broken at iteration %lu (seed %lu)\n", bad, iters, seed);
            return 1;
        }
        iters++;
    }
    printf("fuzz: seed %lu, %lu inputs (%lu well-formed frames), %u ticks, mode %d, rx_errors %u: ok\n", seed, iters,
           frames, tick, g_fw.mode, g_fw.rx_errors);
    return 0;
}
