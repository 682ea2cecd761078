/* Software-in-the-loop HAL (POSIX). The firmware runs as its own process in lockstep with a simulator:
 *
 *   sensor fd   <- one 56-byte sensor packet per 1 ms tick (the simulator's state at that tick)
 *   actuator fd -> one 24-byte actuator packet per tick (torques, gripper commands, UART byte count)
 *   uart fd     <> the pty master; the host's HardwareInterface opens the slave with pyserial
 *
 * The UART releases bytes at baud/10 bytes per second of simulated time in both directions (11.52 bytes
 * per tick at 115200 baud). For reproducible runs each sensor packet says how many bytes the host has
 * written to the pty so far; the HAL waits until it has read all of them before the tick runs, and each
 * actuator packet says how many bytes the firmware has written, so the host can wait for those.
 * Packet layouts: embedded/PROTOCOL.md, section "Software in the loop". */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "../firmware/hal.h"

#define SENSOR_MAGIC 0x4E534442u /* "BDSN" */
#define ACT_MAGIC 0x43414442u    /* "BDAC" */
#define SENSOR_SIZE 56
#define ACT_SIZE 24
#define RX_FIFO 65536

static int g_sensor_fd = -1, g_act_fd = -1, g_uart_fd = -1;
static double g_bytes_per_tick = 11.52;
static double g_rx_credit, g_tx_credit;
static uint8_t g_rx[RX_FIFO];
static size_t g_rx_head, g_rx_tail, g_rx_count;
static uint32_t g_rx_total, g_tx_total, g_tick;
static size_t g_rx_release, g_tx_room;

static int read_full(int fd, uint8_t *buf, size_t n)
{
    size_t got = 0;
    while (got < n) {
        ssize_t r = read(fd, buf + got, n - got);
        if (r == 0) return 1; /* EOF: the simulator is gone */
        if (r < 0) {
            if (errno == EINTR) continue;
            return -1;
        }
        got += (size_t)r;
    }
    return 0;
}

static int write_full(int fd, const uint8_t *buf, size_t n)
{
    size_t put = 0;
    while (put < n) {
        ssize_t r = write(fd, buf + put, n - put);
        if (r < 0) {
            if (errno == EINTR || errno == EAGAIN) continue;
            return -1;
        }
        put += (size_t)r;
    }
    return 0;
}

static uint32_t rd32(const uint8_t *p) { return p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static float rdf(const uint8_t *p) { uint32_t u = rd32(p); float f; memcpy(&f, &u, 4); return f; }
static void wr32(uint8_t *p, uint32_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24); }
static void wrf(uint8_t *p, float f) { uint32_t u; memcpy(&u, &f, 4); wr32(p, u); }

int hal_init(int argc, char **argv)
{
    double baud = 115200.0;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--sensor-fd")) g_sensor_fd = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--actuator-fd")) g_act_fd = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--uart-fd")) g_uart_fd = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--baud")) baud = atof(argv[i + 1]);
        else {
            fprintf(stderr, "hal_sil: unknown option %s\n", argv[i]);
            return -1;
        }
    }
    if (g_sensor_fd < 0 || g_act_fd < 0 || g_uart_fd < 0 || !(baud > 0)) {
        fprintf(stderr, "usage: %s --sensor-fd N --actuator-fd N --uart-fd N [--baud 115200]\n", argv[0]);
        return -1;
    }
    g_bytes_per_tick = baud / 10.0 / 1000.0; /* 8N1: 10 bits per byte */
    return 0;
}

uint8_t hal_reset_cause(void) { return BD_RESET_POWER_ON; }

/* read everything the pty has now into the FIFO; returns bytes read */
static size_t drain_uart(void)
{
    uint8_t buf[4096];
    size_t total = 0;
    for (;;) {
        struct pollfd p = {g_uart_fd, POLLIN, 0};
        if (poll(&p, 1, 0) <= 0 || !(p.revents & POLLIN)) break;
        ssize_t r = read(g_uart_fd, buf, sizeof buf);
        if (r <= 0) break;
        for (ssize_t i = 0; i < r; i++) {
            if (g_rx_count == RX_FIFO) break; /* overrun: bytes lost, like a real UART */
            g_rx[g_rx_head] = buf[i];
            g_rx_head = (g_rx_head + 1) % RX_FIFO;
            g_rx_count++;
        }
        g_rx_total += (uint32_t)r;
        total += (size_t)r;
    }
    return total;
}

int hal_wait_tick(bd_sensors_t *s, int *reset)
{
    uint8_t pk[SENSOR_SIZE];
    int r = read_full(g_sensor_fd, pk, sizeof pk);
    if (r != 0) return r;
    if (rd32(pk) != SENSOR_MAGIC) {
        fprintf(stderr, "hal_sil: bad sensor packet magic 0x%08x\n", rd32(pk));
        return -1;
    }
    uint32_t flags = rd32(pk + 8), host_total = rd32(pk + 12);
    if (flags & 2u) return 1;
    g_tick = rd32(pk + 4);
    s->tick = g_tick;
    s->motor_angle[0] = rdf(pk + 16);
    s->motor_angle[1] = rdf(pk + 20);
    s->motor_speed[0] = rdf(pk + 24);
    s->motor_speed[1] = rdf(pk + 28);
    s->gyro = rdf(pk + 32);
    s->accel[0] = rdf(pk + 36);
    s->accel[1] = rdf(pk + 40);
    s->motor_temp[0] = rdf(pk + 44);
    s->motor_temp[1] = rdf(pk + 48);
    s->status = rd32(pk + 52);
    /* lockstep on the byte stream: wait (up to 5 s) until every byte the host wrote has arrived */
    drain_uart();
    for (int waited = 0; (int32_t)(host_total - g_rx_total) > 0 && waited < 5000; waited++) {
        struct pollfd p = {g_uart_fd, POLLIN, 0};
        poll(&p, 1, 1);
        drain_uart();
    }
    *reset = (flags & 1u) != 0;
    if (*reset) { /* a reset loses what the UART held */
        g_rx_head = g_rx_tail = g_rx_count = 0;
        g_rx_credit = g_tx_credit = 0.0;
    }
    g_rx_credit += g_bytes_per_tick;
    g_rx_release = (size_t)g_rx_credit;
    g_tx_credit += g_bytes_per_tick;
    g_tx_room = (size_t)g_tx_credit;
    return 0;
}

size_t hal_uart_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max && g_rx_count > 0 && g_rx_release > 0) {
        buf[n++] = g_rx[g_rx_tail];
        g_rx_tail = (g_rx_tail + 1) % RX_FIFO;
        g_rx_count--;
        g_rx_release--;
        g_rx_credit -= 1.0;
    }
    if (g_rx_count == 0 && g_rx_credit > 1.0) g_rx_credit = 1.0; /* an idle line banks no credit */
    return n;
}

size_t hal_uart_tx_room(void) { return g_tx_room; }

size_t hal_uart_write(const uint8_t *buf, size_t n)
{
    if (n > g_tx_room) n = g_tx_room;
    if (n == 0) return 0;
    if (write_full(g_uart_fd, buf, n) != 0) return 0;
    g_tx_room -= n;
    g_tx_credit -= (double)n;
    g_tx_total += (uint32_t)n;
    return n;
}

void hal_write_actuators(const bd_actuators_t *a)
{
    if (g_tx_credit > 1.0) g_tx_credit = 1.0; /* an idle transmitter banks no credit */
    uint8_t pk[ACT_SIZE];
    wr32(pk, ACT_MAGIC);
    wr32(pk + 4, g_tick);
    wr32(pk + 8, g_tx_total);
    wrf(pk + 12, a->motor_torque[0]);
    wrf(pk + 16, a->motor_torque[1]);
    pk[20] = a->gripper_close[0];
    pk[21] = a->gripper_close[1];
    pk[22] = a->motor_enable;
    pk[23] = 0;
    if (write_full(g_act_fd, pk, sizeof pk) != 0) {
        fprintf(stderr, "hal_sil: actuator write failed: %s\n", strerror(errno));
        exit(1);
    }
}

void hal_watchdog_kick(void) {}
