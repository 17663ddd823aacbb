/* fuzz_lcm.c - libFuzzer target: arbitrary bytes as a telemetry datagram of one LCM type
 * (PHC_FUZZ_TYPE, set per target by CMake: fuzz_lcm_blobs_t and so on), through the
 * clients' one decode path, phc_lcm_decode, then what the clients do with a message
 * (ctl and snap keep copies; ctl prints the status's mode escaped). It must never crash,
 * leak or allocate beyond the bytes it was given; and what it accepts must be exactly
 * what lcm-gen's encoder writes: decoded and encoded again, it comes back byte for byte. */
#include "fuzz.h"
#include "lcm_samples.h"
#include "phc.h"

#include <stdlib.h>
#include <string.h>

/* keep copies and frees m as the clients do, for every type. */
static void keep(const phc_msg *m)
{
    char text[64];
    switch (PHC_FUZZ_TYPE) {
    case PHC_FLUX_FRAME:
        physarum_flux_frame_t_destroy(physarum_flux_frame_t_copy(&m->flux_frame));
        break;
    case PHC_BLOB:
        physarum_blob_t_destroy(physarum_blob_t_copy(&m->blob));
        break;
    case PHC_BLOBS:
        physarum_blobs_t_destroy(physarum_blobs_t_copy(&m->blobs));
        break;
    case PHC_STIMULUS:
        physarum_stimulus_t_destroy(physarum_stimulus_t_copy(&m->stimulus));
        break;
    case PHC_STIMULI:
        physarum_stimuli_t_destroy(physarum_stimuli_t_copy(&m->stimuli));
        break;
    case PHC_STATUS:
        physarum_status_t_destroy(physarum_status_t_copy(&m->status));
        phc_escape(m->status.mode, text, sizeof text);
        break;
    default:
        physarum_event_t_destroy(physarum_event_t_copy(&m->event));
        phc_escape(m->event.args, text, sizeof text);
        break;
    }
}

static const char *outcome = "(none)";

void fuzz_fresh(void) {}

const char *fuzz_outcome(void)
{
    return outcome;
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    phc_msg m;
    outcome = "refused";
    if (phc_lcm_decode(PHC_FUZZ_TYPE, data, len, &m, NULL) != PH_OK)
        return 0;
    outcome = "accepted";
    uint8_t *again = malloc(len);
    if (!again || sample_reencode(PHC_FUZZ_TYPE, &m, again, (int)len) != (int)len ||
        memcmp(again, data, len))
        abort(); /* the walk accepted something the decoder read otherwise */
    free(again);
    keep(&m);
    phc_lcm_release(PHC_FUZZ_TYPE, &m);
    return 0;
}
