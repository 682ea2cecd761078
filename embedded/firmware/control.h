/* Tracking controller: cascaded PID per actuated joint and the IOL task-space term (controller_defaults.h).
 * Closed-form planar dynamics of the three-link chain in the conventions of docs/model.md. */
#ifndef BD_CONTROL_H
#define BD_CONTROL_H

typedef struct {
    float kp_pos, ki_pos, kd_pos;
    float kp_vel, ki_vel, kd_vel;
    float i_max, tau_max, dt;
} bd_pid_params_t;

typedef struct {
    float i_pos, i_vel, ev_prev;
    int started;
} bd_pid_state_t;

void bd_pid_default_params(bd_pid_params_t *p);
void bd_pid_reset(bd_pid_state_t *s);
/* one 1 kHz step for one joint; `extra` (u_ff + alpha u_task) is added before saturation.
 * Returns the saturated torque; *tau_unsat (may be NULL) receives the unsaturated one. */
float bd_pid_step(const bd_pid_params_t *p, bd_pid_state_t *s, float q_d, float q, float v_d, float v,
                  float extra, float *tau_unsat);

typedef struct {
    float L, Lb, ma, mb, Ia, Ib, g;
} bd_robot_t;

void bd_robot_default(bd_robot_t *r);
/* M(q) qdd + C(q, qd) + G(q) = B u, B = [0 0; 1 0; 0 1] */
void bd_dynamics(const bd_robot_t *r, const float q[3], const float v[3], float M[3][3], float C[3], float G[3]);
void bd_fk(const bd_robot_t *r, const float q[3], float p[2]);           /* swing hand position */
void bd_jacobian(const bd_robot_t *r, const float q[3], float J[2][3]); /* dp/dq */
void bd_jdot_qdot(const bd_robot_t *r, const float q[3], const float v[3], float out[2]);

typedef struct {
    float kp, kd, sv_ratio;
} bd_iol_params_t;

void bd_iol_default_params(bd_iol_params_t *p);
/* u_task = pinv_damped(-J M^-1 B) (nu - pddot_d - J M^-1 (C + G) + Jdot qdot), nu = -kp y - kd ydot,
 * y = p_d - FK(q), ydot = pdot_d - J qdot. Returns 0, or -1 if M is singular (u_task set to 0). */
int bd_iol_task(const bd_robot_t *r, const bd_iol_params_t *p, const float q[3], const float v[3],
                const float p_d[2], const float pdot_d[2], const float pddot_d[2], float u_task[2]);

#endif
