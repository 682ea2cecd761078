#include "estimator.h"

#include <math.h>

#define BD_PI 3.14159265358979f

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
