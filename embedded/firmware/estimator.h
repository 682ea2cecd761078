/* State estimation: q2, q3 from the shoulder encoders; q1 from the IMU on the body.
 *
 * The IMU (gyro + accelerometer, at the body's midpoint) measures the body's absolute angle
 * beta = q1 + q2 (angle of the body axis from straight down, positive counter-clockwise in the x-z view):
 *   gyro           = d beta / dt
 *   accel (f_x, f_z) = specific force in the IMU frame, e_z along the body towards the shoulder,
 *                      e_x = e_z turned by -90 deg; at rest f = g (sin beta, cos beta)
 * A complementary filter fuses them: beta += gyro dt; beta += k_acc * wrap(atan2(f_x, f_z) - beta), with
 * k_acc = dt / tau (tau = BD_EST_TAU_S), so the gyro dominates during a swing (when the accelerometer also
 * sees the swing's own accelerations) and the accelerometer removes gyro drift over seconds.
 * Then q1 = beta - q2 and v1 = gyro - v2.
 *
 * Motor angles: phi_k (k = left/right) = direction of arm k (shoulder -> hand) minus the direction of the
 * body axis (shoulder -> body end), counter-clockwise positive, continuous (unwrapped) in rad. With holding
 * hand h and swing hand s: q2 = pi - phi_h, q3 = phi_s - pi; torques tau_motor_h = -tau2, tau_motor_s = tau3.
 */
#ifndef BD_ESTIMATOR_H
#define BD_ESTIMATOR_H

#define BD_EST_TAU_S 2.0f

typedef struct {
    float beta;
    int initialised;
    float k_acc;
} bd_est_t;

void bd_est_init(bd_est_t *e, float dt);
/* returns the fused body angle */
float bd_est_update(bd_est_t *e, float gyro, float f_x, float f_z, float dt);

/* joint map between motor angles/speeds/torques and the swing coordinates for holding hand `h` (0/1) */
void bd_motors_to_joints(int h, const float phi[2], const float phidot[2], float *q2, float *q3, float *v2,
                         float *v3);
void bd_joints_to_motor_torque(int h, float tau2, float tau3, float motor_tau[2]);
void bd_joints_to_motors(int h, float q2, float q3, float v2, float v3, float phi[2], float phidot[2]);

#endif
