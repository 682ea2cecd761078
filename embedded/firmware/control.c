#include "control.h"

#include <math.h>

#include "controller_defaults.h"
#include "robot_params.h"

void bd_pid_default_params(bd_pid_params_t *p)
{
    p->kp_pos = (float)BD_PID_POS_KP;
    p->ki_pos = (float)BD_PID_POS_KI;
    p->kd_pos = (float)BD_PID_POS_KD;
    p->kp_vel = (float)BD_PID_VEL_KP;
    p->ki_vel = (float)BD_PID_VEL_KI;
    p->kd_vel = (float)BD_PID_VEL_KD;
    p->i_max = (float)BD_PID_I_MAX;
    p->tau_max = (float)BD_TAU_MAX;
    p->dt = 1.0f / (float)BD_CTRL_RATE_HZ;
}

void bd_pid_reset(bd_pid_state_t *s)
{
    s->i_pos = 0.0f;
    s->i_vel = 0.0f;
    s->ev_prev = 0.0f;
    s->started = 0;
}

static float clampf(float x, float lim) { return x > lim ? lim : (x < -lim ? -lim : x); }

/* conditional integration: hold the integrator when the output saturates and e pushes it further */
static float integrate(float i, float e, float dt, float i_max, int saturated, float tau_unsat)
{
    if (saturated && e * tau_unsat > 0.0f) return i;
    return clampf(i + e * dt, i_max);
}

float bd_pid_step(const bd_pid_params_t *p, bd_pid_state_t *s, float q_d, float q, float v_d, float v,
                  float extra, float *tau_unsat)
{
    float e_q = q_d - q;
    float v_cmd = p->kp_pos * e_q + p->ki_pos * s->i_pos + p->kd_pos * (v_d - v);
    float e_v = v_cmd + v_d - v;
    if (!s->started) {
        s->ev_prev = e_v;
        s->started = 1;
    }
    float u = p->kp_vel * e_v + p->ki_vel * s->i_vel + p->kd_vel * (e_v - s->ev_prev) / p->dt + extra;
    float tau = clampf(u, p->tau_max);
    int sat = fabsf(u) > p->tau_max;
    s->i_pos = integrate(s->i_pos, e_q, p->dt, p->i_max, sat, u);
    s->i_vel = integrate(s->i_vel, e_v, p->dt, p->i_max, sat, u);
    s->ev_prev = e_v;
    if (tau_unsat) *tau_unsat = u;
    return tau;
}

void bd_robot_default(bd_robot_t *r)
{
    r->L = (float)BD_ROBOT_ARM_LENGTH;
    r->Lb = (float)BD_ROBOT_BODY_LENGTH;
    r->ma = (float)BD_ROBOT_ARM_MASS;
    r->mb = (float)BD_ROBOT_BODY_MASS;
    r->Ia = (float)BD_ROBOT_ARM_INERTIA;
    r->Ib = (float)BD_ROBOT_BODY_INERTIA;
    r->g = (float)BD_ROBOT_GRAVITY;
}

/* Absolute link angles phi1 = q1, phi2 = q1 + q2 (body), phi3 = q1 + q2 + q3 (swing arm, which points along
 * -u(phi3) from the shoulder), omega = T qdot with T lower-triangular ones. Kinetic energy 1/2 w^T D w with
 *   D11 = ma L^2/4 + Ia + mb L^2 + ma L^2, D22 = mb Lb^2/4 + Ib, D33 = ma L^2/4 + Ia,
 *   D12 = mb L Lb/2 cos q2, D13 = -ma L^2/2 cos(q2 + q3), D23 = 0;
 * M = T^T D T, C = T^T c_abs, G = T^T dV/dphi (see PROTOCOL.md, "controller"). */
void bd_dynamics(const bd_robot_t *r, const float q[3], const float v[3], float M[3][3], float C[3], float G[3])
{
    const float L = r->L, Lb = r->Lb;
    float d11 = r->ma * L * L * 0.25f + r->Ia + r->mb * L * L + r->ma * L * L;
    float d22 = r->mb * Lb * Lb * 0.25f + r->Ib;
    float d33 = r->ma * L * L * 0.25f + r->Ia;
    float a = r->mb * L * Lb * 0.5f, b = -r->ma * L * L * 0.5f;
    float c2 = cosf(q[1]), c23 = cosf(q[1] + q[2]);
    float s2 = sinf(q[1]), s23 = sinf(q[1] + q[2]);
    float d12 = a * c2, d13 = b * c23;
    /* M = T^T D T, with D symmetric and D23 = 0 */
    float D[3][3] = {{d11, d12, d13}, {d12, d22, 0.0f}, {d13, 0.0f, d33}};
    float DT[3][3]; /* D T: column j of D T = sum_{k>=j} D[:,k] */
    for (int i = 0; i < 3; i++) {
        DT[i][2] = D[i][2];
        DT[i][1] = D[i][1] + D[i][2];
        DT[i][0] = D[i][0] + D[i][1] + D[i][2];
    }
    for (int j = 0; j < 3; j++) { /* T^T X: row i = sum_{k>=i} X[k,:] */
        M[2][j] = DT[2][j];
        M[1][j] = DT[1][j] + DT[2][j];
        M[0][j] = DT[0][j] + DT[1][j] + DT[2][j];
    }
    float w1 = v[0], w2 = v[0] + v[1], w3 = v[0] + v[1] + v[2];
    /* sin(phi1 - phi2) = -sin q2, sin(phi1 - phi3) = -sin(q2 + q3) */
    float ca1 = -a * s2 * w2 * w2 - b * s23 * w3 * w3;
    float ca2 = a * s2 * w1 * w1;
    float ca3 = b * s23 * w1 * w1;
    C[2] = ca3;
    C[1] = ca2 + ca3;
    C[0] = ca1 + ca2 + ca3;
    float p1 = q[0], p2 = q[0] + q[1], p3 = q[0] + q[1] + q[2];
    float g1 = r->g * (r->ma * L * 0.5f + r->mb * L + r->ma * L) * sinf(p1);
    float g2 = r->g * r->mb * Lb * 0.5f * sinf(p2);
    float g3 = -r->g * r->ma * L * 0.5f * sinf(p3);
    G[2] = g3;
    G[1] = g2 + g3;
    G[0] = g1 + g2 + g3;
}

void bd_fk(const bd_robot_t *r, const float q[3], float p[2])
{
    float p1 = q[0], p3 = q[0] + q[1] + q[2];
    p[0] = r->L * (sinf(p1) - sinf(p3));
    p[1] = r->L * (-cosf(p1) + cosf(p3));
}

void bd_jacobian(const bd_robot_t *r, const float q[3], float J[2][3])
{
    float p1 = q[0], p3 = q[0] + q[1] + q[2];
    float n3x = r->L * cosf(p3), n3z = r->L * sinf(p3);
    J[0][0] = r->L * cosf(p1) - n3x;
    J[1][0] = r->L * sinf(p1) - n3z;
    J[0][1] = J[0][2] = -n3x;
    J[1][1] = J[1][2] = -n3z;
}

void bd_jdot_qdot(const bd_robot_t *r, const float q[3], const float v[3], float out[2])
{
    float p1 = q[0], p3 = q[0] + q[1] + q[2];
    float w1 = v[0], w3 = v[0] + v[1] + v[2];
    /* d/dt (L n(phi1) w1 - L n(phi3) w3) with dn/dphi = -u(phi) */
    out[0] = r->L * (-sinf(p1) * w1 * w1 + sinf(p3) * w3 * w3);
    out[1] = r->L * (cosf(p1) * w1 * w1 - cosf(p3) * w3 * w3);
}

void bd_iol_default_params(bd_iol_params_t *p)
{
    p->kp = (float)BD_IOL_KP;
    p->kd = (float)BD_IOL_KD;
    p->sv_ratio = (float)BD_IOL_SV_RATIO;
}

static int inv3(float M[3][3], float Mi[3][3])
{
    float c00 = M[1][1] * M[2][2] - M[1][2] * M[2][1];
    float c01 = M[1][2] * M[2][0] - M[1][0] * M[2][2];
    float c02 = M[1][0] * M[2][1] - M[1][1] * M[2][0];
    float det = M[0][0] * c00 + M[0][1] * c01 + M[0][2] * c02;
    if (!(fabsf(det) > 1e-12f)) return -1;
    float id = 1.0f / det;
    Mi[0][0] = c00 * id;
    Mi[1][0] = c01 * id;
    Mi[2][0] = c02 * id;
    Mi[0][1] = (M[0][2] * M[2][1] - M[0][1] * M[2][2]) * id;
    Mi[1][1] = (M[0][0] * M[2][2] - M[0][2] * M[2][0]) * id;
    Mi[2][1] = (M[0][1] * M[2][0] - M[0][0] * M[2][1]) * id;
    Mi[0][2] = (M[0][1] * M[1][2] - M[0][2] * M[1][1]) * id;
    Mi[1][2] = (M[0][2] * M[1][0] - M[0][0] * M[1][2]) * id;
    Mi[2][2] = (M[0][0] * M[1][1] - M[0][1] * M[1][0]) * id;
    return 0;
}

int bd_iol_task(const bd_robot_t *r, const bd_iol_params_t *p, const float q[3], const float v[3],
                const float p_d[2], const float pdot_d[2], const float pddot_d[2], float u_task[2])
{
    float M[3][3], Mi[3][3], C[3], G[3], J[2][3], jd[2], pos[2];
    u_task[0] = u_task[1] = 0.0f;
    bd_dynamics(r, q, v, M, C, G);
    if (inv3(M, Mi) != 0) return -1;
    bd_jacobian(r, q, J);
    bd_jdot_qdot(r, q, v, jd);
    bd_fk(r, q, pos);
    float JMi[2][3];
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++) JMi[i][j] = J[i][0] * Mi[0][j] + J[i][1] * Mi[1][j] + J[i][2] * Mi[2][j];
    /* A = -J M^-1 B: B picks columns 1 and 2 */
    float A[2][2] = {{-JMi[0][1], -JMi[0][2]}, {-JMi[1][1], -JMi[1][2]}};
    float rhs[2];
    for (int i = 0; i < 2; i++) {
        float y = p_d[i] - pos[i];
        float yd = pdot_d[i] - (J[i][0] * v[0] + J[i][1] * v[1] + J[i][2] * v[2]);
        float nu = -p->kp * y - p->kd * yd;
        float jmcg = JMi[i][0] * (C[0] + G[0]) + JMi[i][1] * (C[1] + G[1]) + JMi[i][2] * (C[2] + G[2]);
        rhs[i] = nu - pddot_d[i] - jmcg + jd[i];
    }
    /* damped pseudo-inverse A^T (A A^T + lambda^2 I)^-1, lambda^2 = max(0, (r s_max)^2 - s_min^2);
     * the squared singular values of A are the eigenvalues of A A^T */
    float P00 = A[0][0] * A[0][0] + A[0][1] * A[0][1];
    float S01 = A[0][0] * A[1][0] + A[0][1] * A[1][1];
    float P11 = A[1][0] * A[1][0] + A[1][1] * A[1][1];
    float half_tr = 0.5f * (P00 + P11);
    float disc = sqrtf(fmaxf(0.0f, 0.25f * (P00 - P11) * (P00 - P11) + S01 * S01));
    float e_max = half_tr + disc, e_min = fmaxf(0.0f, half_tr - disc);
    float l2 = fmaxf(0.0f, p->sv_ratio * p->sv_ratio * e_max - e_min);
    float S00 = P00 + l2;
    float S11 = P11 + l2;
    float det = S00 * S11 - S01 * S01;
    if (!(fabsf(det) > 1e-20f)) return -1;
    float w0 = (S11 * rhs[0] - S01 * rhs[1]) / det;
    float w1 = (-S01 * rhs[0] + S00 * rhs[1]) / det;
    u_task[0] = A[0][0] * w0 + A[1][0] * w1;
    u_task[1] = A[0][1] * w0 + A[1][1] * w1;
    return 0;
}
