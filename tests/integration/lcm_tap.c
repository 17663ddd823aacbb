/* lcm_tap.c - a test helper: subscribes to every channel of a physarumd prefix and
 * prints each message decoded, one JSON object a line, so tests in any language can
 * assert on the telemetry. Frames are summarised (size, sum of pixels), not dumped.
 *
 * Usage: lcm_tap URL PREFIX SECONDS
 * Only for our own messages on a private network: the generated decoders trust their
 * length fields.
 */
#include "phc.h"
#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <inttypes.h>
#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static void json_str(const char *s)
{
    putchar('"');
    for (; *s; s++) {
        if (*s == '"' || *s == '\\')
            printf("\\%c", *s);
        else if ((unsigned char)*s < 0x20)
            printf("\\u%04x", *s);
        else
            putchar(*s);
    }
    putchar('"');
}

static void on_flux(const lcm_recv_buf_t *rb, const char *ch, const physarum_flux_frame_t *m,
                    void *u)
{
    (void)rb, (void)u;
    uint64_t sum = 0;
    int32_t nonzero = 0;
    for (int32_t i = 0; i < m->size; i++)
        sum += m->data[i], nonzero += m->data[i] != 0;
    printf("{\"channel\":\"%s\",\"step\":%" PRId64 ",\"kind\":%d,\"width\":%d,\"height\":%d,"
           "\"downsample\":%d,\"scale\":%.9g,\"size\":%d,\"sum\":%" PRIu64 ",\"nonzero\":%d}\n",
           ch, m->step, m->kind, m->width, m->height, m->downsample, m->scale, m->size, sum,
           nonzero);
}

static void on_blobs(const lcm_recv_buf_t *rb, const char *ch, const physarum_blobs_t *m, void *u)
{
    (void)rb, (void)u;
    printf("{\"channel\":\"%s\",\"step\":%" PRId64 ",\"particles\":%d,\"strays\":%d,\"blobs\":[",
           ch, m->step, m->particles, m->strays);
    for (int i = 0; i < m->nblobs; i++) {
        const physarum_blob_t *b = &m->blobs[i];
        printf("%s{\"id\":%d,\"parent\":%d,\"count\":%d,\"area\":%d,\"cx\":%.6f,\"cy\":%.6f,"
               "\"circularity\":%.6f,\"absorbed\":[",
               i ? "," : "", b->id, b->parent, b->count, b->area, b->cx, b->cy, b->circularity);
        for (int k = 0; k < b->nabsorbed; k++)
            printf("%s%d", k ? "," : "", b->absorbed[k]);
        printf("]}");
    }
    printf("]}\n");
}

static void on_stimuli(const lcm_recv_buf_t *rb, const char *ch, const physarum_stimuli_t *m,
                       void *u)
{
    (void)u;
    printf("{\"channel\":\"%s\",\"step\":%" PRId64 ",\"bytes\":%u,\"items\":[", ch, m->step,
           rb->data_size);
    for (int i = 0; i < m->count; i++) {
        const physarum_stimulus_t *s = &m->items[i];
        printf("%s{\"id\":%d,\"kind\":", i ? "," : "", s->id);
        json_str(s->kind);
        printf(",\"shape\":");
        json_str(s->shape);
        printf(",\"x\":%.6g,\"y\":%.6g,\"weight\":%.6g,\"value\":%.6g,\"owner\":", s->x, s->y,
               s->weight, s->value);
        json_str(s->owner);
        printf("}");
    }
    printf("]}\n");
}

static void on_status(const lcm_recv_buf_t *rb, const char *ch, const physarum_status_t *m, void *u)
{
    (void)rb, (void)u;
    printf("{\"channel\":\"%s\",\"step\":%" PRId64 ",\"steps_per_s\":%.3f,\"mode\":", ch, m->step,
           m->steps_per_s);
    json_str(m->mode);
    printf(",\"particles\":%d,\"blobs\":%d,\"clients\":%d,\"served\":%" PRId64
           ",\"rejected\":%" PRId64 ",\"refused\":%" PRId64 ",\"released\":%" PRId64
           ",\"sent\":%" PRId64 ",\"seed\":%" PRId64 ",\"state_hash\":\"%016" PRIx64
           "\",\"instance\":\"%016" PRIx64 "\",\"durable_step\":%" PRId64
           ",\"journal_bytes\":%" PRId64 ",\"last_snapshot\":",
           m->particles, m->blobs, m->clients, m->commands_served, m->commands_rejected,
           m->clients_refused, m->stimuli_released, m->messages_sent, m->seed,
           (uint64_t)m->state_hash, (uint64_t)m->instance_id, m->durable_step,
           m->journal_bytes);
    json_str(m->last_snapshot);
    printf(",\"persistence_error\":");
    json_str(m->persistence_error);
    printf("}\n");
}

static void on_event(const lcm_recv_buf_t *rb, const char *ch, const physarum_event_t *m, void *u)
{
    (void)rb, (void)u;
    printf("{\"channel\":\"%s\",\"step\":%" PRId64 ",\"client\":", ch, m->step);
    json_str(m->client);
    printf(",\"command\":");
    json_str(m->command);
    printf(",\"args\":");
    json_str(m->args);
    printf(",\"result\":");
    json_str(m->result);
    printf(",\"message\":");
    json_str(m->message);
    printf("}\n");
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: lcm_tap URL PREFIX SECONDS\n");
        return 2;
    }
    ph_msg msg;
    lcm_t *lcm = phc_lcm_open(argv[1], &msg);
    if (!lcm) {
        fprintf(stderr, "lcm_tap: %s\n", msg.text);
        return 1;
    }
    char ch[80];
    const char *p = argv[2];
    snprintf(ch, sizeof ch, "%sFLUX", p);
    physarum_flux_frame_t_subscription_t *fs =
        physarum_flux_frame_t_subscribe(lcm, ch, on_flux, NULL);
    snprintf(ch, sizeof ch, "%sBLOBS", p);
    physarum_blobs_t_subscription_t *bs = physarum_blobs_t_subscribe(lcm, ch, on_blobs, NULL);
    physarum_blobs_t_subscription_set_queue_capacity(bs, 1000);
    snprintf(ch, sizeof ch, "%sSTIMULI", p);
    physarum_stimuli_t_subscription_t *ss = physarum_stimuli_t_subscribe(lcm, ch, on_stimuli, NULL);
    snprintf(ch, sizeof ch, "%sSTATUS", p);
    physarum_status_t_subscription_t *st = physarum_status_t_subscribe(lcm, ch, on_status, NULL);
    snprintf(ch, sizeof ch, "%sEVENTS", p);
    physarum_event_t_subscription_t *es = physarum_event_t_subscribe(lcm, ch, on_event, NULL);
    physarum_event_t_subscription_set_queue_capacity(es, 100000);
    printf("{\"channel\":\"(ready)\"}\n");
    fflush(stdout);
    double seconds = atof(argv[3]);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        clock_gettime(CLOCK_MONOTONIC, &t);
        double left = seconds - ((t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) * 1e-9);
        if (left <= 0)
            break;
        lcm_handle_timeout(lcm, (int)(left * 1000) + 1);
        fflush(stdout);
    }
    physarum_flux_frame_t_unsubscribe(lcm, fs);
    physarum_blobs_t_unsubscribe(lcm, bs);
    physarum_stimuli_t_unsubscribe(lcm, ss);
    physarum_status_t_unsubscribe(lcm, st);
    physarum_event_t_unsubscribe(lcm, es);
    lcm_destroy(lcm);
    return 0;
}
