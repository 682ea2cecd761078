/* Host <-> MCU serial protocol (embedded/PROTOCOL.md). Frame on the wire:
 *   COBS(type u8 | seq u8 | payload | crc16 LE) 0x00,  CRC-16/CCITT-FALSE over type|seq|payload.
 * Payload fields little-endian, floats IEEE-754 binary32. Pure C99, no allocation, no HAL. */
#ifndef BD_PROTOCOL_H
#define BD_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#include "robot_params.h"

#define BD_PROTOCOL_VERSION 5
#define BD_FW_MAJOR 0
#define BD_FW_MINOR 5

#define BD_MAX_FRAME_DECODED 256 /* type + seq + payload + crc */
#define BD_MAX_FRAME_ENCODED (BD_MAX_FRAME_DECODED + BD_MAX_FRAME_DECODED / 254 + 1)
#define BD_MAX_PAYLOAD (BD_MAX_FRAME_DECODED - 4)
#define BD_MAX_CHUNK_POINTS 4
#define BD_TRAJ_MAX_POINTS 1500
#define BD_POINT_FLOATS 15
#define BD_POINT_SIZE (4 * BD_POINT_FLOATS)
/* TVLQR knot (TRAJ_KNOTS): t, x*[6], u*[2], K[2][6] row-major; u = u* + K (x_hat - x*) */
#define BD_KNOT_FLOATS 21
#define BD_KNOT_SIZE (4 * BD_KNOT_FLOATS)
#define BD_MAX_CHUNK_KNOTS 2
/* TRAJ_PATCH point: x*[6], u*[2] of one knot of the uploaded TVLQR grid (its t and K stay as uploaded) */
#define BD_PATCH_FLOATS 8
#define BD_PATCH_POINT_SIZE (4 * BD_PATCH_FLOATS)
#define BD_MAX_PATCH_POINTS 7 /* type + seq + 4 + 7 x 32 + crc = 232 of the 256 bytes of a frame (8 would be 264) */
/* TRAJ_BEGIN flags */
#define BD_TRAJ_FLAG_UFF 0x01u
#define BD_TRAJ_FLAG_TVLQR 0x02u /* the trajectory is TVLQR knots (TRAJ_KNOTS), the swing runs the TVLQR law */
#define BD_TRAJ_FLAG_MPC 0x04u   /* with TVLQR: the swing re-plans on the MCU (onboard_mpc.h), protocol 5 */

/* trajectory limits (mirrored in brach_drake/hardware/protocol/limits.py) */
#define BD_TRAJ_T_MAX_S 10.0f
#define BD_TRAJ_Q_MAX_RAD 7.0f
#define BD_TRAJ_V_MAX_RADPS 30.0f
#define BD_TRAJ_P_MAX_M 2.0f
#define BD_TRAJ_PDOT_MAX_MPS 20.0f
#define BD_TRAJ_PDDOT_MAX_MPS2 500.0f
#define BD_TRAJ_UFF_MAX_NM ((float)BD_ROBOT_MOTOR_CONTINUOUS_TORQUE_NM) /* robot_params.h (generated) */
#define BD_KNOT_U_MAX_NM 10.0f   /* |u*| of a TVLQR knot (the output is saturated at the torque limit) */
#define BD_KNOT_K_MAX 10000.0f   /* |K| entries, N m/rad and N m s/rad */

/* command limits (PROTOCOL.md; mirrored in brach_drake/hardware/protocol/limits.py, compared by tests/test_fw_parity.py) */
#define BD_CONFIG_TELEMETRY_PERIOD_MAX_MS 1000 /* 0 turns telemetry off */
#define BD_CONFIG_LINK_TIMEOUT_MIN_MS 50
#define BD_CONFIG_LINK_TIMEOUT_MAX_MS 10000
#define BD_HOMING_DURATION_MIN_S 0.1f
#define BD_HOMING_DURATION_MAX_S 10.0f
#define BD_ALPHA_MAX 1.0f /* START_SWING alpha in [0, BD_ALPHA_MAX] */
#define BD_CATCH_LEAD_MAX_S 0.5f

/* robot model sent with HELLO and TRAJ_BEGIN: 7 f32, L, Lb, ma, mb, Ia, Ib, g (the order of bd_robot_t) */
#define BD_ROBOT_FLOATS 7
#define BD_ROBOT_LENGTH_MIN_M 0.01f /* arm and body length */
#define BD_ROBOT_LENGTH_MAX_M 2.0f
#define BD_ROBOT_MASS_MIN_KG 0.01f
#define BD_ROBOT_MASS_MAX_KG 50.0f
#define BD_ROBOT_INERTIA_MIN_KGM2 1e-7f
#define BD_ROBOT_INERTIA_MAX_KGM2 10.0f
#define BD_ROBOT_GRAVITY_MIN_MPS2 9.7f /* the Earth's surface */
#define BD_ROBOT_GRAVITY_MAX_MPS2 9.9f

enum bd_msg_type {
    BD_MSG_HELLO = 0x01,
    BD_MSG_HEARTBEAT = 0x02,
    BD_MSG_CONFIG = 0x03,
    BD_MSG_TRAJ_BEGIN = 0x10,
    BD_MSG_TRAJ_CHUNK = 0x11,
    BD_MSG_TRAJ_END = 0x12,
    BD_MSG_TRAJ_KNOTS = 0x13,
    BD_MSG_TRAJ_PATCH = 0x14,
    BD_MSG_MOVE_TO_INITIAL = 0x20,
    BD_MSG_START_SWING = 0x21,
    BD_MSG_STOP = 0x22,
    BD_MSG_GRIPPER = 0x23,
    BD_MSG_CLEAR_FAULT = 0x24,
    BD_MSG_HELLO_REPLY = 0x81,
    BD_MSG_ACK = 0x82,
    BD_MSG_NACK = 0x83,
    BD_MSG_TELEMETRY = 0x84,
    BD_MSG_EVENT = 0x85,
    BD_MSG_BOOT = 0x86
};

enum bd_error {
    BD_ERR_OK = 0,
    BD_ERR_BAD_VERSION = 1,
    BD_ERR_NO_SESSION = 2,
    BD_ERR_BAD_LENGTH = 3,
    BD_ERR_UNKNOWN_TYPE = 4,
    BD_ERR_SEQUENCE = 5,
    BD_ERR_BAD_MODE = 6,
    BD_ERR_RANGE = 7,
    BD_ERR_NOT_FINITE = 8,
    BD_ERR_TOO_MANY_POINTS = 9,
    BD_ERR_CHUNK_ORDER = 10,
    BD_ERR_INCOMPLETE = 11,
    BD_ERR_NO_TRAJECTORY = 12,
    BD_ERR_UNSAFE = 13,
    BD_ERR_TIME_ORDER = 14,
    BD_ERR_FAULT_ACTIVE = 15,
    BD_ERR_TRAJ_CRC = 16,
    BD_ERR_ROBOT_MISMATCH = 17,
    BD_ERR_PATCH_PAST = 18
};

typedef struct { float v[BD_POINT_FLOATS]; } bd_point_t; /* t q_d[3] v_d[3] p_d[2] pdot_d[2] pddot_d[2] u_ff[2] */
typedef struct { float v[BD_KNOT_FLOATS]; } bd_knot_t;   /* t x*[6] u*[2] K[2][6] */
typedef struct { float v[BD_PATCH_FLOATS]; } bd_patch_point_t; /* x*[6] u*[2] */

typedef struct {
    uint32_t time_ms;
    float q[3], v[3], tau[2];
    uint8_t mode, grippers, holding_hand, flags;
    uint16_t fault_flags, traj_index;
    float swing_time_s;
    uint16_t tx_dropped, rx_errors, uart_dropped;
} bd_telemetry_t;

typedef struct {
    uint8_t type;
    uint8_t seq;
    union {
        struct { uint8_t version, flags; float robot[BD_ROBOT_FLOATS]; } hello;
        struct { uint32_t host_time_ms; } heartbeat;
        struct { uint16_t telemetry_period_ms, link_timeout_ms; } config;
        struct { uint16_t n_points; uint8_t flags; float robot[BD_ROBOT_FLOATS]; } traj_begin;
        struct { uint16_t first_index; uint8_t count; bd_point_t points[BD_MAX_CHUNK_POINTS]; } traj_chunk;
        struct { uint16_t n_points, crc; } traj_end;
        struct { uint16_t first_index; uint8_t count; bd_knot_t knots[BD_MAX_CHUNK_KNOTS]; } traj_knots;
        struct { uint16_t first_knot; uint8_t stride, count; bd_patch_point_t points[BD_MAX_PATCH_POINTS]; } traj_patch;
        struct { float duration_s; uint8_t swing_hand; } move_to_initial;
        struct { float alpha, catch_lead_s; } start_swing;
        struct { uint8_t immediate; } stop;
        struct { uint8_t hand, close; } gripper;
        struct { uint8_t version, fw_major, fw_minor, reset_cause; uint16_t max_points; uint8_t max_chunk_points;
                 uint16_t control_rate_hz; uint32_t uptime_ms; } hello_reply;
        struct { uint8_t acked_type, acked_seq; } ack;
        struct { uint8_t acked_type, acked_seq, code; uint32_t detail; } nack;
        bd_telemetry_t telemetry;
        struct { uint8_t code, mode; uint16_t fault_flags; uint32_t time_ms; float value; } event;
        struct { uint8_t version, reset_cause; uint32_t boot_count; } boot;
    } u;
} bd_msg_t;

/* decode results (negative) */
enum bd_decode_status {
    BD_DEC_OK = 0,
    BD_DEC_FRAMING = -1, /* invalid COBS, empty, too short */
    BD_DEC_CRC = -2,
    BD_DEC_UNKNOWN_TYPE = -3,
    BD_DEC_BAD_LENGTH = -4,
    BD_DEC_OVERSIZE = -5
};

uint16_t bd_crc16(const uint8_t *data, size_t n, uint16_t crc); /* start with crc = 0xFFFF */
size_t bd_cobs_encode(const uint8_t *in, size_t n, uint8_t *out); /* out >= n + n/254 + 1 */
/* returns decoded length or -1 on invalid COBS; out must hold at least n bytes */
int bd_cobs_decode(const uint8_t *in, size_t n, uint8_t *out);

/* expected payload length of a type, -1 for unknown types, -2 for variable (TRAJ_CHUNK, TRAJ_KNOTS, TRAJ_PATCH) */
int bd_payload_len(uint8_t type);
/* encode message into out (capacity cap); writes COBS frame + 0x00; returns bytes written or 0 on error */
size_t bd_encode(const bd_msg_t *m, uint8_t *out, size_t cap);
/* decode one encoded frame (without its 0x00); on CRC-ok but bad message, m->type/seq are still set */
int bd_decode(const uint8_t *frame, size_t n, bd_msg_t *m);
/* the raw payload <-> message helpers (exposed for tests) */
int bd_pack_payload(const bd_msg_t *m, uint8_t *out, size_t cap);
int bd_unpack_payload(uint8_t type, const uint8_t *p, size_t n, bd_msg_t *m);

/* streaming receiver: feed bytes, get complete frames */
typedef struct {
    uint8_t buf[BD_MAX_FRAME_ENCODED];
    size_t len;
    int overflow;
} bd_rx_t;
void bd_rx_init(bd_rx_t *rx);
/* consume bytes up to and including one delimiter; returns number of bytes consumed and sets *frame_len
 * (> 0 when a frame is ready in rx->buf, -1 when an oversized frame was discarded, 0 otherwise) */
size_t bd_rx_push(bd_rx_t *rx, const uint8_t *data, size_t n, int *frame_len);

#endif
