#include "firmware.h"

#include <math.h>
#include <string.h>

#include "controller_defaults.h"

/* ---------------------------------------------------------------- transmit */

static size_t tx_free(const bd_fw_t *fw) { return BD_TX_RING - fw->tx_count; }

static int tx_push(bd_fw_t *fw, const uint8_t *b, size_t n)
{
    if (n > tx_free(fw)) return 0;
    for (size_t i = 0; i < n; i++) {
        fw->tx[fw->tx_head] = b[i];
        fw->tx_head = (fw->tx_head + 1) % BD_TX_RING;
    }
    fw->tx_count += n;
    return 1;
}

size_t bd_fw_tx_pop(bd_fw_t *fw, uint8_t *out, size_t max)
{
    size_t n = 0;
    while (n < max && fw->tx_count > 0) {
        out[n++] = fw->tx[fw->tx_tail];
        fw->tx_tail = (fw->tx_tail + 1) % BD_TX_RING;
        fw->tx_count--;
    }
    return n;
}

size_t bd_fw_uart_transmit(bd_fw_t *fw, size_t room, size_t (*write)(const uint8_t *buf, size_t n))
{
    uint8_t buf[64];
    size_t sent = 0;
    while (room > 0) {
        size_t n = bd_fw_tx_pop(fw, buf, room < sizeof buf ? room : sizeof buf);
        if (n == 0) break;
        size_t ok = write(buf, n);
        if (ok > n) ok = n;
        sent += ok;
        if (ok < n) { /* the UART is fuller than it said: the rest of this chunk is lost, and counted */
            size_t lost = n - ok;
            fw->uart_dropped = (uint16_t)(fw->uart_dropped + lost < 0xFFFFu ? fw->uart_dropped + lost : 0xFFFFu);
            break;
        }
        room -= n;
    }
    return sent;
}

/* reserve: bytes that must stay free after a telemetry frame so replies and events always fit */
static int send_msg(bd_fw_t *fw, bd_msg_t *m, int is_reply, size_t reserve)
{
    uint8_t buf[BD_MAX_FRAME_ENCODED + 1];
    m->seq = fw->tx_seq;
    size_t n = bd_encode(m, buf, sizeof buf);
    if (n == 0) return 0;
    if (is_reply) {
        memcpy(fw->last_reply, buf, n);
        fw->last_reply_len = n;
    }
    if (n + reserve > tx_free(fw) || !tx_push(fw, buf, n)) {
        if (fw->tx_dropped < 0xFFFF) fw->tx_dropped++;
        return 0;
    }
    fw->tx_seq++;
    return 1;
}

static void send_ack(bd_fw_t *fw, const bd_msg_t *req)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_ACK;
    m.u.ack.acked_type = req->type;
    m.u.ack.acked_seq = req->seq;
    send_msg(fw, &m, 1, 0);
    fw->last_reply_seq = req->seq;
}

static void send_nack(bd_fw_t *fw, const bd_msg_t *req, uint8_t code, uint32_t detail, int remember)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_NACK;
    m.u.nack.acked_type = req->type;
    m.u.nack.acked_seq = req->seq;
    m.u.nack.code = code;
    m.u.nack.detail = detail;
    send_msg(fw, &m, remember, 0);
    if (remember) fw->last_reply_seq = req->seq;
}

static void reply(bd_fw_t *fw, const bd_msg_t *req, int err, uint32_t detail)
{
    if (err == BD_ERR_OK)
        send_ack(fw, req);
    else
        send_nack(fw, req, (uint8_t)err, detail, 1);
}

static void send_event(bd_fw_t *fw, uint8_t code, float value)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_EVENT;
    m.u.event.code = code;
    m.u.event.mode = fw->mode;
    m.u.event.fault_flags = fw->faults;
    m.u.event.time_ms = fw->tick;
    m.u.event.value = value;
    send_msg(fw, &m, 0, 0);
}

/* ---------------------------------------------------------------- grippers, ramp, faults */

uint8_t bd_fw_gripper_state(const bd_fw_t *fw, int hand)
{
    if (fw->grip_timer[hand] > 0) return fw->grip_cmd[hand] ? BD_GRIP_CLOSING : BD_GRIP_OPENING;
    return fw->grip_cmd[hand] ? BD_GRIP_CLOSED : BD_GRIP_OPEN;
}

static void gripper_command(bd_fw_t *fw, int hand, uint8_t close)
{
    if (fw->grip_cmd[hand] == close) return;
    fw->grip_cmd[hand] = close;
    fw->grip_timer[hand] = BD_GRIPPER_MOVE_MS;
}

static void start_ramp(bd_fw_t *fw)
{
    fw->ramp_active = 1;
    fw->ramp_left = BD_RAMP_MS;
    fw->ramp_from[0] = isfinite(fw->tau[0]) ? fw->tau[0] : 0.0f;
    fw->ramp_from[1] = isfinite(fw->tau[1]) ? fw->tau[1] : 0.0f;
}

static void enter_fault(bd_fw_t *fw)
{
    fw->fault_pending = 0;
    fw->stop_after_swing = 0;
    if (fw->mode == BD_MODE_FAULT) return;
    fw->mode = BD_MODE_FAULT;
    start_ramp(fw); /* grippers are left exactly as they are */
}

static void enter_idle(bd_fw_t *fw)
{
    fw->stop_after_swing = 0;
    if (fw->mode != BD_MODE_IDLE && fw->mode != BD_MODE_FAULT) start_ramp(fw);
    if (fw->mode != BD_MODE_FAULT) fw->mode = BD_MODE_IDLE;
    send_event(fw, BD_EVT_STOPPED, 0.0f);
}

static int bit_index(uint16_t bit)
{
    int i = 0;
    while (bit > 1u) {
        bit >>= 1;
        i++;
    }
    return i;
}

static void raise_fault(bd_fw_t *fw, uint16_t bit, float value)
{
    if (fw->faults & bit) return;
    fw->faults |= bit;
    send_event(fw, (uint8_t)bit_index(bit), value);
    if (fw->mode == BD_MODE_SWING && (bit & BD_FAULT_DEFERRABLE)) {
        fw->fault_pending = 1; /* the swing completes its catch, then the fault takes over */
        return;
    }
    enter_fault(fw);
}

/* faults whose condition is present right now (CLEAR_FAULT refuses while any is) */
static uint16_t active_conditions(const bd_fw_t *fw)
{
    uint16_t f = 0;
    if ((fw->sensor_status & BD_SENSOR_IMU_FAIL) || fw->sensor_bad) f |= BD_FAULT_SENSOR;
    if (fw->sensor_status & (BD_SENSOR_MOTOR_TIMEOUT_L | BD_SENSOR_MOTOR_TIMEOUT_R)) f |= BD_FAULT_MOTOR_FEEDBACK;
    if (fw->sensor_status & BD_SENSOR_OVERTEMP) f |= BD_FAULT_OVER_TEMP;
    for (int i = 0; i < 3; i++)
        if (!isfinite(fw->q[i]) || !isfinite(fw->v[i]) || fabsf(fw->q[i]) > BD_STATE_Q_LIMIT_RAD ||
            fabsf(fw->v[i]) > BD_STATE_V_LIMIT_RADPS)
            f |= BD_FAULT_STATE_RANGE;
    return f;
}

/* ---------------------------------------------------------------- the onboard MPC's schedule */

#define MPC_PERIOD_K ((uint32_t)(BD_MPC_PERIOD_MS * BD_CTRL_RATE_HZ / 1000))
#define MPC_DEADLINE_K ((uint32_t)(BD_MPC_DEADLINE_MS * BD_CTRL_RATE_HZ / 1000))

static void mpc_reset(bd_fw_t *fw)
{
    memset(&fw->mpc, 0, sizeof fw->mpc);
    fw->mpc_law.n = 0;
}

/* the catch's state at START_SWING: attempt 1, its catch time the plan's end T, the bar where the plan ends */
static void catch_reset(bd_fw_t *fw)
{
    memset(&fw->catch_, 0, sizeof fw->catch_);
    fw->catch_.phase = BD_CATCH_WAITING;
    fw->catch_.attempt = 1;
    fw->catch_.T = fw->swing_T;
    fw->catch_.t_close = -1.0f;
    fw->catch_.gap = NAN;
    if (bd_traj_is_tvlqr(&fw->traj)) {
        float x[6], u[2], K[2][6];
        bd_traj_sample_tvlqr_at(&fw->traj, fw->swing_T, x, u, K);
        bd_fk(&fw->robot, x, fw->catch_.bar); /* the plan ends with the hand on the bar */
    }
}

/* the law that holds a retry's arms at catch_.q_hold (the HOLD mode's cascaded PID, its integrators off: u =
 * kp_vel (kp_pos (q_hold - q) - v)) as u + K (x - xb): xb the state x with the held arms at rest */
static void hold_law(const bd_fw_t *fw, const float x[6], float xb[6], float u[2], float K[2][6])
{
    memcpy(xb, x, 6 * sizeof(float));
    memset(K, 0, 12 * sizeof(float));
    for (int i = 0; i < 2; i++) {
        xb[1 + i] = fw->catch_.q_hold[i];
        xb[4 + i] = 0.0f;
        u[i] = 0.0f;
        K[i][1 + i] = -fw->pid.kp_vel * fw->pid.kp_pos;
        K[i][4 + i] = -fw->pid.kp_vel;
    }
}

/* the re-plan's grid steps at most: a retry's horizon is long, its grid coarser (BD_MPC_RETRY_MAX_STEPS) */
static int mpc_max_steps(const bd_fw_t *fw)
{
    return fw->catch_.attempt > 1 ? BD_MPC_RETRY_MAX_STEPS : BD_MPC_MAX_STEPS;
}

/* In the 1 kHz step of a swing: at a request's deadline take its law if the background solved it (else the
 * uploaded TVLQR runs: late or failed), then every MPC_PERIOD_K steps request the next re-plan from x_hat. */
static void mpc_schedule(bd_fw_t *fw, float t, const float x_hat[6])
{
    if (fw->mpc.pending && fw->swing_k >= fw->mpc.due_k) {
        fw->mpc.pending = 0;
        if (fw->mpc.done_id == fw->mpc.request_id && fw->mpc.done_ok) {
            fw->mpc_law = fw->mpc_work.sol;
            if (fw->mpc.solves < 0xFFFF) fw->mpc.solves++;
        } else {
            const int late = fw->mpc.done_id != fw->mpc.request_id;
            fw->mpc_law.n = 0; /* the uploaded TVLQR (in a retry: zero torque) until a re-plan succeeds */
            if (late && fw->mpc.late < 0xFFFF) fw->mpc.late++;
            if (!late && fw->mpc.failed < 0xFFFF) fw->mpc.failed++;
            send_event(fw, late ? BD_EVT_MPC_LATE : BD_EVT_MPC_FAILED, t);
        }
    }
    if (!fw->mpc.pending && (fw->swing_k % MPC_PERIOD_K == 0 || fw->catch_.replan_now)) {
        float h;
        fw->catch_.replan_now = 0;
        if (bd_mpc_grid(t, fw->catch_.T, mpc_max_steps(fw), &h) == 0) return; /* too little swing left */
        memcpy(fw->mpc.x0, x_hat, sizeof fw->mpc.x0);
        fw->mpc.t0 = t;
        fw->mpc.request_id++;
        fw->mpc.due_k = fw->swing_k + MPC_DEADLINE_K;
        fw->mpc.pending = 1;
        fw->mpc.tick_seen = fw->tick;
    }
}

static void hold_law(const bd_fw_t *fw, const float x[6], float xb[6], float u[2], float K[2][6]);

/* the hold law of a retry as a bd_law_fn (ctx: the firmware) */
static void hold_law_torque(const void *ctx, float t, const float x[6], float u[2])
{
    (void)t;
    const bd_fw_t *fw = (const bd_fw_t *)ctx;
    float xb[6], K[2][6];
    hold_law(fw, x, xb, u, K);
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 6; j++) u[i] += K[i][j] * (x[j] - xb[j]);
        u[i] = u[i] > fw->pid.tau_max ? fw->pid.tau_max : (u[i] < -fw->pid.tau_max ? -fw->pid.tau_max : u[i]);
    }
}

/* the catch's prediction request, if any: one slice (BD_CATCH_SLICE_STEPS steps) under the law in force (the
 * approach), or under the arms-held law (a retry's return) */
static void catch_background(bd_fw_t *fw)
{
    if (!fw->catch_.pred_pending) return;
    const bd_law_ctx_t ctx = {fw->mpc_law.n > 0 ? &fw->mpc_law : NULL, fw->pid.tau_max,
                              {fw->catch_.pred_u[0], fw->catch_.pred_u[1]}};
    const int ret = fw->catch_.pred_return;
    if (!fw->catch_.pred_started) {
        const float h = ret ? (float)BD_CATCH_RETRY_STEP_S : (float)BD_CATCH_STEP_S;
        const float span = ret ? (float)BD_CATCH_RETRY_TO * fw->swing_T : (float)BD_CATCH_HORIZON_S;
        const int k_from = ret ? (int)((float)BD_CATCH_RETRY_FROM * fw->swing_T / h) : 0;
        bd_catch_begin(&fw->catch_pred, &fw->robot, fw->catch_.bar, fw->catch_.pred_x0, fw->catch_.pred_t0, h,
                       (int)(span / h + 0.5f), k_from);
        fw->catch_.pred_started = 1;
    }
    if (!bd_catch_run(&fw->catch_pred, &fw->robot, ret ? hold_law_torque : bd_law_ctx_torque,
                      ret ? (const void *)fw : (const void *)&ctx, BD_CATCH_SLICE_STEPS))
        return;
    fw->catch_.pred_pending = fw->catch_.pred_started = 0;
    if (ret) { /* the retry's catch time: the return (or, if the model failed, the window's end) */
        if (!fw->catch_pred.failed) fw->catch_.T = fw->catch_pred.t_near;
        fw->catch_.retry_found = 1; /* published last */
        return;
    }
    if (fw->catch_pred.failed) return;
    fw->catch_.t_near = fw->catch_pred.t_near;
    fw->catch_.d_near = fw->catch_pred.d_near;
    fw->catch_.near_interior = (uint8_t)fw->catch_pred.interior;
    fw->catch_.near_attempt = fw->catch_.pred_attempt; /* published last */
}

int bd_fw_background(bd_fw_t *fw)
{
    catch_background(fw);
    const uint32_t id = fw->mpc.request_id;
    if (!fw->mpc.pending || fw->mpc.done_id == id) return 0;
    if ((uint32_t)(fw->tick - fw->mpc.tick_seen) < fw->mpc.test_stall_ticks) return 0; /* injected overrun */
    bd_mpc_work_t *w = &fw->mpc_work;
    int r = 0;
    if (fw->mpc.started_id != id) { /* this call's slice: the new grid's reference and warm start */
        fw->mpc.started_id = id;
        const float t0 = fw->mpc.t0;
        const int retry = fw->catch_.attempt > 1;
        float h;
        const int n = bd_mpc_grid(t0, fw->catch_.T, mpc_max_steps(fw), &h);
        for (int j = 0; j <= n && n > 0; j++) { /* the plan's reference and the law in force, on the grid */
            const float tj = t0 + (float)j * h;
            float K[2][6], u[2];
            bd_traj_sample_tvlqr_at(&fw->traj, tj, w->xr[j], u, K); /* past T: the plan's final knot */
            if (j == n) break;
            if (retry) { /* the arms held at their pose at the miss (the terminal x* stays the plan's end) */
                w->xr[j][1] = fw->catch_.q_hold[0];
                w->xr[j][2] = fw->catch_.q_hold[1];
                w->xr[j][4] = w->xr[j][5] = 0.0f;
            }
            w->ur[j][0] = retry ? 0.0f : u[0];
            w->ur[j][1] = retry ? 0.0f : u[1];
            const bd_mpc_law_t *l = &fw->mpc_law;
            if (l->n > 0 && tj >= l->t0 && tj <= l->t0 + (float)l->n * l->h) { /* the previous re-plan */
                int i = (int)floorf((tj - l->t0) / l->h);
                if (i > l->n - 1) i = l->n - 1;
                const float a = fminf(1.0f, fmaxf(0.0f, (tj - l->t0) / l->h - (float)i));
                for (int k = 0; k < 6; k++) w->warm.x[j][k] = l->x[i][k] + a * (l->x[i + 1][k] - l->x[i][k]);
                memcpy(w->warm.u[j], l->u[i], sizeof w->warm.u[j]);
                memcpy(w->warm.K[j], l->K[i], sizeof w->warm.K[j]);
            } else if (retry) { /* a retry's first re-plan: from the swing back with the arms held */
                hold_law(fw, w->xr[j], w->warm.x[j], w->warm.u[j], w->warm.K[j]);
            } else { /* the uploaded TVLQR */
                memcpy(w->warm.x[j], w->xr[j], sizeof w->warm.x[j]);
                memcpy(w->warm.u[j], u, sizeof w->warm.u[j]);
                memcpy(w->warm.K[j], K, sizeof w->warm.K[j]);
            }
        }
        w->warm.n = n;
        w->warm.t0 = t0;
        w->warm.h = h;
        /* in a retry there is no plan to track: the holding arm swings back freely, the arms stay near their
         * pose at the miss, and the terminal cost is the catch's */
        const bd_mpc_params_t p = {fw->robot, fw->pid.tau_max, retry ? 0.0f : 1.0f, 1.0f};
        bd_mpc_begin(w, &p, fw->mpc.x0, t0, n, h);
        if (n == 0) r = -1;
    } else {
        r = bd_mpc_run(w, BD_MPC_SLICE_KNOTS);
    }
    if (r == 0) return 0;
    fw->mpc.done_ok = (uint8_t)(r > 0);
    fw->mpc.done_id = id; /* published last: the step takes the law only once this says it is done */
    return 1;
}

/* ---------------------------------------------------------------- estimation */

static void ekf_restart(bd_fw_t *fw)
{
    bd_ekf_params_t p;
    bd_ekf_default_params(&p);
    bd_ekf_init(&fw->ekf, &p, fw->dt);
}

/* the robot hangs from both bars (the EKF's held model q+ = q, v+ = 0): both grippers settled closed,
 * outside a swing. Taken at the end of a step for the tick that follows it (fw->held, with the gyro's check
 * BD_HELD_GYRO_MAX_RADPS): the EKF's prediction at a tick covers the interval before it, so the release tick
 * still predicts the held interval. */
static int held_by_both(const bd_fw_t *fw)
{
    return fw->mode != BD_MODE_SWING && bd_fw_gripper_state(fw, 0) == BD_GRIP_CLOSED &&
           bd_fw_gripper_state(fw, 1) == BD_GRIP_CLOSED;
}

/* ---------------------------------------------------------------- init */

void bd_fw_init(bd_fw_t *fw, uint8_t reset_cause, uint32_t boot_count)
{
    memset(fw, 0, sizeof *fw);
    bd_rx_init(&fw->rx);
    fw->telemetry_period_ms = BD_TELEMETRY_PERIOD_MS_DEFAULT;
    fw->link_timeout_ms = BD_LINK_TIMEOUT_MS_DEFAULT;
    fw->reset_cause = reset_cause;
    fw->boot_count = boot_count;
    fw->dt = 1.0f / (float)BD_CTRL_RATE_HZ;
    fw->mode = BD_MODE_IDLE;
    fw->faults = BD_FAULT_RESET; /* informational until the host's HELLO: "the MCU (re)booted" */
    fw->holding_hand = 0;
    fw->swing_hand = 1;
    fw->grip_cmd[0] = fw->grip_cmd[1] = 1; /* a reset never opens a gripper */
    ekf_restart(fw);
    fw->held = 0; /* held once the gyro has been still for BD_HELD_STILL_MS */
    bd_pid_default_params(&fw->pid);
    bd_pid_reset(&fw->pid_state[0]);
    bd_pid_reset(&fw->pid_state[1]);
    bd_robot_default(&fw->robot); /* robot_params.h until a HELLO brings the session's robot */
    {
        const bd_robot_t *r = &fw->robot;
        const float w[BD_ROBOT_FLOATS] = {r->L, r->Lb, r->ma, r->mb, r->Ia, r->Ib, r->g};
        memcpy(fw->robot_wire, w, sizeof w);
    }
    bd_iol_default_params(&fw->iol);
    fw->alpha = (float)BD_IOL_ALPHA;
    bd_traj_reset(&fw->traj);
    /* a delimiter first: a frame the reset cut short on the wire ends here instead of swallowing BOOT */
    const uint8_t delimiter = 0;
    tx_push(fw, &delimiter, 1);
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_BOOT;
    m.u.boot.version = BD_PROTOCOL_VERSION;
    m.u.boot.reset_cause = reset_cause;
    m.u.boot.boot_count = boot_count;
    send_msg(fw, &m, 0, 0);
}

/* ---------------------------------------------------------------- commands */

/* q2, q3, v2, v3 from the shoulder encoders and motor speeds (they measure them); q1, v1 from the EKF */
static void joints_from_last_sensors(bd_fw_t *fw)
{
    bd_motors_to_joints(fw->holding_hand, fw->phi, fw->phidot, &fw->q[1], &fw->q[2], &fw->v[1], &fw->v[2]);
    float x[6];
    bd_ekf_state(&fw->ekf, x);
    fw->q[0] = x[0];
    fw->v[0] = x[3];
}

int bd_robot_check(const float robot[BD_ROBOT_FLOATS])
{
    static const float lo[BD_ROBOT_FLOATS] = {BD_ROBOT_LENGTH_MIN_M, BD_ROBOT_LENGTH_MIN_M, BD_ROBOT_MASS_MIN_KG,
                                              BD_ROBOT_MASS_MIN_KG, BD_ROBOT_INERTIA_MIN_KGM2, BD_ROBOT_INERTIA_MIN_KGM2,
                                              BD_ROBOT_GRAVITY_MIN_MPS2};
    static const float hi[BD_ROBOT_FLOATS] = {BD_ROBOT_LENGTH_MAX_M, BD_ROBOT_LENGTH_MAX_M, BD_ROBOT_MASS_MAX_KG,
                                              BD_ROBOT_MASS_MAX_KG, BD_ROBOT_INERTIA_MAX_KGM2, BD_ROBOT_INERTIA_MAX_KGM2,
                                              BD_ROBOT_GRAVITY_MAX_MPS2};
    for (int i = 0; i < BD_ROBOT_FLOATS; i++)
        if (!(robot[i] >= lo[i] && robot[i] <= hi[i])) return i;
    return -1;
}

static void robot_from_wire(const float w[BD_ROBOT_FLOATS], bd_robot_t *r)
{
    r->L = w[0];
    r->Lb = w[1];
    r->ma = w[2];
    r->mb = w[3];
    r->Ia = w[4];
    r->Ib = w[5];
    r->g = w[6];
}

/* index of the first robot value in which a and b differ (bit for bit), or -1 */
static int robot_diff(const float a[BD_ROBOT_FLOATS], const float b[BD_ROBOT_FLOATS])
{
    for (int i = 0; i < BD_ROBOT_FLOATS; i++)
        if (memcmp(&a[i], &b[i], sizeof a[i]) != 0) return i;
    return -1;
}

static void handle_hello(bd_fw_t *fw, const bd_msg_t *m)
{
    if (m->u.hello.version != BD_PROTOCOL_VERSION) {
        send_nack(fw, m, BD_ERR_BAD_VERSION, BD_PROTOCOL_VERSION, 0);
        return;
    }
    int bad = bd_robot_check(m->u.hello.robot);
    if (bad >= 0) {
        send_nack(fw, m, BD_ERR_RANGE, (uint32_t)bad, 0);
        return;
    }
    memcpy(fw->robot_wire, m->u.hello.robot, sizeof fw->robot_wire);
    /* the IOL model is the session's robot from now on, except that a swing under way (a host reconnecting
     * mid-swing) finishes with the model it started with, its plan's */
    if (fw->mode != BD_MODE_SWING) robot_from_wire(fw->robot_wire, &fw->robot);
    fw->session = 1;
    fw->last_seq = m->seq;
    fw->last_rx_tick = fw->tick;
    fw->faults &= (uint16_t)~BD_FAULT_RESET;
    bd_msg_t r;
    memset(&r, 0, sizeof r);
    r.type = BD_MSG_HELLO_REPLY;
    r.u.hello_reply.version = BD_PROTOCOL_VERSION;
    r.u.hello_reply.fw_major = BD_FW_MAJOR;
    r.u.hello_reply.fw_minor = BD_FW_MINOR;
    r.u.hello_reply.reset_cause = fw->reset_cause;
    r.u.hello_reply.max_points = BD_TRAJ_MAX_POINTS;
    r.u.hello_reply.max_chunk_points = BD_MAX_CHUNK_POINTS;
    r.u.hello_reply.control_rate_hz = BD_CTRL_RATE_HZ;
    r.u.hello_reply.uptime_ms = fw->tick;
    send_msg(fw, &r, 1, 0);
    fw->last_reply_seq = m->seq;
}

static int gripper_settled_closed(const bd_fw_t *fw, int hand)
{
    return bd_fw_gripper_state(fw, hand) == BD_GRIP_CLOSED;
}

/* Host commands after the session and sequence checks (handle_frame): one handler per message type, indexed
 * by type in COMMANDS. A handler acts or refuses; it returns BD_ERR_OK or the NACK code, with *detail the
 * NACK's detail, and dispatch() answers ACK/NACK (HEARTBEAT has no reply: telemetry shows the MCU is alive).
 * Each handler sees the mode as it was when the command arrived. */
typedef int (*bd_command_fn)(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail);

static int on_heartbeat(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    (void)fw;
    (void)m;
    (void)detail;
    return BD_ERR_OK;
}

static int on_config(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    if (m->u.config.telemetry_period_ms > BD_CONFIG_TELEMETRY_PERIOD_MAX_MS) {
        *detail = 0;
        return BD_ERR_RANGE;
    }
    if (m->u.config.link_timeout_ms < BD_CONFIG_LINK_TIMEOUT_MIN_MS ||
        m->u.config.link_timeout_ms > BD_CONFIG_LINK_TIMEOUT_MAX_MS) {
        *detail = 1;
        return BD_ERR_RANGE;
    }
    fw->telemetry_period_ms = m->u.config.telemetry_period_ms;
    fw->link_timeout_ms = m->u.config.link_timeout_ms;
    return BD_ERR_OK;
}

/* an upload (TRAJ_BEGIN, _CHUNK, _KNOTS, _END) is refused while the arms move on the stored trajectory */
static int upload_refused(const bd_fw_t *fw, uint32_t *detail)
{
    if (fw->mode == BD_MODE_SWING || fw->mode == BD_MODE_HOMING) {
        *detail = fw->mode;
        return BD_ERR_BAD_MODE;
    }
    return BD_ERR_OK;
}

static int on_traj_begin(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    uint8_t mode = fw->mode;
    int err = upload_refused(fw, detail);
    if (err != BD_ERR_OK) return err;
    int diff = robot_diff(m->u.traj_begin.robot, fw->robot_wire);
    if (diff >= 0) { /* a plan for another robot: refused, the stored trajectory stays as it was */
        *detail = (uint32_t)diff;
        return BD_ERR_ROBOT_MISMATCH;
    }
    err = bd_traj_begin(&fw->traj, m->u.traj_begin.n_points, m->u.traj_begin.flags, detail);
    if (err == BD_ERR_OK) memcpy(fw->traj_robot, m->u.traj_begin.robot, sizeof fw->traj_robot);
    if (err == BD_ERR_OK && mode == BD_MODE_READY) fw->mode = BD_MODE_HOLD; /* keeps its hold target */
    return err;
}

static int on_traj_chunk(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    int err = upload_refused(fw, detail);
    if (err != BD_ERR_OK) return err;
    return bd_traj_chunk(&fw->traj, m->u.traj_chunk.first_index, m->u.traj_chunk.count, m->u.traj_chunk.points,
                         detail);
}

static int on_traj_knots(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    int err = upload_refused(fw, detail);
    if (err != BD_ERR_OK) return err;
    return bd_traj_knots(&fw->traj, m->u.traj_knots.first_index, m->u.traj_knots.count, m->u.traj_knots.knots,
                         detail);
}

static int on_traj_end(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    int err = upload_refused(fw, detail);
    if (err != BD_ERR_OK) return err;
    return bd_traj_end(&fw->traj, m->u.traj_end.n_points, m->u.traj_end.crc, detail);
}

/* the laptop's MPC: new x*, u* ahead of the swing on the uploaded knots and gains */
static int on_traj_patch(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    uint8_t mode = fw->mode;
    if (!fw->traj.valid || !bd_traj_is_tvlqr(&fw->traj)) return BD_ERR_NO_TRAJECTORY;
    if (mode != BD_MODE_READY && mode != BD_MODE_SWING) {
        *detail = mode;
        return BD_ERR_BAD_MODE;
    }
    /* in a swing the knot of the running interval and those before it are passed */
    uint16_t min_knot = mode == BD_MODE_SWING ? (uint16_t)(fw->traj.cursor + 1) : 0;
    return bd_traj_patch(&fw->traj, min_knot, m->u.traj_patch.first_knot, m->u.traj_patch.stride,
                         m->u.traj_patch.count, m->u.traj_patch.points, detail);
}

static int on_move_to_initial(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    uint8_t mode = fw->mode;
    float T = m->u.move_to_initial.duration_s;
    uint8_t sh = m->u.move_to_initial.swing_hand;
    int diff = robot_diff(fw->traj_robot, fw->robot_wire);
    /* not in HOMING: a second homing would restart from a moving arm, possibly with the hands swapped */
    if (!(mode == BD_MODE_IDLE || mode == BD_MODE_READY || mode == BD_MODE_HOLD)) {
        *detail = mode;
        return BD_ERR_BAD_MODE;
    }
    if (!fw->traj.valid) return BD_ERR_NO_TRAJECTORY;
    if (fw->traj.patched) { /* patched references serve the swing they were sent for: upload again */
        *detail = 1;
        return BD_ERR_NO_TRAJECTORY;
    }
    if (diff >= 0) { /* a HELLO for another robot came after the upload */
        *detail = (uint32_t)diff;
        return BD_ERR_ROBOT_MISMATCH;
    }
    if (!(T >= BD_HOMING_DURATION_MIN_S && T <= BD_HOMING_DURATION_MAX_S)) {
        *detail = 0;
        return BD_ERR_RANGE;
    }
    if (sh > 1) {
        *detail = 1;
        return BD_ERR_RANGE;
    }
    if (!gripper_settled_closed(fw, 1 - sh)) {
        *detail = 1u - sh;
        return BD_ERR_UNSAFE;
    }
    fw->swing_hand = sh;
    fw->holding_hand = (uint8_t)(1 - sh);
    joints_from_last_sensors(fw);
    fw->homing_start[0] = fw->q[1];
    fw->homing_start[1] = fw->q[2];
    const float *first = bd_traj_is_tvlqr(&fw->traj) ? &fw->traj.tv.ref[0].v[BD_K_X] : &fw->traj.pts[0].v[BD_P_Q];
    fw->homing_goal[0] = first[1];
    fw->homing_goal[1] = first[2];
    fw->homing_T = T;
    fw->homing_k = 0;
    fw->ramp_active = 0;
    fw->tracking_bad_ms = 0;
    bd_pid_reset(&fw->pid_state[0]);
    bd_pid_reset(&fw->pid_state[1]);
    fw->mode = BD_MODE_HOMING;
    return BD_ERR_OK;
}

static int on_start_swing(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    uint8_t mode = fw->mode;
    float al = m->u.start_swing.alpha, cl = m->u.start_swing.catch_lead_s;
    int diff = robot_diff(fw->traj_robot, fw->robot_wire);
    if (mode != BD_MODE_READY) {
        *detail = mode;
        return BD_ERR_BAD_MODE;
    }
    if (!fw->traj.valid) return BD_ERR_NO_TRAJECTORY;
    if (diff >= 0) {
        *detail = (uint32_t)diff;
        return BD_ERR_ROBOT_MISMATCH;
    }
    if (!(al >= 0.0f && al <= BD_ALPHA_MAX)) {
        *detail = 0;
        return BD_ERR_RANGE;
    }
    if (!(cl >= 0.0f && cl <= BD_CATCH_LEAD_MAX_S)) {
        *detail = 1;
        return BD_ERR_RANGE;
    }
    if (!gripper_settled_closed(fw, fw->holding_hand)) {
        *detail = fw->holding_hand;
        return BD_ERR_UNSAFE;
    }
    robot_from_wire(fw->robot_wire, &fw->robot); /* = the plan's robot (checked above) */
    fw->alpha = al;
    fw->catch_lead = cl;
    fw->swing_T = bd_traj_duration(&fw->traj);
    fw->swing_k = 0;
    fw->catch_sent = 0;
    fw->iol_failed = 0;
    mpc_reset(fw);
    fw->mpc.enabled = (fw->traj.flags & BD_TRAJ_FLAG_MPC) != 0;
    catch_reset(fw);
    fw->traj.cursor = 0;
    fw->tracking_bad_ms = 0;
    bd_pid_reset(&fw->pid_state[0]);
    bd_pid_reset(&fw->pid_state[1]);
    gripper_command(fw, fw->swing_hand, 0); /* release the swing hand */
    fw->mode = BD_MODE_SWING;
    send_event(fw, BD_EVT_SWING_STARTED, fw->swing_T);
    return BD_ERR_OK;
}

static int on_stop(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    (void)detail;
    if (m->u.stop.immediate > 1) return BD_ERR_RANGE;
    if (fw->mode == BD_MODE_SWING && !m->u.stop.immediate)
        fw->stop_after_swing = 1;
    else
        enter_idle(fw);
    return BD_ERR_OK;
}

static int on_gripper(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    uint8_t mode = fw->mode;
    uint8_t h = m->u.gripper.hand, c = m->u.gripper.close;
    if (h > 1 || c > 1) {
        *detail = h > 1 ? 0u : 1u;
        return BD_ERR_RANGE;
    }
    if (mode == BD_MODE_SWING) { /* the MCU owns the grippers during a swing */
        *detail = h;
        return BD_ERR_UNSAFE;
    }
    if (!c && (mode == BD_MODE_FAULT || mode == BD_MODE_HOMING || !gripper_settled_closed(fw, 1 - h))) {
        *detail = h; /* never let go of the only bar */
        return BD_ERR_UNSAFE;
    }
    gripper_command(fw, h, c);
    return BD_ERR_OK;
}

static int on_clear_fault(bd_fw_t *fw, const bd_msg_t *m, uint32_t *detail)
{
    (void)m;
    uint16_t act = active_conditions(fw);
    if (act) {
        *detail = act;
        return BD_ERR_FAULT_ACTIVE;
    }
    if (fw->mode == BD_MODE_FAULT || fw->faults) {
        /* a sensor, state-range or NaN fault may have left a damaged estimate: start again (the others,
         * e.g. the informational RESET bit a session clears first, leave it) */
        if (fw->faults & (BD_FAULT_SENSOR | BD_FAULT_STATE_RANGE | BD_FAULT_CONTROL_NAN)) ekf_restart(fw);
        fw->faults = 0;
        fw->fault_pending = 0;
        if (fw->mode == BD_MODE_FAULT) fw->mode = BD_MODE_IDLE;
        send_event(fw, BD_EVT_FAULT_CLEARED, 0.0f);
    }
    return BD_ERR_OK;
}

/* HELLO is handled before the session check (handle_frame, handle_hello); types without a handler are
 * unknown (NACK UNKNOWN_TYPE) */
static const struct {
    bd_command_fn fn;
    uint8_t replies; /* 0: no ACK/NACK */
} COMMANDS[BD_MSG_CLEAR_FAULT + 1] = {
    [BD_MSG_HEARTBEAT] = {on_heartbeat, 0},
    [BD_MSG_CONFIG] = {on_config, 1},
    [BD_MSG_TRAJ_BEGIN] = {on_traj_begin, 1},
    [BD_MSG_TRAJ_CHUNK] = {on_traj_chunk, 1},
    [BD_MSG_TRAJ_END] = {on_traj_end, 1},
    [BD_MSG_TRAJ_KNOTS] = {on_traj_knots, 1},
    [BD_MSG_TRAJ_PATCH] = {on_traj_patch, 1},
    [BD_MSG_MOVE_TO_INITIAL] = {on_move_to_initial, 1},
    [BD_MSG_START_SWING] = {on_start_swing, 1},
    [BD_MSG_STOP] = {on_stop, 1},
    [BD_MSG_GRIPPER] = {on_gripper, 1},
    [BD_MSG_CLEAR_FAULT] = {on_clear_fault, 1},
};

static void dispatch(bd_fw_t *fw, const bd_msg_t *m)
{
    uint32_t detail = 0;
    if (m->type >= sizeof COMMANDS / sizeof COMMANDS[0] || !COMMANDS[m->type].fn) {
        reply(fw, m, BD_ERR_UNKNOWN_TYPE, detail);
        return;
    }
    int err = COMMANDS[m->type].fn(fw, m, &detail);
    if (COMMANDS[m->type].replies) reply(fw, m, err, detail);
}

static void handle_frame(bd_fw_t *fw, const uint8_t *frame, size_t len)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    int st = bd_decode(frame, len, &m);
    if (st == BD_DEC_FRAMING || st == BD_DEC_CRC || st == BD_DEC_OVERSIZE) {
        if (fw->rx_errors < 0xFFFF) fw->rx_errors++;
        return; /* nothing trustworthy to answer: the host retries on its timeout */
    }
    if (st == BD_DEC_UNKNOWN_TYPE || (m.type & 0x80u)) {
        if (fw->rx_errors < 0xFFFF) fw->rx_errors++;
        send_nack(fw, &m, BD_ERR_UNKNOWN_TYPE, m.type, 0);
        return;
    }
    if (st == BD_DEC_BAD_LENGTH) {
        if (fw->rx_errors < 0xFFFF) fw->rx_errors++;
        if (m.type == BD_MSG_HELLO && m.u.hello.version != BD_PROTOCOL_VERSION) {
            send_nack(fw, &m, BD_ERR_BAD_VERSION, BD_PROTOCOL_VERSION, 0); /* a host of another version */
            return;
        }
        int want = bd_payload_len(m.type);
        uint32_t var = m.type == BD_MSG_TRAJ_KNOTS   ? 3u + BD_KNOT_SIZE
                       : m.type == BD_MSG_TRAJ_PATCH ? 4u + BD_PATCH_POINT_SIZE
                                                     : 3u + BD_POINT_SIZE;
        send_nack(fw, &m, BD_ERR_BAD_LENGTH, want >= 0 ? (uint32_t)want : var, 0);
        return;
    }
    if (m.type == BD_MSG_HELLO) {
        handle_hello(fw, &m);
        return;
    }
    if (!fw->session) {
        send_nack(fw, &m, BD_ERR_NO_SESSION, 0, 0);
        return;
    }
    fw->last_rx_tick = fw->tick;
    int8_t d = (int8_t)(uint8_t)(m.seq - fw->last_seq);
    if (d == 0) { /* a retry whose reply was lost: answer again, do not act twice */
        if (fw->last_reply_len && fw->last_reply_seq == m.seq) tx_push(fw, fw->last_reply, fw->last_reply_len);
        return;
    }
    if (d < 0) {
        send_nack(fw, &m, BD_ERR_SEQUENCE, fw->last_seq, 0);
        return;
    }
    fw->last_seq = m.seq;
    fw->last_reply_len = 0;
    dispatch(fw, &m);
}

void bd_fw_rx(bd_fw_t *fw, const uint8_t *data, size_t n)
{
    while (n > 0) {
        int flen;
        size_t used = bd_rx_push(&fw->rx, data, n, &flen);
        if (flen > 0)
            handle_frame(fw, fw->rx.buf, (size_t)flen);
        else if (flen < 0 && fw->rx_errors < 0xFFFF)
            fw->rx_errors++;
        data += used;
        n -= used;
    }
}

/* ---------------------------------------------------------------- the 1 kHz step */

static void telemetry(bd_fw_t *fw)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TELEMETRY;
    bd_telemetry_t *t = &m.u.telemetry;
    t->time_ms = fw->tick;
    for (int i = 0; i < 3; i++) {
        t->q[i] = fw->q[i];
        t->v[i] = fw->v[i];
    }
    t->tau[0] = fw->tau[0];
    t->tau[1] = fw->tau[1];
    t->mode = fw->mode;
    t->grippers = (uint8_t)(bd_fw_gripper_state(fw, 0) | (bd_fw_gripper_state(fw, 1) << 2));
    t->holding_hand = fw->holding_hand;
    t->flags = (uint8_t)((fw->session ? BD_TFLAG_SESSION : 0) | (fw->traj.valid ? BD_TFLAG_TRAJ_VALID : 0) |
                         (fw->ramp_active ? BD_TFLAG_RAMP : 0) |
                         ((fw->mode != BD_MODE_IDLE && fw->mode != BD_MODE_FAULT) || fw->ramp_active
                              ? BD_TFLAG_MOTORS
                              : 0) |
                         ((fw->traj.flags & 1u) ? BD_TFLAG_UFF : 0) | (fw->fault_pending ? BD_TFLAG_FAULT_PENDING : 0) |
                         (fw->iol_failed ? BD_TFLAG_IOL_FAILED : 0) |
                         (bd_traj_is_tvlqr(&fw->traj) ? BD_TFLAG_TVLQR : 0));
    t->fault_flags = fw->faults;
    t->traj_index = fw->traj.cursor;
    t->swing_time_s = fw->mode == BD_MODE_SWING || fw->mode == BD_MODE_HOLD ? (float)fw->swing_k * fw->dt : 0.0f;
    t->tx_dropped = fw->tx_dropped;
    t->rx_errors = fw->rx_errors;
    t->uart_dropped = fw->uart_dropped;
    send_msg(fw, &m, 0, 128);
}

static void check_tracking(bd_fw_t *fw, float e2, float e3)
{
    if (fabsf(e2) > BD_TRACKING_LIMIT_RAD || fabsf(e3) > BD_TRACKING_LIMIT_RAD) {
        if (++fw->tracking_bad_ms > BD_TRACKING_TIME_MS) raise_fault(fw, BD_FAULT_TRACKING, fabsf(e2) + fabsf(e3));
    } else {
        fw->tracking_bad_ms = 0;
    }
}

static void track(bd_fw_t *fw, const float qd[2], const float vd[2], const float extra[2], float tau[2])
{
    for (int j = 0; j < 2; j++)
        tau[j] = bd_pid_step(&fw->pid, &fw->pid_state[j], qd[j], fw->q[j + 1], vd[j], fw->v[j + 1], extra[j], NULL);
    check_tracking(fw, qd[0] - fw->q[1], qd[1] - fw->q[2]);
}

/* the tracking controller of a swing: cascaded PID (+ u_ff) (+ alpha u_task) on the plan's points */
static void iol_step(bd_fw_t *fw, float t, float tau[2], float q_end[2])
{
    bd_point_t r;
    bd_traj_sample(&fw->traj, t, &r);
    float extra[2] = {0.0f, 0.0f};
    if (fw->traj.flags & BD_TRAJ_FLAG_UFF) {
        extra[0] = r.v[BD_P_UFF];
        extra[1] = r.v[BD_P_UFF + 1];
    }
    if (fw->alpha > 0.0f) {
        float ut[2];
        if (bd_iol_task(&fw->robot, &fw->iol, fw->q, fw->v, &r.v[BD_P_P], &r.v[BD_P_PD], &r.v[BD_P_PDD], ut) == 0) {
            extra[0] += fw->alpha * ut[0];
            extra[1] += fw->alpha * ut[1];
        } else {
            fw->iol_failed = 1; /* the PID (and u_ff) carry on alone; telemetry flags it */
        }
    }
    fw->last_extra[0] = extra[0];
    fw->last_extra[1] = extra[1];
    track(fw, &r.v[BD_P_Q + 1], &r.v[BD_P_V + 1], extra, tau);
    q_end[0] = r.v[BD_P_Q + 1];
    q_end[1] = r.v[BD_P_Q + 2];
}

/* TVLQR: u = u*(t) + K(t) (x_hat - x*(t)), saturated (brach_drake.control.tvlqr.GainSchedule.torque) */
static void tvlqr_step(bd_fw_t *fw, float t, float tau[2], float q_end[2])
{
    float xr[6], ur[2], K[2][6];
    bd_traj_sample_tvlqr(&fw->traj, t, xr, ur, K);
    const float xh[6] = {fw->q[0], fw->q[1], fw->q[2], fw->v[0], fw->v[1], fw->v[2]};
    if (fw->mpc.enabled) mpc_schedule(fw, t, xh);
    const int retry = fw->mpc.enabled && fw->catch_.attempt > 1;
    if (fw->mpc.enabled && bd_mpc_law_torque(&fw->mpc_law, t, xh, fw->pid.tau_max, tau)) {
        /* the newest onboard re-plan's law */
    } else if (retry) { /* a retry before its first re-plan (or after a late or failed one): the arms held */
        float xb[6], u[2], Kh[2][6];
        hold_law(fw, xh, xb, u, Kh);
        for (int i = 0; i < 2; i++) {
            float v = u[i];
            for (int j = 0; j < 6; j++) v += Kh[i][j] * (xh[j] - xb[j]);
            tau[i] = v > fw->pid.tau_max ? fw->pid.tau_max : (v < -fw->pid.tau_max ? -fw->pid.tau_max : v);
        }
    } else for (int i = 0; i < 2; i++) {
        float u = ur[i];
        for (int j = 0; j < 6; j++) u += K[i][j] * (xh[j] - xr[j]);
        const float lim = fw->pid.tau_max;
        tau[i] = u > lim ? lim : (u < -lim ? -lim : u); /* NaN passes: the caller's finiteness check faults */
    }
    if (!retry) check_tracking(fw, xr[1] - fw->q[1], xr[2] - fw->q[2]); /* a retry has left the plan */
    q_end[0] = xr[1];
    q_end[1] = xr[2];
}

static int within(float x, float lo, float hi) { return x >= lo && x <= hi; } /* false for NaN */


/* index of the first non-physical reading (NaN, infinite or beyond the sensor's physical limit), or -1:
 * 0/1 motor angle, 2/3 motor speed, 4 gyro, 5/6 accelerometer, 7/8 motor temperature */
static int implausible_reading(const bd_sensors_t *s)
{
    for (int k = 0; k < 2; k++) {
        if (!within(s->motor_angle[k], -BD_SENSOR_MOTOR_ANGLE_MAX_RAD, BD_SENSOR_MOTOR_ANGLE_MAX_RAD)) return k;
        if (!within(s->motor_speed[k], -BD_SENSOR_MOTOR_SPEED_MAX_RADPS, BD_SENSOR_MOTOR_SPEED_MAX_RADPS)) return 2 + k;
    }
    if (!within(s->gyro, -BD_SENSOR_GYRO_MAX_RADPS, BD_SENSOR_GYRO_MAX_RADPS)) return 4;
    for (int k = 0; k < 2; k++)
        if (!within(s->accel[k], -BD_SENSOR_ACCEL_MAX_MPS2, BD_SENSOR_ACCEL_MAX_MPS2)) return 5 + k;
    for (int k = 0; k < 2; k++)
        if (!within(s->motor_temp[k], BD_SENSOR_TEMP_MIN_C, BD_SENSOR_TEMP_MAX_C)) return 7 + k;
    return -1;
}

/* one EKF step on this tick's readings, every tick: u = the joint torques applied since the last tick,
 * z = [q2, q3, gyro, f_x, f_z], an implausible reading's entry NaN (the filter skips it and its prediction
 * carries on: a glitch never freezes the estimate while the robot moves) */
static void estimate(bd_fw_t *fw, const bd_sensors_t *s)
{
    const int h = fw->holding_hand;
    const float phi[2] = {within(s->motor_angle[0], -BD_SENSOR_MOTOR_ANGLE_MAX_RAD, BD_SENSOR_MOTOR_ANGLE_MAX_RAD)
                              ? s->motor_angle[0]
                              : NAN,
                          within(s->motor_angle[1], -BD_SENSOR_MOTOR_ANGLE_MAX_RAD, BD_SENSOR_MOTOR_ANGLE_MAX_RAD)
                              ? s->motor_angle[1]
                              : NAN};
    const float zero[2] = {0.0f, 0.0f};
    float q2, q3, v2, v3;
    bd_motors_to_joints(h, phi, zero, &q2, &q3, &v2, &v3);
    const int accel_ok = within(s->accel[0], -BD_SENSOR_ACCEL_MAX_MPS2, BD_SENSOR_ACCEL_MAX_MPS2) &&
                         within(s->accel[1], -BD_SENSOR_ACCEL_MAX_MPS2, BD_SENSOR_ACCEL_MAX_MPS2);
    const float z[BD_EKF_NZ] = {q2, q3,
                                within(s->gyro, -BD_SENSOR_GYRO_MAX_RADPS, BD_SENSOR_GYRO_MAX_RADPS) ? s->gyro : NAN,
                                accel_ok ? s->accel[0] : NAN, accel_ok ? s->accel[1] : NAN};
    bd_ekf_step(&fw->ekf, fw->tau, z, fw->held);
}

/* the swing ends (caught, or its catch failed): HOLD the arms at q_hold; then a deferred fault or STOP acts */
static void end_swing(bd_fw_t *fw, float t, const float q_hold[2], const float tau[2])
{
    fw->hold_target[0] = q_hold[0];
    fw->hold_target[1] = q_hold[1];
    fw->mode = BD_MODE_HOLD;
    send_event(fw, BD_EVT_SWING_DONE, t);
    fw->tau[0] = tau[0];
    fw->tau[1] = tau[1];
    if (fw->fault_pending)
        enter_fault(fw);
    else if (fw->stop_after_swing)
        enter_idle(fw);
}

/* a miss at swing time t (the gap, m: predicted, or estimated when the jaws closed on nothing): the next attempt
 * (catch time BD_CATCH_RETRY_DELAY plan durations later, re-planned at once, from the free swing) or, after
 * BD_CATCH_MAX_ATTEMPTS, FAILED */
static void catch_missed(bd_fw_t *fw, float t, float gap, const float x_hat[6])
{
    send_event(fw, BD_EVT_CATCH_MISSED, gap);
    gripper_command(fw, fw->swing_hand, 0); /* open again: the jaws closed on nothing, or never closed */
    if (fw->catch_.attempt >= BD_CATCH_MAX_ATTEMPTS) {
        fw->catch_.phase = BD_CATCH_FAILED;
        return;
    }
    fw->catch_.attempt++;
    fw->catch_.phase = BD_CATCH_WAITING;
    fw->catch_.q_hold[0] = fw->q[1];
    fw->catch_.q_hold[1] = fw->q[2];
    fw->catch_.t_attempt = t;
    fw->catch_.T = t + (float)BD_CATCH_RETRY_TO * fw->swing_T; /* until the background finds the return */
    fw->mpc.pending = 0; /* the old attempt's re-plan is dropped; the arms are held until the retry's lands */
    fw->mpc_law.n = 0;
    memcpy(fw->catch_.pred_x0, x_hat, sizeof fw->catch_.pred_x0);
    fw->catch_.pred_t0 = t;
    fw->catch_.pred_attempt = fw->catch_.attempt;
    fw->catch_.pred_return = 1;
    fw->catch_.retry_found = 0;
    fw->catch_.pred_started = 0;
    fw->catch_.pred_pending = 1;
}

static float hand_gap_now(const bd_fw_t *fw, const float x_hat[6])
{
    float ph[2];
    bd_fk(&fw->robot, x_hat, ph);
    return hypotf(ph[0] - fw->catch_.bar[0], ph[1] - fw->catch_.bar[1]);
}

/* The catch of an onboard-MPC swing, each step at swing time t (brach_drake.control.catch.CatchTimer on the
 * MCU): in the attempt's second half and within BD_CATCH_HORIZON_S of its catch time the step requests a
 * prediction of the hand's nearest approach from x_hat under the law in force (bd_fw_background makes it);
 * when the latest one's approach is one closing time away, the close is commanded if its gap is within
 * BD_CATCH_CLOSE_MARGIN capture radii, else the attempt is missed without closing. When the closing ends the
 * estimate judges it: the hand within the capture radius, CAUGHT; else missed (reopen, retry). An attempt
 * still open BD_CATCH_OVERDUE_S after its catch time is missed. Returns the phase. */
static int catch_step(bd_fw_t *fw, float t, const float x_hat[6], const float tau[2])
{
    const float closing = (float)BD_GRIPPER_MOVE_MS * fw->dt;
    const float radius = (float)BD_ROBOT_CAPTURE_RADIUS_M;
    if (fw->catch_.phase == BD_CATCH_CLOSING) {
        if (bd_fw_gripper_state(fw, fw->swing_hand) != BD_GRIP_CLOSED) return BD_CATCH_CLOSING;
        fw->catch_.gap = hand_gap_now(fw, x_hat);
        if (fw->catch_.gap <= radius)
            fw->catch_.phase = BD_CATCH_CAUGHT;
        else
            catch_missed(fw, t, fw->catch_.gap, x_hat);
        return fw->catch_.phase;
    }
    if (fw->catch_.phase != BD_CATCH_WAITING) return fw->catch_.phase;
    if (fw->catch_.pred_return) { /* a retry waits for its return's time, then re-plans to it */
        if (!fw->catch_.retry_found) return fw->catch_.phase;
        fw->catch_.pred_return = 0;
        fw->catch_.replan_now = 1;
        send_event(fw, BD_EVT_RETRY_STARTED, fw->catch_.T);
    }
    const float T = fw->catch_.T;
    if (!fw->catch_.pred_pending && t >= 0.5f * (fw->catch_.t_attempt + T) && T - t <= (float)BD_CATCH_HORIZON_S) {
        memcpy(fw->catch_.pred_x0, x_hat, sizeof fw->catch_.pred_x0);
        fw->catch_.pred_t0 = t;
        fw->catch_.pred_u[0] = tau[0];
        fw->catch_.pred_u[1] = tau[1];
        fw->catch_.pred_attempt = fw->catch_.attempt;
        fw->catch_.pred_pending = 1;
    }
    if (fw->catch_.near_attempt == fw->catch_.attempt && fw->catch_.near_interior &&
        t >= fw->catch_.t_near - closing - 1.5f * fw->dt) { /* the jaws move from the next tick on */
        fw->catch_.near_attempt = 0; /* decided on */
        if (fw->catch_.d_near <= (float)BD_CATCH_CLOSE_MARGIN * radius) {
            gripper_command(fw, fw->swing_hand, 1);
            fw->catch_.phase = BD_CATCH_CLOSING;
            fw->catch_.t_close = t;
            send_event(fw, BD_EVT_CATCH_COMMANDED, t);
        } else {
            catch_missed(fw, t, fw->catch_.d_near, x_hat);
        }
    } else if (t >= T + (float)BD_CATCH_OVERDUE_S) {
        catch_missed(fw, t, INFINITY, x_hat);
    }
    return fw->catch_.phase;
}

void bd_fw_step(bd_fw_t *fw, const bd_sensors_t *s, bd_actuators_t *a)
{
    fw->tick = s->tick;
    fw->sensor_status = s->status;
    /* ---- estimation, from plausible readings only (the last good ones are kept otherwise) */
    int bad_reading = implausible_reading(s);
    fw->sensor_bad = bad_reading >= 0;
    if (!fw->sensor_bad) {
        for (int k = 0; k < 2; k++) {
            fw->phi[k] = s->motor_angle[k];
            fw->phidot[k] = s->motor_speed[k];
        }
        fw->gyro = s->gyro;
    }
    estimate(fw, s);
    joints_from_last_sensors(fw);

    /* ---- fault detection */
    if (fw->sensor_bad) raise_fault(fw, BD_FAULT_SENSOR, (float)(1 + bad_reading)); /* value: 1 + reading index */
    if (s->status & BD_SENSOR_IMU_FAIL) raise_fault(fw, BD_FAULT_SENSOR, 0.0f);
    if (s->status & (BD_SENSOR_MOTOR_TIMEOUT_L | BD_SENSOR_MOTOR_TIMEOUT_R))
        raise_fault(fw, BD_FAULT_MOTOR_FEEDBACK, (float)s->status);
    if ((s->status & BD_SENSOR_OVERTEMP) || s->motor_temp[0] > BD_TEMP_LIMIT_C || s->motor_temp[1] > BD_TEMP_LIMIT_C)
        raise_fault(fw, BD_FAULT_OVER_TEMP, fmaxf(s->motor_temp[0], s->motor_temp[1]));
    if (active_conditions(fw) & BD_FAULT_STATE_RANGE) raise_fault(fw, BD_FAULT_STATE_RANGE, 0.0f);
    if (fw->session && (uint32_t)(fw->tick - fw->last_rx_tick) > fw->link_timeout_ms)
        raise_fault(fw, BD_FAULT_LINK_LOST, (float)(fw->tick - fw->last_rx_tick));

    for (int h = 0; h < 2; h++)
        if (fw->grip_timer[h] > 0) fw->grip_timer[h]--;

    /* ---- mode machine and control */
    float tau[2] = {0.0f, 0.0f};
    const float zero[2] = {0.0f, 0.0f};
    switch (fw->mode) {
    case BD_MODE_HOMING: {
        float T = fw->homing_T, t = (float)fw->homing_k * fw->dt;
        float x = t / T > 1.0f ? 1.0f : t / T;
        float sm = x * x * (3.0f - 2.0f * x), dsm = 6.0f * x * (1.0f - x) / T;
        float qd[2], vd[2];
        for (int j = 0; j < 2; j++) {
            float d = fw->homing_goal[j] - fw->homing_start[j];
            qd[j] = fw->homing_start[j] + d * sm;
            vd[j] = d * dsm;
        }
        track(fw, qd, vd, zero, tau);
        fw->homing_k++;
        if ((float)fw->homing_k * fw->dt >= T && fw->mode == BD_MODE_HOMING) {
            fw->hold_target[0] = fw->homing_goal[0];
            fw->hold_target[1] = fw->homing_goal[1];
            fw->mode = BD_MODE_READY;
            send_event(fw, BD_EVT_HOMING_DONE, fw->homing_goal[1] - fw->q[2]);
        }
        break;
    }
    case BD_MODE_READY:
    case BD_MODE_HOLD:
        track(fw, fw->hold_target, zero, zero, tau);
        break;
    case BD_MODE_SWING: {
        float t = (float)fw->swing_k * fw->dt;
        float q_end[2]; /* the reference's q2, q3 now: the hold target when the swing ends */
        if (bd_traj_is_tvlqr(&fw->traj))
            tvlqr_step(fw, t, tau, q_end);
        else
            iol_step(fw, t, tau, q_end);
        if (fw->mode != BD_MODE_SWING) break; /* a critical fault stopped the swing */
        if (fw->mpc.enabled) { /* the time-adaptive catch and the retry, decided here */
            const float x_hat[6] = {fw->q[0], fw->q[1], fw->q[2], fw->v[0], fw->v[1], fw->v[2]};
            const int c = catch_step(fw, t, x_hat, tau);
            if (c != BD_CATCH_WAITING && c != BD_CATCH_CLOSING) {
                /* caught: hold the plan's final arms on attempt 1, the arms as they are after a retry */
                const float q_hold[2] = {fw->catch_.attempt > 1 || c == BD_CATCH_FAILED ? fw->q[1] : q_end[0],
                                         fw->catch_.attempt > 1 || c == BD_CATCH_FAILED ? fw->q[2] : q_end[1]};
                end_swing(fw, t, q_hold, tau);
            } else {
                fw->swing_k++;
            }
            break;
        }
        /* the catch: closing ends catch_lead before T */
        float close_at = fw->swing_T - fw->catch_lead;
        if (!fw->catch_sent && t >= close_at - 0.5f * fw->dt) {
            gripper_command(fw, fw->swing_hand, 1);
            fw->catch_sent = 1;
            send_event(fw, BD_EVT_CATCH_COMMANDED, t);
        }
        if (t >= fw->swing_T - 0.5f * fw->dt)
            end_swing(fw, t, q_end, tau);
        else
            fw->swing_k++;
        break;
    }
    default:
        break;
    }
    if (fw->mode == BD_MODE_IDLE || fw->mode == BD_MODE_FAULT) {
        tau[0] = tau[1] = 0.0f;
        if (fw->ramp_active) {
            float w = (float)fw->ramp_left / (float)BD_RAMP_MS;
            tau[0] = fw->ramp_from[0] * w;
            tau[1] = fw->ramp_from[1] * w;
            if (fw->ramp_left > 0) fw->ramp_left--;
            if (fw->ramp_left == 0) fw->ramp_active = 0;
        }
    }
    if (!isfinite(tau[0]) || !isfinite(tau[1])) {
        tau[0] = tau[1] = 0.0f;
        fw->tau[0] = fw->tau[1] = 0.0f;
        raise_fault(fw, BD_FAULT_CONTROL_NAN, 0.0f);
    }
    fw->tau[0] = tau[0];
    fw->tau[1] = tau[1];

    if (fabsf(fw->gyro) < BD_HELD_GYRO_MAX_RADPS) {
        if (fw->still_ms < 0xFFFF) fw->still_ms++;
    } else {
        fw->still_ms = 0;
    }
    fw->held = (uint8_t)(held_by_both(fw) && fw->still_ms >= BD_HELD_STILL_MS);

    /* ---- outputs */
    bd_joints_to_motor_torque(fw->holding_hand, tau[0], tau[1], a->motor_torque);
    a->gripper_close[0] = fw->grip_cmd[0];
    a->gripper_close[1] = fw->grip_cmd[1];
    a->motor_enable = (uint8_t)((fw->mode != BD_MODE_IDLE && fw->mode != BD_MODE_FAULT) || fw->ramp_active);
    if (fw->telemetry_period_ms && fw->tick % fw->telemetry_period_ms == 0) telemetry(fw);
}
