/* lcm_spoof.c - a test helper that plays the spoofer of issue 10: it publishes hostile
 * telemetry on a channel with LCM's real udpm transport, as any local process can.
 *
 *   lcm_spoof URL CHANNEL PAYLOAD COUNT RATE [ARGS]
 *
 * PAYLOAD (RATE messages a second, 0 = as fast as it can, COUNT times):
 *   huge-blobs        168-byte BLOBS of one blob whose count says 2^31-1 blobs
 *   many-blobs N      a valid BLOBS of N blobs (the daemon lists 256 at most)
 *   truncated-blobs   BLOBS claiming 340 blobs (46 KB decoded), cut after 2,000 bytes
 *   nan-blobs         a BLOBS whose one blob's centroid is NaN, its counts adding up
 *   goal X Y          a plausible BLOBS: blob 1 of 1,500 particles centred at (X, Y)
 *   huge-stimuli      STIMULI of one item whose count says 2^31-1
 *   truncated-stimuli STIMULI claiming 1,000 items, cut after 1,000 bytes
 *   huge-frame        FLUX whose size says 2^31-1 bytes
 *   evil-status       STATUS whose mode is terminal escape sequences
 *   not-utf8-status   STATUS whose persistence error holds bytes that are not UTF-8
 *   nan-status        STATUS on prefix PHYSARUM_ whose steps_per_s is NaN
 *   file PATH         the bytes of a file
 * Only for private network namespaces (tests/integration/netns_run.sh).
 */
#include "physarum_blobs_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <lcm/lcm.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    uint8_t *p;
    int len;
} payload;

static void put32(uint8_t *p, int32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)((uint32_t)v >> (24 - 8 * i));
}

/* cell_of is v as a box edge: a forged NaN or huge centroid gets edge 0, since the cast
 * of such a double to int is undefined (UBSan's float-cast-overflow stopped the forger). */
static int32_t cell_of(double v)
{
    return v > -1e9 && v < 1e9 ? (int32_t)v : 0;
}

static physarum_blob_t one_blob(double x, double y, int32_t count)
{
    physarum_blob_t b = {1,
                         0,
                         count,
                         1200,
                         x,
                         y,
                         cell_of(x) - 20,
                         cell_of(y) - 20,
                         cell_of(x) + 20,
                         cell_of(y) + 20,
                         0,
                         0.1,
                         10,
                         9,
                         0.9,
                         3,
                         0,
                         0,
                         0,
                         0,
                         0,
                         NULL};
    return b;
}

/* blobs encodes n copies of b in one message whose counts add up. */
static payload blobs(physarum_blob_t b, int n)
{
    physarum_blob_t *items = calloc((size_t)n, sizeof *items);
    for (int i = 0; i < n; i++)
        items[i] = b, items[i].id = i + 1;
    physarum_blobs_t m = {1, 1, n * b.count, 0, n, items};
    payload out = {malloc((size_t)physarum_blobs_t_encoded_size(&m)), 0};
    out.len = physarum_blobs_t_encode(out.p, 0, physarum_blobs_t_encoded_size(&m), &m);
    free(items);
    return out;
}

static payload stimuli(int n)
{
    physarum_stimulus_t *items = calloc((size_t)n, sizeof *items);
    for (int i = 0; i < n; i++)
        items[i] = (physarum_stimulus_t){i + 1, "light", "disc", 10, 10, 0, 0,   5, 0, NULL,
                                         NULL,  0,       0,      0,  0,  0, 0.5, 0, 0, "spoof"};
    physarum_stimuli_t m = {1, 1, n, items};
    payload out = {malloc((size_t)physarum_stimuli_t_encoded_size(&m)), 0};
    out.len = physarum_stimuli_t_encode(out.p, 0, physarum_stimuli_t_encoded_size(&m), &m);
    free(items);
    return out;
}

static payload frame(void)
{
    static uint8_t px[4] = {1, 2, 3, 4};
    physarum_flux_frame_t m = {1, 1, 0, 0, 0, 2, 2, 1, 2, 2, 1.0, 0, 4, px};
    payload out = {malloc(256), 0};
    out.len = physarum_flux_frame_t_encode(out.p, 0, 256, &m);
    return out;
}

static payload status(char *mode, char *error)
{
    physarum_status_t m = {1,    1, 100, 100, mode,
                           1500, 1, 1,   0,   0,
                           0,    0, 0,   0,   0,
                           1,    0, 0, 0, "\x1b[2JPHYSARUM_", "tcp://\x1b[31mevil:1", "none",
                           100, 100, -1, 0, "", error};
    payload out = {malloc(512), 0};
    out.len = physarum_status_t_encode(out.p, 0, 512, &m);
    return out;
}

/* nan_status: a STATUS that discover takes (its prefix is its channel's) but for its rate */
static payload nan_status(void)
{
    physarum_status_t m = {1,    1, NAN, 100, "running",
                           1500, 1, 1,   0,   0,
                           0,    0, 0,   0,   0,
                           1,    0, 0, 0, "PHYSARUM_", "tcp://127.0.0.1:7700", "none",
                           100, 100, -1, 0, "", ""};
    payload out = {malloc(512), 0};
    out.len = physarum_status_t_encode(out.p, 0, 512, &m);
    return out;
}

static payload from_file(const char *path)
{
    payload out = {malloc(1 << 20), 0};
    FILE *f = fopen(path, "rb");
    if (f) {
        out.len = (int)fread(out.p, 1, 1 << 20, f);
        fclose(f);
    }
    return out;
}

/* make builds PAYLOAD; len 0 when it is unknown or lacks its arguments. */
static payload make(const char *what, int argc, char **argv)
{
    payload p = {NULL, 0};
    if (!strcmp(what, "huge-blobs")) {
        p = blobs(one_blob(100, 100, 150), 1); /* 168 bytes */
        put32(p.p + 32, INT32_MAX);
    } else if (!strcmp(what, "many-blobs") && argc >= 1) {
        p = blobs(one_blob(100, 100, 30), atoi(argv[0]));
    } else if (!strcmp(what, "truncated-blobs")) {
        p = blobs(one_blob(100, 100, 30), 340);
        p.len = 2000;
    } else if (!strcmp(what, "nan-blobs")) {
        p = blobs(one_blob(NAN, NAN, 1500), 1);
    } else if (!strcmp(what, "goal") && argc >= 2) {
        p = blobs(one_blob(atof(argv[0]), atof(argv[1]), 1500), 1);
    } else if (!strcmp(what, "huge-stimuli")) {
        p = stimuli(1);
        put32(p.p + 24, INT32_MAX);
    } else if (!strcmp(what, "truncated-stimuli")) {
        p = stimuli(1000);
        p.len = 1000;
    } else if (!strcmp(what, "huge-frame")) {
        p = frame();
        put32(p.p + 62, INT32_MAX);
    } else if (!strcmp(what, "evil-status")) {
        static char mode[] = "\x1b]0;pwned\x07\x1b[2J\x1b[31mrunning\x1b[0m", none[] = "";
        p = status(mode, none);
    } else if (!strcmp(what, "not-utf8-status")) {
        static char mode[] = "running";
        static char error[] = "disk \xff\xfe \xc3\x28 \xc2\x85 \xed\xa0\x80 full \xc3\xa9";
        p = status(mode, error);
    } else if (!strcmp(what, "nan-status")) {
        p = nan_status();
    } else if (!strcmp(what, "file") && argc >= 1) {
        p = from_file(argv[0]);
    }
    return p;
}

int main(int argc, char **argv)
{
    if (argc < 6) {
        fprintf(stderr, "usage: lcm_spoof URL CHANNEL PAYLOAD COUNT RATE [ARGS]\n");
        return 2;
    }
    payload p = make(argv[3], argc - 6, argv + 6);
    long count = atol(argv[4]);
    double rate = atof(argv[5]);
    lcm_t *lcm = p.len > 0 ? lcm_create(argv[1]) : NULL;
    if (!lcm) {
        fprintf(stderr, "lcm_spoof: %s\n", p.len > 0 ? "cannot start LCM" : "bad payload");
        free(p.p);
        return 2;
    }
    struct timespec gap = {0, rate > 0 ? (long)(1e9 / rate) : 0};
    long sent = 0;
    for (long i = 0; i < count; i++) {
        sent += lcm_publish(lcm, argv[2], p.p, (unsigned)p.len) == 0;
        if (rate > 0)
            nanosleep(&gap, NULL);
    }
    printf("{\"sent\":%ld,\"bytes\":%d}\n", sent, p.len);
    lcm_destroy(lcm);
    free(p.p);
    return sent == count ? 0 : 1;
}
