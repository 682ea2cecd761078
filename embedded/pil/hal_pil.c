/* Processor-in-the-loop HAL: the firmware cross-compiled for a Cortex-M4F, run by QEMU (MPS2 AN386), in
 * lockstep with the Drake plant. The same lockstep as the SIL build (host/hal_sil.c), over two emulated UARTs:
 *
 *   UART0 (PIL_UART_LINK)  the host link: QEMU connects it to a pty that HardwareInterface opens;
 *   UART1 (PIL_UART_IO)    the plant's sensors and actuators: one 56-byte sensor packet in and one 40-byte
 *                          actuator packet out per 1 ms tick (PROTOCOL.md, "Processor in the loop").
 *
 * The receive loops sleep (WFI) until the UART's receive interrupt: under -icount QEMU delivers the next byte
 * to a UART only when its main loop runs, which an idle CPU triggers (a spinning one would leave each byte
 * waiting for an unrelated wake-up).
 *
 * Time is driven by the sensor packets, not a timer (a tick starts when its packet has arrived). UART0's bytes
 * are released at baud/10 bytes per simulated second as in the SIL HAL, and each sensor packet carries the
 * host's byte count so the HAL waits for all of them: a run is reproducible to the byte.
 *
 * Measurements, sent with every actuator packet (no debugger needed):
 *   work_counts   SysTick counts (processor clock) from the sensor packet's arrival to the actuator packet:
 *                 everything main.c does in a tick (received bytes parsed, bd_fw_step, bytes to send). Under
 *                 QEMU's -icount the virtual clock advances a fixed time per instruction, so the counts are an
 *                 instruction count; calib_counts converts them (below).
 *   stack_hw      stack high water (bytes) of the 8 KB stack the reset handler painted.
 *   calib_counts  SysTick counts of a loop of exactly PIL_CALIB_INSNS instructions, measured at boot.
 *   bg_counts     SysTick counts from the previous actuator packet to this tick's start: the background loop
 *                 main.c ran after the previous tick (the onboard MPC's slice; bd_fw_background). */
#include <stdint.h>
#include <string.h>

#include "../firmware/hal.h"
#include "board.h"

#define SENSOR_MAGIC 0x4E534442u /* "BDSN" */
#define ACT_MAGIC 0x43414442u    /* "BDAC" */
#define SENSOR_SIZE 56
#define ACT_SIZE 40
#define RX_FIFO 4096
#define PIL_CALIB_LOOPS 50000u
#define PIL_CALIB_INSNS (2u * PIL_CALIB_LOOPS + 2u) /* mov + (subs, bne) x n + the second SysTick read */

extern uint32_t _sstack, _estack;

/* double, as in hal_sil.c: the same byte release tick by tick as the host build (8N1: 10 bits a byte) */
static const double k_bytes_per_tick = (double)PIL_UART_BAUD / 10.0 / 1000.0;
static double g_rx_credit, g_tx_credit;
static uint8_t g_rx[RX_FIFO];
static uint32_t g_rx_head, g_rx_tail, g_rx_count;
static uint32_t g_rx_total, g_tx_total, g_tick;
static uint32_t g_rx_release, g_tx_room;
static uint32_t g_work_start, g_calib_counts;
static uint32_t g_bg_start, g_bg_counts, g_bg_started; /* the background loop after the last tick (main.c) */
static uint32_t *g_stack_low; /* lowest stack word found written so far */

static void uart_init(uint32_t base)
{
    UART_BAUDDIV(base) = PIL_SYSCLK_HZ / PIL_UART_BAUD;
    UART_CTRL(base) = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_RX_INTEN; /* the interrupt only wakes WFI */
}

static void uart_put(uint32_t base, uint8_t b)
{
    while (UART_STATE(base) & UART_STATE_TXFULL) {
    }
    UART_DATA(base) = b;
}

static uint8_t uart_get(uint32_t base)
{
    for (;;) { /* the check and the sleep with interrupts masked: a byte arriving between them still wakes WFI */
        __asm volatile("cpsid i" ::: "memory");
        if (UART_STATE(base) & UART_STATE_RXFULL) break;
        __asm volatile("wfi");
        __asm volatile("cpsie i" ::: "memory"); /* the pending receive interrupt is taken (and cleared) here */
    }
    __asm volatile("cpsie i" ::: "memory");
    return (uint8_t)UART_DATA(base);
}

/* receive interrupts: they end the WFI of uart_get; the byte is read there */
void UART0RX_IRQHandler(void) { UART_INTSTATUS(PIL_UART_LINK) = UART_INT_RX; }
void UART1RX_IRQHandler(void) { UART_INTSTATUS(PIL_UART_IO) = UART_INT_RX; }

static uint32_t systick(void) { return SYST_CVR; }
static uint32_t systick_elapsed(uint32_t from, uint32_t to) { return (from - to) & 0xFFFFFFu; } /* counts down */

static uint32_t calibrate(void)
{
    uint32_t n = PIL_CALIB_LOOPS, t0, t1;
    volatile uint32_t *cvr = &SYST_CVR;
    __asm volatile("ldr %0, [%3]\n"
                   "1: subs %1, %1, #1\n"
                   "bne 1b\n"
                   "ldr %2, [%3]\n"
                   : "=&r"(t0), "+r"(n), "=&r"(t1)
                   : "r"(cvr)
                   : "cc", "memory");
    return systick_elapsed(t0, t1);
}

int hal_init(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    uart_init(PIL_UART_LINK);
    uart_init(PIL_UART_IO);
    NVIC_ISER0 = (1u << PIL_UART_LINK_RX_IRQn) | (1u << PIL_UART_IO_RX_IRQn);
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 5u; /* processor clock, no interrupt, enabled */
    g_stack_low = &_estack;
    g_calib_counts = calibrate();
    return 0;
}

uint8_t hal_reset_cause(void) { return BD_RESET_POWER_ON; }

static uint32_t rd32(const uint8_t *p) { return p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static float rdf(const uint8_t *p) { uint32_t u = rd32(p); float f; memcpy(&f, &u, 4); return f; }
static void wr32(uint8_t *p, uint32_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24); }
static void wrf(uint8_t *p, float f) { uint32_t u; memcpy(&u, &f, 4); wr32(p, u); }

static void link_rx_byte(uint8_t b)
{
    if (g_rx_count < RX_FIFO) { /* overrun otherwise: the byte is lost, like a real UART's */
        g_rx[g_rx_head] = b;
        g_rx_head = (g_rx_head + 1) % RX_FIFO;
        g_rx_count++;
    }
    g_rx_total++;
}

/* stack high water: the lowest painted word overwritten so far (scanned up from the stack's bottom) */
static uint32_t stack_high_water(void)
{
    uint32_t *p = &_sstack;
    while (p < g_stack_low && *p == PIL_STACK_PAINT) p++;
    g_stack_low = p;
    return (uint32_t)((uintptr_t)&_estack - (uintptr_t)p);
}

int hal_wait_tick(bd_sensors_t *s, int *reset)
{
    g_bg_counts = g_bg_started ? systick_elapsed(g_bg_start, systick()) : 0u; /* after the last tick's outputs */
    uint8_t pk[SENSOR_SIZE];
    for (;;) { /* resynchronise on the magic: a packet starts with "BDSN" */
        for (int i = 0; i < 4; i++) pk[i] = uart_get(PIL_UART_IO);
        if (rd32(pk) == SENSOR_MAGIC) break;
    }
    for (int i = 4; i < SENSOR_SIZE; i++) pk[i] = uart_get(PIL_UART_IO);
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
    /* lockstep on the byte stream: every byte the host wrote before this tick is received first */
    while ((int32_t)(host_total - g_rx_total) > 0) link_rx_byte(uart_get(PIL_UART_LINK));
    *reset = (flags & 1u) != 0;
    if (*reset) { /* a reset loses what the UART held */
        g_rx_head = g_rx_tail = g_rx_count = 0;
        g_rx_credit = g_tx_credit = 0.0;
    }
    g_rx_credit += k_bytes_per_tick;
    g_rx_release = (uint32_t)g_rx_credit;
    g_tx_credit += k_bytes_per_tick;
    g_tx_room = (uint32_t)g_tx_credit;
    g_work_start = systick();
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
    for (size_t i = 0; i < n; i++) uart_put(PIL_UART_LINK, buf[i]);
    g_tx_room -= (uint32_t)n;
    g_tx_credit -= (double)n;
    g_tx_total += (uint32_t)n;
    return n;
}

void hal_write_actuators(const bd_actuators_t *a)
{
    uint32_t work = systick_elapsed(g_work_start, systick());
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
    wr32(pk + 24, work);
    wr32(pk + 28, stack_high_water());
    wr32(pk + 32, g_calib_counts);
    wr32(pk + 36, g_bg_counts);
    for (int i = 0; i < ACT_SIZE; i++) uart_put(PIL_UART_IO, pk[i]);
    g_bg_start = systick();
    g_bg_started = 1;
}

void hal_watchdog_kick(void) {}
