/* Controller laws' parameters: the ONE place for their defaults, shared with the Python LeafSystems.
 * tests/test_fw_parity.py parses every "#define BD_<NAME> <value>" line of this file and compares it with
 * the Python side (and tests/test_control.py the PID's and IOL's), so keep one plain numeric literal per
 * define (no expressions, no suffix other than f), or the name of one robot_params.h define (generated).
 *
 * Laws (per actuated joint i in {2,3}, dt = 1 / BD_CTRL_RATE_HZ):
 *   e_q    = q_d - q
 *   v_cmd  = KP_POS e_q + KI_POS I_pos + KD_POS (v_d - v)
 *   e_v    = v_cmd + v_d - v
 *   tau_u  = KP_VEL e_v + KI_VEL I_vel + KD_VEL (e_v - e_v_prev) / dt  (+ u_ff if enabled) (+ alpha u_task)
 *   tau    = clamp(tau_u, -TAU_MAX, TAU_MAX)
 *   I_pos += e_q dt, I_vel += e_v dt after the output is computed, unless tau_u is saturated and the error
 *   has the sign of tau_u (conditional integration); then |I| <= I_MAX. e_v_prev = e_v at the first step.
 */
#ifndef BD_CONTROLLER_DEFAULTS_H
#define BD_CONTROLLER_DEFAULTS_H

#include "robot_params.h"

#define BD_CTRL_RATE_HZ 1000

/* outer (position) loop: output is a velocity command in rad/s */
#define BD_PID_POS_KP 20.0
#define BD_PID_POS_KI 0.0
#define BD_PID_POS_KD 0.0
/* inner (velocity) loop: output is a torque in N m */
#define BD_PID_VEL_KP 1.0
#define BD_PID_VEL_KI 0.0
#define BD_PID_VEL_KD 0.0
/* integrator clamp |I| <= I_MAX for both loops */
#define BD_PID_I_MAX 1.0
/* torque saturation: the shoulder motor's continuous torque (robot_params.h, generated from RobotParams.motor) */
#define BD_TAU_MAX BD_ROBOT_MOTOR_CONTINUOUS_TORQUE_NM
/* 0: the plan's u_ff is not added (START_SWING/TRAJ_BEGIN flag bit 0 turns it on) */
#define BD_UFF_ENABLE 0

/* IOL task-space term u_task, weight alpha (0 = off on the MCU by default) */
#define BD_IOL_ALPHA 0.0
#define BD_IOL_KP 100.0
#define BD_IOL_KD 20.0
/* damped inverse A^T (A A^T + lambda^2 I)^-1 of A = -J M^-1 B with
 * lambda^2 = max(0, (r sigma_max)^2 - sigma_min^2): undamped while cond(A) <= 1/r (the Python IolParams rule) */
#define BD_IOL_SV_RATIO 0.1

#endif
