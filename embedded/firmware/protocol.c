#include "protocol.h"

#include <string.h>

uint16_t bd_crc16(const uint8_t *data, size_t n, uint16_t crc)
{
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (int b = 0; b < 8; b++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t bd_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_pos = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_pos] = code;
            code_pos = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF && i + 1 < n) {
                out[code_pos] = code;
                code_pos = o++;
                code = 1;
            }
        }
    }
    out[code_pos] = code;
    return o;
}

int bd_cobs_decode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0) return -1;
        size_t end = i + (size_t)code - 1;
        if (end > n) return -1;
        for (; i < end; i++) {
            if (in[i] == 0) return -1;
            out[o++] = in[i];
        }
        if (code != 0xFF && i < n) out[o++] = 0;
    }
    return (int)o;
}

/* ---- little-endian helpers ---- */
typedef struct { uint8_t *p; size_t n, cap; int err; } wr_t;
static void w8(wr_t *w, uint8_t v) { if (w->n < w->cap) w->p[w->n++] = v; else w->err = 1; }
static void w16(wr_t *w, uint16_t v) { w8(w, (uint8_t)v); w8(w, (uint8_t)(v >> 8)); }
static void w32(wr_t *w, uint32_t v) { w16(w, (uint16_t)v); w16(w, (uint16_t)(v >> 16)); }
static void wf(wr_t *w, float f) { uint32_t v; memcpy(&v, &f, 4); w32(w, v); }

typedef struct { const uint8_t *p; size_t n, pos; } rd_t;
static uint8_t r8(rd_t *r) { return r->pos < r->n ? r->p[r->pos++] : 0; }
static uint16_t r16(rd_t *r) { uint16_t lo = r8(r); return (uint16_t)(lo | ((uint16_t)r8(r) << 8)); }
static uint32_t r32(rd_t *r) { uint32_t lo = r16(r); return lo | ((uint32_t)r16(r) << 16); }
static float rf(rd_t *r) { uint32_t v = r32(r); float f; memcpy(&f, &v, 4); return f; }

int bd_payload_len(uint8_t type)
{
    switch (type) {
    case BD_MSG_HELLO: return 2 + 4 * BD_ROBOT_FLOATS;
    case BD_MSG_HEARTBEAT: return 4;
    case BD_MSG_CONFIG: return 4;
    case BD_MSG_TRAJ_BEGIN: return 3 + 4 * BD_ROBOT_FLOATS;
    case BD_MSG_TRAJ_CHUNK: return -2;
    case BD_MSG_TRAJ_KNOTS: return -2;
    case BD_MSG_TRAJ_PATCH: return -2;
    case BD_MSG_TRAJ_END: return 4;
    case BD_MSG_MOVE_TO_INITIAL: return 5;
    case BD_MSG_START_SWING: return 8;
    case BD_MSG_STOP: return 1;
    case BD_MSG_GRIPPER: return 2;
    case BD_MSG_CLEAR_FAULT: return 0;
    case BD_MSG_HELLO_REPLY: return 13;
    case BD_MSG_ACK: return 2;
    case BD_MSG_NACK: return 7;
    case BD_MSG_TELEMETRY: return 54;
    case BD_MSG_EVENT: return 12;
    case BD_MSG_BOOT: return 6;
    default: return -1;
    }
}

int bd_pack_payload(const bd_msg_t *m, uint8_t *out, size_t cap)
{
    wr_t w = {out, 0, cap, 0};
    switch (m->type) {
    case BD_MSG_HELLO:
        w8(&w, m->u.hello.version); w8(&w, m->u.hello.flags);
        for (int i = 0; i < BD_ROBOT_FLOATS; i++) wf(&w, m->u.hello.robot[i]);
        break;
    case BD_MSG_HEARTBEAT: w32(&w, m->u.heartbeat.host_time_ms); break;
    case BD_MSG_CONFIG: w16(&w, m->u.config.telemetry_period_ms); w16(&w, m->u.config.link_timeout_ms); break;
    case BD_MSG_TRAJ_BEGIN:
        w16(&w, m->u.traj_begin.n_points); w8(&w, m->u.traj_begin.flags);
        for (int i = 0; i < BD_ROBOT_FLOATS; i++) wf(&w, m->u.traj_begin.robot[i]);
        break;
    case BD_MSG_TRAJ_CHUNK:
        if (m->u.traj_chunk.count < 1 || m->u.traj_chunk.count > BD_MAX_CHUNK_POINTS) return -1;
        w16(&w, m->u.traj_chunk.first_index);
        w8(&w, m->u.traj_chunk.count);
        for (int i = 0; i < m->u.traj_chunk.count; i++)
            for (int j = 0; j < BD_POINT_FLOATS; j++) wf(&w, m->u.traj_chunk.points[i].v[j]);
        break;
    case BD_MSG_TRAJ_KNOTS:
        if (m->u.traj_knots.count < 1 || m->u.traj_knots.count > BD_MAX_CHUNK_KNOTS) return -1;
        w16(&w, m->u.traj_knots.first_index);
        w8(&w, m->u.traj_knots.count);
        for (int i = 0; i < m->u.traj_knots.count; i++)
            for (int j = 0; j < BD_KNOT_FLOATS; j++) wf(&w, m->u.traj_knots.knots[i].v[j]);
        break;
    case BD_MSG_TRAJ_PATCH:
        if (m->u.traj_patch.count < 1 || m->u.traj_patch.count > BD_MAX_PATCH_POINTS) return -1;
        w16(&w, m->u.traj_patch.first_knot);
        w8(&w, m->u.traj_patch.stride);
        w8(&w, m->u.traj_patch.count);
        for (int i = 0; i < m->u.traj_patch.count; i++)
            for (int j = 0; j < BD_PATCH_FLOATS; j++) wf(&w, m->u.traj_patch.points[i].v[j]);
        break;
    case BD_MSG_TRAJ_END: w16(&w, m->u.traj_end.n_points); w16(&w, m->u.traj_end.crc); break;
    case BD_MSG_MOVE_TO_INITIAL: wf(&w, m->u.move_to_initial.duration_s); w8(&w, m->u.move_to_initial.swing_hand); break;
    case BD_MSG_START_SWING:
        wf(&w, m->u.start_swing.alpha); wf(&w, m->u.start_swing.catch_lead_s);
        break;
    case BD_MSG_STOP: w8(&w, m->u.stop.immediate); break;
    case BD_MSG_GRIPPER: w8(&w, m->u.gripper.hand); w8(&w, m->u.gripper.close); break;
    case BD_MSG_CLEAR_FAULT: break;
    case BD_MSG_HELLO_REPLY:
        w8(&w, m->u.hello_reply.version); w8(&w, m->u.hello_reply.fw_major); w8(&w, m->u.hello_reply.fw_minor);
        w8(&w, m->u.hello_reply.reset_cause); w16(&w, m->u.hello_reply.max_points);
        w8(&w, m->u.hello_reply.max_chunk_points); w16(&w, m->u.hello_reply.control_rate_hz);
        w32(&w, m->u.hello_reply.uptime_ms);
        break;
    case BD_MSG_ACK: w8(&w, m->u.ack.acked_type); w8(&w, m->u.ack.acked_seq); break;
    case BD_MSG_NACK:
        w8(&w, m->u.nack.acked_type); w8(&w, m->u.nack.acked_seq); w8(&w, m->u.nack.code); w32(&w, m->u.nack.detail);
        break;
    case BD_MSG_TELEMETRY: {
        const bd_telemetry_t *t = &m->u.telemetry;
        w32(&w, t->time_ms);
        for (int i = 0; i < 3; i++) wf(&w, t->q[i]);
        for (int i = 0; i < 3; i++) wf(&w, t->v[i]);
        for (int i = 0; i < 2; i++) wf(&w, t->tau[i]);
        w8(&w, t->mode); w8(&w, t->grippers); w8(&w, t->holding_hand); w8(&w, t->flags);
        w16(&w, t->fault_flags); w16(&w, t->traj_index); wf(&w, t->swing_time_s);
        w16(&w, t->tx_dropped); w16(&w, t->rx_errors); w16(&w, t->uart_dropped);
        break;
    }
    case BD_MSG_EVENT:
        w8(&w, m->u.event.code); w8(&w, m->u.event.mode); w16(&w, m->u.event.fault_flags);
        w32(&w, m->u.event.time_ms); wf(&w, m->u.event.value);
        break;
    case BD_MSG_BOOT: w8(&w, m->u.boot.version); w8(&w, m->u.boot.reset_cause); w32(&w, m->u.boot.boot_count); break;
    default: return -1;
    }
    return w.err ? -1 : (int)w.n;
}

int bd_unpack_payload(uint8_t type, const uint8_t *p, size_t n, bd_msg_t *m)
{
    int want = bd_payload_len(type);
    if (want == -1) return BD_DEC_UNKNOWN_TYPE;
    if (want >= 0 && (size_t)want != n) {
        /* a HELLO of another protocol version has another length: keep its version for the NACK */
        if (type == BD_MSG_HELLO && n >= 1) m->u.hello.version = p[0];
        return BD_DEC_BAD_LENGTH;
    }
    rd_t r = {p, n, 0};
    m->type = type;
    switch (type) {
    case BD_MSG_HELLO:
        m->u.hello.version = r8(&r); m->u.hello.flags = r8(&r);
        for (int i = 0; i < BD_ROBOT_FLOATS; i++) m->u.hello.robot[i] = rf(&r);
        break;
    case BD_MSG_HEARTBEAT: m->u.heartbeat.host_time_ms = r32(&r); break;
    case BD_MSG_CONFIG: m->u.config.telemetry_period_ms = r16(&r); m->u.config.link_timeout_ms = r16(&r); break;
    case BD_MSG_TRAJ_BEGIN:
        m->u.traj_begin.n_points = r16(&r); m->u.traj_begin.flags = r8(&r);
        for (int i = 0; i < BD_ROBOT_FLOATS; i++) m->u.traj_begin.robot[i] = rf(&r);
        break;
    case BD_MSG_TRAJ_CHUNK: {
        if (n < 3) return BD_DEC_BAD_LENGTH;
        m->u.traj_chunk.first_index = r16(&r);
        uint8_t count = r8(&r);
        if (count < 1 || count > BD_MAX_CHUNK_POINTS || n != 3u + (size_t)count * BD_POINT_SIZE)
            return BD_DEC_BAD_LENGTH;
        m->u.traj_chunk.count = count;
        for (int i = 0; i < count; i++)
            for (int j = 0; j < BD_POINT_FLOATS; j++) m->u.traj_chunk.points[i].v[j] = rf(&r);
        break;
    }
    case BD_MSG_TRAJ_KNOTS: {
        if (n < 3) return BD_DEC_BAD_LENGTH;
        m->u.traj_knots.first_index = r16(&r);
        uint8_t count = r8(&r);
        if (count < 1 || count > BD_MAX_CHUNK_KNOTS || n != 3u + (size_t)count * BD_KNOT_SIZE)
            return BD_DEC_BAD_LENGTH;
        m->u.traj_knots.count = count;
        for (int i = 0; i < count; i++)
            for (int j = 0; j < BD_KNOT_FLOATS; j++) m->u.traj_knots.knots[i].v[j] = rf(&r);
        break;
    }
    case BD_MSG_TRAJ_PATCH: {
        if (n < 4) return BD_DEC_BAD_LENGTH;
        m->u.traj_patch.first_knot = r16(&r);
        m->u.traj_patch.stride = r8(&r);
        uint8_t count = r8(&r);
        if (count < 1 || count > BD_MAX_PATCH_POINTS || n != 4u + (size_t)count * BD_PATCH_POINT_SIZE)
            return BD_DEC_BAD_LENGTH;
        m->u.traj_patch.count = count;
        for (int i = 0; i < count; i++)
            for (int j = 0; j < BD_PATCH_FLOATS; j++) m->u.traj_patch.points[i].v[j] = rf(&r);
        break;
    }
    case BD_MSG_TRAJ_END: m->u.traj_end.n_points = r16(&r); m->u.traj_end.crc = r16(&r); break;
    case BD_MSG_MOVE_TO_INITIAL:
        m->u.move_to_initial.duration_s = rf(&r); m->u.move_to_initial.swing_hand = r8(&r);
        break;
    case BD_MSG_START_SWING:
        m->u.start_swing.alpha = rf(&r); m->u.start_swing.catch_lead_s = rf(&r);
        break;
    case BD_MSG_STOP: m->u.stop.immediate = r8(&r); break;
    case BD_MSG_GRIPPER: m->u.gripper.hand = r8(&r); m->u.gripper.close = r8(&r); break;
    case BD_MSG_CLEAR_FAULT: break;
    case BD_MSG_HELLO_REPLY:
        m->u.hello_reply.version = r8(&r); m->u.hello_reply.fw_major = r8(&r); m->u.hello_reply.fw_minor = r8(&r);
        m->u.hello_reply.reset_cause = r8(&r); m->u.hello_reply.max_points = r16(&r);
        m->u.hello_reply.max_chunk_points = r8(&r); m->u.hello_reply.control_rate_hz = r16(&r);
        m->u.hello_reply.uptime_ms = r32(&r);
        break;
    case BD_MSG_ACK: m->u.ack.acked_type = r8(&r); m->u.ack.acked_seq = r8(&r); break;
    case BD_MSG_NACK:
        m->u.nack.acked_type = r8(&r); m->u.nack.acked_seq = r8(&r); m->u.nack.code = r8(&r);
        m->u.nack.detail = r32(&r);
        break;
    case BD_MSG_TELEMETRY: {
        bd_telemetry_t *t = &m->u.telemetry;
        t->time_ms = r32(&r);
        for (int i = 0; i < 3; i++) t->q[i] = rf(&r);
        for (int i = 0; i < 3; i++) t->v[i] = rf(&r);
        for (int i = 0; i < 2; i++) t->tau[i] = rf(&r);
        t->mode = r8(&r); t->grippers = r8(&r); t->holding_hand = r8(&r); t->flags = r8(&r);
        t->fault_flags = r16(&r); t->traj_index = r16(&r); t->swing_time_s = rf(&r);
        t->tx_dropped = r16(&r); t->rx_errors = r16(&r); t->uart_dropped = r16(&r);
        break;
    }
    case BD_MSG_EVENT:
        m->u.event.code = r8(&r); m->u.event.mode = r8(&r); m->u.event.fault_flags = r16(&r);
        m->u.event.time_ms = r32(&r); m->u.event.value = rf(&r);
        break;
    case BD_MSG_BOOT: m->u.boot.version = r8(&r); m->u.boot.reset_cause = r8(&r); m->u.boot.boot_count = r32(&r); break;
    default: return BD_DEC_UNKNOWN_TYPE;
    }
    return BD_DEC_OK;
}

size_t bd_encode(const bd_msg_t *m, uint8_t *out, size_t cap)
{
    uint8_t body[BD_MAX_FRAME_DECODED];
    body[0] = m->type;
    body[1] = m->seq;
    int n = bd_pack_payload(m, body + 2, BD_MAX_PAYLOAD);
    if (n < 0) return 0;
    size_t len = (size_t)n + 2;
    uint16_t crc = bd_crc16(body, len, 0xFFFF);
    body[len++] = (uint8_t)crc;
    body[len++] = (uint8_t)(crc >> 8);
    if (cap < len + len / 254 + 2) return 0;
    size_t e = bd_cobs_encode(body, len, out);
    out[e++] = 0;
    return e;
}

int bd_decode(const uint8_t *frame, size_t n, bd_msg_t *m)
{
    uint8_t body[BD_MAX_FRAME_ENCODED];
    if (n == 0) return BD_DEC_FRAMING;
    if (n > BD_MAX_FRAME_ENCODED) return BD_DEC_OVERSIZE;
    int len = bd_cobs_decode(frame, n, body);
    if (len < 0) return BD_DEC_FRAMING;
    if (len > BD_MAX_FRAME_DECODED) return BD_DEC_OVERSIZE;
    if (len < 4) return BD_DEC_FRAMING;
    uint16_t crc = (uint16_t)(body[len - 2] | ((uint16_t)body[len - 1] << 8));
    if (bd_crc16(body, (size_t)len - 2, 0xFFFF) != crc) return BD_DEC_CRC;
    m->type = body[0];
    m->seq = body[1];
    return bd_unpack_payload(body[0], body + 2, (size_t)len - 4, m);
}

void bd_rx_init(bd_rx_t *rx)
{
    rx->len = 0;
    rx->overflow = 0;
}

size_t bd_rx_push(bd_rx_t *rx, const uint8_t *data, size_t n, int *frame_len)
{
    *frame_len = 0;
    for (size_t i = 0; i < n; i++) {
        uint8_t b = data[i];
        if (b == 0) {
            if (rx->overflow) {
                *frame_len = -1;
            } else if (rx->len > 0) {
                *frame_len = (int)rx->len;
            }
            rx->overflow = 0;
            rx->len = 0; /* the caller reads rx->buf[0..frame_len) before the next push */
            if (*frame_len != 0) return i + 1;
            continue;
        }
        if (rx->overflow) continue;
        if (rx->len >= sizeof rx->buf) {
            rx->overflow = 1;
            rx->len = 0;
            continue;
        }
        rx->buf[rx->len++] = b;
    }
    return n;
}
