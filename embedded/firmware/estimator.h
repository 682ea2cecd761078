/* The joint map between the shoulder motors and the swing coordinates. (The body angle q1 is estimated by the
 * EKF, ekf.h: from the IMU on the body, at its midpoint, which measures the body's absolute angle
 * beta = q1 + q2 (from straight down, counter-clockwise positive in the x-z view): gyro = d beta / dt, and
 * the specific force (f_x, f_z) in the IMU frame, e_z along the body towards the shoulder, e_x = e_z turned
 * by -90 deg; at rest f = g (sin beta, cos beta).)
 *
 * Motor angles: phi_k (k = left/right) = direction of arm k (shoulder -> hand) minus the direction of the
 * body axis (shoulder -> body end), counter-clockwise positive, continuous (unwrapped) in rad. With holding
 * hand h and swing hand s: q2 = pi - phi_h, q3 = phi_s - pi; torques tau_motor_h = -tau2, tau_motor_s = tau3.
 */
#ifndef BD_ESTIMATOR_H
#define BD_ESTIMATOR_H

/* joint map between motor angles/speeds/torques and the swing coordinates for holding hand `h` (0/1) */
void bd_motors_to_joints(int h, const float phi[2], const float phidot[2], float *q2, float *q3, float *v2,
                         float *v3);
void bd_joints_to_motor_torque(int h, float tau2, float tau3, float motor_tau[2]);
void bd_joints_to_motors(int h, float q2, float q3, float v2, float v3, float phi[2], float phidot[2]);

#endif
