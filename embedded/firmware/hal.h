/* Hardware abstraction layer. Two implementations:
 *   host/hal_sil.c      software in the loop: sensors/actuators over pipes in lockstep, UART over a pty at a
 *                       simulated byte rate;
 *   target/hal_stm32.c  STM32F427: GM6020 motors over CAN1, MPU6500 IMU over SPI5, grippers on TIM4 PWM,
 *                       Bluetooth SPP module on USART6, SysTick 1 kHz, IWDG.
 * The firmware core (firmware.c) never calls the HAL: main.c moves data between the two. */
#ifndef BD_HAL_H
#define BD_HAL_H

#include <stddef.h>
#include <stdint.h>

/* sensor status bits (bd_sensors_t.status) */
#define BD_SENSOR_IMU_FAIL 0x01u
#define BD_SENSOR_MOTOR_TIMEOUT_L 0x02u
#define BD_SENSOR_MOTOR_TIMEOUT_R 0x04u
#define BD_SENSOR_OVERTEMP 0x08u

typedef struct {
    uint32_t tick;          /* 1 ms ticks since boot */
    float motor_angle[2];   /* rad, arm rel. body (estimator.h), left/right, unwrapped */
    float motor_speed[2];   /* rad/s */
    float gyro;             /* rad/s, body angular rate (counter-clockwise in the x-z view) */
    float accel[2];         /* m/s^2, specific force (f_x, f_z) in the IMU frame */
    float motor_temp[2];    /* deg C */
    uint32_t status;        /* BD_SENSOR_* */
} bd_sensors_t;

typedef struct {
    float motor_torque[2];     /* N m, left/right, on the arm relative to the body */
    uint8_t gripper_close[2];  /* 1: closed, 0: open */
    uint8_t motor_enable;
} bd_actuators_t;

/* reset causes (BOOT / HELLO_REPLY) */
#define BD_RESET_POWER_ON 0
#define BD_RESET_PIN 1
#define BD_RESET_SOFTWARE 2
#define BD_RESET_WATCHDOG 3
#define BD_RESET_SIL 4

int hal_init(int argc, char **argv);   /* 0 on success */
uint8_t hal_reset_cause(void);
/* wait for the next 1 ms tick and read the sensors; returns 0, 1 when the run should end, <0 on error.
 * *reset is set to 1 when the MCU must re-initialise (SIL: simulated reset). */
int hal_wait_tick(bd_sensors_t *s, int *reset);
void hal_write_actuators(const bd_actuators_t *a);
size_t hal_uart_read(uint8_t *buf, size_t max);          /* non-blocking */
size_t hal_uart_tx_room(void);                           /* bytes the UART accepts this tick */
size_t hal_uart_write(const uint8_t *buf, size_t n);     /* non-blocking, returns bytes accepted */
void hal_watchdog_kick(void);

#endif
