/* fuzz_command.c - libFuzzer target: arbitrary bytes as a command request, executed on a
 * small live world (decoder, validator and handlers together), built in memory by
 * tests/daemon/memd.h. Every input must produce exactly one reply map, or a pending step,
 * and never crash or leak. */
#include "fuzz.h"
#include "memd.h"

#include <stdlib.h>
#include <string.h>

static const char config[] = "{\"seed\": 1, \"arena\": {\"width\": 48, \"height\": 48},"
                             "\"run\": {\"mode\": \"lockstep\"}, \"setup\": "
                             "[{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200}],"
                             "\"commands\": {\"max_step\": 20, \"max_frame_bytes\": 4096},"
                             "\"telemetry\": {\"frame_max_bytes\": 4096}}";
static memd *world;
static char outcome[96] = "(none)";

void fuzz_fresh(void)
{
    ph_msg m;
    memd_close(world);
    if (!(world = memd_open(config, 0, &m)))
        abort();
}

const char *fuzz_outcome(void)
{
    return outcome;
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    if (!world)
        fuzz_fresh();
    snprintf(outcome, sizeof outcome, "(too long)");
    if (len > 65536)
        return 0;
    memd_reply r;
    memd_request(world, "fuzzer", data, len, &r);
    if (!r.map)
        abort(); /* every request gets one reply map */
    memd_outcome(&r, outcome, sizeof outcome);
    memd_reply_free(&r);
    /* Keep the world small and bounded across inputs. */
    const sim_t *s = memd_sim(world);
    if (sim_particle_count(s) > 2000 || stim_count(sim_stimuli(s)) > 200)
        fuzz_fresh();
    return 0;
}
