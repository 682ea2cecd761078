/* Unit tests of the firmware core (host build, run under ASan + UBSan by `make test-host`).
 * Usage: test_main <path to golden.json> */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../firmware/controller_defaults.h"
#include "../firmware/firmware.h"
#include "../firmware/swing_model_gen.h"
#include "json_mini.h"

static int g_fail, g_checks;
#define CHECK(cond, ...)                                                             \
    do {                                                                             \
        g_checks++;                                                                  \
        if (!(cond)) {                                                               \
            g_fail++;                                                                \
            fprintf(stderr, "FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);          \
            fprintf(stderr, __VA_ARGS__);                                            \
            fprintf(stderr, "\n");                                                   \
        }                                                                            \
    } while (0)
#define NEAR(a, b, tol) (fabs((double)(a) - (double)(b)) <= (tol))

static size_t unhex(const char *h, uint8_t *out, size_t cap)
{
    size_t n = strlen(h) / 2;
    if (n > cap) n = cap;
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        sscanf(h + 2 * i, "%2x", &v);
        out[i] = (uint8_t)v;
    }
    return n;
}

/* ------------------------------------------------------------------ golden vectors */

static double fnum(const jv_t *fields, const char *k)
{
    jv_t *v = json_get(fields, k);
    if (!v) {
        fprintf(stderr, "golden: missing field %s\n", k);
        g_fail++;
        return 0;
    }
    return v->num;
}

static void point_from_json(const jv_t *arr, bd_point_t *p)
{
    for (int j = 0; j < BD_POINT_FLOATS; j++) p->v[j] = (float)json_at(arr, (size_t)j)->num;
}

static void robot_from_json(const jv_t *arr, float robot[BD_ROBOT_FLOATS])
{
    if (!arr || json_len(arr) != BD_ROBOT_FLOATS) {
        fprintf(stderr, "golden: robot needs %d values\n", BD_ROBOT_FLOATS);
        g_fail++;
        return;
    }
    for (int j = 0; j < BD_ROBOT_FLOATS; j++) robot[j] = (float)json_at(arr, (size_t)j)->num;
}

static int msg_from_json(const jv_t *e, bd_msg_t *m)
{
    const jv_t *f = json_get(e, "fields");
    memset(m, 0, sizeof *m);
    m->type = (uint8_t)json_get(e, "type")->num;
    m->seq = (uint8_t)json_get(e, "seq")->num;
    switch (m->type) {
    case BD_MSG_HELLO:
        m->u.hello.version = (uint8_t)fnum(f, "version");
        m->u.hello.flags = (uint8_t)fnum(f, "flags");
        robot_from_json(json_get(f, "robot"), m->u.hello.robot);
        break;
    case BD_MSG_HEARTBEAT: m->u.heartbeat.host_time_ms = (uint32_t)fnum(f, "host_time_ms"); break;
    case BD_MSG_CONFIG:
        m->u.config.telemetry_period_ms = (uint16_t)fnum(f, "telemetry_period_ms");
        m->u.config.link_timeout_ms = (uint16_t)fnum(f, "link_timeout_ms");
        break;
    case BD_MSG_TRAJ_BEGIN:
        m->u.traj_begin.n_points = (uint16_t)fnum(f, "n_points");
        m->u.traj_begin.flags = (uint8_t)fnum(f, "flags");
        robot_from_json(json_get(f, "robot"), m->u.traj_begin.robot);
        break;
    case BD_MSG_TRAJ_CHUNK: {
        jv_t *pts = json_get(f, "points");
        m->u.traj_chunk.first_index = (uint16_t)fnum(f, "first_index");
        m->u.traj_chunk.count = (uint8_t)json_len(pts);
        for (size_t i = 0; i < json_len(pts) && i < BD_MAX_CHUNK_POINTS; i++)
            point_from_json(json_at(pts, i), &m->u.traj_chunk.points[i]);
        break;
    }
    case BD_MSG_TRAJ_KNOTS: {
        jv_t *ks = json_get(f, "knots");
        m->u.traj_knots.first_index = (uint16_t)fnum(f, "first_index");
        m->u.traj_knots.count = (uint8_t)json_len(ks);
        for (size_t i = 0; i < json_len(ks) && i < BD_MAX_CHUNK_KNOTS; i++)
            for (size_t j = 0; j < BD_KNOT_FLOATS && j < json_len(json_at(ks, i)); j++)
                m->u.traj_knots.knots[i].v[j] = (float)json_at(json_at(ks, i), j)->num;
        break;
    }
    case BD_MSG_TRAJ_PATCH: {
        jv_t *pts = json_get(f, "points");
        m->u.traj_patch.first_knot = (uint16_t)fnum(f, "first_knot");
        m->u.traj_patch.stride = (uint8_t)fnum(f, "stride");
        m->u.traj_patch.count = (uint8_t)json_len(pts);
        for (size_t i = 0; i < json_len(pts) && i < BD_MAX_PATCH_POINTS; i++)
            for (size_t j = 0; j < BD_PATCH_FLOATS && j < json_len(json_at(pts, i)); j++)
                m->u.traj_patch.points[i].v[j] = (float)json_at(json_at(pts, i), j)->num;
        break;
    }
    case BD_MSG_TRAJ_END: m->u.traj_end.n_points = (uint16_t)fnum(f, "n_points"); m->u.traj_end.crc = (uint16_t)fnum(f, "crc"); break;
    case BD_MSG_MOVE_TO_INITIAL:
        m->u.move_to_initial.duration_s = (float)fnum(f, "duration_s");
        m->u.move_to_initial.swing_hand = (uint8_t)fnum(f, "swing_hand");
        break;
    case BD_MSG_START_SWING:
        m->u.start_swing.alpha = (float)fnum(f, "alpha");
        m->u.start_swing.catch_lead_s = (float)fnum(f, "catch_lead_s");
        break;
    case BD_MSG_STOP: m->u.stop.immediate = (uint8_t)fnum(f, "immediate"); break;
    case BD_MSG_GRIPPER: m->u.gripper.hand = (uint8_t)fnum(f, "hand"); m->u.gripper.close = (uint8_t)fnum(f, "close"); break;
    case BD_MSG_CLEAR_FAULT: break;
    case BD_MSG_HELLO_REPLY:
        m->u.hello_reply.version = (uint8_t)fnum(f, "version");
        m->u.hello_reply.fw_major = (uint8_t)fnum(f, "fw_major");
        m->u.hello_reply.fw_minor = (uint8_t)fnum(f, "fw_minor");
        m->u.hello_reply.reset_cause = (uint8_t)fnum(f, "reset_cause");
        m->u.hello_reply.max_points = (uint16_t)fnum(f, "max_points");
        m->u.hello_reply.max_chunk_points = (uint8_t)fnum(f, "max_chunk_points");
        m->u.hello_reply.control_rate_hz = (uint16_t)fnum(f, "control_rate_hz");
        m->u.hello_reply.uptime_ms = (uint32_t)fnum(f, "uptime_ms");
        break;
    case BD_MSG_ACK: m->u.ack.acked_type = (uint8_t)fnum(f, "acked_type"); m->u.ack.acked_seq = (uint8_t)fnum(f, "acked_seq"); break;
    case BD_MSG_NACK:
        m->u.nack.acked_type = (uint8_t)fnum(f, "acked_type");
        m->u.nack.acked_seq = (uint8_t)fnum(f, "acked_seq");
        m->u.nack.code = (uint8_t)fnum(f, "code");
        m->u.nack.detail = (uint32_t)fnum(f, "detail");
        break;
    case BD_MSG_TELEMETRY: {
        bd_telemetry_t *t = &m->u.telemetry;
        static const char *qn[3] = {"q1", "q2", "q3"}, *vn[3] = {"v1", "v2", "v3"};
        t->time_ms = (uint32_t)fnum(f, "time_ms");
        for (int i = 0; i < 3; i++) {
            t->q[i] = (float)fnum(f, qn[i]);
            t->v[i] = (float)fnum(f, vn[i]);
        }
        t->tau[0] = (float)fnum(f, "tau2");
        t->tau[1] = (float)fnum(f, "tau3");
        t->mode = (uint8_t)fnum(f, "mode");
        t->grippers = (uint8_t)fnum(f, "grippers");
        t->holding_hand = (uint8_t)fnum(f, "holding_hand");
        t->flags = (uint8_t)fnum(f, "flags");
        t->fault_flags = (uint16_t)fnum(f, "fault_flags");
        t->traj_index = (uint16_t)fnum(f, "traj_index");
        t->swing_time_s = (float)fnum(f, "swing_time_s");
        t->tx_dropped = (uint16_t)fnum(f, "tx_dropped");
        t->rx_errors = (uint16_t)fnum(f, "rx_errors");
        t->uart_dropped = (uint16_t)fnum(f, "uart_dropped");
        break;
    }
    case BD_MSG_EVENT:
        m->u.event.code = (uint8_t)fnum(f, "code");
        m->u.event.mode = (uint8_t)fnum(f, "mode");
        m->u.event.fault_flags = (uint16_t)fnum(f, "fault_flags");
        m->u.event.time_ms = (uint32_t)fnum(f, "time_ms");
        m->u.event.value = (float)fnum(f, "value");
        break;
    case BD_MSG_BOOT:
        m->u.boot.version = (uint8_t)fnum(f, "version");
        m->u.boot.reset_cause = (uint8_t)fnum(f, "reset_cause");
        m->u.boot.boot_count = (uint32_t)fnum(f, "boot_count");
        break;
    default: return -1;
    }
    return 0;
}

static void test_golden(const char *path)
{
    char *text = read_file(path);
    CHECK(text != NULL, "cannot read %s", path);
    if (!text) return;
    jv_t *g = json_parse(text);
    free(text);
    CHECK(g != NULL, "cannot parse %s", path);
    if (!g) return;
    CHECK((int)json_get(g, "protocol_version")->num == BD_PROTOCOL_VERSION, "protocol version");
    uint8_t a[1024], b[1024], c[1024];
    jv_t *crc = json_get(g, "crc");
    size_t n = unhex(json_get(crc, "input_hex")->str, a, sizeof a);
    CHECK(bd_crc16(a, n, 0xFFFF) == (uint16_t)json_get(crc, "value")->num, "crc check value");

    jv_t *cobs = json_get(g, "cobs");
    for (size_t i = 0; i < json_len(cobs); i++) {
        jv_t *e = json_at(cobs, i);
        size_t nd = unhex(json_get(e, "decoded")->str, a, sizeof a);
        size_t ne = unhex(json_get(e, "encoded")->str, b, sizeof b);
        size_t got = bd_cobs_encode(a, nd, c);
        CHECK(got == ne && memcmp(c, b, ne) == 0, "cobs encode case %zu", i);
        int dec = bd_cobs_decode(b, ne, c);
        CHECK(dec == (int)nd && memcmp(c, a, nd) == 0, "cobs decode case %zu (%d vs %zu)", i, dec, nd);
    }

    jv_t *msgs = json_get(g, "messages");
    CHECK(json_len(msgs) >= 17, "message vectors present");
    for (size_t i = 0; i < json_len(msgs); i++) {
        jv_t *e = json_at(msgs, i);
        const char *name = json_get(e, "name")->str;
        bd_msg_t m, d;
        CHECK(msg_from_json(e, &m) == 0, "%s: type known", name);
        size_t nf = unhex(json_get(e, "frame")->str, b, sizeof b);
        size_t ne = bd_encode(&m, c, sizeof c);
        CHECK(ne == nf && memcmp(c, b, nf) == 0, "%s: C encoding equals the golden frame", name);
        memset(&d, 0, sizeof d);
        int st = bd_decode(b, nf - 1, &d);
        CHECK(st == BD_DEC_OK, "%s: golden frame decodes (%d)", name, st);
        size_t nr = bd_encode(&d, a, sizeof a);
        CHECK(nr == nf && memcmp(a, b, nf) == 0, "%s: decode/encode round trip", name);
        CHECK(d.type == m.type && d.seq == m.seq, "%s: type/seq", name);
        if (m.type == BD_MSG_TRAJ_PATCH)
            CHECK(d.u.traj_patch.first_knot == m.u.traj_patch.first_knot && d.u.traj_patch.stride == m.u.traj_patch.stride &&
                      d.u.traj_patch.count == m.u.traj_patch.count &&
                      memcmp(d.u.traj_patch.points, m.u.traj_patch.points, m.u.traj_patch.count * sizeof(bd_patch_point_t)) == 0,
                  "%s: patch fields", name);
    }

    jv_t *bad = json_get(g, "bad_frames");
    for (size_t i = 0; i < json_len(bad); i++) {
        jv_t *e = json_at(bad, i);
        const char *name = json_get(e, "name")->str, *err = json_get(e, "error")->str;
        size_t nf = unhex(json_get(e, "frame")->str, b, sizeof b);
        bd_msg_t d;
        int st = bd_decode(b, nf - 1, &d);
        int want = !strcmp(err, "crc") ? BD_DEC_CRC : !strcmp(err, "framing") ? BD_DEC_FRAMING
                   : !strcmp(err, "unknown_type") ? BD_DEC_UNKNOWN_TYPE : BD_DEC_BAD_LENGTH;
        CHECK(st == want, "bad frame %s: got %d want %d", name, st, want);
    }
    json_free(g);
}

/* ------------------------------------------------------------------ controller */

static void test_pid(void)
{
    bd_pid_params_t p;
    bd_pid_state_t s;
    bd_pid_default_params(&p);
    CHECK(NEAR(p.kp_pos, BD_PID_POS_KP, 1e-6) && NEAR(p.tau_max, BD_TAU_MAX, 1e-6) && NEAR(p.dt, 1e-3, 1e-9), "defaults");
    bd_pid_reset(&s);
    /* P only: tau = Kp_vel (Kp_pos e_q + v_d - v) */
    float tau = bd_pid_step(&p, &s, 0.01f, 0.0f, 0.2f, 0.1f, 0.0f, NULL);
    CHECK(NEAR(tau, 1.0 * (20.0 * 0.01 + 0.1), 1e-6), "P law: %g", tau);
    /* saturation */
    float un;
    tau = bd_pid_step(&p, &s, 1.0f, 0.0f, 0.0f, 0.0f, 0.0f, &un);
    CHECK(NEAR(tau, BD_TAU_MAX, 1e-6) && NEAR(un, 20.0, 1e-5), "saturation %g %g", tau, un);
    /* integrators, clamp and conditional integration */
    p.ki_pos = 0.0f;
    p.ki_vel = 10.0f;
    p.kp_pos = 0.0f;
    p.kp_vel = 0.1f;
    bd_pid_reset(&s);
    for (int k = 0; k < 100; k++) bd_pid_step(&p, &s, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, NULL); /* e_v = 1, u < tau_max */
    CHECK(NEAR(s.i_vel, 0.1, 1e-5), "integrates e dt: %g", s.i_vel);
    for (int k = 0; k < 5000; k++) bd_pid_step(&p, &s, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, NULL);
    /* u = 0.1 + 10 I saturates at 1.2 once I >= 0.11: integration stops there (no windup) */
    CHECK(s.i_vel > 0.109f && s.i_vel < 0.112f, "anti-windup holds the integrator: %g", s.i_vel);
    tau = bd_pid_step(&p, &s, 0.0f, 0.0f, -1.0f, 0.0f, 0.0f, NULL); /* error of the other sign integrates again */
    CHECK(s.i_vel < 0.11f, "integrates out of saturation");
    p.ki_vel = 0.01f;
    bd_pid_reset(&s);
    for (int k = 0; k < 3000; k++) bd_pid_step(&p, &s, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, NULL);
    CHECK(NEAR(s.i_vel, 1.0, 1e-6), "clamp |I| <= I_max: %g", s.i_vel);
    /* derivative term: zero at the first step, (e - e_prev)/dt after */
    bd_pid_default_params(&p);
    p.kd_vel = 0.01f;
    p.kp_vel = 0.0f;
    bd_pid_reset(&s);
    tau = bd_pid_step(&p, &s, 0.0f, 0.0f, 0.5f, 0.0f, 0.0f, NULL);
    CHECK(NEAR(tau, 0.0, 1e-7), "no derivative kick at the first step");
    tau = bd_pid_step(&p, &s, 0.0f, 0.0f, 0.6f, 0.0f, 0.0f, NULL);
    CHECK(NEAR(tau, 0.01 * 0.1 / 1e-3, 1e-4), "derivative %g", tau);
}

static double energy(const bd_robot_t *r, const float q[3], const float v[3])
{
    float M[3][3], C[3], G[3];
    bd_dynamics(r, q, v, M, C, G);
    double ke = 0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) ke += 0.5 * v[i] * M[i][j] * v[j];
    double L = r->L, Lb = r->Lb, p1 = q[0], p2 = q[0] + q[1], p3 = q[0] + q[1] + q[2];
    double V = -r->g * ((r->ma * L / 2 + r->mb * L + r->ma * L) * cos(p1) + r->mb * Lb / 2 * cos(p2) - r->ma * L / 2 * cos(p3));
    return ke + V;
}

static void solve3(float M[3][3], const float b[3], float x[3])
{
    double a[3][4];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) a[i][j] = M[i][j];
        a[i][3] = b[i];
    }
    for (int k = 0; k < 3; k++)
        for (int i = k + 1; i < 3; i++) {
            double f = a[i][k] / a[k][k];
            for (int j = k; j < 4; j++) a[i][j] -= f * a[k][j];
        }
    for (int i = 2; i >= 0; i--) {
        double s = a[i][3];
        for (int j = i + 1; j < 3; j++) s -= a[i][j] * x[j];
        x[i] = (float)(s / a[i][i]);
    }
}

static void accel(const bd_robot_t *r, const float q[3], const float v[3], const float u[2], float qdd[3])
{
    float M[3][3], C[3], G[3], b[3];
    bd_dynamics(r, q, v, M, C, G);
    b[0] = -C[0] - G[0];
    b[1] = u[0] - C[1] - G[1];
    b[2] = u[1] - C[2] - G[2];
    solve3(M, b, qdd);
}

static void test_dynamics(void)
{
    bd_robot_t r;
    bd_robot_default(&r);
    float q[3] = {0.3f, -0.4f, -5.0f}, v[3] = {1.0f, -2.0f, 3.0f}, M[3][3], C[3], G[3];
    bd_dynamics(&r, q, v, M, C, G);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) CHECK(NEAR(M[i][j], M[j][i], 1e-7), "M symmetric");
    CHECK(M[0][0] > 0 && M[0][0] * M[1][1] - M[0][1] * M[1][0] > 0, "M positive definite (minors)");
    /* passive motion conserves energy (checks C and G against M): RK4, 1 s at 0.5 ms */
    float x[6] = {0.6f, 0.2f, -5.6f, 0.0f, 0.0f, 0.0f};
    const float u[2] = {0, 0};
    double e0 = energy(&r, x, x + 3);
    for (int k = 0; k < 2000; k++) {
        float h = 0.5e-3f, k1[6], k2[6], k3[6], k4[6], t[6];
        for (int i = 0; i < 3; i++) k1[i] = x[3 + i];
        accel(&r, x, x + 3, u, k1 + 3);
        for (int i = 0; i < 6; i++) t[i] = x[i] + 0.5f * h * k1[i];
        for (int i = 0; i < 3; i++) k2[i] = t[3 + i];
        accel(&r, t, t + 3, u, k2 + 3);
        for (int i = 0; i < 6; i++) t[i] = x[i] + 0.5f * h * k2[i];
        for (int i = 0; i < 3; i++) k3[i] = t[3 + i];
        accel(&r, t, t + 3, u, k3 + 3);
        for (int i = 0; i < 6; i++) t[i] = x[i] + h * k3[i];
        for (int i = 0; i < 3; i++) k4[i] = t[3 + i];
        accel(&r, t, t + 3, u, k4 + 3);
        for (int i = 0; i < 6; i++) x[i] += h / 6.0f * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    double e1 = energy(&r, x, x + 3);
    CHECK(NEAR(e0, e1, 2e-3), "energy conserved: %g -> %g", e0, e1);
    /* G is the gradient of the potential */
    for (int i = 0; i < 3; i++) {
        float qp[3] = {q[0], q[1], q[2]}, qm[3] = {q[0], q[1], q[2]}, z[3] = {0, 0, 0};
        qp[i] += 1e-3f;
        qm[i] -= 1e-3f;
        double dV = (energy(&r, qp, z) - energy(&r, qm, z)) / 2e-3;
        CHECK(NEAR(dV, G[i], 2e-3), "G[%d] %g vs dV/dq %g", i, G[i], dV);
    }
    /* FK / Jacobian consistency */
    float p0[2], J[2][3];
    bd_fk(&r, q, p0);
    bd_jacobian(&r, q, J);
    for (int j = 0; j < 3; j++) {
        float qp[3] = {q[0], q[1], q[2]}, pp[2];
        qp[j] += 1e-3f;
        bd_fk(&r, qp, pp);
        CHECK(NEAR((pp[0] - p0[0]) / 1e-3, J[0][j], 2e-3) && NEAR((pp[1] - p0[1]) / 1e-3, J[1][j], 2e-3), "J col %d", j);
    }
    float zq[3] = {0, 0, 0};
    bd_fk(&r, zq, p0);
    CHECK(NEAR(p0[0], 0, 1e-6) && NEAR(p0[1], 0, 1e-6), "q = 0: swing hand at the holding bar");
}

static void test_iol(void)
{
    bd_robot_t r;
    bd_iol_params_t ip;
    bd_robot_default(&r);
    bd_iol_default_params(&ip);
    ip.sv_ratio = 0.0f;
    float q[3] = {-0.7f, 0.1f, -4.9f}, v[3] = {1.2f, 0.5f, -1.0f};
    float pd[2] = {0.1f, -0.2f}, pdd[2] = {0.3f, 0.1f}, pddd[2] = {1.0f, -2.0f}, u[2], qdd[3];
    CHECK(bd_iol_task(&r, &ip, q, v, pd, pdd, pddd, u) == 0, "iol ok");
    accel(&r, q, v, u, qdd);
    float J[2][3], jd[2], p[2];
    bd_jacobian(&r, q, J);
    bd_jdot_qdot(&r, q, v, jd);
    bd_fk(&r, q, p);
    for (int i = 0; i < 2; i++) {
        double y = pd[i] - p[i], yd = pdd[i] - (J[i][0] * v[0] + J[i][1] * v[1] + J[i][2] * v[2]);
        double ydd = pddd[i] - (J[i][0] * qdd[0] + J[i][1] * qdd[1] + J[i][2] * qdd[2]) - jd[i];
        double nu = -ip.kp * y - ip.kd * yd;
        CHECK(NEAR(ydd, nu, 2e-2 * (1 + fabs(nu))), "IOL gives ydd = nu: %g vs %g", ydd, nu);
    }
    /* Jdot qdot by finite differences of J(q(t)) qdot */
    float J2[2][3], q2[3];
    for (int j = 0; j < 3; j++) q2[j] = q[j] + 1e-3f * v[j];
    bd_jacobian(&r, q2, J2);
    for (int i = 0; i < 2; i++) {
        double fd = 0;
        for (int j = 0; j < 3; j++) fd += (J2[i][j] - J[i][j]) / 1e-3 * v[j];
        CHECK(NEAR(fd, jd[i], 5e-3 * (1 + fabs(jd[i]))), "Jdot qdot %g vs %g", jd[i], fd);
    }
}

/* ------------------------------------------------------------------ trajectory */

static bd_traj_t g_traj;

static void mkpoint(bd_point_t *p, float t)
{
    memset(p, 0, sizeof *p);
    p->v[0] = t;
    p->v[1] = -0.7f + t;
    p->v[2] = 0.0f;
    p->v[3] = -4.9f + 2.0f * t;
    p->v[4] = 1.0f;
    p->v[6] = 2.0f;
}

static void test_traj(void)
{
    uint32_t d = 0;
    bd_point_t pts[4];
    CHECK(bd_traj_begin(&g_traj, 1, 0, &d) == BD_ERR_TOO_MANY_POINTS, "1 point refused");
    CHECK(bd_traj_begin(&g_traj, BD_TRAJ_MAX_POINTS + 1, 0, &d) == BD_ERR_TOO_MANY_POINTS && d == BD_TRAJ_MAX_POINTS, "too many");
    CHECK(bd_traj_begin(&g_traj, 8, 0, &d) == BD_ERR_OK, "begin");
    for (int i = 0; i < 4; i++) mkpoint(&pts[i], 0.1f * (float)(i + 4));
    CHECK(bd_traj_chunk(&g_traj, 4, 4, pts, &d) == BD_ERR_CHUNK_ORDER && d == 0, "chunk out of order");
    for (int i = 0; i < 4; i++) mkpoint(&pts[i], 0.1f * (float)i);
    pts[2].v[5] = NAN;
    CHECK(bd_traj_chunk(&g_traj, 0, 4, pts, &d) == BD_ERR_NOT_FINITE && d == 2, "NaN refused at its index");
    pts[2].v[5] = 0.0f;
    pts[3].v[2] = 8.0f;
    CHECK(bd_traj_chunk(&g_traj, 0, 4, pts, &d) == BD_ERR_RANGE && d == 3, "out of range q refused");
    pts[3].v[2] = 0.0f;
    pts[1].v[0] = 0.0f;
    CHECK(bd_traj_chunk(&g_traj, 0, 4, pts, &d) == BD_ERR_TIME_ORDER && d == 1, "time not increasing");
    pts[1].v[0] = 0.1f;
    CHECK(bd_traj_chunk(&g_traj, 0, 4, pts, &d) == BD_ERR_OK, "chunk 0");
    CHECK(bd_traj_chunk(&g_traj, 0, 4, pts, &d) == BD_ERR_OK, "identical resend accepted");
    CHECK(bd_traj_end(&g_traj, 8, g_traj.crc, &d) == BD_ERR_INCOMPLETE && d == 4, "incomplete");
    for (int i = 0; i < 4; i++) mkpoint(&pts[i], 0.1f * (float)(i + 4));
    CHECK(bd_traj_chunk(&g_traj, 4, 4, pts, &d) == BD_ERR_OK, "chunk 1");
    CHECK(bd_traj_end(&g_traj, 8, (uint16_t)(g_traj.crc ^ 1), &d) == BD_ERR_TRAJ_CRC, "crc mismatch");
    CHECK(bd_traj_end(&g_traj, 8, g_traj.crc, &d) == BD_ERR_OK && g_traj.valid, "end");
    bd_point_t s;
    bd_traj_sample(&g_traj, 0.25f, &s);
    CHECK(NEAR(s.v[1], -0.45, 1e-5) && NEAR(s.v[3], -4.4, 1e-5), "interpolation %g %g", s.v[1], s.v[3]);
    bd_traj_sample(&g_traj, 5.0f, &s);
    CHECK(NEAR(s.v[1], -0.7 + 0.7, 1e-5), "clamped at the end");
    bd_traj_sample(&g_traj, 0.05f, &s);
    CHECK(NEAR(s.v[1], -0.65, 1e-5), "cursor rewinds");
}

/* TVLQR knots: upload rules (a point chunk is refused on a knot upload and vice versa), limits, the CRC over the
 * knots' wire bytes, and the reference rule of GainSchedule.reference (x* linear, u* and K of the interval) */
static void mkknot(bd_knot_t *k, float t)
{
    memset(k, 0, sizeof *k);
    k->v[BD_K_T] = t;
    for (int j = 0; j < 6; j++) k->v[BD_K_X + j] = 0.5f * (float)j + t;
    k->v[BD_K_U] = 10.0f * t;
    k->v[BD_K_U + 1] = -t;
    for (int j = 0; j < 12; j++) k->v[BD_K_K + j] = (float)j + 100.0f * t;
}

static void test_tvlqr_knots(void)
{
    uint32_t d = 0;
    bd_knot_t k[2];
    bd_point_t pt;
    CHECK(bd_traj_begin(&g_traj, 4, BD_TRAJ_FLAG_TVLQR | BD_TRAJ_FLAG_UFF | 8u, &d) == BD_ERR_RANGE, "unknown flag");
    CHECK(bd_traj_begin(&g_traj, 4, BD_TRAJ_FLAG_MPC, &d) == BD_ERR_RANGE && d == 1, "the MPC flag needs TVLQR knots");
    CHECK(bd_traj_begin(&g_traj, 4, BD_TRAJ_FLAG_TVLQR, &d) == BD_ERR_OK && bd_traj_is_tvlqr(&g_traj), "begin");
    mkpoint(&pt, 0.0f);
    CHECK(bd_traj_chunk(&g_traj, 0, 1, &pt, &d) == BD_ERR_NO_TRAJECTORY, "point chunk refused on a knot upload");
    mkknot(&k[0], 0.0f);
    mkknot(&k[1], 0.1f);
    k[1].v[BD_K_K + 5] = 2.0f * BD_KNOT_K_MAX;
    CHECK(bd_traj_knots(&g_traj, 0, 2, k, &d) == BD_ERR_RANGE && d == 1, "|K| limit at its knot");
    k[1].v[BD_K_K + 5] = 5.0f + 10.0f;
    k[1].v[BD_K_U] = 2.0f * BD_KNOT_U_MAX_NM;
    CHECK(bd_traj_knots(&g_traj, 0, 2, k, &d) == BD_ERR_RANGE, "|u*| limit");
    k[1].v[BD_K_U] = 1.0f;
    CHECK(bd_traj_knots(&g_traj, 0, 3, k, &d) == BD_ERR_RANGE, "3 knots in a chunk");
    CHECK(bd_traj_knots(&g_traj, 0, 2, k, &d) == BD_ERR_OK, "knots 0-1");
    mkknot(&k[0], 0.2f);
    mkknot(&k[1], 0.3f);
    CHECK(bd_traj_knots(&g_traj, 2, 2, k, &d) == BD_ERR_OK, "knots 2-3");
    /* the CRC is the one of the knots' bytes, as the host computes it over its float32 array */
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < BD_KNOT_FLOATS; j++) {
            uint32_t u;
            const float v = j < BD_K_K ? g_traj.tv.ref[i].v[j] : g_traj.tv.gain[i].K[(j - BD_K_K) / 6][(j - BD_K_K) % 6];
            memcpy(&u, &v, 4);
            const uint8_t b[4] = {(uint8_t)u, (uint8_t)(u >> 8), (uint8_t)(u >> 16), (uint8_t)(u >> 24)};
            crc = bd_crc16(b, 4, crc);
        }
    CHECK(bd_traj_end(&g_traj, 4, crc, &d) == BD_ERR_OK && g_traj.valid, "end with the knots' CRC");
    CHECK(NEAR(bd_traj_duration(&g_traj), 0.3, 1e-7), "duration of a knot trajectory");
    float x[6], u[2], K[2][6];
    bd_traj_sample_tvlqr(&g_traj, 0.15f, x, u, K);
    CHECK(NEAR(x[2], 1.0 + 0.15, 1e-6) && NEAR(u[0], 1.0, 1e-6) && NEAR(K[1][5], 11.0 + 10.0, 1e-4),
          "x* linear, u*, K of the interval's first knot: %g %g %g", x[2], u[0], K[1][5]);
    bd_traj_sample_tvlqr(&g_traj, 0.3f, x, u, K);
    CHECK(NEAR(x[0], 0.3, 1e-6) && NEAR(u[0], 3.0, 1e-6), "at the last knot: its values");
    bd_traj_sample_tvlqr(&g_traj, 9.0f, x, u, K);
    CHECK(NEAR(x[5], 2.8, 1e-6) && NEAR(K[0][0], 30.0, 1e-4), "after the last knot: its values");
    bd_traj_sample_tvlqr(&g_traj, 0.0f, x, u, K);
    CHECK(NEAR(x[1], 0.5, 1e-7) && u[0] == 0.0f, "cursor rewinds to the first knot");
    CHECK(bd_traj_begin(&g_traj, 4, 0, &d) == BD_ERR_OK && bd_traj_knots(&g_traj, 0, 1, k, &d) == BD_ERR_NO_TRAJECTORY,
          "knots refused on a point upload");
}


/* TRAJ_PATCH on the stored knots: the patch points land on their knots, the knots in between are linear in time
 * between two patch points (checked in double precision), t and K of every knot stay bit for bit, and a bad
 * patch (structure, values, passed knots) is refused whole with its documented NACK code and detail */
static void test_traj_patch(void)
{
    uint32_t d = 0;
    const int n = 12;
    bd_knot_t k[2];
    bd_patch_point_t pp[BD_MAX_PATCH_POINTS];
    bd_patch_point_t one;
    memset(&one, 0, sizeof one);
    CHECK(bd_traj_begin(&g_traj, (uint16_t)n, BD_TRAJ_FLAG_TVLQR, &d) == BD_ERR_OK, "begin");
    CHECK(bd_traj_patch(&g_traj, 0, 0, 1, 1, &one, &d) == BD_ERR_NO_TRAJECTORY, "no patch during an upload");
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i += 2) {
        /* non-uniform knot times: the interpolation weights are the times', not the indices' */
        mkknot(&k[0], 0.005f * (float)(i * i) + 0.02f * (float)i);
        mkknot(&k[1], 0.005f * (float)((i + 1) * (i + 1)) + 0.02f * (float)(i + 1));
        CHECK(bd_traj_knots(&g_traj, (uint16_t)i, 2, k, &d) == BD_ERR_OK, "knots %d", i);
        for (int a = 0; a < 2; a++)
            for (int j = 0; j < BD_KNOT_FLOATS; j++) {
                uint32_t u;
                memcpy(&u, &k[a].v[j], 4);
                const uint8_t b[4] = {(uint8_t)u, (uint8_t)(u >> 8), (uint8_t)(u >> 16), (uint8_t)(u >> 24)};
                crc = bd_crc16(b, 4, crc);
            }
    }
    CHECK(bd_traj_end(&g_traj, (uint16_t)n, crc, &d) == BD_ERR_OK && !g_traj.patched, "end");
    static bd_knot_ref_t ref0[12];
    static bd_knot_gain_t gain0[12];
    memcpy(ref0, g_traj.tv.ref, sizeof ref0);
    memcpy(gain0, g_traj.tv.gain, sizeof gain0);
    for (int j = 0; j < BD_MAX_PATCH_POINTS; j++)
        for (int c = 0; c < BD_PATCH_FLOATS; c++) pp[j].v[c] = 0.25f * (float)(c + 1) - 0.5f * (float)j + 0.125f;
    /* refusals: nothing changes */
    CHECK(bd_traj_patch(&g_traj, 0, 12, 1, 1, pp, &d) == BD_ERR_RANGE && d == 0, "first_knot beyond the knots");
    CHECK(bd_traj_patch(&g_traj, 0, 0, 0, 2, pp, &d) == BD_ERR_RANGE && d == 1, "stride 0");
    CHECK(bd_traj_patch(&g_traj, 0, 2, 4, 4, pp, &d) == BD_ERR_RANGE && d == 2, "2 + 3 x 4 = 14 beyond knot 11");
    CHECK(bd_traj_patch(&g_traj, 0, 0, 1, BD_MAX_PATCH_POINTS + 1, pp, &d) == BD_ERR_RANGE && d == 2, "8 points");
    pp[2].v[4] = NAN;
    CHECK(bd_traj_patch(&g_traj, 0, 1, 3, 3, pp, &d) == BD_ERR_NOT_FINITE && d == 3 + 8 * 2 + 4, "NaN v2* (%u)", d);
    pp[2].v[4] = 31.0f;
    CHECK(bd_traj_patch(&g_traj, 0, 1, 3, 3, pp, &d) == BD_ERR_RANGE && d == 3 + 8 * 2 + 4, "|v*| > 30 (%u)", d);
    pp[2].v[4] = 0.5f;
    pp[1].v[6] = -10.5f;
    CHECK(bd_traj_patch(&g_traj, 0, 1, 3, 3, pp, &d) == BD_ERR_RANGE && d == 3 + 8 + 6, "|u*| > 10 (%u)", d);
    pp[1].v[6] = 0.5f;
    pp[0].v[2] = -7.5f;
    CHECK(bd_traj_patch(&g_traj, 0, 1, 3, 3, pp, &d) == BD_ERR_RANGE && d == 3 + 2, "|q*| > 7 (%u)", d);
    pp[0].v[2] = 0.5f;
    CHECK(bd_traj_patch(&g_traj, 5, 4, 2, 3, pp, &d) == BD_ERR_PATCH_PAST && d == 5, "knot 4 passed: detail 5");
    CHECK(memcmp(ref0, g_traj.tv.ref, sizeof ref0) == 0 && !g_traj.patched, "a refused patch changes nothing");
    /* knots 3, 6, 9 := pp[0..2]; 4, 5, 7, 8 linear in time between them */
    CHECK(bd_traj_patch(&g_traj, 3, 3, 3, 3, pp, &d) == BD_ERR_OK && g_traj.patched, "patch 3, 6, 9");
    CHECK(memcmp(gain0, g_traj.tv.gain, sizeof gain0) == 0, "K of every knot unchanged");
    int ok = 1;
    for (int i = 0; i < n; i++) {
        ok = ok && g_traj.tv.ref[i].v[BD_K_T] == ref0[i].v[BD_K_T];
        for (int c = 0; c < BD_PATCH_FLOATS; c++) {
            double want = ref0[i].v[BD_K_X + c];
            if (i >= 3 && i <= 9) {
                int j = (i - 3) / 3, a = 3 + 3 * j, b = a + 3;
                if (i == a) {
                    want = pp[j].v[c];
                } else {
                    double w = ((double)ref0[i].v[BD_K_T] - ref0[a].v[BD_K_T]) / ((double)ref0[b].v[BD_K_T] - ref0[a].v[BD_K_T]);
                    want = pp[j].v[c] + w * ((double)pp[j + 1].v[c] - pp[j].v[c]);
                }
            }
            if (!NEAR(g_traj.tv.ref[i].v[BD_K_X + c], want, 1e-6)) {
                ok = 0;
                fprintf(stderr, "knot %d value %d: %g, want %g\n", i, c, g_traj.tv.ref[i].v[BD_K_X + c], want);
            }
        }
    }
    CHECK(ok, "patched knots: the points, linear in time between them; t and the other knots unchanged");
    float x[6], u[2], K[2][6];
    bd_traj_sample_tvlqr(&g_traj, g_traj.tv.ref[6].v[BD_K_T], x, u, K);
    CHECK(x[0] == pp[1].v[0] && u[1] == pp[1].v[7] && memcmp(K, gain0[6].K, sizeof K) == 0,
          "the swing samples the patched x*, u* with the uploaded K");
    CHECK(bd_traj_patch(&g_traj, 0, 11, 200, 1, pp, &d) == BD_ERR_OK, "a single point at the last knot");
    bd_point_t pt;
    mkpoint(&pt, 0.0f);
    CHECK(bd_traj_begin(&g_traj, 4, 0, &d) == BD_ERR_OK && bd_traj_chunk(&g_traj, 0, 1, &pt, &d) == BD_ERR_OK, "points");
    g_traj.valid = 1;
    CHECK(bd_traj_patch(&g_traj, 0, 0, 1, 1, pp, &d) == BD_ERR_NO_TRAJECTORY, "no patch of tracking points");
    bd_traj_reset(&g_traj);
}

/* ------------------------------------------------------------------ firmware in a closed loop */

static bd_fw_t g_fw;
static uint8_t g_host_seq;

typedef struct {
    float q[3], v[3];
} plant_t;

static void host_send(bd_msg_t *m)
{
    uint8_t buf[BD_MAX_FRAME_ENCODED + 2];
    m->seq = ++g_host_seq;
    size_t n = bd_encode(m, buf, sizeof buf);
    bd_fw_rx(&g_fw, buf, n);
}

#define MAXF 4096
static bd_msg_t g_rxm[MAXF];
static int g_nrx;
static bd_rx_t g_hrx;

static void host_collect(void)
{
    uint8_t buf[512];
    size_t n;
    while ((n = bd_fw_tx_pop(&g_fw, buf, sizeof buf)) > 0) {
        const uint8_t *p = buf;
        while (n > 0) {
            int fl;
            size_t used = bd_rx_push(&g_hrx, p, n, &fl);
            if (fl > 0 && g_nrx < MAXF && bd_decode(g_hrx.buf, (size_t)fl, &g_rxm[g_nrx]) == BD_DEC_OK) g_nrx++;
            p += used;
            n -= used;
        }
    }
}

static int last_reply(uint8_t *code, uint32_t *detail)
{
    host_collect();
    for (int i = g_nrx - 1; i >= 0; i--) {
        if (g_rxm[i].type == BD_MSG_ACK) {
            *code = 0;
            return g_rxm[i].u.ack.acked_seq;
        }
        if (g_rxm[i].type == BD_MSG_NACK) {
            *code = g_rxm[i].u.nack.code;
            if (detail) *detail = g_rxm[i].u.nack.detail;
            return g_rxm[i].u.nack.acked_seq;
        }
    }
    *code = 0xFF;
    return -1;
}

static int count_type(uint8_t type)
{
    int c = 0;
    for (int i = 0; i < g_nrx; i++) c += g_rxm[i].type == type;
    return c;
}

static uint32_t g_tick;
static float g_qdd[3]; /* the plant's accelerations over the last tick (what the accelerometer feels) */

static void plant_sensors(const plant_t *pl, int holding, bd_sensors_t *s)
{
    memset(s, 0, sizeof *s);
    s->tick = g_tick;
    bd_joints_to_motors(holding, pl->q[1], pl->q[2], pl->v[1], pl->v[2], s->motor_angle, s->motor_speed);
    float y[3]; /* the body IMU: rate and specific force, the swing's own accelerations included */
    bd_imu_predict(pl->q, pl->v, g_qdd, y);
    s->gyro = y[0];
    s->accel[0] = y[1];
    s->accel[1] = y[2];
    s->motor_temp[0] = s->motor_temp[1] = 30.0f;
}

static bd_actuators_t g_act;
static uint32_t g_sensor_status;
static float g_plan_robot[BD_ROBOT_FLOATS]; /* the robot upload_swing's TRAJ_BEGIN names (default: paper's) */
static int g_plan_robot_set;
/* a sensor glitch: reading g_glitch_index (0..8, as in firmware.c's implausible_reading) is replaced by
 * g_glitch_value while g_glitch_on */
static int g_glitch_on, g_glitch_index;
static float g_glitch_value;

static void apply_glitch(bd_sensors_t *s)
{
    if (!g_glitch_on) return;
    float *r[9] = {&s->motor_angle[0], &s->motor_angle[1], &s->motor_speed[0], &s->motor_speed[1], &s->gyro,
                   &s->accel[0], &s->accel[1], &s->motor_temp[0], &s->motor_temp[1]};
    *r[g_glitch_index] = g_glitch_value;
}

/* one tick: firmware step, then the plant (pinned at the holding bar) integrates 1 ms */
static void tick(plant_t *pl)
{
    bd_sensors_t s;
    bd_robot_t r;
    bd_robot_default(&r);
    plant_sensors(pl, g_fw.holding_hand, &s);
    s.status = g_sensor_status;
    apply_glitch(&s);
    bd_fw_step(&g_fw, &s, &g_act);
    bd_fw_background(&g_fw); /* as main.c: the background's slice after the step */
    float u[2] = {0, 0}, qdd[3];
    if (g_act.motor_enable) { /* motor torques back to joint torques: tau_h = -tau2, tau_s = tau3 */
        u[0] = -g_act.motor_torque[g_fw.holding_hand];
        u[1] = g_act.motor_torque[1 - g_fw.holding_hand];
    }
    if (g_act.gripper_close[0] && g_act.gripper_close[1] && g_fw.mode != BD_MODE_SWING) {
        /* both hands on their bars (the rig before a release, or after a catch): the robot hangs still */
        for (int i = 0; i < 3; i++) pl->v[i] = g_qdd[i] = 0.0f;
        g_tick++;
        return;
    }
    for (int sub = 0; sub < 4; sub++) {
        accel(&r, pl->q, pl->v, u, qdd);
        for (int i = 0; i < 3; i++) {
            pl->v[i] += 0.25e-3f * qdd[i];
            pl->q[i] += 0.25e-3f * pl->v[i];
        }
    }
    for (int i = 0; i < 3; i++) g_qdd[i] = qdd[i];
    g_tick++;
}

static void run(plant_t *pl, int ms, int heartbeat)
{
    for (int k = 0; k < ms; k++) {
        if (heartbeat && k % 100 == 0) {
            bd_msg_t m = {.type = BD_MSG_HEARTBEAT};
            host_send(&m);
        }
        tick(pl);
    }
    host_collect();
}

static void fw_restart(plant_t *pl)
{
    g_nrx = 0;
    g_host_seq = 0;
    g_tick = 0;
    g_sensor_status = 0;
    g_glitch_on = 0;
    g_plan_robot_set = 0;
    bd_rx_init(&g_hrx);
    bd_fw_init(&g_fw, BD_RESET_POWER_ON, 0);
    /* hanging from two bars 0.3 m apart: q0 = [-theta, 0, 2 theta - 2 pi] */
    float th = asinf(0.3f / (2 * 0.3098f));
    plant_t p0 = {{-th, 0.0f, 2 * th - 6.2831853f}, {0, 0, 0}};
    *pl = p0;
}

/* the robot of robot_params.h as it travels in HELLO and TRAJ_BEGIN */
static void default_robot_wire(float w[BD_ROBOT_FLOATS])
{
    bd_robot_t r;
    bd_robot_default(&r);
    const float v[BD_ROBOT_FLOATS] = {r.L, r.Lb, r.ma, r.mb, r.Ia, r.Ib, r.g};
    memcpy(w, v, sizeof v);
}


static void upload_swing(float T, int n)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_BEGIN;
    m.u.traj_begin.n_points = (uint16_t)n;
    if (g_plan_robot_set)
        memcpy(m.u.traj_begin.robot, g_plan_robot, sizeof g_plan_robot);
    else
        default_robot_wire(m.u.traj_begin.robot);
    host_send(&m);
    float th = asinf(0.3f / (2 * 0.3098f));
    uint16_t crc = 0xFFFF;
    for (int i = 0; i < n; i += 4) {
        memset(&m, 0, sizeof m);
        m.type = BD_MSG_TRAJ_CHUNK;
        m.u.traj_chunk.first_index = (uint16_t)i;
        m.u.traj_chunk.count = (uint8_t)(n - i < 4 ? n - i : 4);
        for (int j = 0; j < m.u.traj_chunk.count; j++) {
            float t = T * (float)(i + j) / (float)(n - 1), x = t / T;
            float sm = x * x * (3 - 2 * x), dsm = 6 * x * (1 - x) / T;
            bd_point_t *p = &m.u.traj_chunk.points[j];
            memset(p, 0, sizeof *p);
            p->v[0] = t;
            p->v[1] = -th + 2 * th * sm;
            p->v[2] = 0.0f;
            p->v[3] = (2 * th - 6.2831853f) + (6.2831853f - 4 * th) * sm;
            p->v[4] = 2 * th * dsm;
            p->v[6] = (6.2831853f - 4 * th) * dsm;
            uint8_t b[BD_POINT_SIZE];
            for (int k = 0; k < BD_POINT_FLOATS; k++) memcpy(b + 4 * k, &p->v[k], 4);
            crc = bd_crc16(b, sizeof b, crc);
        }
        host_send(&m);
    }
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_END;
    m.u.traj_end.n_points = (uint16_t)n;
    m.u.traj_end.crc = crc;
    host_send(&m);
}

static void hello_robot(const float robot[BD_ROBOT_FLOATS])
{
    bd_msg_t m = {.type = BD_MSG_HELLO};
    m.u.hello.version = BD_PROTOCOL_VERSION;
    memcpy(m.u.hello.robot, robot, sizeof m.u.hello.robot);
    host_send(&m);
}

static void hello(void)
{
    float w[BD_ROBOT_FLOATS];
    default_robot_wire(w);
    hello_robot(w);
}

static void test_session(void)
{
    plant_t pl;
    uint8_t code;
    uint32_t detail = 0;
    fw_restart(&pl);
    host_collect();
    CHECK(count_type(BD_MSG_BOOT) == 1, "BOOT frame at start");
    /* no session yet */
    bd_msg_t m = {.type = BD_MSG_GRIPPER};
    m.u.gripper.hand = 1;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_NO_SESSION, "no session: %d", code);
    /* wrong version */
    m.type = BD_MSG_HELLO;
    m.u.hello.version = 9;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_VERSION && detail == BD_PROTOCOL_VERSION && !g_fw.session, "bad version");
    hello();
    host_collect();
    CHECK(count_type(BD_MSG_HELLO_REPLY) == 1 && g_fw.session && !(g_fw.faults & BD_FAULT_RESET), "hello");
    run(&pl, 50, 1);
    CHECK(count_type(BD_MSG_TELEMETRY) >= 5, "telemetry at 100 Hz: %d", count_type(BD_MSG_TELEMETRY));
    /* sequence: a duplicate gets the same reply again, an older one a NACK */
    m.type = BD_MSG_CONFIG;
    m.u.config.telemetry_period_ms = 10;
    m.u.config.link_timeout_ms = 500;
    host_send(&m);
    int acks = (host_collect(), count_type(BD_MSG_ACK));
    g_host_seq--;
    host_send(&m);
    host_collect();
    CHECK(count_type(BD_MSG_ACK) == acks + 1, "duplicate re-acknowledged");
    g_host_seq -= 3;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_SEQUENCE, "old seq refused: %d", code);
    g_host_seq += 3;
    m.u.config.link_timeout_ms = 20;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 1, "config range");
    /* commands that need a trajectory */
    m.type = BD_MSG_MOVE_TO_INITIAL;
    m.u.move_to_initial.duration_s = 0.5f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_NO_TRAJECTORY, "move needs a trajectory");
    m.type = BD_MSG_START_SWING;
    m.u.start_swing.alpha = 0;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_BAD_MODE, "start needs READY");
    /* unsafe gripper opening: only hand 1 may open while hand 0 holds, never both */
    m.type = BD_MSG_GRIPPER;
    m.u.gripper.hand = 1;
    m.u.gripper.close = 0;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0, "open hand 1 while hand 0 holds");
    run(&pl, 150, 1);
    m.u.gripper.hand = 0;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_UNSAFE, "refuses to open the last holding hand");
    m.u.gripper.hand = 1;
    m.u.gripper.close = 1;
    host_send(&m);
    run(&pl, 150, 1);
    CHECK(bd_fw_gripper_state(&g_fw, 1) == BD_GRIP_CLOSED, "closed again");

    /* upload, move, swing */
    upload_swing(0.6f, 61);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.traj.valid, "upload ok (%d)", code);
    m.type = BD_MSG_MOVE_TO_INITIAL;
    m.u.move_to_initial.duration_s = 0.3f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    run(&pl, 200, 1);
    CHECK(g_fw.mode == BD_MODE_HOMING, "homing");
    run(&pl, 200, 1);
    CHECK(g_fw.mode == BD_MODE_READY, "ready: mode %d", g_fw.mode);
    m.type = BD_MSG_START_SWING;
    m.u.start_swing.alpha = 0.0f;
    m.u.start_swing.catch_lead_s = 0.05f;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0, "start swing: %d", code);
    run(&pl, 10, 1);
    CHECK(g_fw.mode == BD_MODE_SWING && bd_fw_gripper_state(&g_fw, 1) == BD_GRIP_OPENING, "swing, hand released (mode %d, faults 0x%x, q1 %g v1 %g)", g_fw.mode, g_fw.faults, (double)g_fw.q[0], (double)g_fw.v[0]);
    m.type = BD_MSG_GRIPPER;
    m.u.gripper.hand = 0;
    m.u.gripper.close = 0;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_UNSAFE, "no gripper commands during a swing");
    run(&pl, 700, 1);
    CHECK(g_fw.mode == BD_MODE_HOLD, "hold after the swing: %d", g_fw.mode);
    CHECK(g_act.gripper_close[0] && g_act.gripper_close[1], "both grippers closed after the catch");
    CHECK(count_type(BD_MSG_EVENT) >= 3, "events");
    float pd[2], r_q[3] = {pl.q[0], pl.q[1], pl.q[2]};
    bd_robot_t r;
    bd_robot_default(&r);
    bd_fk(&r, r_q, pd);
    printf("  closed-loop run of a naive (not dynamically planned) reference: final hand at (%.3f, %.3f)\n", pd[0], pd[1]);
}

static void session_to_swing(plant_t *pl)
{
    fw_restart(pl);
    hello();
    upload_swing(0.6f, 61);
    bd_msg_t m = {.type = BD_MSG_MOVE_TO_INITIAL};
    m.u.move_to_initial.duration_s = 0.2f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    run(pl, 300, 1);
}

static void start_swing(void)
{
    bd_msg_t m = {.type = BD_MSG_START_SWING};
    host_send(&m);
}


/* a TVLQR swing of n knots over T s: the smoothstep of upload_swing as x*, u* = 0, a joint PD as K */
static void upload_knots_flags(float T, int n, uint8_t flags);
static void upload_knots(float T, int n) { upload_knots_flags(T, n, BD_TRAJ_FLAG_TVLQR); }
static void upload_knots_flags(float T, int n, uint8_t flags)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_BEGIN;
    m.u.traj_begin.n_points = (uint16_t)n;
    m.u.traj_begin.flags = flags;
    default_robot_wire(m.u.traj_begin.robot);
    host_send(&m);
    float th = asinf(0.3f / (2 * 0.3098f));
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
            v[BD_K_K + 1] = -3.0f; /* tau2 = -3 (q2 - q2*) - 0.3 (v2 - v2*) */
            v[BD_K_K + 4] = -0.3f;
            v[BD_K_K + 6 + 2] = -3.0f;
            v[BD_K_K + 6 + 5] = -0.3f;
            uint8_t b[BD_KNOT_SIZE];
            for (int k = 0; k < BD_KNOT_FLOATS; k++) memcpy(b + 4 * k, &v[k], 4);
            crc = bd_crc16(b, sizeof b, crc);
        }
        host_send(&m);
    }
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_END;
    m.u.traj_end.n_points = (uint16_t)n;
    m.u.traj_end.crc = crc;
    host_send(&m);
}

static void send_patch(uint16_t first, uint8_t stride, uint8_t count, const bd_patch_point_t *pts)
{
    bd_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = BD_MSG_TRAJ_PATCH;
    m.u.traj_patch.first_knot = first;
    m.u.traj_patch.stride = stride;
    m.u.traj_patch.count = count;
    memcpy(m.u.traj_patch.points, pts, count * sizeof *pts);
    host_send(&m);
}

/* TRAJ_PATCH through the protocol: the modes it is accepted in, the knots a running swing has passed, the gains
 * it never touches, the one swing a patched trajectory serves, and its BAD_LENGTH detail */
static void test_patch_session(void)
{
    plant_t pl;
    uint8_t code;
    uint32_t detail = 0;
    bd_patch_point_t pp[3];
    static bd_knot_gain_t gain0[61];
    fw_restart(&pl);
    hello();
    upload_swing(0.6f, 61);
    memset(pp, 0, sizeof pp);
    send_patch(1, 1, 1, pp);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_NO_TRAJECTORY, "no patch of tracking points: %d", code);
    upload_knots(0.6f, 61);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.traj.valid && bd_traj_is_tvlqr(&g_fw.traj), "TVLQR upload (%d)", code);
    memcpy(gain0, g_fw.traj.tv.gain, sizeof gain0);
    send_patch(1, 1, 1, pp);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_MODE && detail == BD_MODE_IDLE, "no patch in IDLE: %d", code);
    bd_msg_t m = {.type = BD_MSG_MOVE_TO_INITIAL};
    m.u.move_to_initial.duration_s = 0.2f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    run(&pl, 300, 1);
    CHECK(g_fw.mode == BD_MODE_READY, "ready: %d", g_fw.mode);
    for (int j = 0; j < 3; j++) memcpy(pp[j].v, &g_fw.traj.tv.ref[20 + 5 * j].v[BD_K_X], sizeof pp[j].v);
    send_patch(20, 5, 3, pp);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.traj.patched, "a patch before the swing (READY): %d", code);
    start_swing();
    last_reply(&code, NULL);
    CHECK(code == 0, "a patched trajectory swings once: %d", code);
    run(&pl, 150, 1);
    /* 150 ticks from t = 0: the last step ran t = 0.149 s, in the interval of knot 14 (10 ms apart) */
    CHECK(g_fw.mode == BD_MODE_SWING && g_fw.traj.cursor == 14, "in the swing at knot %u", g_fw.traj.cursor);
    static bd_knot_ref_t ref0[61];
    memcpy(ref0, g_fw.traj.tv.ref, sizeof ref0);
    send_patch(14, 2, 3, pp);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_PATCH_PAST && detail == 15, "the running knot is passed: %d, detail %u", code, detail);
    CHECK(memcmp(ref0, g_fw.traj.tv.ref, sizeof ref0) == 0, "a refused patch changes nothing");
    for (int j = 0; j < 3; j++) {
        memcpy(pp[j].v, &ref0[15 + 2 * j].v[BD_K_X], sizeof pp[j].v);
        pp[j].v[1] += 0.01f; /* q2* 10 mrad further */
    }
    send_patch(15, 2, 3, pp);
    last_reply(&code, NULL);
    CHECK(code == 0 && NEAR(g_fw.traj.tv.ref[16].v[BD_K_X + 1], ref0[16].v[BD_K_X + 1] + 0.01, 1e-6),
          "the next knots patched during the swing (%d)", code);
    CHECK(memcmp(gain0, g_fw.traj.tv.gain, sizeof gain0) == 0, "no gain changed by any patch");
    run(&pl, 600, 1);
    CHECK(g_fw.mode == BD_MODE_HOLD, "hold after the swing: %d", g_fw.mode);
    send_patch(50, 1, 1, pp);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_MODE && detail == BD_MODE_HOLD, "no patch in HOLD: %d", code);
    m.type = BD_MSG_MOVE_TO_INITIAL;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_NO_TRAJECTORY && detail == 1, "a patched trajectory is not homed again: %d", code);
    upload_knots(0.6f, 61);
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0 && !g_fw.traj.patched, "after a new upload it is (%d)", code);
    /* a patch of the wrong length: BAD_LENGTH with the length of a one-point patch */
    uint8_t body[2 + 4 + 2 * BD_PATCH_POINT_SIZE + 2], enc[BD_MAX_FRAME_ENCODED + 2];
    memset(body, 0, sizeof body);
    body[0] = BD_MSG_TRAJ_PATCH;
    body[1] = ++g_host_seq;
    body[4] = 1;
    body[5] = 3; /* three points announced, two sent */
    uint16_t crc = bd_crc16(body, sizeof body - 2, 0xFFFF);
    body[sizeof body - 2] = (uint8_t)crc;
    body[sizeof body - 1] = (uint8_t)(crc >> 8);
    size_t ne = bd_cobs_encode(body, sizeof body, enc);
    enc[ne++] = 0;
    bd_fw_rx(&g_fw, enc, ne);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_LENGTH && detail == 4 + BD_PATCH_POINT_SIZE, "bad patch length: %d %u", code, detail);
}

/* the TVLQR law of the uploaded knots at the last step's swing time and estimate (firmware.c's tvlqr_step) */
static void uploaded_law(float tau[2])
{
    float xr[6], ur[2], K[2][6];
    const float t = (float)(g_fw.swing_k - 1) * g_fw.dt;
    bd_traj_sample_tvlqr_at(&g_fw.traj, t, xr, ur, K);
    const float xh[6] = {g_fw.q[0], g_fw.q[1], g_fw.q[2], g_fw.v[0], g_fw.v[1], g_fw.v[2]};
    for (int i = 0; i < 2; i++) {
        float u = ur[i];
        for (int j = 0; j < 6; j++) u += K[i][j] * (xh[j] - xr[j]);
        tau[i] = fmaxf(-g_fw.pid.tau_max, fminf(g_fw.pid.tau_max, u));
    }
}

/* a swing with the onboard MPC (TRAJ_FLAG_MPC), the background solve stalled by `stall` ticks (the test hook) */
static void mpc_swing(plant_t *pl, uint32_t stall, int ms)
{
    uint8_t code;
    fw_restart(pl);
    hello();
    upload_knots_flags(0.6f, 61, BD_TRAJ_FLAG_TVLQR | BD_TRAJ_FLAG_MPC);
    last_reply(&code, NULL);
    CHECK(code == 0 && (g_fw.traj.flags & BD_TRAJ_FLAG_MPC), "MPC upload (%d)", code);
    bd_msg_t m = {.type = BD_MSG_MOVE_TO_INITIAL};
    m.u.move_to_initial.duration_s = 0.2f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    run(pl, 300, 1);
    start_swing();
    g_fw.mpc.test_stall_ticks = stall;
    g_nrx = 0;
    run(pl, ms, 1);
}

/* The onboard MPC's schedule: a re-plan every 50 ms, its law due 40 ms later; solved in the background (in
 * slices after each step) its law runs; stalled past the deadline (the injected overrun) the step runs the
 * uploaded TVLQR, torque for torque, and reports MPC_LATE. */
static void test_onboard_mpc_schedule(void)
{
    plant_t pl;
    float tv[2];
    mpc_swing(&pl, 0, 300);
    CHECK(g_fw.mode == BD_MODE_SWING && g_fw.mpc.enabled, "an MPC swing (mode %d)", g_fw.mode);
    CHECK(g_fw.mpc.solves >= 5 && g_fw.mpc.late == 0 && g_fw.mpc.failed == 0 && g_fw.mpc_law.n > 0,
          "re-plans in time: %u solved, %u late, %u failed", g_fw.mpc.solves, g_fw.mpc.late, g_fw.mpc.failed);
    uploaded_law(tv);
    CHECK(fabsf(tv[0] - g_fw.tau[0]) + fabsf(tv[1] - g_fw.tau[1]) > 1e-4f,
          "the re-plan's law runs, not the uploaded one: %g %g vs %g %g", (double)g_fw.tau[0], (double)g_fw.tau[1],
          (double)tv[0], (double)tv[1]);
    run(&pl, 400, 1);
    CHECK(g_fw.mode == BD_MODE_HOLD && count_type(BD_MSG_EVENT) >= 3, "the MPC swing ends in HOLD (%d)", g_fw.mode);

    mpc_swing(&pl, 1000, 300); /* every solve stalled beyond its deadline */
    CHECK(g_fw.mpc.solves == 0 && g_fw.mpc.late >= 5 && g_fw.mpc_law.n == 0, "all late: %u solved, %u late",
          g_fw.mpc.solves, g_fw.mpc.late);
    uploaded_law(tv);
    CHECK(tv[0] == g_fw.tau[0] && tv[1] == g_fw.tau[1], "late: the uploaded TVLQR runs: %g %g vs %g %g",
          (double)g_fw.tau[0], (double)g_fw.tau[1], (double)tv[0], (double)tv[1]);
    int late_events = 0;
    for (int i = 0; i < g_nrx; i++)
        late_events += g_rxm[i].type == BD_MSG_EVENT && g_rxm[i].u.event.code == BD_EVT_MPC_LATE;
    CHECK(late_events == g_fw.mpc.late, "each late re-plan is an MPC_LATE event: %d of %u", late_events,
          g_fw.mpc.late);

    mpc_swing(&pl, 5, 300); /* stalled, but the solve (about 30 slices at the start) still meets its deadline */
    CHECK(g_fw.mpc.solves >= 5 && g_fw.mpc.late == 0, "a stall inside the deadline: %u solved, %u late",
          g_fw.mpc.solves, g_fw.mpc.late);
}

static void test_faults(void)
{
    plant_t pl;
    uint8_t code;
    /* link lost while READY: fault, torques ramp to zero, grippers untouched */
    session_to_swing(&pl);
    CHECK(g_fw.mode == BD_MODE_READY, "ready");
    run(&pl, 390, 0); /* the last heartbeat was 100 ms ago: 490 ms of silence */
    CHECK(g_fw.mode == BD_MODE_READY, "still ready before the timeout");
    run(&pl, 20, 0);
    CHECK(g_fw.mode == BD_MODE_FAULT && (g_fw.faults & BD_FAULT_LINK_LOST) && g_fw.ramp_active, "link lost -> fault");
    float t0 = fabsf(g_fw.tau[0]) + fabsf(g_fw.tau[1]);
    run(&pl, 100, 0);
    float t1 = fabsf(g_fw.tau[0]) + fabsf(g_fw.tau[1]);
    CHECK(t1 <= t0 + 1e-6f, "ramping down");
    run(&pl, 120, 0);
    CHECK(g_fw.tau[0] == 0.0f && g_fw.tau[1] == 0.0f && !g_act.motor_enable, "torques reached zero, motors off");
    CHECK(g_act.gripper_close[0] && g_act.gripper_close[1], "a fault never opens a gripper");
    CHECK(count_type(BD_MSG_EVENT) >= 1, "fault reported");
    /* gripper open refused in FAULT, fault cleared by CLEAR_FAULT */
    bd_msg_t m = {.type = BD_MSG_GRIPPER};
    m.u.gripper.hand = 1;
    m.u.gripper.close = 0;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_UNSAFE, "no gripper opening in fault");
    m.type = BD_MSG_CLEAR_FAULT;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.mode == BD_MODE_IDLE && g_fw.faults == 0, "fault cleared");

    /* link lost mid-swing: the swing completes its catch, then the fault takes over */
    session_to_swing(&pl);
    start_swing();
    run(&pl, 100, 1);
    run(&pl, 700, 0);
    CHECK(g_fw.faults & BD_FAULT_LINK_LOST, "link loss latched");
    CHECK(g_fw.mode == BD_MODE_FAULT, "fault after the swing: mode %d", g_fw.mode);
    CHECK(g_act.gripper_close[1] && g_act.gripper_close[0], "the catch happened (swing gripper closed)");
    int swing_done = 0, fault_evt = 0;
    for (int i = 0; i < g_nrx; i++)
        if (g_rxm[i].type == BD_MSG_EVENT) {
            if (g_rxm[i].u.event.code == BD_EVT_SWING_DONE) swing_done = i;
            if (g_rxm[i].u.event.code == 0) fault_evt = i;
        }
    CHECK(fault_evt > 0 && swing_done > fault_evt, "fault raised during the swing, swing done after it");

    /* a sensor fault mid-swing stops at once, the holding gripper stays closed */
    session_to_swing(&pl);
    start_swing();
    run(&pl, 100, 1);
    g_sensor_status = BD_SENSOR_MOTOR_TIMEOUT_L;
    run(&pl, 5, 1);
    CHECK(g_fw.mode == BD_MODE_FAULT && (g_fw.faults & BD_FAULT_MOTOR_FEEDBACK), "motor feedback lost -> fault");
    CHECK(g_act.gripper_close[0], "holding gripper stays closed");
    m.type = BD_MSG_CLEAR_FAULT;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_FAULT_ACTIVE, "cannot clear while the condition persists");
    g_sensor_status = 0;

    /* STOP during a swing (not immediate) waits for the catch */
    session_to_swing(&pl);
    start_swing();
    run(&pl, 100, 1);
    m.type = BD_MSG_STOP;
    m.u.stop.immediate = 0;
    host_send(&m);
    run(&pl, 50, 1);
    CHECK(g_fw.mode == BD_MODE_SWING, "safe stop lets the swing finish");
    run(&pl, 600, 1);
    CHECK(g_fw.mode == BD_MODE_IDLE && g_act.gripper_close[1], "idle after the catch");

    /* state out of range (plausible readings, impossible joint angle) */
    session_to_swing(&pl);
    pl.q[1] = 13.0f;
    run(&pl, 2, 1);
    CHECK(g_fw.mode == BD_MODE_FAULT && (g_fw.faults & BD_FAULT_STATE_RANGE), "|q2| > 12.6 rad -> fault");
    CHECK(isfinite(g_act.motor_torque[0]) && isfinite(g_act.motor_torque[1]), "torques stay finite");

    /* an MCU reset: BOOT again, RESET flag, session gone */
    plant_t p2;
    fw_restart(&p2);
    bd_fw_init(&g_fw, BD_RESET_WATCHDOG, 1);
    host_collect();
    m.type = BD_MSG_HEARTBEAT;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == BD_ERR_NO_SESSION && (g_fw.faults & BD_FAULT_RESET), "after a reset: no session, reset flag");

    /* corrupted and oversized frames are counted, not answered */
    fw_restart(&p2);
    hello();
    uint8_t junk[600];
    for (size_t i = 0; i < sizeof junk; i++) junk[i] = (uint8_t)(i % 255 + 1); /* no delimiter */
    bd_fw_rx(&g_fw, junk, sizeof junk);
    uint8_t z = 0;
    bd_fw_rx(&g_fw, &z, 1);
    uint8_t bad[] = {0x03, 0x02, 0x05, 0x01, 0x00};
    bd_fw_rx(&g_fw, bad, sizeof bad);
    CHECK(g_fw.rx_errors == 2, "rx errors counted: %u", g_fw.rx_errors);
}

/* One glitch of reading `index` with value `value` while READY (swing = 0) or mid-swing (swing = 1): a latched
 * SENSOR fault at once, torques finite and ramping, the holding gripper closed; CLEAR_FAULT is refused while
 * the glitch lasts, accepted after it, and the estimator then starts again from the accelerometer. */
static void sensor_glitch_case(int index, float value, int swing, const char *what)
{
    plant_t pl;
    uint8_t code;
    uint32_t detail = 0;
    session_to_swing(&pl);
    CHECK(g_fw.mode == BD_MODE_READY, "%s: ready", what);
    if (swing) {
        start_swing();
        run(&pl, 100, 1);
        CHECK(g_fw.mode == BD_MODE_SWING, "%s: swinging", what);
    }
    int holding = g_fw.holding_hand;
    g_glitch_on = 1;
    g_glitch_index = index;
    g_glitch_value = value;
    run(&pl, 3, 1);
    CHECK(g_fw.mode == BD_MODE_FAULT && (g_fw.faults & BD_FAULT_SENSOR), "%s: sensor fault latched (mode %d, faults 0x%x)",
          what, g_fw.mode, g_fw.faults);
    CHECK(g_act.gripper_close[holding], "%s: the holding gripper stays closed", what);
    CHECK(isfinite(g_fw.q[0]) && fabsf(g_fw.q[0]) < 7.0f, "%s: the estimate keeps the last good reading: %g", what,
          (double)g_fw.q[0]);
    bd_msg_t m = {.type = BD_MSG_CLEAR_FAULT};
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_FAULT_ACTIVE && (detail & BD_FAULT_SENSOR), "%s: no clearing while the glitch lasts", what);
    run(&pl, 200, 1);
    CHECK(g_fw.tau[0] == 0.0f && g_fw.tau[1] == 0.0f && !g_act.motor_enable, "%s: torques ramped to zero", what);
    CHECK(g_act.gripper_close[holding], "%s: the holding gripper is still closed", what);
    g_glitch_on = 0;
    run(&pl, 1, 1);
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == 0 && g_fw.mode == BD_MODE_IDLE && g_fw.faults == 0, "%s: cleared after the glitch (%d, detail 0x%x, q %g %g %g v %g %g %g)", what, code, detail, (double)g_fw.q[0], (double)g_fw.q[1], (double)g_fw.q[2], (double)g_fw.v[0], (double)g_fw.v[1], (double)g_fw.v[2]);
    CHECK(!g_fw.ekf.initialised, "%s: CLEAR_FAULT re-initialises the estimator", what);
    bd_sensors_t next; /* the EKF starts from the accelerometer's tilt minus the encoder's q2 of the next tick */
    plant_sensors(&pl, g_fw.holding_hand, &next);
    float q1 = atan2f(next.accel[0], next.accel[1]) - pl.q[1];
    run(&pl, 1, 1);
    CHECK(g_fw.ekf.initialised && NEAR(g_fw.q[0], q1, 1e-3), "%s: estimate back from the accelerometer: %g vs %g",
          what, (double)g_fw.q[0], (double)q1);
}

static void test_sensor_glitches(void)
{
    /* the finding: one finite but huge gyro sample used to make wrap_pi loop for ever (x - 2 pi == x) */
    sensor_glitch_case(4, 1.4e11f, 0, "gyro 1.4e11 rad/s while READY");
    sensor_glitch_case(4, 1.4e11f, 1, "gyro 1.4e11 rad/s mid-swing");
    sensor_glitch_case(4, NAN, 0, "gyro NaN");
    sensor_glitch_case(4, -INFINITY, 1, "gyro -inf mid-swing");
    sensor_glitch_case(4, BD_SENSOR_GYRO_MAX_RADPS * 1.01f, 0, "gyro just beyond full scale");
    sensor_glitch_case(0, 1e9f, 1, "left encoder 1e9 rad mid-swing");
    sensor_glitch_case(1, BD_SENSOR_MOTOR_ANGLE_MAX_RAD + 0.5f, 0, "right encoder beyond three turns");
    sensor_glitch_case(3, INFINITY, 1, "right motor speed inf");
    sensor_glitch_case(6, NAN, 0, "accelerometer NaN");
    sensor_glitch_case(7, NAN, 0, "motor temperature NaN");
    /* the EKF alone: a huge finite rate leaves a finite estimate or restarts the filter, never a NaN state */
    bd_ekf_t e;
    bd_ekf_params_t ep;
    bd_ekf_default_params(&ep);
    bd_ekf_init(&e, &ep, 1e-3f);
    const float u0[2] = {0.0f, 0.0f};
    const float rest[BD_EKF_NZ] = {0.5f, -1.0f, 0.0f, 0.0f, 9.81f};
    bd_ekf_step(&e, u0, rest, 0);
    float huge[BD_EKF_NZ] = {0.5f, -1.0f, 3e38f, 0.0f, 9.81f};
    int ok = bd_ekf_step(&e, u0, huge, 0);
    float x[6];
    bd_ekf_state(&e, x);
    CHECK(ok ? isfinite(x[0]) && isfinite(x[3]) : !e.initialised, "EKF survives a huge rate: ok %d, q1 %g", ok,
          (double)x[0]);
    bd_ekf_step(&e, u0, rest, 0);
    bd_ekf_step(&e, u0, rest, 0);
    bd_ekf_state(&e, x);
    CHECK(e.initialised && isfinite(x[0]), "EKF running again after the glitch: q1 %g", (double)x[0]);
}

static size_t g_uart_accept; /* a UART that takes at most this many bytes per call */
static size_t half_uart_write(const uint8_t *buf, size_t n)
{
    (void)buf;
    return n < g_uart_accept ? n : g_uart_accept;
}

static const bd_msg_t *last_of_type(uint8_t type)
{
    for (int i = g_nrx - 1; i >= 0; i--)
        if (g_rxm[i].type == type) return &g_rxm[i];
    return NULL;
}

/* protocol 2: the robot model in HELLO and TRAJ_BEGIN, the named limits, IOL failure and UART drops in telemetry */
static void test_robot_model_and_status(void)
{
    plant_t pl;
    uint8_t code;
    uint32_t detail = 0;
    float paper[BD_ROBOT_FLOATS], other[BD_ROBOT_FLOATS];
    default_robot_wire(paper);
    memcpy(other, paper, sizeof other);
    other[0] = 0.36f; /* 0.36 m arms */

    /* a HELLO of protocol 1 (2-byte payload) gets BAD_VERSION, not BAD_LENGTH */
    fw_restart(&pl);
    uint8_t body[8] = {BD_MSG_HELLO, 1, 1, 0}, frame[16];
    uint16_t crc = bd_crc16(body, 4, 0xFFFF);
    body[4] = (uint8_t)crc;
    body[5] = (uint8_t)(crc >> 8);
    size_t fl = bd_cobs_encode(body, 6, frame);
    frame[fl++] = 0;
    bd_fw_rx(&g_fw, frame, fl);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_VERSION && detail == BD_PROTOCOL_VERSION && !g_fw.session, "old HELLO: BAD_VERSION (%d)", code);
    /* a HELLO with a non-physical robot is refused, no session */
    float bad[BD_ROBOT_FLOATS];
    memcpy(bad, paper, sizeof bad);
    bad[3] = NAN;
    hello_robot(bad);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 3 && !g_fw.session, "HELLO with body mass NaN refused (%d, %u)", code, detail);
    bad[3] = paper[3];
    bad[6] = 1.62f; /* the Moon */
    hello_robot(bad);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 6 && !g_fw.session, "HELLO with g = 1.62 refused (%d, %u)", code, detail);
    /* the HELLO's robot is the IOL model */
    hello_robot(other);
    host_collect();
    CHECK(g_fw.session && g_fw.robot.L == 0.36f && g_fw.robot.mb == paper[3], "the IOL model is the HELLO's robot");
    /* a plan for another robot is refused at TRAJ_BEGIN, and nothing is stored */
    upload_swing(0.6f, 61); /* names the paper robot */
    host_collect();
    int mismatch = 0;
    for (int i = 0; i < g_nrx; i++)
        if (g_rxm[i].type == BD_MSG_NACK && g_rxm[i].u.nack.acked_type == BD_MSG_TRAJ_BEGIN)
            mismatch = g_rxm[i].u.nack.code == BD_ERR_ROBOT_MISMATCH && g_rxm[i].u.nack.detail == 0;
    CHECK(mismatch && !g_fw.traj.valid, "TRAJ_BEGIN for another robot: ROBOT_MISMATCH (detail = arm length)");
    /* the same plan with the session's robot is accepted */
    memcpy(g_plan_robot, other, sizeof other);
    g_plan_robot_set = 1;
    upload_swing(0.6f, 61);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.traj.valid, "plan for the session's robot accepted (%d)", code);
    /* a new HELLO for another robot after the upload: no homing, no swing on that plan */
    hello_robot(paper);
    bd_msg_t m = {.type = BD_MSG_MOVE_TO_INITIAL};
    m.u.move_to_initial.duration_s = 0.2f;
    m.u.move_to_initial.swing_hand = 1;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_ROBOT_MISMATCH && detail == 0 && g_fw.mode == BD_MODE_IDLE, "MOVE_TO_INITIAL refused (%d)", code);
    hello_robot(other);
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0 && g_fw.mode == BD_MODE_HOMING, "homing on the matching robot (%d)", code);
    /* MOVE_TO_INITIAL is refused while HOMING (a second homing would start from a moving arm) */
    run(&pl, 50, 1);
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_BAD_MODE && detail == BD_MODE_HOMING && g_fw.mode == BD_MODE_HOMING, "no MOVE_TO_INITIAL in HOMING");
    run(&pl, 250, 1);
    CHECK(g_fw.mode == BD_MODE_READY, "ready: %d", g_fw.mode);
    hello_robot(paper);
    m.type = BD_MSG_START_SWING;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_ROBOT_MISMATCH && g_fw.mode == BD_MODE_READY, "START_SWING on another robot's plan refused");
    /* a HELLO mid-swing (a host reconnecting) does not change the model of the swing under way */
    hello_robot(other);
    host_send(&m);
    last_reply(&code, NULL);
    run(&pl, 50, 1);
    CHECK(code == 0 && g_fw.mode == BD_MODE_SWING && g_fw.robot.L == 0.36f, "swinging on the plan's robot (%d)", code);
    hello_robot(paper);
    run(&pl, 10, 1);
    CHECK(g_fw.mode == BD_MODE_SWING && g_fw.robot.L == 0.36f, "a HELLO mid-swing keeps the swing's model");
    run(&pl, 700, 1);
    CHECK(g_fw.mode == BD_MODE_HOLD && g_fw.robot.L == 0.36f, "after the swing: hold (%d)", g_fw.mode);

    /* an IOL term that cannot be computed is flagged in telemetry (a tiny robot: M is numerically singular) */
    float tiny[BD_ROBOT_FLOATS] = {0.01f, 0.01f, 0.01f, 0.01f, 1e-7f, 1e-7f, 9.81f};
    fw_restart(&pl);
    hello_robot(tiny);
    memcpy(g_plan_robot, tiny, sizeof tiny);
    g_plan_robot_set = 1;
    upload_swing(0.6f, 61);
    m.type = BD_MSG_MOVE_TO_INITIAL;
    host_send(&m);
    run(&pl, 300, 1);
    const bd_msg_t *t = last_of_type(BD_MSG_TELEMETRY);
    CHECK(t && !(t->u.telemetry.flags & BD_TFLAG_IOL_FAILED), "no IOL flag before the swing");
    m.type = BD_MSG_START_SWING;
    m.u.start_swing.alpha = 1.0f;
    m.u.start_swing.catch_lead_s = 0.0f;
    host_send(&m);
    run(&pl, 50, 1);
    t = last_of_type(BD_MSG_TELEMETRY);
    CHECK(g_fw.mode == BD_MODE_SWING && t && (t->u.telemetry.flags & BD_TFLAG_IOL_FAILED), "IOL failure flagged (mode %d)",
          g_fw.mode);
    CHECK(isfinite(g_fw.tau[0]) && isfinite(g_fw.tau[1]), "the PID carries on");

    /* named command limits at their boundaries */
    fw_restart(&pl);
    hello();
    m.type = BD_MSG_CONFIG;
    m.u.config.telemetry_period_ms = BD_CONFIG_TELEMETRY_PERIOD_MAX_MS;
    m.u.config.link_timeout_ms = BD_CONFIG_LINK_TIMEOUT_MAX_MS;
    host_send(&m);
    last_reply(&code, NULL);
    CHECK(code == 0, "CONFIG at the maxima accepted");
    m.u.config.link_timeout_ms = BD_CONFIG_LINK_TIMEOUT_MAX_MS + 1;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 1, "link timeout above the maximum refused");
    m.u.config.link_timeout_ms = BD_CONFIG_LINK_TIMEOUT_MIN_MS - 1;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 1, "link timeout below the minimum refused");
    m.u.config.link_timeout_ms = BD_CONFIG_LINK_TIMEOUT_MIN_MS;
    m.u.config.telemetry_period_ms = BD_CONFIG_TELEMETRY_PERIOD_MAX_MS + 1;
    host_send(&m);
    last_reply(&code, &detail);
    CHECK(code == BD_ERR_RANGE && detail == 0, "telemetry period above the maximum refused");

    /* UART bytes the HAL does not accept are counted and reported */
    fw_restart(&pl);
    hello();
    m.type = BD_MSG_CONFIG;
    m.u.config.telemetry_period_ms = 10;
    m.u.config.link_timeout_ms = 500;
    host_send(&m);
    g_nrx = 0;
    host_collect(); /* drain: BOOT, HELLO_REPLY, ACK */
    for (int k = 0; k < 10; k++) tick(&pl); /* one telemetry frame queued, not collected */
    size_t queued = g_fw.tx_count;
    CHECK(queued == 60, "one telemetry frame of 60 bytes queued: %zu", queued);
    g_uart_accept = 20;
    size_t sent = bd_fw_uart_transmit(&g_fw, 64, half_uart_write);
    CHECK(sent == 20 && g_fw.uart_dropped == 40 && g_fw.tx_count == 0, "UART drops counted: %u of %zu",
          g_fw.uart_dropped, queued);
    uint16_t dropped = g_fw.uart_dropped;
    g_uart_accept = 1000;
    for (int k = 0; k < 10; k++) tick(&pl);
    bd_fw_uart_transmit(&g_fw, 1000, half_uart_write);
    CHECK(g_fw.uart_dropped == dropped && g_fw.tx_count == 0, "a UART that takes everything drops nothing");
    g_nrx = 0;
    run(&pl, 10, 0);
    host_collect();
    t = last_of_type(BD_MSG_TELEMETRY);
    CHECK(t && t->u.telemetry.uart_dropped == dropped && dropped > 0, "telemetry reports the UART drops");
}

static void test_telemetry_rate(void)
{
    /* at 1 ms telemetry period the TX ring fills; frames are dropped and counted, replies still fit */
    plant_t pl;
    fw_restart(&pl);
    hello();
    bd_msg_t m = {.type = BD_MSG_CONFIG};
    m.u.config.telemetry_period_ms = 1;
    m.u.config.link_timeout_ms = 500;
    host_send(&m);
    uint8_t buf[16];
    int frames = 0;
    bd_rx_t rx;
    bd_rx_init(&rx);
    for (int k = 0; k < 2000; k++) {
        tick(&pl);
        size_t room = 11 + (k % 25 < 13); /* 11.52 bytes per ms */
        size_t n = bd_fw_tx_pop(&g_fw, buf, room < sizeof buf ? room : sizeof buf);
        const uint8_t *p = buf;
        while (n > 0) {
            int fl;
            size_t used = bd_rx_push(&rx, p, n, &fl);
            bd_msg_t d;
            if (fl > 0 && k >= 1000 && bd_decode(rx.buf, (size_t)fl, &d) == BD_DEC_OK && d.type == BD_MSG_TELEMETRY)
                frames++;
            p += used;
            n -= used;
        }
    }
    CHECK(g_fw.tx_dropped > 1000, "telemetry frames dropped on a slow link: %u", g_fw.tx_dropped);
    CHECK(frames >= 186 && frames <= 193, "the link carries about 192 telemetry frames/s (60 bytes each): %d", frames);
    printf("  telemetry over 115200 baud at a 1 ms period: %d frames/s delivered, %u dropped in 2 s\n", frames,
           g_fw.tx_dropped);
}

int main(int argc, char **argv)
{
    const char *golden = argc > 1 ? argv[1] : "test_vectors/golden.json";
    test_golden(golden);
    test_pid();
    test_dynamics();
    test_iol();
    test_traj();
    test_tvlqr_knots();
    test_traj_patch();
    test_session();
    test_patch_session();
    test_faults();
    test_onboard_mpc_schedule();
    test_sensor_glitches();
    test_robot_model_and_status();
    test_telemetry_rate();
    printf("%d checks, %d failures\n", g_checks, g_fail);
    return g_fail ? 1 : 0;
}
