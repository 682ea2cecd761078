#include "traj.h"

#include <math.h>
#include <string.h>

void bd_traj_reset(bd_traj_t *t)
{
    t->n_expected = t->n_received = 0;
    t->crc = 0xFFFF;
    t->flags = 0;
    t->uploading = t->valid = 0;
    t->patched = 0;
    t->cursor = 0;
}

int bd_traj_begin(bd_traj_t *t, uint16_t n_points, uint8_t flags, uint32_t *detail)
{
    if (n_points < 2 || n_points > BD_TRAJ_MAX_POINTS) {
        *detail = BD_TRAJ_MAX_POINTS;
        return BD_ERR_TOO_MANY_POINTS;
    }
    if ((flags & ~(BD_TRAJ_FLAG_UFF | BD_TRAJ_FLAG_TVLQR | BD_TRAJ_FLAG_MPC)) ||
        ((flags & BD_TRAJ_FLAG_MPC) && !(flags & BD_TRAJ_FLAG_TVLQR))) { /* the MPC re-plans TVLQR knots */
        *detail = 1;
        return BD_ERR_RANGE;
    }
    bd_traj_reset(t);
    t->n_expected = n_points;
    t->flags = flags;
    t->uploading = 1;
    return BD_ERR_OK;
}

static const struct { int first, count; float limit; } k_limits[] = {
    {BD_P_Q, 3, BD_TRAJ_Q_MAX_RAD},   {BD_P_V, 3, BD_TRAJ_V_MAX_RADPS},      {BD_P_P, 2, BD_TRAJ_P_MAX_M},
    {BD_P_PD, 2, BD_TRAJ_PDOT_MAX_MPS}, {BD_P_PDD, 2, BD_TRAJ_PDDOT_MAX_MPS2}, {BD_P_UFF, 2, BD_TRAJ_UFF_MAX_NM},
};

int bd_point_check(const bd_point_t *p, const bd_point_t *prev, uint32_t *field)
{
    for (int j = 0; j < BD_POINT_FLOATS; j++)
        if (!isfinite(p->v[j])) {
            *field = (uint32_t)j;
            return BD_ERR_NOT_FINITE;
        }
    *field = 0;
    if (prev == NULL ? p->v[0] != 0.0f : !(p->v[0] > prev->v[0])) return BD_ERR_TIME_ORDER;
    if (p->v[0] > BD_TRAJ_T_MAX_S) return BD_ERR_RANGE;
    for (size_t k = 0; k < sizeof k_limits / sizeof k_limits[0]; k++)
        for (int j = k_limits[k].first; j < k_limits[k].first + k_limits[k].count; j++)
            if (fabsf(p->v[j]) > k_limits[k].limit) {
                *field = (uint32_t)j;
                return BD_ERR_RANGE;
            }
    return BD_ERR_OK;
}

static uint16_t crc_floats(uint16_t crc, const float *v, int n)
{
    for (int j = 0; j < n; j++) {
        uint32_t u;
        memcpy(&u, &v[j], 4);
        const uint8_t b[4] = {(uint8_t)u, (uint8_t)(u >> 8), (uint8_t)(u >> 16), (uint8_t)(u >> 24)};
        crc = bd_crc16(b, 4, crc);
    }
    return crc;
}

static uint16_t crc_point(uint16_t crc, const bd_point_t *p) { return crc_floats(crc, p->v, BD_POINT_FLOATS); }

static const struct { int first, count; float limit; } k_knot_limits[] = {
    {BD_K_X, 3, BD_TRAJ_Q_MAX_RAD}, {BD_K_X + 3, 3, BD_TRAJ_V_MAX_RADPS}, {BD_K_U, 2, BD_KNOT_U_MAX_NM},
    {BD_K_K, 12, BD_KNOT_K_MAX},
};

int bd_knot_check(const bd_knot_t *k, const bd_knot_t *prev, uint32_t *field)
{
    for (int j = 0; j < BD_KNOT_FLOATS; j++)
        if (!isfinite(k->v[j])) {
            *field = (uint32_t)j;
            return BD_ERR_NOT_FINITE;
        }
    *field = 0;
    if (prev == NULL ? k->v[0] != 0.0f : !(k->v[0] > prev->v[0])) return BD_ERR_TIME_ORDER;
    if (k->v[0] > BD_TRAJ_T_MAX_S) return BD_ERR_RANGE;
    for (size_t i = 0; i < sizeof k_knot_limits / sizeof k_knot_limits[0]; i++)
        for (int j = k_knot_limits[i].first; j < k_knot_limits[i].first + k_knot_limits[i].count; j++)
            if (fabsf(k->v[j]) > k_knot_limits[i].limit) {
                *field = (uint32_t)j;
                return BD_ERR_RANGE;
            }
    return BD_ERR_OK;
}

int bd_traj_chunk(bd_traj_t *t, uint16_t first, uint8_t count, const bd_point_t *pts, uint32_t *detail)
{
    if (!t->uploading || bd_traj_is_tvlqr(t)) { /* a TVLQR upload takes TRAJ_KNOTS */
        *detail = 0;
        return BD_ERR_NO_TRAJECTORY;
    }
    if (count < 1 || count > BD_MAX_CHUNK_POINTS || (uint32_t)first + count > t->n_expected) {
        *detail = t->n_expected;
        return BD_ERR_RANGE;
    }
    if (first > t->n_received) {
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    if ((uint32_t)first + count <= t->n_received) { /* a resend of stored points: fine if identical */
        if (memcmp(&t->pts[first], pts, (size_t)count * sizeof(bd_point_t)) == 0) return BD_ERR_OK;
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    if (first != t->n_received) { /* partial overlap */
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    for (int i = 0; i < count; i++) {
        uint32_t field;
        const bd_point_t *prev = (first + i == 0) ? NULL : (i == 0 ? &t->pts[first - 1] : &pts[i - 1]);
        int err = bd_point_check(&pts[i], prev, &field);
        if (err != BD_ERR_OK) {
            *detail = (uint32_t)(first + i);
            return err;
        }
    }
    for (int i = 0; i < count; i++) {
        t->pts[first + i] = pts[i];
        t->crc = crc_point(t->crc, &pts[i]);
    }
    t->n_received = (uint16_t)(first + count);
    return BD_ERR_OK;
}

int bd_traj_knots(bd_traj_t *t, uint16_t first, uint8_t count, const bd_knot_t *knots, uint32_t *detail)
{
    if (!t->uploading || !bd_traj_is_tvlqr(t)) { /* TRAJ_KNOTS only after a TRAJ_BEGIN with the TVLQR flag */
        *detail = 0;
        return BD_ERR_NO_TRAJECTORY;
    }
    if (count < 1 || count > BD_MAX_CHUNK_KNOTS || (uint32_t)first + count > t->n_expected) {
        *detail = t->n_expected;
        return BD_ERR_RANGE;
    }
    if (first > t->n_received) {
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    if ((uint32_t)first + count <= t->n_received) { /* a resend of stored knots: fine if identical */
        int same = 1;
        for (int i = 0; i < count; i++)
            same = same && memcmp(t->tv.ref[first + i].v, knots[i].v, sizeof(bd_knot_ref_t)) == 0 &&
                   memcmp(t->tv.gain[first + i].K, &knots[i].v[BD_K_K], sizeof(bd_knot_gain_t)) == 0;
        if (same) return BD_ERR_OK;
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    if (first != t->n_received) {
        *detail = t->n_received;
        return BD_ERR_CHUNK_ORDER;
    }
    for (int i = 0; i < count; i++) {
        uint32_t field;
        int err;
        if (first + i == 0) {
            err = bd_knot_check(&knots[i], NULL, &field);
        } else if (i == 0) { /* the stored predecessor: only its time is compared */
            bd_knot_t prev;
            memset(&prev, 0, sizeof prev);
            prev.v[BD_K_T] = t->tv.ref[first - 1].v[BD_K_T];
            err = bd_knot_check(&knots[i], &prev, &field);
        } else {
            err = bd_knot_check(&knots[i], &knots[i - 1], &field);
        }
        if (err != BD_ERR_OK) {
            *detail = (uint32_t)(first + i);
            return err;
        }
    }
    for (int i = 0; i < count; i++) {
        memcpy(t->tv.ref[first + i].v, knots[i].v, sizeof(bd_knot_ref_t));
        memcpy(t->tv.gain[first + i].K, &knots[i].v[BD_K_K], sizeof(bd_knot_gain_t));
        t->crc = crc_floats(t->crc, knots[i].v, BD_KNOT_FLOATS);
    }
    t->n_received = (uint16_t)(first + count);
    return BD_ERR_OK;
}

int bd_traj_end(bd_traj_t *t, uint16_t n_points, uint16_t crc, uint32_t *detail)
{
    if (!t->uploading) {
        *detail = 0;
        return BD_ERR_NO_TRAJECTORY;
    }
    if (n_points != t->n_expected || t->n_received != t->n_expected) {
        *detail = t->n_received;
        return BD_ERR_INCOMPLETE;
    }
    if (crc != t->crc) {
        *detail = t->crc;
        return BD_ERR_TRAJ_CRC;
    }
    t->uploading = 0;
    t->valid = 1;
    t->cursor = 0;
    return BD_ERR_OK;
}

/* the references of a patch: pts[j] at knot first + j stride; the knots between two patch points get x*, u*
 * linear in their times between the two (the knots' times are not changed). Only the reference array. */
static int patch_refs(bd_knot_ref_t *ref, uint16_t n, uint16_t min_knot, uint16_t first, uint8_t stride,
                      uint8_t count, const bd_patch_point_t *pts, uint32_t *detail)
{
    static const float lim[BD_PATCH_FLOATS] = {BD_TRAJ_Q_MAX_RAD,   BD_TRAJ_Q_MAX_RAD,   BD_TRAJ_Q_MAX_RAD,
                                               BD_TRAJ_V_MAX_RADPS, BD_TRAJ_V_MAX_RADPS, BD_TRAJ_V_MAX_RADPS,
                                               BD_KNOT_U_MAX_NM,    BD_KNOT_U_MAX_NM};
    /* field indices of the NACK detail: 0 first_knot, 1 stride, 2 count, 3 + 8 j + k value k of point j */
    if (first >= n) {
        *detail = 0;
        return BD_ERR_RANGE;
    }
    if (stride < 1) {
        *detail = 1;
        return BD_ERR_RANGE;
    }
    if (count < 1 || count > BD_MAX_PATCH_POINTS || (uint32_t)first + (uint32_t)(count - 1) * stride >= n) {
        *detail = 2;
        return BD_ERR_RANGE;
    }
    for (int j = 0; j < count; j++)
        for (int k = 0; k < BD_PATCH_FLOATS; k++) {
            float v = pts[j].v[k];
            if (!isfinite(v) || fabsf(v) > lim[k]) {
                *detail = (uint32_t)(3 + BD_PATCH_FLOATS * j + k);
                return isfinite(v) ? BD_ERR_RANGE : BD_ERR_NOT_FINITE;
            }
        }
    if (first < min_knot) { /* all or nothing: a knot the running swing has passed (or is in) is not changed */
        *detail = min_knot;
        return BD_ERR_PATCH_PAST;
    }
    for (int j = 0; j < count; j++) {
        uint16_t a = (uint16_t)(first + j * stride);
        memcpy(&ref[a].v[BD_K_X], pts[j].v, sizeof pts[j].v);
        if (j == 0) continue;
        uint16_t p = (uint16_t)(a - stride);
        const float t0 = ref[p].v[BD_K_T], t1 = ref[a].v[BD_K_T];
        for (uint16_t i = (uint16_t)(p + 1); i < a; i++) {
            const float w = (ref[i].v[BD_K_T] - t0) / (t1 - t0);
            for (int k = 0; k < BD_PATCH_FLOATS; k++)
                ref[i].v[BD_K_X + k] = pts[j - 1].v[k] + w * (pts[j].v[k] - pts[j - 1].v[k]);
        }
    }
    return BD_ERR_OK;
}

int bd_traj_patch(bd_traj_t *t, uint16_t min_knot, uint16_t first, uint8_t stride, uint8_t count,
                  const bd_patch_point_t *pts, uint32_t *detail)
{
    if (!t->valid || !bd_traj_is_tvlqr(t)) { /* only the references of an uploaded TVLQR trajectory */
        *detail = 0;
        return BD_ERR_NO_TRAJECTORY;
    }
    int err = patch_refs(t->tv.ref, t->n_expected, min_knot, first, stride, count, pts, detail);
    if (err == BD_ERR_OK) t->patched = 1;
    return err;
}

float bd_traj_duration(const bd_traj_t *t)
{
    if (!t->n_expected) return 0.0f;
    return bd_traj_is_tvlqr(t) ? t->tv.ref[t->n_expected - 1].v[BD_K_T] : t->pts[t->n_expected - 1].v[BD_P_T];
}

void bd_traj_sample_tvlqr(bd_traj_t *t, float s, float x[6], float u[2], float K[2][6])
{
    uint16_t n = t->n_expected;
    const bd_knot_ref_t *ref = t->tv.ref;
    if (t->cursor >= n || (t->cursor > 0 && ref[t->cursor].v[BD_K_T] > s)) t->cursor = 0;
    while (t->cursor + 1 < n && ref[t->cursor + 1].v[BD_K_T] <= s) t->cursor++;
    const bd_knot_ref_t *a = &ref[t->cursor];
    float w = 0.0f;
    const bd_knot_ref_t *b = a;
    if (t->cursor + 1 < n && s > a->v[BD_K_T]) {
        b = &ref[t->cursor + 1];
        w = (s - a->v[BD_K_T]) / (b->v[BD_K_T] - a->v[BD_K_T]);
    }
    for (int j = 0; j < 6; j++) x[j] = a->v[BD_K_X + j] + w * (b->v[BD_K_X + j] - a->v[BD_K_X + j]);
    u[0] = a->v[BD_K_U];
    u[1] = a->v[BD_K_U + 1];
    memcpy(K, t->tv.gain[t->cursor].K, sizeof t->tv.gain[t->cursor].K);
}

void bd_traj_sample_tvlqr_at(const bd_traj_t *t, float s, float x[6], float u[2], float K[2][6])
{
    const uint16_t n = t->n_expected;
    const bd_knot_ref_t *ref = t->tv.ref;
    uint16_t lo = 0, hi = n > 0 ? (uint16_t)(n - 1) : 0; /* the last knot with t_i <= s (or 0) */
    while (lo < hi) {
        const uint16_t mid = (uint16_t)((lo + hi + 1) / 2);
        if (ref[mid].v[BD_K_T] <= s)
            lo = mid;
        else
            hi = (uint16_t)(mid - 1);
    }
    const bd_knot_ref_t *a = &ref[lo], *b = a;
    float w = 0.0f;
    if (lo + 1 < n && s > a->v[BD_K_T]) {
        b = &ref[lo + 1];
        w = (s - a->v[BD_K_T]) / (b->v[BD_K_T] - a->v[BD_K_T]);
    }
    for (int j = 0; j < 6; j++) x[j] = a->v[BD_K_X + j] + w * (b->v[BD_K_X + j] - a->v[BD_K_X + j]);
    u[0] = a->v[BD_K_U];
    u[1] = a->v[BD_K_U + 1];
    memcpy(K, t->tv.gain[lo].K, sizeof t->tv.gain[lo].K);
}

void bd_traj_sample(bd_traj_t *t, float s, bd_point_t *out)
{
    uint16_t n = t->n_expected;
    if (n == 0) {
        memset(out, 0, sizeof *out);
        return;
    }
    if (t->cursor >= n || (t->cursor > 0 && t->pts[t->cursor].v[0] > s)) t->cursor = 0;
    while (t->cursor + 1 < n && t->pts[t->cursor + 1].v[0] <= s) t->cursor++;
    const bd_point_t *a = &t->pts[t->cursor];
    if (t->cursor + 1 >= n || s <= a->v[0]) {
        *out = *a;
        out->v[0] = s;
        return;
    }
    const bd_point_t *b = &t->pts[t->cursor + 1];
    float w = (s - a->v[0]) / (b->v[0] - a->v[0]);
    for (int j = 1; j < BD_POINT_FLOATS; j++) out->v[j] = a->v[j] + w * (b->v[j] - a->v[j]);
    out->v[0] = s;
}
