/* analyst.h - blob analysis on a thread of its own, on a copy of the state.
 *
 * At 10^6 particles an analysis takes about 28 ms, a step's time or more: on the stepping
 * thread it stops the model for that long. analyst_start copies what an analysis reads
 * (the cell grid, the trail and the particles: about 2 ms at that scale, a memcpy) and
 * analyses the copy on the analyst's thread while the model steps on.
 *
 * Ownership. From analyst_start to analyst_finish the tracker belongs to the analyst's
 * thread: its owner must not read or change it. analyst_finish gives it back.
 *
 * Results. The analysis sees the same view an analysis on the stepping thread at the
 * same step would see, so its descriptors and ids are the same to the bit; only when
 * they become readable differs.
 *
 * The thread starts with the first job, so an owner that never starts one has none.
 */
#ifndef ANALYST_H
#define ANALYST_H

#include "blob.h"
#include "ph_err.h"
#include "sim.h"

#include <stdbool.h>

typedef struct analyst analyst_t;

/* analyst_create makes an analyst with no job (and no thread yet); NULL on no memory. */
analyst_t *analyst_create(void);

/* analyst_destroy finishes a job under way, stops the thread; NULL is ignored. */
void analyst_destroy(analyst_t *a);

/* analyst_start copies v and analyses the copy into t on the analyst's thread. There
 * must be no job under way (analyst_busy false). PH_ENOMEM, with msg, when the copy or
 * the thread cannot be had: then nothing started and t is untouched. */
ph_err analyst_start(analyst_t *a, blob_tracker *t, const sim_view *v, ph_msg *msg);

/* analyst_busy: a job was started and not finished. */
bool analyst_busy(const analyst_t *a);

/* analyst_ready: busy, and the analysis is done, so analyst_finish will not wait. */
bool analyst_ready(analyst_t *a);

/* analyst_finish waits for the job under way and gives its tracker back; returns what
 * blob_analyze returned (PH_OK when there was no job), and in *seconds (if not NULL) how
 * long the analysis itself took. */
ph_err analyst_finish(analyst_t *a, double *seconds);

/* analyst_again makes the last job's analysis again, into t, on the caller's thread,
 * from the copy it kept: after a failure (no memory), which leaves the tracker as it was
 * (blob_analyze). PH_EINVAL when there is no such copy, or a job is under way. */
ph_err analyst_again(analyst_t *a, blob_tracker *t);

#endif
