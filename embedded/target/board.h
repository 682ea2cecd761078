/* Board configuration of the robot's STM32F427 controller (pins, motor IDs, calibration). The pin choice
 * follows the RoboMaster development board A (12 MHz HSE, CAN1 on PD0/PD1, IMU MPU6500 on SPI5,
 * USART6 on PG14/PG9, PWM on TIM4 PD12/PD13); change it here for another board. */
#ifndef BD_BOARD_H
#define BD_BOARD_H

#define BD_HSE_HZ 12000000u
#define BD_SYSCLK_HZ 168000000u /* PLL: M 6, N 168, P 2, Q 7; AHB 168, APB1 42, APB2 84 MHz */
#define BD_APB1_HZ 42000000u
#define BD_APB2_HZ 84000000u
#define BD_UART_BAUD 115200u

/* GM6020: IDs 1 (left arm) and 2 (right arm); feedback 0x204 + ID */
#define BD_GM6020_ID_LEFT 1
#define BD_GM6020_ID_RIGHT 2
/* 0: voltage frames on 0x1FF (IDs 1-4) / 0x2FF (IDs 5-7), -30000..30000 = -24..24 V (torque via
 *    V = R tau / Kt + Ke omega); 1: current frames on 0x1FE / 0x2FE, -16384..16384 = -3..3 A (newer
 *    GM6020 firmware) */
#define BD_GM6020_CURRENT_MODE 0
#define BD_GM6020_KT 0.741f      /* N m / A */
#define BD_GM6020_R 1.8f         /* ohm, phase resistance */
#define BD_GM6020_KE 0.7164f     /* V s / rad (13.33 rpm / V) */
#define BD_GM6020_VSUPPLY 24.0f
#define BD_GM6020_FEEDBACK_TIMEOUT_MS 20u
/* calibration: raw encoder count (0..8191) when the arm lies along the body's shoulder direction
 * (phi = pi, the home configuration q = 0), and the sign from encoder counts to phi */
#define BD_MOTOR_OFFSET_RAW_LEFT 4096
#define BD_MOTOR_OFFSET_RAW_RIGHT 4096
#define BD_MOTOR_DIR_LEFT 1.0f
#define BD_MOTOR_DIR_RIGHT (-1.0f) /* mirrored mounting */

/* MPU6500 axes -> IMU frame of estimator.h: f_x = +accel_x, f_z = +accel_z, gyro = -gyro_y
 * (the body rotates about -Y for positive angles) */
#define BD_IMU_ACC_X_IDX 0
#define BD_IMU_ACC_X_SIGN 1.0f
#define BD_IMU_ACC_Z_IDX 2
#define BD_IMU_ACC_Z_SIGN 1.0f
#define BD_IMU_GYRO_IDX 1
#define BD_IMU_GYRO_SIGN (-1.0f)

/* gripper servos: pulse widths on TIM4 CH1 (left, PD12) and CH2 (right, PD13), 50 Hz */
#define BD_SERVO_OPEN_US 1000u
#define BD_SERVO_CLOSED_US 2000u

#endif
