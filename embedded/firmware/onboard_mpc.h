/* The onboard MPC: a shrinking-horizon re-plan of the swing from the MCU's own estimate, float32, on a coarse
 * grid, with the generated swing model (swing_model_gen.h, the planner's symbolic source). docs/hardware.md,
 * "Onboard MPC", has the design and its measured cost; the Python twin is brach_drake.onboard_mpc.
 *
 * Problem, from x0 at swing time t0 to the catch at T (the uploaded plan's end): the grid t_j = t0 + j h,
 * j = 0..n, n = ceil((T - t0) / BD_MPC_DT_S) capped at BD_MPC_MAX_STEPS, h = (T - t0) / n; the model
 * semi-implicit Euler on eq. 1, v+ = v + h vdot(q, v, u), q+ = q + h v+; the cost
 *   sum_j h [(x_j - x*_j)^T Q (x_j - x*_j) + (u_j - u*_j)^T R (u_j - u*_j)]
 *   + W_hand |p_hand(q_n) - p_bar|^2 + W_q |q_n - q*_n|^2 + W_v |v_n - v*_n|^2
 * with (x*, u*) the uploaded plan's reference on the grid, p_hand the swing hand (control.h, bd_fk) and the bar
 * p_bar = p_hand(q*(T)) (the plan ends with the hand on the bar): the catch's own measure at T, like the
 * laptop MPC's "hand" terminal cost (brach_drake.replan), while the running cost keeps the re-plan near the
 * plan the gains were made for.
 *
 * Solver: iLQR (Gauss-Newton on the terminal hand term), BD_MPC_ITERATIONS iterations at most (a fixed
 * budget), each a backward pass on the linearization along the current rollout and a forward rollout with the
 * box |u| <= tau_max clamped; a step that does not lower the cost is tried once at BD_MPC_SHORT_STEP, and if
 * that does not either, the iterations stop. Warm start: the rollout of the law in force (the previous
 * solve's, or the uploaded TVLQR), u = u_w + K_w (x - x_w), sampled on the new grid by the caller.
 * Everything lives in one bd_mpc_work_t sized at compile time; no allocation, no recursion. The solve is
 * resumable (bd_mpc_begin, bd_mpc_run): the firmware's background loop runs BD_MPC_SLICE_KNOTS knot-steps of it
 * after each 1 ms step, so the step never waits for it and the loop's iteration stays inside its tick.
 * Returns the law u = u_j + K_j (x_hat - x_j) on the grid (bd_mpc_law_t) for the 1 kHz loop. */
#ifndef BD_ONBOARD_MPC_H
#define BD_ONBOARD_MPC_H

/* Defaults (tests/test_onboard_mpc.py parses these "#define BD_MPC_<NAME> <number>" lines and compares them
 * with brach_drake.onboard_mpc.MpcParams). */
#define BD_MPC_DT_S 0.025             /* s: the grid's step at most */
#define BD_MPC_MAX_STEPS 32           /* grid steps at most (32 x 25 ms: 0.8 s of swing) */
#define BD_MPC_MIN_STEPS 2            /* fewer steps left: no re-plan (the last law runs out) */
#define BD_MPC_ITERATIONS 2           /* iLQR iterations per solve (the fixed budget) */
#define BD_MPC_SHORT_STEP 0.25        /* the step tried when the full one does not lower the cost */
#define BD_MPC_Q_ANGLE 20.0           /* running weight on (q - q*)^2, per s */
#define BD_MPC_Q_RATE 0.5             /* running weight on (v - v*)^2, per s */
#define BD_MPC_R 2.0                  /* running weight on (u - u*)^2, per s */
#define BD_MPC_W_HAND 20000.0         /* terminal weight on |p_hand - p_bar|^2, per m^2 */
#define BD_MPC_W_Q 1.0                /* terminal weight on (q - q*)^2 */
#define BD_MPC_W_V 2.0                /* terminal weight on (v - v*)^2 */
#define BD_MPC_REG 1e-4               /* added to R_uu's diagonal in the backward pass */
#define BD_MPC_PERIOD_MS 50           /* a re-plan every 50 ms of swing (20 Hz) */
#define BD_MPC_DEADLINE_MS 40         /* its law is due 40 ms after the estimate it started from */
#define BD_MPC_SLICE_KNOTS 8          /* knot-steps of the solve per background call (one per 1 ms tick) */
#define BD_MPC_RETRY_MAX_STEPS 24     /* a retry's grid steps at most (its 1 s horizon: 41 ms steps), so that its
                                       * solve (10 knot-steps a step, 2 more per short step) meets the deadline */

/* The time-adaptive catch and the swing-back retry (firmware.c; the rules of brach_drake.control.catch and of
 * SwingMpc's retry; tests/test_onboard_mpc.py compares these with CatchParams and MpcOptions). */
#define BD_CATCH_HORIZON_S 0.25       /* s: the nearest approach is predicted this far ahead of x_hat */
#define BD_CATCH_STEP_S 0.002         /* s: ... in semi-implicit Euler steps of the model under the law */
#define BD_CATCH_SLICE_STEPS 25       /* prediction steps per background call */
#define BD_CATCH_CLOSE_MARGIN 1.5     /* close only if the predicted gap is within this many capture radii */
#define BD_CATCH_MAX_ATTEMPTS 3       /* attempts in all (1 + retries) */
#define BD_CATCH_RETRY_FROM 1.2       /* a retry's catch: the hand's return to the bar, swinging back with the */
#define BD_CATCH_RETRY_TO 2.6         /* arms held, between these many plan durations after the miss, */
#define BD_CATCH_RETRY_STEP_S 0.005   /* predicted in steps of this (s) */
#define BD_CATCH_OVERDUE_S 0.25       /* an attempt with no close this long after its catch time is missed */

#define BD_MPC_N BD_MPC_MAX_STEPS

#include "control.h"

typedef struct {
    bd_robot_t robot; /* the hand's kinematics (bd_fk, bd_jacobian: its arm length) */
    float tau_max;    /* the torque box */
    float track_q1;   /* the running cost's weights on (q1, v1) times this, and on the arms' (q2, q3, v2, v3)  */
    float track_arms; /* times this: 1, 1 along the plan; 0, 1 in a retry (the holding arm swings back freely,
                       * the arms stay near their pose at the miss, x*, u* = (q_hold, 0), 0) */
} bd_mpc_params_t;

typedef struct {
    int n;          /* grid steps (0: no law) */
    float t0, h;    /* t_j = t0 + j h */
    float x[BD_MPC_N + 1][6];
    float u[BD_MPC_N][2];
    float K[BD_MPC_N][2][6];
} bd_mpc_law_t;

typedef struct {
    /* inputs on the grid, filled by the caller after bd_mpc_grid */
    float xr[BD_MPC_N + 1][6], ur[BD_MPC_N][2]; /* the plan's reference */
    bd_mpc_law_t warm;                          /* the law in force, sampled on the grid */
    /* the solve's own */
    float A[BD_MPC_N][36], B[BD_MPC_N][12], kff[BD_MPC_N][2];
    float xn[BD_MPC_N + 1][6], un[BD_MPC_N][2];
    bd_mpc_law_t sol; /* the result */
    float bar[2];
    float cost_start, cost;
    int iterations;
    /* the resumable solve's place (bd_mpc_run) */
    bd_mpc_params_t p;
    int stage, j, n;
    float h, acc, alpha;
    float Vx[6], Vxx[36];
} bd_mpc_work_t;

/* the grid from t0 to T of at most max_steps steps: returns n (0 if fewer than BD_MPC_MIN_STEPS steps fit), *h
 * the step */
int bd_mpc_grid(float t0, float T, int max_steps, float *h);
/* The solve in slices (the background loop's budget per tick): bd_mpc_begin from x0 at t0 on the grid (n, h)
 * the caller filled w->xr, ur, warm for; then bd_mpc_run(w, knots) does at most `knots` knot-steps (one knot
 * of a rollout, a linearization or the backward pass each) and returns 0 while unfinished, 1 with w->sol the
 * new law, -1 if it failed (non-finite cost or model, Q_uu not positive definite): keep the old law. */
void bd_mpc_begin(bd_mpc_work_t *w, const bd_mpc_params_t *p, const float x0[6], float t0, int n, float h);
int bd_mpc_run(bd_mpc_work_t *w, int knots);
/* begin and run to the end: returns 1 with w->sol the new law, 0 if it failed */
int bd_mpc_solve(bd_mpc_work_t *w, const bd_mpc_params_t *p, const float x0[6], float t0, int n, float h);
/* the law at time t: u = clamp(u_j + K_j (x_hat - x(t)), tau_max), x(t) linear between grid knots, u_j, K_j
 * of the step that holds t; past the grid's end the last step's u, K about its final knot (the law runs on
 * until the catch, which may come late); returns 0 (u untouched) if t is before t0 or there is no law */
int bd_mpc_law_torque(const bd_mpc_law_t *l, float t, const float x_hat[6], float tau_max, float u[2]);

/* A law for a prediction: u(t, x) into u; ctx its data */
typedef void (*bd_law_fn)(const void *ctx, float t, const float x[6], float u[2]);
/* the law of bd_mpc_law_torque (bd_law_ctx_t: the law, its torque box, and the torque held if it has none) */
typedef struct {
    const bd_mpc_law_t *law;
    float tau_max, u_held[2];
} bd_law_ctx_t;
void bd_law_ctx_torque(const void *ctx, float t, const float x[6], float u[2]);

/* The catch's prediction (brach_drake.control.catch.predict_approach on the MCU): the swing hand's nearest
 * approach to the bar over `steps` semi-implicit Euler steps of h (s) of the generated model under a law, from
 * x0 at swing time t0, the first k_from steps left out of the search (a retry looks for the hand's return, not
 * its start near the bar), the minimum refined by a parabola through three samples. Resumable like the solve:
 * bd_catch_run does at most `slice` steps and returns 1 when the prediction is done (t_near, d_near, interior
 * set), 0 while unfinished. */
typedef struct {
    float x[6], t0, h, bar[2];
    int k, steps, k_from;                  /* steps done, of; the first step searched */
    float d_prev, d_best, d_left, d_right; /* the last distance, the least so far and its neighbours */
    int k_best;
    float t_near, d_near; /* the result: swing time (s) and distance (m) of the nearest approach */
    int interior;         /* 0: the distance still falls at the horizon (the approach lies beyond it) */
    int failed;           /* the model failed (non-finite): no prediction */
} bd_catch_pred_t;

void bd_catch_begin(bd_catch_pred_t *c, const bd_robot_t *r, const float bar[2], const float x0[6], float t0,
                    float h, int steps, int k_from);
int bd_catch_run(bd_catch_pred_t *c, const bd_robot_t *r, bd_law_fn law, const void *ctx, int slice);
/* begin and run to the end: the catch's own prediction (BD_CATCH_HORIZON_S in steps of BD_CATCH_STEP_S) under
 * the law l (n = 0: the torque u_held) */
void bd_catch_predict(bd_catch_pred_t *c, const bd_robot_t *r, const bd_mpc_law_t *l, float tau_max,
                      const float bar[2], const float x0[6], float t0, const float u_held[2]);

#endif
