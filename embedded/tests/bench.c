#define _POSIX_C_SOURCE 200809L
/* Control-loop rate of the host build: bd_fw_step (estimation, mode machine, cascaded PID, IOL term with
 * alpha = 0.5, telemetry encoding) in a swing, timed over many steps. Usage: bench [steps] */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "../firmware/firmware.h"

static bd_fw_t g_fw;

int main(int argc, char **argv)
{
    long steps = argc > 1 ? atol(argv[1]) : 2000000;
    bd_fw_init(&g_fw, 0, 0);
    uint32_t d;
    bd_point_t pts[4];
    bd_traj_begin(&g_fw.traj, 400, 0, &d);
    for (int i = 0; i < 400; i += 4) {
        for (int j = 0; j < 4; j++) {
            memset(&pts[j], 0, sizeof pts[j]);
            pts[j].v[0] = 0.002f * (float)(i + j);
            pts[j].v[1] = -0.5f + 0.001f * (float)(i + j);
            pts[j].v[3] = -5.0f + 0.01f * (float)(i + j);
        }
        bd_traj_chunk(&g_fw.traj, (uint16_t)i, 4, pts, &d);
    }
    bd_traj_end(&g_fw.traj, 400, g_fw.traj.crc, &d);
    uint8_t sink[256];
    bd_sensors_t s;
    bd_actuators_t a;
    memset(&s, 0, sizeof s);
    s.accel[1] = 9.81f;
    s.motor_angle[0] = 3.0f;
    s.motor_angle[1] = -2.0f;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    double acc = 0;
    for (long k = 0; k < steps; k++) {
        if (g_fw.mode != BD_MODE_SWING) { /* restart the swing */
            g_fw.mode = BD_MODE_SWING;
            g_fw.alpha = 0.5f;
            g_fw.swing_T = bd_traj_duration(&g_fw.traj);
            g_fw.swing_k = 0;
        }
        s.tick = (uint32_t)k;
        s.gyro = 0.001f * (float)(k % 100);
        bd_fw_step(&g_fw, &s, &a);
        acc += a.motor_torque[0];
        while (bd_fw_tx_pop(&g_fw, sink, sizeof sink) > 0) {
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double sec = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    printf("control step (PID + IOL + telemetry): %.2f us, %.0f steps/s (%ld steps; checksum %g)\n",
           1e6 * sec / (double)steps, (double)steps / sec, steps, acc);
    return 0;
}
