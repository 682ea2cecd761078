/* Firmware core: protocol handling, mode machine, safety rules, controller. No HAL calls: main.c feeds it
 * received bytes and sensor readings each 1 ms tick and takes actuator commands and bytes to send. */
#ifndef BD_FIRMWARE_H
#define BD_FIRMWARE_H

#include <stddef.h>
#include <stdint.h>

#include "control.h"
#include "ekf.h"
#include "estimator.h"
#include "hal.h"
#include "onboard_mpc.h"
#include "protocol.h"
#include "traj.h"

enum bd_mode { BD_MODE_IDLE = 0, BD_MODE_HOMING = 1, BD_MODE_READY = 2, BD_MODE_SWING = 3, BD_MODE_HOLD = 4,
               BD_MODE_FAULT = 5 };
enum bd_gripper_state { BD_GRIP_OPEN = 0, BD_GRIP_CLOSED = 1, BD_GRIP_OPENING = 2, BD_GRIP_CLOSING = 3 };

/* fault bits (telemetry fault_flags, latched until CLEAR_FAULT) */
#define BD_FAULT_LINK_LOST (1u << 0)
#define BD_FAULT_SENSOR (1u << 1)
#define BD_FAULT_MOTOR_FEEDBACK (1u << 2)
#define BD_FAULT_OVER_TEMP (1u << 3)
#define BD_FAULT_STATE_RANGE (1u << 4)
#define BD_FAULT_TRACKING (1u << 5)
#define BD_FAULT_RESET (1u << 6)
#define BD_FAULT_CONTROL_NAN (1u << 7)
/* faults a running swing rides out (it completes its catch first); the others stop it at once */
#define BD_FAULT_DEFERRABLE (BD_FAULT_LINK_LOST | BD_FAULT_TRACKING)

/* telemetry flags */
#define BD_TFLAG_SESSION 0x01u
#define BD_TFLAG_TRAJ_VALID 0x02u
#define BD_TFLAG_RAMP 0x04u
#define BD_TFLAG_MOTORS 0x08u
#define BD_TFLAG_UFF 0x10u
#define BD_TFLAG_FAULT_PENDING 0x20u
#define BD_TFLAG_IOL_FAILED 0x40u /* u_task could not be computed (and was left out) at least once this swing */
#define BD_TFLAG_TVLQR 0x80u      /* the stored trajectory is TVLQR knots: a swing runs u = u* + K (x_hat - x*) */

/* event codes (besides fault bit numbers 0..15) */
#define BD_EVT_HOMING_DONE 32
#define BD_EVT_SWING_STARTED 33
#define BD_EVT_CATCH_COMMANDED 34
#define BD_EVT_SWING_DONE 35
#define BD_EVT_STOPPED 36
#define BD_EVT_FAULT_CLEARED 37
#define BD_EVT_MPC_LATE 38   /* an onboard re-plan missed its deadline: the uploaded TVLQR runs (value: swing time) */
#define BD_EVT_MPC_FAILED 39 /* an onboard re-plan failed (non-finite): the uploaded TVLQR runs (value: swing time) */
#define BD_EVT_CATCH_MISSED 40  /* an onboard-MPC swing's catch attempt missed (value: the gap, m) */
#define BD_EVT_RETRY_STARTED 41 /* ... and the swing-back retry began (value: its catch time, swing time s) */

/* the catch of an onboard-MPC swing (fw->catch_.phase; brach_drake.control.catch.CatchPhase) */
enum bd_catch_phase { BD_CATCH_WAITING = 0, BD_CATCH_CLOSING = 1, BD_CATCH_CAUGHT = 2, BD_CATCH_FAILED = 3 };

#define BD_TX_RING 2048
#define BD_TELEMETRY_PERIOD_MS_DEFAULT 10
#define BD_LINK_TIMEOUT_MS_DEFAULT 500
#define BD_RAMP_MS 200
#define BD_GRIPPER_MOVE_MS 100
#define BD_TRACKING_LIMIT_RAD 1.0f
#define BD_TRACKING_TIME_MS 200
#define BD_STATE_Q_LIMIT_RAD 12.6f
#define BD_STATE_V_LIMIT_RADPS 50.0f
#define BD_TEMP_LIMIT_C 80.0f
/* the EKF's held model (both hands on their bars) only while the gyro agrees the body is still: a gripper
 * closed on nothing (a missed catch) or a test rig that lets the robot swing then gets the swing model */
#define BD_HELD_GYRO_MAX_RADPS 0.2f
#define BD_HELD_STILL_MS 100 /* ... for this long without a break (a swinging body's turning point is shorter) */
/* physical limits of the sensors: a reading beyond one cannot come from a working sensor, so it is a latched
 * SENSOR fault (the reading is not used; the estimator starts again at CLEAR_FAULT) */
#define BD_SENSOR_GYRO_MAX_RADPS 35.0f        /* MPU6500 full scale +-2000 deg/s = 34.9 rad/s */
#define BD_SENSOR_ACCEL_MAX_MPS2 80.0f        /* MPU6500 full scale +-8 g = 78.5 m/s^2 */
#define BD_SENSOR_MOTOR_SPEED_MAX_RADPS 70.0f /* twice the GM6020's no-load speed (24 V / Ke = 33.5 rad/s) */
#define BD_SENSOR_MOTOR_ANGLE_MAX_RAD 20.0f   /* unwrapped arm angle: about three turns either way */
#define BD_SENSOR_TEMP_MIN_C (-40.0f)         /* GM6020 temperature feedback outside [-40, 150] C */
#define BD_SENSOR_TEMP_MAX_C 150.0f

typedef struct {
    /* session and protocol */
    uint8_t session, last_seq, tx_seq;
    bd_rx_t rx;
    uint8_t last_reply[BD_MAX_FRAME_ENCODED + 1];
    size_t last_reply_len;
    uint8_t last_reply_seq;
    uint8_t tx[BD_TX_RING];
    size_t tx_head, tx_tail, tx_count;
    uint16_t tx_dropped, rx_errors;
    uint16_t uart_dropped; /* bytes the UART did not accept (bd_fw_uart_transmit) */
    uint16_t telemetry_period_ms, link_timeout_ms;
    uint32_t last_rx_tick;
    uint8_t reset_cause;
    uint32_t boot_count;
    /* time */
    uint32_t tick;
    float dt;
    /* modes */
    uint8_t mode;
    uint16_t faults;       /* latched */
    uint8_t fault_pending; /* a deferrable fault during a swing */
    uint8_t stop_after_swing;
    uint8_t holding_hand, swing_hand;
    float hold_target[2];
    float homing_start[2], homing_goal[2], homing_T;
    uint32_t homing_k, swing_k;
    float swing_T, alpha, catch_lead;
    uint8_t catch_sent;
    uint32_t tracking_bad_ms;
    /* torque ramp to zero */
    uint8_t ramp_active;
    uint32_t ramp_left;
    float ramp_from[2];
    /* grippers */
    uint8_t grip_cmd[2];
    uint16_t grip_timer[2];
    /* estimation and control */
    bd_ekf_t ekf;  /* q1, v1 (and the gyro's bias) on the swing model: ekf.h */
    uint8_t held;  /* the robot hangs from both bars over the coming tick (the EKF's held model) */
    uint16_t still_ms; /* ticks in a row with |gyro| < BD_HELD_GYRO_MAX_RADPS (saturating) */
    float q[3], v[3];
    float phi[2], phidot[2], gyro; /* the last plausible encoder and gyro readings */
    uint32_t sensor_status;
    uint8_t sensor_bad; /* the last reading had a non-physical value (BD_SENSOR_*_MAX) */
    float last_extra[2];
    float tau[2];       /* joint torques tau2, tau3 last applied */
    bd_pid_params_t pid;
    bd_pid_state_t pid_state[2];
    bd_robot_t robot;                    /* the model of the IOL term: the session's (HELLO) robot */
    float robot_wire[BD_ROBOT_FLOATS];   /* the same as it came in the HELLO */
    float traj_robot[BD_ROBOT_FLOATS];   /* the robot the stored trajectory was planned for (TRAJ_BEGIN) */
    uint8_t iol_failed;
    bd_iol_params_t iol;
    bd_traj_t traj;
    /* the onboard MPC (onboard_mpc.h): the 1 kHz step requests a re-plan and, at its deadline, takes its law;
     * bd_fw_background solves it outside the step */
    struct {
        uint8_t enabled;          /* this swing re-plans (TRAJ_BEGIN flag BD_TRAJ_FLAG_MPC) */
        uint32_t request_id;      /* the last request (0: none yet) */
        uint32_t started_id;      /* the request whose solve the background has begun */
        uint32_t done_id;         /* the last request the background finished */
        uint8_t done_ok;          /* ... successfully */
        uint8_t pending;          /* a request awaits its deadline */
        uint32_t due_k;           /* the swing step (swing_k) of its deadline */
        float x0[6], t0;          /* the request: the estimate and its swing time */
        uint16_t solves, late, failed;
        uint32_t test_stall_ticks; /* test hook: the background starts a solve this many ticks late */
        uint32_t tick_seen;       /* the tick the background last saw */
    } mpc;
    /* the time-adaptive catch and the swing-back retry of an onboard-MPC swing (firmware.c, catch_step): the
     * step requests predictions of the hand's nearest approach from x_hat, bd_fw_background makes them */
    struct {
        uint8_t phase;          /* enum bd_catch_phase */
        uint8_t attempt;        /* 1 first, up to BD_CATCH_MAX_ATTEMPTS */
        float t_attempt, T;     /* the attempt's start and its catch time (swing time, s) */
        float bar[2];           /* the bar: the plan's final hand position */
        float q_hold[2];        /* a retry's arms (q2, q3 at the miss): held until its first re-plan lands */
        uint8_t replan_now;     /* a retry began: request its first re-plan at the next step */
        uint8_t pred_pending;   /* a prediction request awaits the background */
        uint8_t pred_started;   /* ... whose prediction the background has begun */
        uint8_t pred_attempt;   /* the attempt of the request */
        uint8_t pred_return;    /* the request is a retry's: the hand's return to the bar with the arms held */
        uint8_t retry_found;    /* the background found the retry's return: catch_.T is its time */
        float pred_x0[6], pred_t0, pred_u[2];
        uint8_t near_attempt;   /* the attempt of the last finished prediction (0: none) */
        uint8_t near_interior;
        float t_near, d_near;   /* its nearest approach: swing time (s), distance (m) */
        float t_close;          /* the last close command (swing time s, -1: none) */
        float gap;              /* the estimated gap when the last closing ended (m) */
    } catch_;
    bd_catch_pred_t catch_pred; /* the background's prediction workspace */
    bd_mpc_law_t mpc_law;  /* the law the 1 kHz step runs (n = 0: the uploaded TVLQR; in a retry: the arms held) */
    bd_mpc_work_t mpc_work; /* the background's workspace */
} bd_fw_t;

void bd_fw_init(bd_fw_t *fw, uint8_t reset_cause, uint32_t boot_count);
void bd_fw_rx(bd_fw_t *fw, const uint8_t *data, size_t n);
void bd_fw_step(bd_fw_t *fw, const bd_sensors_t *s, bd_actuators_t *a);
size_t bd_fw_tx_pop(bd_fw_t *fw, uint8_t *out, size_t max);
/* the background loop's work (main.c, after the 1 kHz step's outputs, once per tick): one slice of the catch's
 * pending prediction (BD_CATCH_SLICE_STEPS steps), if any, then one slice of the onboard MPC's pending re-plan
 * (BD_MPC_SLICE_KNOTS knot-steps), if any. Returns 1 when it finished a re-plan. */
int bd_fw_background(bd_fw_t *fw);
/* hand up to `room` queued bytes to `write` (the HAL's UART: returns the bytes it accepted); bytes it does not
 * accept are lost and counted in uart_dropped (telemetry). Returns the bytes accepted. */
size_t bd_fw_uart_transmit(bd_fw_t *fw, size_t room, size_t (*write)(const uint8_t *buf, size_t n));
/* index of the first of the 7 robot values outside its range (PROTOCOL.md), or -1 */
int bd_robot_check(const float robot[BD_ROBOT_FLOATS]);
uint8_t bd_fw_gripper_state(const bd_fw_t *fw, int hand);

#endif
