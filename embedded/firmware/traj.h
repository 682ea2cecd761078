/* Trajectory buffer: chunked upload with validation, then linear interpolation in time. It holds either
 * tracking points (TRAJ_CHUNK; PID + IOL) or TVLQR knots (TRAJ_KNOTS, TRAJ_BEGIN flag BD_TRAJ_FLAG_TVLQR) in the
 * same memory: 1500 knots of 84 bytes (126 kB; 2000 before the onboard MPC's buffers) are the largest part of
 * the MCU's 192 kB RAM. A knot is kept in two arrays, its reference (t, x*, u*) and its gains K: TRAJ_PATCH (bd_traj_patch) rewrites references of
 * knots ahead of a running swing and is handed the reference array alone, so it cannot touch a gain. */
#ifndef BD_TRAJ_H
#define BD_TRAJ_H

#include <stdint.h>

#include "protocol.h"

enum { BD_P_T = 0, BD_P_Q = 1, BD_P_V = 4, BD_P_P = 7, BD_P_PD = 9, BD_P_PDD = 11, BD_P_UFF = 13 };
enum { BD_K_T = 0, BD_K_X = 1, BD_K_U = 7, BD_K_K = 9 }; /* offsets in a wire knot (bd_knot_t) and in bd_knot_ref_t */

#define BD_KNOT_REF_FLOATS 9 /* t x*[6] u*[2] */
typedef struct { float v[BD_KNOT_REF_FLOATS]; } bd_knot_ref_t;
typedef struct { float K[2][6]; } bd_knot_gain_t;

typedef struct {
    union {
        bd_point_t pts[BD_TRAJ_MAX_POINTS];
        struct {
            bd_knot_ref_t ref[BD_TRAJ_MAX_POINTS];
            bd_knot_gain_t gain[BD_TRAJ_MAX_POINTS];
        } tv;
    };
    uint16_t n_expected, n_received;
    uint16_t crc; /* running CRC-16 of the received points in wire format */
    uint8_t flags;
    uint8_t uploading, valid;
    uint8_t patched; /* a TRAJ_PATCH changed the references since the upload: they serve that swing only */
    uint16_t cursor;
} bd_traj_t;

void bd_traj_reset(bd_traj_t *t);
/* each returns a bd_error; *detail gets the NACK detail */
int bd_traj_begin(bd_traj_t *t, uint16_t n_points, uint8_t flags, uint32_t *detail);
int bd_traj_chunk(bd_traj_t *t, uint16_t first, uint8_t count, const bd_point_t *pts, uint32_t *detail);
int bd_traj_knots(bd_traj_t *t, uint16_t first, uint8_t count, const bd_knot_t *knots, uint32_t *detail);
int bd_traj_end(bd_traj_t *t, uint16_t n_points, uint16_t crc, uint32_t *detail);
/* TRAJ_PATCH: x*, u* of knots first + j stride (j < count) := pts[j], the knots between two patch points
 * linear in time between them; knots below min_knot (passed by the running swing) refuse the whole patch
 * (BD_ERR_PATCH_PAST, detail = min_knot). Needs a valid TVLQR trajectory. t and K of every knot stay. */
int bd_traj_patch(bd_traj_t *t, uint16_t min_knot, uint16_t first, uint8_t stride, uint8_t count,
                  const bd_patch_point_t *pts, uint32_t *detail);
/* check one point against the limits (and its predecessor's time, prev may be NULL); returns bd_error and
 * sets *field to the offending field index */
int bd_point_check(const bd_point_t *p, const bd_point_t *prev, uint32_t *field);
int bd_knot_check(const bd_knot_t *k, const bd_knot_t *prev, uint32_t *field);
static inline int bd_traj_is_tvlqr(const bd_traj_t *t) { return (t->flags & BD_TRAJ_FLAG_TVLQR) != 0; }

float bd_traj_duration(const bd_traj_t *t);
/* linear interpolation at time s (clamped to [0, T]); advances the cursor monotonically when possible */
void bd_traj_sample(bd_traj_t *t, float s, bd_point_t *out);
/* TVLQR reference at time s (the rule of brach_drake.control.tvlqr.GainSchedule.reference): x* linear between
 * knots, u* and K those of the knot that starts the interval; at and after the last knot, its values */
void bd_traj_sample_tvlqr(bd_traj_t *t, float s, float x[6], float u[2], float K[2][6]);
/* the same, by binary search, without the cursor (for the background's re-plan: the step owns the cursor) */
void bd_traj_sample_tvlqr_at(const bd_traj_t *t, float s, float x[6], float u[2], float K[2][6]);

#endif
