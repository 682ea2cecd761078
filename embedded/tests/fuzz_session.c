/* Stateful fuzzer of the firmware (host build, under ASan + UBSan): valid sessions driven at random through
 * HOMING / READY / SWING / HOLD / FAULT, with trajectory uploads (for this robot and for another), link drops,
 * commands in every mode, HAL status faults and sensor glitches (NaN, inf, huge finite values, values stuck for
 * many ticks), while a simulated robot hangs from its holding hand. Checked at every tick:
 *   - a holding gripper never opens on a fault: a fault mid-swing finds the holding hand's gripper closed, in
 *     FAULT no gripper command goes from closed to open (except the swing hand that a START_SWING of the very
 *     tick the fault came released), and never are both grippers commanded open;
 *   - the commanded torques are finite and within tau_max;
 *   - every tick returns within a fixed step budget: BD_FUZZ_STEP_BUDGET_US of thread CPU time per tick (a CPU-time
 *     alarm catches a tick that never returns), and at most BD_FUZZ_SLOW_FRACTION of the ticks above
 *     BD_FUZZ_SLOW_TICK_US (a normal tick takes about a microsecond; a loaded shared virtual machine adds rare
 *     spikes of up to a few ms to any tick, 5.6 ms in 1e7 ticks at load 7 on 2 cores, which the budget and the
 *     fraction allow, while a systematic slowdown, such as the old estimator's 0.9 ms per update after a huge
 *     gyro sample, fails the fraction and a hang trips the alarm).
 * Usage: fuzz_session [seed] [ticks]. Prints the mode visits and the step time statistics. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#include "../firmware/controller_defaults.h"
#include "../firmware/firmware.h"

#define BD_FUZZ_STEP_BUDGET_US 25000.0 /* 25 MCU periods: far above any real tick, below any hang */
#define BD_FUZZ_SLOW_TICK_US 100.0
#define BD_FUZZ_SLOW_FRACTION 1e-3

static uint64_t g_s;
static uint32_t rnd(void)
{
    g_s ^= g_s << 13;
    g_s ^= g_s >> 7;
    g_s ^= g_s << 17;
    return (uint32_t)(g_s >> 11);
}
static float frand(float lo, float hi) { return lo + (hi - lo) * (float)(rnd() % 1000001u) * 1e-6f; }

static bd_fw_t g_fw;
static uint8_t g_seq;
static float g_robot[BD_ROBOT_FLOATS], g_other[BD_ROBOT_FLOATS];

static void send(bd_msg_t *m)
{
    uint8_t buf[BD_MAX_FRAME_ENCODED + 2];
    m->seq = ++g_seq;
    size_t n = bd_encode(m, buf, sizeof buf);
    if (n) bd_fw_rx(&g_fw, buf, n);
}

/* ---- the simulated robot: the closed-form chain of control.c, pinned at the holding hand ---- */
typedef struct {
    float q[3], v[3];
} plant_t;

static void solve3(float M[3][3], const float b[3], float x[3])
{
    float a[3][4];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) a[i][j] = M[i][j];
        a[i][3] = b[i];
    }
    for (int c = 0; c < 3; c++)
        for (int r = c + 1; r < 3; r++) {
            float f = a[r][c] / a[c][c];
            for (int k = c; k < 4; k++) a[r][k] -= f * a[c][k];
        }
    for (int r = 2; r >= 0; r--) {
        float s = a[r][3];
        for (int k = r + 1; k < 3; k++) s -= a[r][k] * x[k];
        x[r] = s / a[r][r];
    }
}

static void plant_step(const bd_robot_t *r, plant_t *pl, const float u[2])
{
    for (int sub = 0; sub < 4; sub++) {
        float M[3][3], C[3], G[3], rhs[3], qdd[3];
        bd_dynamics(r, pl->q, pl->v, M, C, G);
        rhs[0] = -C[0] - G[0] - 0.02f * pl->v[0]; /* a little friction at the bar keeps the fuzz bounded */
        rhs[1] = u[0] - C[1] - G[1];
        rhs[2] = u[1] - C[2] - G[2];
        solve3(M, rhs, qdd);
        for (int i = 0; i < 3; i++) {
            pl->v[i] += 0.25e-3f * qdd[i];
            pl->q[i] += 0.25e-3f * pl->v[i];
        }
    }
    for (int i = 0; i < 3; i++) /* the simulated robot itself stays physical: a fault is the firmware's matter */
        if (!isfinite(pl->q[i]) || !isfinite(pl->v[i]) || fabsf(pl->v[i]) > 30.0f || fabsf(pl->q[i]) > 9.0f) {
            const plant_t rest = {{-0.5f, 0.0f, -5.3f}, {0, 0, 0}};
            *pl = rest;
            return;
        }
}

/* ---- sensor glitches ---- */
enum { G_NONE, G_NAN, G_INF, G_HUGE, G_STUCK, G_BEYOND };
static int g_glitch, g_glitch_index, g_glitch_left;
static float g_stuck_value;

static float *reading(bd_sensors_t *s, int i)
{
    float *r[9] = {&s->motor_angle[0], &s->motor_angle[1], &s->motor_speed[0], &s->motor_speed[1], &s->gyro,
                   &s->accel[0],       &s->accel[1],       &s->motor_temp[0],  &s->motor_temp[1]};
    return r[i];
}

static void sensors_of(const plant_t *pl, int holding, uint32_t tick, bd_sensors_t *s)
{
    memset(s, 0, sizeof *s);
    s->tick = tick;
    bd_joints_to_motors(holding, pl->q[1], pl->q[2], pl->v[1], pl->v[2], s->motor_angle, s->motor_speed);
    float beta = pl->q[0] + pl->q[1];
    s->gyro = pl->v[0] + pl->v[1];
    s->accel[0] = 9.81f * sinf(beta);
    s->accel[1] = 9.81f * cosf(beta);
    s->motor_temp[0] = s->motor_temp[1] = 35.0f;
    if (g_glitch_left > 0) {
        float *x = reading(s, g_glitch_index);
        switch (g_glitch) {
        case G_NAN: *x = NAN; break;
        case G_INF: *x = (rnd() & 1) ? INFINITY : -INFINITY; break;
        case G_HUGE: *x = (rnd() & 1 ? 1.0f : -1.0f) * powf(10.0f, frand(8.0f, 38.0f)); break;
        case G_STUCK: *x = g_stuck_value; break;
        case G_BEYOND: *x *= 1e3f; break;
        default: break;
        }
        g_glitch_left--;
    }
}

/* ---- host actions ---- */
static void robot_wire(const bd_robot_t *r, float w[BD_ROBOT_FLOATS])
{
    const float v[BD_ROBOT_FLOATS] = {r->L, r->Lb, r->ma, r->mb, r->Ia, r->Ib, r->g};
    memcpy(w, v, sizeof v);
}

static void hello(const float robot[BD_ROBOT_FLOATS])
{
    bd_msg_t m = {.type = BD_MSG_HELLO};
    m.u.hello.version = BD_PROTOCOL_VERSION;
    memcpy(m.u.hello.robot, robot, sizeof m.u.hello.robot);
    send(&m);
}

/* a smoothstep swing between two hanging configurations, with the IOL references of the paper robot */
static void upload(const float robot[BD_ROBOT_FLOATS], int corrupt)
{
    int n = 2 + (int)(rnd() % 120);
    float T = frand(0.3f, 1.2f), th = frand(0.2f, 0.7f);
    bd_msg_t m = {.type = BD_MSG_TRAJ_BEGIN};
    m.u.traj_begin.n_points = (uint16_t)n;
    m.u.traj_begin.flags = (uint8_t)(rnd() & 1);
    memcpy(m.u.traj_begin.robot, robot, sizeof m.u.traj_begin.robot);
    send(&m);
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i += 4) {
        memset(&m, 0, sizeof m);
        m.type = BD_MSG_TRAJ_CHUNK;
        m.u.traj_chunk.first_index = (uint16_t)i;
        m.u.traj_chunk.count = (uint8_t)(n - i < 4 ? n - i : 4);
        for (int j = 0; j < m.u.traj_chunk.count; j++) {
            float t = T * (float)(i + j) / (float)(n - 1), x = t / T;
            float sm = x * x * (3 - 2 * x), dsm = 6 * x * (1 - x) / T;
            float *v = m.u.traj_chunk.points[j].v;
            v[0] = t;
            v[1] = -th + 2 * th * sm;
            v[3] = (2 * th - 6.2831853f) + (6.2831853f - 4 * th) * sm;
            v[4] = 2 * th * dsm;
            v[6] = (6.2831853f - 4 * th) * dsm;
            v[7] = 0.4f * sm;
            v[9] = 0.4f * dsm;
            v[13] = frand(-BD_TRAJ_UFF_MAX_NM, BD_TRAJ_UFF_MAX_NM);
            v[14] = frand(-BD_TRAJ_UFF_MAX_NM, BD_TRAJ_UFF_MAX_NM);
            uint8_t b[BD_POINT_SIZE];
            for (int k = 0; k < BD_POINT_FLOATS; k++) memcpy(b + 4 * k, &v[k], 4);
            crc = bd_crc16(b, sizeof b, crc);
        }
        if (corrupt && rnd() % 8 == 0) continue; /* a lost chunk: TRAJ_END must refuse */
        send(&m);
    }
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_END;
    m.u.traj_end.n_points = (uint16_t)n;
    m.u.traj_end.crc = corrupt && rnd() % 2 ? (uint16_t)~crc : crc;
    send(&m);
}

/* the same swing as TVLQR knots (x* the smoothstep, u* random, K a random joint PD), or at times an invalid knot */
static void upload_knots(const float robot[BD_ROBOT_FLOATS], int corrupt)
{
    int n = 2 + (int)(rnd() % 120);
    float T = frand(0.3f, 1.2f), th = frand(0.2f, 0.7f), kp = frand(0.0f, 20.0f), kd = frand(0.0f, 2.0f);
    bd_msg_t m = {.type = BD_MSG_TRAJ_BEGIN};
    m.u.traj_begin.n_points = (uint16_t)n;
    m.u.traj_begin.flags = BD_TRAJ_FLAG_TVLQR;
    memcpy(m.u.traj_begin.robot, robot, sizeof m.u.traj_begin.robot);
    send(&m);
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i += 2) {
        memset(&m, 0, sizeof m);
        m.type = BD_MSG_TRAJ_KNOTS;
        m.u.traj_knots.first_index = (uint16_t)i;
        m.u.traj_knots.count = (uint8_t)(n - i < 2 ? n - i : 2);
        for (int j = 0; j < m.u.traj_knots.count; j++) {
            float t = T * (float)(i + j) / (float)(n - 1), x = t / T;
            float sm = x * x * (3 - 2 * x), dsm = 6 * x * (1 - x) / T;
            float *v = m.u.traj_knots.knots[j].v;
            v[BD_K_T] = t;
            v[BD_K_X] = -th + 2 * th * sm;
            v[BD_K_X + 2] = (2 * th - 6.2831853f) + (6.2831853f - 4 * th) * sm;
            v[BD_K_X + 3] = 2 * th * dsm;
            v[BD_K_X + 5] = (6.2831853f - 4 * th) * dsm;
            v[BD_K_U] = frand(-(float)BD_TAU_MAX, (float)BD_TAU_MAX);
            v[BD_K_U + 1] = frand(-(float)BD_TAU_MAX, (float)BD_TAU_MAX);
            v[BD_K_K + 1] = -kp;
            v[BD_K_K + 4] = -kd;
            v[BD_K_K + 8] = -kp;
            v[BD_K_K + 11] = -kd;
            if (corrupt && rnd() % 16 == 0) v[rnd() % BD_KNOT_FLOATS] = rnd() % 2 ? NAN : 1e6f;
            uint8_t b[BD_KNOT_SIZE];
            for (int k = 0; k < BD_KNOT_FLOATS; k++) memcpy(b + 4 * k, &v[k], 4);
            crc = bd_crc16(b, sizeof b, crc);
        }
        send(&m);
    }
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_END;
    m.u.traj_end.n_points = (uint16_t)n;
    m.u.traj_end.crc = crc;
    send(&m);
}

/* a TRAJ_PATCH as the laptop's MPC sends it (knots just ahead of the swing, near the stored x*) or a random one:
 * any index and stride, values out of range or not finite */
static void patch(void)
{
    bd_msg_t m = {.type = BD_MSG_TRAJ_PATCH};
    uint16_t n = g_fw.traj.n_expected;
    int sane = rnd() % 3 != 0;
    uint8_t count = (uint8_t)(1 + rnd() % BD_MAX_PATCH_POINTS);
    m.u.traj_patch.count = count;
    m.u.traj_patch.stride = (uint8_t)(sane ? 1 + rnd() % 6 : rnd() % 256);
    m.u.traj_patch.first_knot = (uint16_t)(sane ? g_fw.traj.cursor + rnd() % 4 : rnd() % (n + 10u));
    for (int j = 0; j < count; j++) {
        uint32_t k = m.u.traj_patch.first_knot + (uint32_t)j * m.u.traj_patch.stride;
        for (int c = 0; c < BD_PATCH_FLOATS; c++) {
            float base = k < n && k < BD_TRAJ_MAX_POINTS ? g_fw.traj.tv.ref[k].v[BD_K_X + c] : 0.0f;
            float v = base + frand(-0.3f, 0.3f);
            if (!sane && rnd() % 4 == 0) v = rnd() % 3 == 0 ? NAN : (rnd() % 2 ? INFINITY : frand(-100.0f, 100.0f));
            m.u.traj_patch.points[j].v[c] = c >= 6 ? fmaxf(-(float)BD_TAU_MAX, fminf((float)BD_TAU_MAX, v)) * (sane ? 1.0f : 10.0f) : v;
        }
    }
    send(&m);
}

static int g_open_cmd_hand = -1; /* the hand a GRIPPER open of the current host action names, or -1 */

static void random_command(void)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    switch (rnd() % 10) {
    case 0:
        m.type = BD_MSG_MOVE_TO_INITIAL;
        m.u.move_to_initial.duration_s = rnd() % 10 ? frand(0.1f, 0.6f) : frand(-1.0f, 20.0f);
        m.u.move_to_initial.swing_hand = (uint8_t)(rnd() % 5 ? g_fw.swing_hand : rnd() % 3);
        break;
    case 1:
    case 2:
        m.type = BD_MSG_START_SWING;
        m.u.start_swing.alpha = rnd() % 8 ? frand(0.0f, 1.0f) : frand(-2.0f, 3.0f);
        m.u.start_swing.catch_lead_s = frand(0.0f, 0.55f);
        break;
    case 3:
        m.type = BD_MSG_STOP;
        m.u.stop.immediate = (uint8_t)(rnd() % 3);
        break;
    case 4:
    case 5:
        m.type = BD_MSG_GRIPPER;
        m.u.gripper.hand = (uint8_t)(rnd() % 3);
        m.u.gripper.close = (uint8_t)(rnd() % 3);
        if (m.u.gripper.close == 0) g_open_cmd_hand = m.u.gripper.hand;
        break;
    case 6:
    case 7:
        m.type = BD_MSG_CLEAR_FAULT;
        break;
    case 8:
        m.type = BD_MSG_CONFIG;
        m.u.config.telemetry_period_ms = (uint16_t)(rnd() % 4 ? 10 : rnd() % 1200);
        m.u.config.link_timeout_ms = (uint16_t)(rnd() % 4 ? 500 : rnd() % 12000);
        break;
    default:
        m.type = BD_MSG_HEARTBEAT;
        break;
    }
    send(&m);
}

/* the watchdog: a step that never returns (as the old estimator's wrap_pi loop) is caught by a CPU-time
 * alarm, armed for each batch of ticks, since the per-tick check after the step would never run */
static volatile sig_atomic_t g_in_step;
static void on_watchdog(int sig)
{
    (void)sig;
    static const char msg[] = "fuzz_session: step budget exceeded: a tick did not return (watchdog)\n";
    if (write(2, msg, sizeof msg - 1) < 0) _exit(3);
    _exit(g_in_step ? 2 : 3);
}

static void arm_watchdog(double seconds)
{
    struct itimerval it = {{0, 0}, {(time_t)seconds, (suseconds_t)((seconds - (double)(time_t)seconds) * 1e6)}};
    setitimer(ITIMER_PROF, &it, NULL);
}

static size_t uart_write(const uint8_t *buf, size_t n)
{
    (void)buf;
    return rnd() % 500 == 0 ? n / 2 : n;
}

static double cpu_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

int main(int argc, char **argv)
{
    unsigned long seed = argc > 1 ? strtoul(argv[1], NULL, 10) : 1;
    unsigned long long total = argc > 2 ? strtoull(argv[2], NULL, 10) : 200000ull;
    const double budget_us = BD_FUZZ_STEP_BUDGET_US;
    g_s = seed * 2654435761u + 7;
    bd_robot_t robot;
    bd_robot_default(&robot);
    robot_wire(&robot, g_robot);
    memcpy(g_other, g_robot, sizeof g_other);
    g_other[0] = 0.36f;
    bd_fw_init(&g_fw, BD_RESET_POWER_ON, 0);
    plant_t pl = {{-0.5f, 0.0f, -5.3f}, {0, 0, 0}};
    unsigned long long tick = 0, visits[6] = {0}, fault_entries = 0, glitches = 0, drops = 0, swings_done = 0;
    unsigned long long tvlqr_swings = 0, patched_swings = 0;
    double max_us = 0.0, sum_us = 0.0;
    unsigned long long slow = 0; /* ticks above 100 us of CPU time */
    int link_down = 0, prev_mode = g_fw.mode;
    uint8_t prev_grip[2] = {1, 1};
    signal(SIGPROF, on_watchdog);
    hello(g_robot);
    while (tick < total) {
        /* ---- one host action */
        uint32_t a = rnd() % 100;
        g_open_cmd_hand = -1;
        if (a < 45) { /* the next step of a session in this mode, so every mode is visited often */
            bd_msg_t m;
            memset(&m, 0, sizeof m);
            if (g_fw.mode == BD_MODE_FAULT || (g_fw.faults && rnd() % 2)) {
                m.type = BD_MSG_CLEAR_FAULT;
            } else if (!g_fw.session) {
                hello(g_robot);
            } else if (!g_fw.traj.valid || (g_fw.traj.patched && g_fw.mode != BD_MODE_SWING)) {
                if (rnd() % 2)
                    upload(g_robot, 0);
                else
                    upload_knots(g_robot, 0);
            } else if (g_fw.mode == BD_MODE_IDLE || g_fw.mode == BD_MODE_HOLD) {
                m.type = BD_MSG_MOVE_TO_INITIAL;
                m.u.move_to_initial.duration_s = frand(0.1f, 0.4f);
                m.u.move_to_initial.swing_hand = g_fw.mode == BD_MODE_HOLD ? g_fw.holding_hand : g_fw.swing_hand;
            } else if (g_fw.mode == BD_MODE_SWING && bd_traj_is_tvlqr(&g_fw.traj)) {
                patch(); /* the laptop's MPC re-planning the swing under way */
            } else if (g_fw.mode == BD_MODE_READY) {
                m.type = BD_MSG_START_SWING;
                m.u.start_swing.alpha = rnd() % 2 ? 0.0f : frand(0.0f, 1.0f);
                m.u.start_swing.catch_lead_s = frand(0.0f, 0.1f);
            }
            if (m.type) send(&m);
        } else if (a < 48) {
            hello(rnd() % 10 ? g_robot : g_other);
        } else if (a < 52) {
            upload(rnd() % 6 ? g_robot : g_other, rnd() % 5 == 0);
        } else if (a < 55) {
            upload_knots(rnd() % 6 ? g_robot : g_other, rnd() % 5 == 0);
        } else if (a < 62 && bd_traj_is_tvlqr(&g_fw.traj)) {
            patch();
        } else if (a < 85) {
            random_command();
        } else if (a < 88) {
            link_down = 50 + (int)(rnd() % 1500); /* silence: beyond the 500 ms link timeout at times */
            drops++;
        } else if (a < 92 && g_glitch_left == 0) {
            g_glitch = 1 + (int)(rnd() % 5);
            g_glitch_index = (int)(rnd() % 9);
            g_glitch_left = g_glitch == G_STUCK ? 20 + (int)(rnd() % 400) : 1 + (int)(rnd() % 20);
            g_stuck_value = rnd() % 2 ? frand(-40.0f, 40.0f) : 1e6f;
            glitches++;
        } else if (a < 93) {
            bd_fw_init(&g_fw, BD_RESET_WATCHDOG, (uint32_t)tick); /* an MCU reset */
            hello(g_robot);
        }
        uint32_t status = rnd() % 400 == 0 ? rnd() % 16 : 0;
        int ticks = 1 + (int)(rnd() % 80);
        arm_watchdog(0.5 + (double)ticks * budget_us * 1e-6); /* plus the plant and the host side */
        for (int k = 0; k < ticks && tick < total; k++, tick++) {
            if (link_down > 0)
                link_down--;
            else if (tick % 100 == 0) {
                bd_msg_t hb = {.type = BD_MSG_HEARTBEAT};
                send(&hb);
            }
            bd_sensors_t s;
            bd_actuators_t act;
            sensors_of(&pl, g_fw.holding_hand, (uint32_t)tick, &s);
            s.status = status;
            double t0 = cpu_us();
            g_in_step = 1;
            bd_fw_step(&g_fw, &s, &act);
            g_in_step = 0;
            double us = cpu_us() - t0;
            sum_us += us;
            if (us > max_us) max_us = us;
            if (us > BD_FUZZ_SLOW_TICK_US) slow++;
            /* ---- invariants */
            const char *broken = NULL;
            if (us > budget_us) broken = "step budget exceeded";
            for (int j = 0; j < 2; j++)
                if (!isfinite(act.motor_torque[j]) || fabsf(act.motor_torque[j]) > (float)BD_TAU_MAX + 1e-6f)
                    broken = "torque not finite or beyond tau_max";
            if (!act.gripper_close[0] && !act.gripper_close[1]) broken = "both grippers commanded open";
            if (g_fw.mode == BD_MODE_FAULT) {
                /* a fault mid-swing finds the holding hand closed; no gripper opens at or in FAULT, except the
                 * swing hand that a START_SWING of this very tick released (READY before the tick), or a hand
                 * that a GRIPPER open accepted before the fault, in this very tick, released (not in FAULT) */
                if (prev_mode == BD_MODE_SWING && !act.gripper_close[g_fw.holding_hand])
                    broken = "the holding gripper is open at a fault mid-swing";
                for (int j = 0; j < 2; j++) {
                    int released_by_start = prev_mode == BD_MODE_READY && j == g_fw.swing_hand;
                    int opened_by_command = k == 0 && prev_mode != BD_MODE_FAULT && j == g_open_cmd_hand;
                    if (prev_grip[j] && !act.gripper_close[j] && !released_by_start && !opened_by_command)
                        broken = "a gripper opened in FAULT";
                }
            }
            if (broken) {
                fprintf(stderr, "fuzz_session: %s at tick %llu (seed %lu, mode %d, faults 0x%x, %.1f us)\n", broken,
                        tick, seed, g_fw.mode, g_fw.faults, us);
                return 1;
            }
            visits[g_fw.mode]++;
            if (g_fw.mode == BD_MODE_FAULT && prev_mode != BD_MODE_FAULT) fault_entries++;
            if (g_fw.mode == BD_MODE_HOLD && prev_mode == BD_MODE_SWING) {
                swings_done++;
                if (bd_traj_is_tvlqr(&g_fw.traj)) tvlqr_swings++;
                if (g_fw.traj.patched) patched_swings++;
            }
            prev_mode = g_fw.mode;
            prev_grip[0] = act.gripper_close[0];
            prev_grip[1] = act.gripper_close[1];
            /* ---- the robot: motor torques back to joint torques; a released hand is not a free body here */
            float u[2] = {0.0f, 0.0f};
            if (act.motor_enable) {
                u[0] = -act.motor_torque[g_fw.holding_hand];
                u[1] = act.motor_torque[1 - g_fw.holding_hand];
            }
            plant_step(&robot, &pl, u);
            /* the UART: 115200 baud (11.52 bytes per tick) that now and then takes fewer bytes than it offered */
            bd_fw_uart_transmit(&g_fw, 11u + (tick % 25 < 13), uart_write);
        }
    }
    arm_watchdog(0.0);
    if ((double)slow > BD_FUZZ_SLOW_FRACTION * (double)total) {
        fprintf(stderr, "fuzz_session: step budget exceeded: %llu of %llu ticks above %.0f us (seed %lu)\n", slow, total,
                BD_FUZZ_SLOW_TICK_US, seed);
        return 1;
    }
    printf("fuzz_session: seed %lu, %llu ticks: IDLE %llu HOMING %llu READY %llu SWING %llu HOLD %llu FAULT %llu; "
           "%llu swings completed (%llu TVLQR, %llu of them patched), %llu fault entries, %llu glitches, %llu link drops; step CPU time mean %.2f us, "
           "max %.1f us, %llu ticks above %.0f us (budget %.0f us per tick): ok\n",
           seed, total, visits[0], visits[1], visits[2], visits[3], visits[4], visits[5], swings_done, tvlqr_swings, patched_swings, fault_entries,
           glitches, drops, sum_us / (double)(total ? total : 1), max_us, slow, BD_FUZZ_SLOW_TICK_US, budget_us);
    return 0;
}
