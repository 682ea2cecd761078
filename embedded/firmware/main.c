/* The firmware's main loop, the same for the SIL and the STM32 builds: one iteration per 1 ms tick. */
#include <stddef.h>

#include "firmware.h"
#include "hal.h"

static bd_fw_t g_fw; /* ~130 kB, mostly the trajectory buffer */

int main(int argc, char **argv)
{
    if (hal_init(argc, argv) != 0) return 2;
    uint32_t boots = 0;
    bd_fw_init(&g_fw, hal_reset_cause(), boots);
    for (;;) {
        bd_sensors_t s;
        bd_actuators_t a;
        uint8_t buf[64];
        size_t n;
        int reset = 0;
        int r = hal_wait_tick(&s, &reset);
        if (r != 0) return r > 0 ? 0 : 1;
        if (reset) bd_fw_init(&g_fw, BD_RESET_SIL, ++boots);
        while ((n = hal_uart_read(buf, sizeof buf)) > 0) bd_fw_rx(&g_fw, buf, n);
        bd_fw_step(&g_fw, &s, &a);
        bd_fw_uart_transmit(&g_fw, hal_uart_tx_room(), hal_uart_write);
        hal_write_actuators(&a);
        hal_watchdog_kick();
        /* the background: one bounded slice of the onboard MPC's re-plan, after the tick's outputs are out, so
         * the next tick never waits for a whole solve */
        bd_fw_background(&g_fw);
    }
}
