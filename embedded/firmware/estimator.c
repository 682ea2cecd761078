#include "estimator.h"

#include <math.h>

#define BD_PI 3.14159265358979f

void bd_est_init(bd_est_t *e, float dt)
{
    e->beta = 0.0f;
    e->initialised = 0;
    e->k_acc = dt / BD_EST_TAU_S;
}

/* x mapped to [-pi, pi] in constant time (a subtraction loop never ends once x - 2 pi == x) */
static float wrap_pi(float x) { return remainderf(x, 2.0f * BD_PI); }

float bd_est_update(bd_est_t *e, float gyro, float f_x, float f_z, float dt)
{
    int acc_ok = isfinite(f_x) && isfinite(f_z) && (f_x * f_x + f_z * f_z) > 1.0f;
    float beta_acc = acc_ok ? atan2f(f_x, f_z) : e->beta;
    if (!e->initialised) {
        e->beta = beta_acc;
        e->initialised = acc_ok;
        return e->beta;
    }
    if (isfinite(gyro)) e->beta += gyro * dt;
    if (acc_ok) e->beta += e->k_acc * wrap_pi(beta_acc - e->beta);
    if (!isfinite(e->beta)) { /* never keep a damaged estimate: start again from the accelerometer */
        e->beta = beta_acc;
        e->initialised = acc_ok && isfinite(beta_acc);
    }
    return e->beta;
}

void bd_motors_to_joints(int h, const float phi[2], const float phidot[2], float *q2, float *q3, float *v2,
                         float *v3)
{
    int s = 1 - h;
    *q2 = BD_PI - phi[h];
    *q3 = phi[s] - BD_PI;
    *v2 = -phidot[h];
    *v3 = phidot[s];
}

void bd_joints_to_motor_torque(int h, float tau2, float tau3, float motor_tau[2])
{
    motor_tau[h] = -tau2;
    motor_tau[1 - h] = tau3;
}

void bd_joints_to_motors(int h, float q2, float q3, float v2, float v3, float phi[2], float phidot[2])
{
    phi[h] = BD_PI - q2;
    phi[1 - h] = q3 + BD_PI;
    phidot[h] = -v2;
    phidot[1 - h] = v3;
}
