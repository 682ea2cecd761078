#include "ekf.h"

#include <math.h>
#include <string.h>

#include "swing_model_gen.h"

#define N BD_EKF_N

void bd_ekf_default_params(bd_ekf_params_t *p)
{
    p->accel_process_std = (float)BD_EKF_ACCEL_PROCESS_STD;
    p->gyro_std = (float)BD_EKF_GYRO_STD;
    p->accel_std = (float)BD_EKF_ACCEL_STD;
    p->encoder_std = (float)BD_EKF_ENCODER_STD;
    p->bias_rw_std = (float)BD_EKF_BIAS_RW_STD;
    p->accel_gate = (float)BD_EKF_ACCEL_GATE;
    p->init_q1_std = (float)BD_EKF_INIT_Q1_STD;
    p->init_v_std = (float)BD_EKF_INIT_V_STD;
    p->init_bias_std = (float)BD_EKF_INIT_BIAS_STD;
}

void bd_ekf_init(bd_ekf_t *e, const bd_ekf_params_t *p, float dt)
{
    memset(e, 0, sizeof *e);
    e->p = *p;
    e->dt = dt;
}

void bd_ekf_state(const bd_ekf_t *e, float x[6])
{
    for (int i = 0; i < 6; i++) x[i] = e->x[i];
}

static void start(bd_ekf_t *e, const float z[BD_EKF_NZ])
{
    const bd_ekf_params_t *p = &e->p;
    memset(e->x, 0, sizeof e->x);
    memset(e->P, 0, sizeof e->P);
    /* at rest the specific force is g (sin beta, cos beta) in the IMU frame, beta = q1 + q2 */
    e->x[1] = z[0];
    e->x[2] = z[1];
    e->x[0] = atan2f(z[3], z[4]) - z[0];
    const float var[N] = {p->init_q1_std * p->init_q1_std, p->encoder_std * p->encoder_std,
                          p->encoder_std * p->encoder_std, p->init_v_std * p->init_v_std,
                          p->init_v_std * p->init_v_std, p->init_v_std * p->init_v_std,
                          p->init_bias_std * p->init_bias_std};
    for (int i = 0; i < N; i++) e->P[N * i + i] = var[i];
    e->initialised = 1;
}

/* first column of dF's row i that may be non-zero: the rows of q have entries in the columns of v only
 * (q+ = q + dt v) */
static int first_column(int i) { return i < 3 ? 3 : 0; }

/* P = F P F^T + Q, with F = I + dF (dF's rows 0..5, columns 0..5; row-major 6x6) */
static void propagate(bd_ekf_t *e, const float dF[36], const float Q[N * N])
{
    float FP[N * N];
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            float s = e->P[N * i + j];
            if (i < 6)
                for (int k = first_column(i); k < 6; k++) s += dF[6 * i + k] * e->P[N * k + j];
            FP[N * i + j] = s;
        }
    for (int i = 0; i < N; i++)
        for (int j = i; j < N; j++) {
            float s = FP[N * i + j];
            if (j < 6)
                for (int k = first_column(j); k < 6; k++) s += FP[N * i + k] * dF[6 * j + k];
            s += Q[N * i + j];
            e->P[N * i + j] = s;
            e->P[N * j + i] = s;
        }
}

/* scalar update with the row H (7), innovation r, variance R; with gate > 0 an innovation beyond gate
 * standard deviations is rejected (returns 0) */
static int update(bd_ekf_t *e, const float H[N], float r, float R, float gate)
{
    float PH[N];
    float S = R;
    for (int i = 0; i < N; i++) PH[i] = 0.0f;
    for (int k = 0; k < N; k++) { /* P H, over the non-zero entries of H (the encoders' and gyro's are sparse) */
        if (H[k] == 0.0f) continue;
        for (int i = 0; i < N; i++) PH[i] += e->P[N * i + k] * H[k];
    }
    for (int i = 0; i < N; i++) S += H[i] * PH[i];
    if (!(S > 0.0f)) return 0;
    if (gate > 0.0f && r * r > gate * gate * S) return 0;
    const float inv_s = 1.0f / S; /* one division (14 cycles on the M4F), then products */
    float K[N];
    for (int i = 0; i < N; i++) {
        K[i] = PH[i] * inv_s;
        e->x[i] += K[i] * r;
    }
    for (int i = 0; i < N; i++) /* the upper triangle, mirrored: P stays symmetric */
        for (int j = i; j < N; j++) {
            const float s = e->P[N * i + j] - PH[i] * K[j];
            e->P[N * i + j] = s;
            e->P[N * j + i] = s;
        }
    return 1;
}

int bd_ekf_step(bd_ekf_t *e, const float u[2], const float z[BD_EKF_NZ], int held)
{
    const bd_ekf_params_t *p = &e->p;
    const float dt = e->dt;
    int z_ok[BD_EKF_NZ];
    for (int i = 0; i < BD_EKF_NZ; i++) z_ok[i] = isfinite(z[i]);
    if (!e->initialised) {
        if (!(z_ok[0] && z_ok[1] && z_ok[3] && z_ok[4])) return 0;
        start(e, z);
        return 1;
    }
    const float uu[2] = {isfinite(u[0]) ? u[0] : 0.0f, isfinite(u[1]) ? u[1] : 0.0f};

    /* ---- predict */
    float f[6], fx[36], fu[12], dF[36], Q[N * N];
    memset(Q, 0, sizeof Q);
    const float qa = p->accel_process_std * p->accel_process_std;
    Q[N * 6 + 6] = p->bias_rw_std * p->bias_rw_std * dt;
    if (held) { /* hanging from both bars: q+ = q, v+ = 0 */
        memset(dF, 0, sizeof dF);
        for (int i = 3; i < 6; i++) {
            dF[6 * i + i] = -1.0f;
            e->x[i] = 0.0f;
        }
    } else {
        bd_swing_jacobians(e->x, uu, f, fx, fu);
        for (int i = 0; i < 36; i++) dF[i] = dt * fx[i];
        for (int i = 0; i < 6; i++) e->x[i] += dt * f[i];
        for (int i = 0; i < 3; i++) { /* white acceleration noise of intensity qa on v_i */
            Q[N * i + i] = qa * dt * dt * dt / 3.0f;
            Q[N * i + 3 + i] = Q[N * (3 + i) + i] = qa * dt * dt / 2.0f;
            Q[N * (3 + i) + 3 + i] = qa * dt;
        }
    }
    propagate(e, dF, Q);

    /* ---- the IMU's prediction at the predicted state, linearized there */
    float xp[N], vdot[3] = {0.0f, 0.0f, 0.0f}, dvdot[18], y[3], Hm[27];
    memcpy(xp, e->x, sizeof xp);
    memset(dvdot, 0, sizeof dvdot);
    if (!held) {
        bd_swing_jacobians(xp, uu, f, fx, fu);
        for (int i = 0; i < 3; i++) {
            vdot[i] = f[3 + i];
            for (int k = 0; k < 6; k++) dvdot[6 * i + k] = fx[6 * (3 + i) + k];
        }
    }
    bd_imu_jacobian(xp, xp + 3, vdot, y, Hm);
    float Himu[3][N];
    for (int j = 0; j < 3; j++) {
        for (int k = 0; k < 6; k++) {
            float s = Hm[9 * j + k];
            for (int m = 0; m < 3; m++) s += Hm[9 * j + 6 + m] * dvdot[6 * m + k];
            Himu[j][k] = s;
        }
        Himu[j][6] = j == 0 ? 1.0f : 0.0f; /* the gyro reads v1 + v2 + b_g */
    }
    y[0] += xp[6];

    /* ---- update: encoders, gyro, accelerometer */
    for (int j = 0; j < 2; j++) {
        if (!z_ok[j]) continue;
        float H[N] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
        H[1 + j] = 1.0f;
        update(e, H, z[j] - e->x[1 + j], p->encoder_std * p->encoder_std, 0.0f);
    }
    e->accel_rejected = 0;
    for (int j = 0; j < 3; j++) {
        if (!z_ok[2 + j]) continue;
        float r = z[2 + j] - y[j]; /* h(x) ~ h(xp) + H (x - xp) after the earlier updates */
        for (int k = 0; k < N; k++) r -= Himu[j][k] * (e->x[k] - xp[k]);
        const float R = j == 0 ? p->gyro_std * p->gyro_std : p->accel_std * p->accel_std;
        if (!update(e, Himu[j], r, R, j == 0 ? 0.0f : p->accel_gate) && j > 0) e->accel_rejected++;
    }

    int ok = 1;
    for (int i = 0; i < N; i++) ok = ok && isfinite(e->x[i]) && isfinite(e->P[N * i + i]);
    if (!ok) e->initialised = 0; /* never keep a damaged estimate: start again at the next step */
    return ok;
}
