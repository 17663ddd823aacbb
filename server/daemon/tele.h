/* tele.h - telemetry over LCM: flux frames, blob descriptors, stimuli, status and
 * events, on channels named PREFIX + FLUX / BLOBS / STIMULI / STATUS / EVENTS.
 *
 * Each function publishes one message now; when to publish is the main loop's choice.
 * A failed publication is counted, never fatal: telemetry must not stop the model.
 */
#ifndef TELE_H
#define TELE_H

#include "config.h"
#include "ph_err.h"
#include "physd.h"

#include <stdint.h>

/* tele_create opens LCM at cfg->lcm_url. Returns NULL with msg when LCM cannot start
 * (for udpm: no multicast route, or the port is refused). */
tele_t *tele_create(const cfg_t *cfg, ph_msg *msg);
void tele_destroy(tele_t *t);

void tele_blobs(tele_t *t, physd *d);
void tele_frame(tele_t *t, physd *d);
/* tele_stimuli publishes the whole stimulus list; its size in bytes (0: none sent). */
size_t tele_stimuli(tele_t *t, physd *d);
void tele_status(tele_t *t, physd *d, double steps_per_s);
void tele_event(tele_t *t, uint64_t step, const char *client, const char *command, const char *args,
                const char *result, const char *message);

/* tele_channel writes PREFIX + suffix into out. */
void tele_channel(const tele_t *t, const char *suffix, char *out, size_t cap);

typedef struct {
    uint64_t sent, errors, frames_skipped;
} tele_stats;

tele_stats tele_get_stats(const tele_t *t);

/* tele_frame_downsample returns the factor used for a w x h lattice: the configured one,
 * or the smallest whose frame fits frame_max_bytes. */
int tele_frame_downsample(const cfg_t *cfg, int w, int h);

/* tele_frame_misfit: whether settings can publish a w x h lattice's frames at all. NULL
 * when they can; else the field at fault ("frame_downsample" when the one given is too
 * small for max_bytes, "frame_max_bytes" when no downsample fits), with why filled. */
const char *tele_frame_misfit(int w, int h, uint32_t max_bytes, uint32_t downsample, char *why,
                              size_t cap);

#endif
