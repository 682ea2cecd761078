/* The onboard EKF (firmware/ekf.c) on the emulated Cortex-M4F (QEMU MPS2 AN386, -icount), bare metal: steps
 * the filter over a recorded swing (pil_ekf_data.h, written by tests/test_ekf.py: readings, torques, held
 * flags and the host build's q1 estimates) and prints over UART0, one line:
 *   calib <counts> steps <n> swing_max <counts> swing_sum <counts> held_max <counts> dq1_max_nrad <nrad>
 * SysTick counts under -icount are instruction counts; calib is that of the HAL's calibration loop
 * (hal_pil.c: 2 * 50000 + 1 instructions). dq1_max is the largest |q1 (ARM) - q1 (host)|. */
#include <math.h>
#include <stdint.h>

#include "board.h"
#include "ekf.h"
#include "pil_ekf_data.h"

void UART0RX_IRQHandler(void);
void UART1RX_IRQHandler(void);
void UART0RX_IRQHandler(void) {}
void UART1RX_IRQHandler(void) {}

static void out_char(char c)
{
    while (UART_STATE(PIL_UART_LINK) & UART_STATE_TXFULL) {
    }
    UART_DATA(PIL_UART_LINK) = (uint32_t)(unsigned char)c;
}

static void out_text(const char *s)
{
    while (*s) out_char(*s++);
}

static void out_uint(uint32_t v)
{
    char b[12];
    int n = 0;
    do {
        b[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) out_char(b[--n]);
}

static uint32_t elapsed(uint32_t from, uint32_t to) { return (from - to) & 0xFFFFFFu; } /* counts down */

static uint32_t calibrate(void)
{
    uint32_t n = 50000u, t0, t1;
    volatile uint32_t *cvr = &SYST_CVR;
    __asm volatile("ldr %0, [%3]\n"
                   "1: subs %1, %1, #1\n"
                   "bne 1b\n"
                   "ldr %2, [%3]\n"
                   : "=&r"(t0), "+r"(n), "=&r"(t1)
                   : "r"(cvr)
                   : "cc", "memory");
    return elapsed(t0, t1);
}

int main(int argc, char **argv);
int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    UART_BAUDDIV(PIL_UART_LINK) = PIL_SYSCLK_HZ / PIL_UART_BAUD;
    UART_CTRL(PIL_UART_LINK) = UART_CTRL_TX_EN;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 5u; /* processor clock, no interrupt, enabled */
    const uint32_t calib = calibrate();
    static bd_ekf_t e;
    bd_ekf_params_t p;
    bd_ekf_default_params(&p);
    bd_ekf_init(&e, &p, 1e-3f);
    uint32_t swing_max = 0, held_max = 0, swing_sum = 0;
    float dq1 = 0.0f;
    for (int k = 0; k < PIL_EKF_STEPS; k++) {
        const uint32_t t0 = SYST_CVR;
        bd_ekf_step(&e, PIL_EKF_U[k], PIL_EKF_Z[k], PIL_EKF_HELD[k]);
        const uint32_t c = elapsed(t0, SYST_CVR);
        if (PIL_EKF_HELD[k]) {
            if (k > 0 && c > held_max) held_max = c; /* step 0 initialises */
        } else {
            swing_sum += c;
            if (c > swing_max) swing_max = c;
        }
        const float d = fabsf(e.x[0] - PIL_EKF_Q1_HOST[k]);
        if (!(d <= dq1)) dq1 = d; /* NaN propagates as a huge error */
    }
    out_text("calib ");
    out_uint(calib);
    out_text(" steps ");
    out_uint(PIL_EKF_STEPS);
    out_text(" swing_max ");
    out_uint(swing_max);
    out_text(" swing_sum ");
    out_uint(swing_sum);
    out_text(" held_max ");
    out_uint(held_max);
    out_text(" dq1_max_nrad ");
    out_uint(dq1 < 4.0f ? (uint32_t)(dq1 * 1e9f) : 0xFFFFFFFFu);
    out_text("\n");
    for (;;) {
    }
}
