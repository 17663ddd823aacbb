/* fuzz_command.c - libFuzzer target: arbitrary bytes as a command request, executed on a
 * small live world (decoder, validator and handlers together). Every input must produce
 * exactly one reply map, or a pending step, and never crash or leak. */
#include "cmd.h"

#include <stdlib.h>
#include <string.h>

static physd *world;

static void setup(void)
{
    ph_msg m;
    static const char cfg[] = "{\"arena\": {\"width\": 48, \"height\": 48}, \"setup\": "
                              "[{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200}],"
                              "\"commands\": {\"max_step\": 20, \"max_frame_bytes\": 4096},"
                              "\"telemetry\": {\"frame_max_bytes\": 4096}}";
    cfg_t *c = cfg_parse(cfg, strlen(cfg), "fuzz", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    if (!c || !(world = physd_create(c, 0, &m)))
        abort();
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    if (!world)
        setup();
    if (len > 65536)
        return 0;
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    cmd_pending p = {0};
    bool done = cmd_execute(world, "fuzzer", (const char *)data, len, &out, &p);
    if (!done) {
        for (uint64_t i = 0; i < p.remaining; i++)
            sim_step(world_sim(world->world));
        cmd_finish_step(world, &p, &out);
    }
    if (out.size == 0)
        abort(); /* every request gets a reply */
    msgpack_sbuffer_destroy(&out);
    /* Keep the world small and bounded across inputs. */
    sim_t *sim = world_sim(world->world);
    if (sim_particle_count(sim) > 2000 || stim_count(sim_stimuli(sim)) > 200) {
        ph_msg m;
        cmd_reset(world, 1, &m);
    }
    return 0;
}
