/* Onboard state estimator: an extended Kalman filter on the swing model (docs/hardware.md, "Onboard
 * estimator").
 *
 * State (7): x = [q1, q2, q3, v1, v2, v3, b_g], the swing state and the gyro's bias (rad/s).
 * Measurements per 1 ms tick (z, 5): the shoulder encoders q2, q3 (rad), the body gyro (rad/s) and the
 * accelerometer's specific force (f_x, f_z) in the IMU frame (m/s^2; estimator.h has the frame).
 *
 * Predict: x+ = x + dt f(x, u) (explicit Euler of eq. 1 with the torque u being applied; the model and
 * its Jacobian are generated: swing_model_gen.h), b_g+ = b_g; P+ = F P F^T + Q, Q = white acceleration
 * noise on v (pushes and model error) and the gyro bias's random walk.
 * Update: scalar (sequential) updates with z_q = q2, q3; z_g = v1 + v2 + b_g; z_f = h(q, v, vdot(x, u))
 * the IMU's predicted specific force including the swing's own tangential and centripetal accelerations
 * (bd_imu_jacobian; dz_f/dx through vdot's Jacobian). An accelerometer innovation beyond
 * BD_EKF_ACCEL_GATE standard deviations (a push the model does not know) is not used.
 * While the robot hangs from both bars (held = 1, before a release) the model is q+ = q, v+ = 0.
 *
 * The first step initialises q1 from the accelerometer's tilt (at rest), q2, q3 from the encoders, v = 0,
 * b_g = 0. A non-finite state restarts the filter at the next step. float32, fixed size, no allocation.
 * The Python twin is brach_drake.ekf.OnboardEkf.
 */
#ifndef BD_EKF_H
#define BD_EKF_H

#define BD_EKF_N 7
#define BD_EKF_NZ 5

/* Defaults (one source: tests/test_ekf.py parses these "#define BD_EKF_<NAME> <number>" lines and compares
 * them with brach_drake.ekf.EkfParams). */
#define BD_EKF_ACCEL_PROCESS_STD 3.0     /* rad/s^2/sqrt(Hz): white acceleration noise on v1, v2, v3 */
#define BD_EKF_GYRO_STD 0.0016           /* rad/s per sample */
#define BD_EKF_ACCEL_STD 0.3             /* m/s^2 per sample: sensor noise and the model's error */
#define BD_EKF_ENCODER_STD 0.0002216      /* rad: 8192-count quantization, 2 pi / 8192 / sqrt(12) */
#define BD_EKF_BIAS_RW_STD 0.0003        /* rad/s per sqrt(s): random walk of the gyro bias */
#define BD_EKF_ACCEL_GATE 4.0            /* innovations beyond this many standard deviations are rejected */
#define BD_EKF_INIT_Q1_STD 0.03          /* rad */
#define BD_EKF_INIT_V_STD 0.01           /* rad/s */
#define BD_EKF_INIT_BIAS_STD 0.02        /* rad/s */

typedef struct {
    float accel_process_std, gyro_std, accel_std, encoder_std, bias_rw_std, accel_gate;
    float init_q1_std, init_v_std, init_bias_std;
} bd_ekf_params_t;

typedef struct {
    float x[BD_EKF_N];
    float P[BD_EKF_N * BD_EKF_N];
    float dt;
    int initialised;
    int accel_rejected; /* accelerometer components rejected by the gate at the last step (0..2) */
    bd_ekf_params_t p;
} bd_ekf_t;

void bd_ekf_default_params(bd_ekf_params_t *p);
void bd_ekf_init(bd_ekf_t *e, const bd_ekf_params_t *p, float dt);
/* One tick: predict under the torque u = [tau2, tau3] applied since the last tick, then update with
 * z = [q2, q3, gyro, f_x, f_z] (a non-finite entry is skipped). Returns 1 if the filter is running. */
int bd_ekf_step(bd_ekf_t *e, const float u[2], const float z[BD_EKF_NZ], int held);
/* the swing state estimate [q1, q2, q3, v1, v2, v3] */
void bd_ekf_state(const bd_ekf_t *e, float x[6]);

#endif
