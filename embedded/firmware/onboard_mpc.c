#include "onboard_mpc.h"

#include <math.h>
#include <string.h>

#include "swing_model_gen.h"

#define NX 6
#define NU 2

static float clampf(float x, float m) { return x > m ? m : (x < -m ? -m : x); }

int bd_mpc_grid(float t0, float T, int max_steps, float *h)
{
    const float span = T - t0;
    if (!(span > 0.0f)) return 0;
    int n = (int)ceilf(span / (float)BD_MPC_DT_S - 1e-3f);
    if (max_steps > BD_MPC_MAX_STEPS) max_steps = BD_MPC_MAX_STEPS;
    if (n > max_steps) n = max_steps;
    if (n < BD_MPC_MIN_STEPS) return 0;
    *h = span / (float)n;
    return n;
}

/* semi-implicit Euler: v+ = v + h vdot, q+ = q + h v+; returns 0 if the model failed */
static int step(const float x[NX], const float u[NU], float h, float xp[NX])
{
    float vdot[3];
    if (!bd_swing_accelerations(x, x + 3, u, vdot)) return 0;
    for (int i = 0; i < 3; i++) {
        xp[3 + i] = x[3 + i] + h * vdot[i];
        xp[i] = x[i] + h * xp[3 + i];
    }
    return 1;
}

/* A = d x+ / d x, B = d x+ / d u of step() at (x, u), row-major; returns 0 if the model failed */
static int linearize(const float x[NX], const float u[NU], float h, float A[36], float B[12])
{
    float f[6], fx[36], fu[12];
    if (!bd_swing_jacobians(x, u, f, fx, fu)) return 0;
    /* the rows 3..5 of fx, fu are d vdot / d x, d vdot / d u */
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < NX; k++) {
            const float av = h * fx[NX * (3 + i) + k];
            A[NX * (3 + i) + k] = (k == 3 + i ? 1.0f : 0.0f) + av;
            A[NX * i + k] = (k == i ? 1.0f : 0.0f) + h * A[NX * (3 + i) + k];
        }
        for (int k = 0; k < NU; k++) {
            B[NU * (3 + i) + k] = h * fu[NU * (3 + i) + k];
            B[NU * i + k] = h * B[NU * (3 + i) + k];
        }
    }
    return 1;
}

/* the running cost's weight on joint i's angle and rate (the params' track_q1, track_arms) */
static float weight_q(const bd_mpc_params_t *p, int i)
{
    return (i == 0 ? p->track_q1 : p->track_arms) * (float)BD_MPC_Q_ANGLE;
}
static float weight_v(const bd_mpc_params_t *p, int i)
{
    return (i == 0 ? p->track_q1 : p->track_arms) * (float)BD_MPC_Q_RATE;
}

static float running_cost(const bd_mpc_params_t *p, const float x[NX], const float u[NU], const float xr[NX],
                          const float ur[NU], float h)
{
    float c = 0.0f;
    for (int i = 0; i < 3; i++) {
        const float dq = x[i] - xr[i], dv = x[3 + i] - xr[3 + i];
        c += weight_q(p, i) * dq * dq + weight_v(p, i) * dv * dv;
    }
    for (int i = 0; i < NU; i++) {
        const float du = u[i] - ur[i];
        c += (float)BD_MPC_R * du * du;
    }
    return h * c;
}

/* terminal cost at x; with g, H (may be NULL) its gradient and Gauss-Newton Hessian (row-major 6x6) */
static float terminal_cost(const bd_mpc_params_t *p, const float x[NX], const float xr[NX], const float bar[2],
                           float g[NX], float H[36])
{
    float ph[2], J[2][3];
    bd_fk(&p->robot, x, ph);
    const float e[2] = {ph[0] - bar[0], ph[1] - bar[1]};
    float c = (float)BD_MPC_W_HAND * (e[0] * e[0] + e[1] * e[1]);
    for (int i = 0; i < 3; i++) {
        const float dq = x[i] - xr[i], dv = x[3 + i] - xr[3 + i];
        c += (float)BD_MPC_W_Q * dq * dq + (float)BD_MPC_W_V * dv * dv;
    }
    if (g) {
        bd_jacobian(&p->robot, x, J);
        memset(H, 0, 36 * sizeof(float));
        for (int i = 0; i < 3; i++) {
            g[i] = 2.0f * (float)BD_MPC_W_HAND * (J[0][i] * e[0] + J[1][i] * e[1]) +
                   2.0f * (float)BD_MPC_W_Q * (x[i] - xr[i]);
            g[3 + i] = 2.0f * (float)BD_MPC_W_V * (x[3 + i] - xr[3 + i]);
            for (int k = 0; k < 3; k++)
                H[NX * i + k] = 2.0f * (float)BD_MPC_W_HAND * (J[0][i] * J[0][k] + J[1][i] * J[1][k]);
            H[NX * i + i] += 2.0f * (float)BD_MPC_W_Q;
            H[NX * (3 + i) + 3 + i] = 2.0f * (float)BD_MPC_W_V;
        }
    }
    return c;
}

enum { ST_IDLE = 0, ST_WARM, ST_LIN, ST_BACK, ST_ROLL, ST_DONE, ST_FAILED };

/* the terminal cost-to-go: V_x, V_xx at the end of the current rollout */
static void back_start(bd_mpc_work_t *w)
{
    terminal_cost(&w->p, w->sol.x[w->n], w->xr[w->n], w->bar, w->Vx, w->Vxx);
    w->j = w->n - 1;
}

/* one knot j of the backward pass along (sol.x, sol.u) with its A, B: kff[j], sol.K[j] and V_x, V_xx one knot
 * earlier; returns 0 if Q_uu is not positive definite */
static int back_knot(bd_mpc_work_t *w, int j)
{
    const float h = w->h;
    const float *A = w->A[j], *B = w->B[j], *x = w->sol.x[j], *u = w->sol.u[j];
    float *Vx = w->Vx, *Vxx = w->Vxx;
    float Qx[NX], Qu[NU], Qxx[36], Quu[4], Qux[12], VA[36], VB[12];
    /* l_x = 2 h Q (x - x*), l_u = 2 h R (u - u*) */
    for (int i = 0; i < 3; i++) {
        Qx[i] = 2.0f * h * weight_q(&w->p, i) * (x[i] - w->xr[j][i]);
        Qx[3 + i] = 2.0f * h * weight_v(&w->p, i) * (x[3 + i] - w->xr[j][3 + i]);
    }
    for (int i = 0; i < NU; i++) Qu[i] = 2.0f * h * (float)BD_MPC_R * (u[i] - w->ur[j][i]);
    for (int i = 0; i < NX; i++) { /* VA = Vxx A, VB = Vxx B */
        for (int k = 0; k < NX; k++) {
            float t = 0.0f;
            for (int m = 0; m < NX; m++) t += Vxx[NX * i + m] * A[NX * m + k];
            VA[NX * i + k] = t;
        }
        for (int k = 0; k < NU; k++) {
            float t = 0.0f;
            for (int m = 0; m < NX; m++) t += Vxx[NX * i + m] * B[NU * m + k];
            VB[NU * i + k] = t;
        }
    }
    for (int i = 0; i < NX; i++) {
        for (int m = 0; m < NX; m++) Qx[i] += A[NX * m + i] * Vx[m];
        for (int k = i; k < NX; k++) {
            float t = 0.0f;
            for (int m = 0; m < NX; m++) t += A[NX * m + i] * VA[NX * m + k];
            Qxx[NX * i + k] = Qxx[NX * k + i] = t;
        }
    }
    for (int i = 0; i < 3; i++) {
        Qxx[NX * i + i] += 2.0f * h * weight_q(&w->p, i);
        Qxx[NX * (3 + i) + 3 + i] += 2.0f * h * weight_v(&w->p, i);
    }
    for (int i = 0; i < NU; i++) {
        for (int m = 0; m < NX; m++) Qu[i] += B[NU * m + i] * Vx[m];
        for (int k = 0; k < NU; k++) {
            float t = 0.0f;
            for (int m = 0; m < NX; m++) t += B[NU * m + i] * VB[NU * m + k];
            Quu[NU * i + k] = t;
        }
        Quu[NU * i + i] += 2.0f * h * (float)BD_MPC_R + (float)BD_MPC_REG;
        for (int k = 0; k < NX; k++) {
            float t = 0.0f;
            for (int m = 0; m < NX; m++) t += B[NU * m + i] * VA[NX * m + k];
            Qux[NX * i + k] = t;
        }
    }
    const float det = Quu[0] * Quu[3] - Quu[1] * Quu[2];
    if (!(Quu[0] > 0.0f && det > 0.0f)) return 0;
    const float id = 1.0f / det;
    const float Qi[4] = {Quu[3] * id, -Quu[1] * id, -Quu[2] * id, Quu[0] * id};
    float *kj = w->kff[j];
    float(*K)[NX] = w->sol.K[j];
    for (int i = 0; i < NU; i++) {
        kj[i] = -(Qi[NU * i] * Qu[0] + Qi[NU * i + 1] * Qu[1]);
        for (int k = 0; k < NX; k++) K[i][k] = -(Qi[NU * i] * Qux[k] + Qi[NU * i + 1] * Qux[NX + k]);
    }
    /* V_x = Q_x + K^T (Q_uu k + Q_u) + Q_ux^T k; V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K */
    float Quuk[NU], QuuK[NU][NX];
    for (int i = 0; i < NU; i++) {
        Quuk[i] = Quu[NU * i] * kj[0] + Quu[NU * i + 1] * kj[1];
        for (int k = 0; k < NX; k++) QuuK[i][k] = Quu[NU * i] * K[0][k] + Quu[NU * i + 1] * K[1][k];
    }
    for (int i = 0; i < NX; i++) {
        float t = Qx[i];
        for (int m = 0; m < NU; m++) t += K[m][i] * (Quuk[m] + Qu[m]) + Qux[NX * m + i] * kj[m];
        Vx[i] = t;
        for (int k = i; k < NX; k++) {
            float v = Qxx[NX * i + k];
            for (int m = 0; m < NU; m++)
                v += K[m][i] * QuuK[m][k] + K[m][i] * Qux[NX * m + k] + Qux[NX * m + i] * K[m][k];
            Vxx[NX * i + k] = Vxx[NX * k + i] = v;
        }
    }
    return 1;
}

void bd_mpc_begin(bd_mpc_work_t *w, const bd_mpc_params_t *p, const float x0[6], float t0, int n, float h)
{
    w->p = *p;
    w->n = n;
    w->h = h;
    w->sol.n = 0;
    w->sol.t0 = t0;
    w->sol.h = h;
    w->iterations = 0;
    w->cost_start = w->cost = NAN;
    if (n < BD_MPC_MIN_STEPS || n > BD_MPC_MAX_STEPS || !(h > 0.0f)) {
        w->stage = ST_FAILED;
        return;
    }
    bd_fk(&p->robot, w->xr[n], w->bar); /* the plan ends with the hand on the bar */
    memcpy(w->sol.x[0], x0, sizeof w->sol.x[0]);
    memcpy(w->xn[0], x0, sizeof w->xn[0]);
    w->stage = ST_WARM;
    w->j = 0;
    w->acc = 0.0f;
}

/* the forward step of knot j: u = clamp(ub + alpha k + K (x - xb)), x+ by the model; returns 0 if it failed */
static int forward_knot(bd_mpc_work_t *w, int j, const float *xb, const float *ub, const float *k,
                        const float (*K)[NX], float alpha, float (*xo)[NX], float (*uo)[NU])
{
    for (int i = 0; i < NU; i++) {
        float u = ub[i];
        if (k) u += alpha * k[i];
        for (int m = 0; m < NX; m++) u += K[i][m] * (xo[j][m] - xb[m]);
        uo[j][i] = clampf(u, w->p.tau_max);
    }
    w->acc += running_cost(&w->p, xo[j], uo[j], w->xr[j], w->ur[j], w->h);
    return step(xo[j], uo[j], w->h, xo[j + 1]);
}

int bd_mpc_run(bd_mpc_work_t *w, int knots)
{
    const int n = w->n;
    for (; knots > 0; knots--) {
        switch (w->stage) {
        case ST_WARM: /* the rollout of the law in force, from x0 */
            if (!forward_knot(w, w->j, w->warm.x[w->j], w->warm.u[w->j], NULL,
                              (const float(*)[NX])w->warm.K[w->j], 0.0f, w->sol.x, w->sol.u)) {
                w->stage = ST_FAILED;
                break;
            }
            if (++w->j == n) {
                w->cost = w->cost_start = w->acc + terminal_cost(&w->p, w->sol.x[n], w->xr[n], w->bar, NULL, NULL);
                w->stage = isfinite(w->cost) ? ST_LIN : ST_FAILED;
                w->j = 0;
            }
            break;
        case ST_LIN:
            if (!linearize(w->sol.x[w->j], w->sol.u[w->j], w->h, w->A[w->j], w->B[w->j])) {
                w->stage = ST_FAILED;
                break;
            }
            if (++w->j == n) {
                back_start(w);
                w->stage = ST_BACK;
            }
            break;
        case ST_BACK:
            if (!back_knot(w, w->j)) {
                w->stage = ST_FAILED;
                break;
            }
            if (--w->j < 0) {
                if (w->iterations >= BD_MPC_ITERATIONS) {
                    w->stage = ST_DONE;
                } else {
                    w->stage = ST_ROLL;
                    w->alpha = 1.0f;
                    w->j = 0;
                    w->acc = 0.0f;
                }
            }
            break;
        case ST_ROLL:
            if (!forward_knot(w, w->j, w->sol.x[w->j], w->sol.u[w->j], w->kff[w->j],
                              (const float(*)[NX])w->sol.K[w->j], w->alpha, w->xn, w->un)) {
                w->stage = ST_FAILED;
                break;
            }
            if (++w->j == n) {
                const float cn = w->acc + terminal_cost(&w->p, w->xn[n], w->xr[n], w->bar, NULL, NULL);
                w->j = 0;
                w->acc = 0.0f;
                if (cn < w->cost) { /* a descent: the new rollout, linearized next */
                    memcpy(w->sol.x, w->xn, sizeof(float) * NX * (size_t)(n + 1));
                    memcpy(w->sol.u, w->un, sizeof(float) * NU * (size_t)n);
                    w->cost = cn;
                    w->iterations++;
                    w->stage = ST_LIN;
                } else if (w->alpha == 1.0f) {
                    w->alpha = (float)BD_MPC_SHORT_STEP;
                } else { /* no descent: the current rollout stands, with the gains of its backward pass */
                    w->stage = ST_DONE;
                }
            }
            break;
        case ST_DONE:
            for (int j = 0; j < n; j++)
                for (int i = 0; i < NU; i++)
                    for (int k = 0; k < NX; k++)
                        if (!isfinite(w->sol.K[j][i][k])) w->stage = ST_FAILED;
            if (w->stage == ST_DONE) {
                w->sol.n = n;
                return 1;
            }
            return -1;
        case ST_FAILED:
            return -1;
        default:
            return -1;
        }
    }
    return w->stage == ST_FAILED ? -1 : 0;
}

int bd_mpc_solve(bd_mpc_work_t *w, const bd_mpc_params_t *p, const float x0[6], float t0, int n, float h)
{
    bd_mpc_begin(w, p, x0, t0, n, h);
    int r;
    while ((r = bd_mpc_run(w, BD_MPC_MAX_STEPS)) == 0) {
    }
    return r > 0;
}

int bd_mpc_law_torque(const bd_mpc_law_t *l, float t, const float x_hat[6], float tau_max, float u[2])
{
    if (l->n <= 0 || !(t >= l->t0)) return 0;
    float s = (t - l->t0) / l->h;
    int j = (int)floorf(s);
    if (j > l->n - 1) j = l->n - 1;
    if (j < 0) j = 0;
    float a = s - (float)j;
    a = a < 0.0f ? 0.0f : (a > 1.0f ? 1.0f : a); /* past the end: about the final knot */
    for (int i = 0; i < NU; i++) {
        float v = l->u[j][i];
        for (int k = 0; k < NX; k++) {
            const float xb = l->x[j][k] + a * (l->x[j + 1][k] - l->x[j][k]);
            v += l->K[j][i][k] * (x_hat[k] - xb);
        }
        u[i] = clampf(v, tau_max); /* NaN passes: the caller's finiteness check faults */
    }
    return 1;
}

void bd_law_ctx_torque(const void *ctx, float t, const float x[6], float u[2])
{
    const bd_law_ctx_t *c = (const bd_law_ctx_t *)ctx;
    if (!c->law || !bd_mpc_law_torque(c->law, t, x, c->tau_max, u)) {
        u[0] = c->u_held[0];
        u[1] = c->u_held[1];
    }
}

static float hand_gap(const bd_robot_t *r, const float x[NX], const float bar[2])
{
    float ph[2];
    bd_fk(r, x, ph);
    return sqrtf((ph[0] - bar[0]) * (ph[0] - bar[0]) + (ph[1] - bar[1]) * (ph[1] - bar[1]));
}

void bd_catch_begin(bd_catch_pred_t *c, const bd_robot_t *r, const float bar[2], const float x0[6], float t0,
                    float h, int steps, int k_from)
{
    memcpy(c->x, x0, sizeof c->x);
    c->t0 = t0;
    c->h = h;
    c->steps = steps;
    c->k_from = k_from;
    c->bar[0] = bar[0];
    c->bar[1] = bar[1];
    c->k = 0;
    c->failed = 0;
    c->d_prev = hand_gap(r, x0, bar);
    c->d_best = k_from == 0 ? c->d_prev : INFINITY;
    c->d_left = c->d_right = NAN;
    c->k_best = k_from;
    c->t_near = NAN;
    c->d_near = INFINITY;
    c->interior = 0;
}

int bd_catch_run(bd_catch_pred_t *c, const bd_robot_t *r, bd_law_fn law, const void *ctx, int slice)
{
    for (; slice > 0 && c->k < c->steps && !c->failed; slice--) {
        float u[2], xp[NX];
        law(ctx, c->t0 + (float)c->k * c->h, c->x, u);
        if (!step(c->x, u, c->h, xp) || !isfinite(xp[0]) || !isfinite(xp[1]) || !isfinite(xp[2])) {
            c->failed = 1;
            break;
        }
        memcpy(c->x, xp, sizeof c->x);
        c->k++;
        const float d = hand_gap(r, c->x, c->bar);
        if (c->k >= c->k_from) {
            if (c->k_best == c->k - 1) c->d_right = d; /* the sample after the minimum so far */
            if (d < c->d_best) {
                c->d_best = d;
                c->k_best = c->k;
                c->d_left = c->d_prev;
            }
        }
        c->d_prev = d;
    }
    if (c->failed) return 1;
    if (c->k < c->steps) return 0;
    const int kb = c->k_best;
    float shift = 0.0f, d = c->d_best;
    c->interior = kb < c->steps; /* at k_from: the hand already moves away (the approach is then) */
    if (kb > c->k_from && c->interior) { /* a parabola through the minimum and its neighbours */
        const float den = c->d_left - 2.0f * c->d_best + c->d_right;
        shift = den > 0.0f ? 0.5f * (c->d_left - c->d_right) / den : 0.0f;
        d = c->d_best - 0.25f * (c->d_left - c->d_right) * shift;
    }
    c->t_near = c->t0 + ((float)kb + shift) * c->h;
    c->d_near = d;
    return 1;
}

void bd_catch_predict(bd_catch_pred_t *c, const bd_robot_t *r, const bd_mpc_law_t *l, float tau_max,
                      const float bar[2], const float x0[6], float t0, const float u_held[2])
{
    const bd_law_ctx_t ctx = {l, tau_max, {u_held[0], u_held[1]}};
    const int steps = (int)(BD_CATCH_HORIZON_S / BD_CATCH_STEP_S + 0.5);
    bd_catch_begin(c, r, bar, x0, t0, (float)BD_CATCH_STEP_S, steps, 0);
    while (!bd_catch_run(c, r, bd_law_ctx_torque, &ctx, steps)) {
    }
}
