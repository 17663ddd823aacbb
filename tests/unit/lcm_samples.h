/* lcm_samples.h - one valid message of every LCM type, every field set, every array and
 * string non-empty, encoded by lcm-gen's own encoders. Used by phc_test (round trips,
 * truncations, lying counts) and by tests/fuzz/lcm_seeds.c (the fuzzers' seed corpora).
 *
 * The byte offsets in sample_counts() are where the count and length fields of these
 * samples lie on the wire, worked out by hand from the .lcm files (not by the code under
 * test); phc_test checks that each holds the value it should before it patches it.
 */
#ifndef LCM_SAMPLES_H
#define LCM_SAMPLES_H

#include "phc.h"

#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <stdlib.h>

static int32_t sample_absorbed[] = {7, 3};
static double sample_vx[] = {1, 30, 15}, sample_vy[] = {2, 2, 20};
static uint8_t sample_pixels[6] = {0, 10, 255, 3, 4, 5};

static inline physarum_blob_t sample_blob(int32_t id)
{
    physarum_blob_t b = {id,  0,   150, 180, 50.5, 60.25, 40,    50,  61,  70, 12.5,
                         0.3, 4.1, 3.2, 0.9, 2.5,  0.01,  -0.02, 100, 200, 2,  sample_absorbed};
    return b;
}

static inline physarum_stimulus_t sample_stimulus(void)
{
    physarum_stimulus_t s = {5,         "light", "polygon", 1, 2, 0, 0,   0,  3, sample_vx,
                             sample_vy, 10,      2.5,       0, 0, 1, 0.4, 77, 0, "steer"};
    return s;
}

/* sample_encode returns a malloc'd encoding of the sample of type t and its length. */
static inline uint8_t *sample_encode(phc_type t, int *len)
{
    physarum_blob_t blobs[2] = {sample_blob(1), sample_blob(2)};
    physarum_blobs_t bs = {1700000000000000, 420, 400, 100, 2, blobs};
    physarum_stimulus_t items[1] = {sample_stimulus()};
    physarum_stimuli_t st = {1, 421, 1, items};
    physarum_flux_frame_t f = {2, 422, 0, 0, 0, 6, 4, 2, 3, 2, 40.0, 1, 6, sample_pixels};
    physarum_status_t s = {3,  423, 199.5, 200, "running", 400, 2, 1,  10, 1, 0, 0, 99, 0,
                           0,  7,   11,    13,  17,        "PHYSARUM_", "tcp://127.0.0.1:7700",
                           "none", 200, 120, 23, 29, "snap-0000000002", ""};
    physarum_event_t e = {4, 424, "steer", "attract", "{\"x\": 1}", "ok", "stimulus 5"};
    uint8_t *buf = malloc(4096);
    switch (t) {
    case PHC_FLUX_FRAME:
        *len = physarum_flux_frame_t_encode(buf, 0, 4096, &f);
        break;
    case PHC_BLOB:
        *len = physarum_blob_t_encode(buf, 0, 4096, &blobs[0]);
        break;
    case PHC_BLOBS:
        *len = physarum_blobs_t_encode(buf, 0, 4096, &bs);
        break;
    case PHC_STIMULUS:
        *len = physarum_stimulus_t_encode(buf, 0, 4096, &items[0]);
        break;
    case PHC_STIMULI:
        *len = physarum_stimuli_t_encode(buf, 0, 4096, &st);
        break;
    case PHC_STATUS:
        *len = physarum_status_t_encode(buf, 0, 4096, &s);
        break;
    default:
        *len = physarum_event_t_encode(buf, 0, 4096, &e);
        break;
    }
    return buf;
}

/* sample_reencode encodes a decoded message of type t again with lcm-gen's encoder. */
static inline int sample_reencode(phc_type t, const phc_msg *m, uint8_t *buf, int cap)
{
    switch (t) {
    case PHC_FLUX_FRAME:
        return physarum_flux_frame_t_encode(buf, 0, cap, &m->flux_frame);
    case PHC_BLOB:
        return physarum_blob_t_encode(buf, 0, cap, &m->blob);
    case PHC_BLOBS:
        return physarum_blobs_t_encode(buf, 0, cap, &m->blobs);
    case PHC_STIMULUS:
        return physarum_stimulus_t_encode(buf, 0, cap, &m->stimulus);
    case PHC_STIMULI:
        return physarum_stimuli_t_encode(buf, 0, cap, &m->stimuli);
    case PHC_STATUS:
        return physarum_status_t_encode(buf, 0, cap, &m->status);
    default:
        return physarum_event_t_encode(buf, 0, cap, &m->event);
    }
}

/* A count or string length on the wire of a sample: its offset and its honest value. */
typedef struct {
    int offset;
    int32_t value;
} sample_count;

/* sample_counts lists the count and length fields of the sample of t (up to 8). */
static inline int sample_counts(phc_type t, sample_count *out)
{
    /* Offsets count the 8-byte fingerprint. blob_t: 4 int32 (16), cx cy (16), box (16),
     * 8 doubles (64), born and lineage_step (16): nabsorbed at 8 + 128 = 136. */
    static const sample_count blob[] = {{136, 2}};
    /* blobs_t: utime step (16), particles strays (8): nblobs at 32; the first blob at 36,
     * its nabsorbed at 36 + 128, its 2 ids end at 176; the second blob's at 176 + 128. */
    static const sample_count blobs[] = {{32, 2}, {164, 2}, {304, 2}};
    /* stimulus_t: id at 8, kind "light" (4 + 6) at 12, shape "polygon" (4 + 8) at 22, five
     * doubles from 34: nverts at 74; vx vy 48 bytes, 4 doubles, a boolean, a double and
     * two int64 (57): owner "steer" at 74 + 4 + 48 + 57 = 183. */
    static const sample_count stimulus[] = {{12, 6}, {22, 8}, {74, 3}, {183, 6}};
    /* stimuli_t: count at 24, the item from 28: each offset above + 20. */
    static const sample_count stimuli[] = {{24, 1}, {32, 6}, {42, 8}, {94, 3}, {203, 6}};
    /* flux_frame_t: utime step (16), kind (1), 7 int32 (28), scale (8), auto_scale (1):
     * size at 8 + 54 = 62. */
    static const sample_count frame[] = {{62, 6}};
    /* status_t: four 8-byte fields, then mode "running" (ending at 52); 3 int32 and 11
     * int64 fields, then prefix "PHYSARUM_" at 152, endpoint "tcp://127.0.0.1:7700" at
     * 166 and auth "none" at 191. */
    static const sample_count status[] = {{40, 8}, {152, 10}, {166, 21}, {191, 5}};
    /* event_t: utime step, then "steer", "attract", "{\"x\": 1}", "ok", "stimulus 5". */
    static const sample_count event[] = {{24, 6}, {34, 8}, {46, 9}, {59, 3}, {66, 11}};
    const sample_count *src[PHC_NTYPES] = {frame, blob, blobs, stimulus, stimuli, status, event};
    const int n[PHC_NTYPES] = {1, 1, 3, 4, 5, 4, 5};
    for (int i = 0; i < n[t]; i++)
        out[i] = src[t][i];
    return n[t];
}

#endif
