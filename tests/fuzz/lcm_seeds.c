/* lcm_seeds.c - writes the seed corpora of the fuzz_lcm_* targets: the valid sample of
 * each LCM type (tests/unit/lcm_samples.h) as DIR/lcm_<type>/sample, and for the blobs
 * the 168-byte message of one blob (issue 10's datagram, honest). Run once by hand:
 *   build/tests/fuzz/lcm_seeds tests/fuzz/corpus */
#include "lcm_samples.h"

#include <stdio.h>
#include <sys/stat.h>

static int write_seed(const char *dir, phc_type t, const char *name, const uint8_t *p, int n)
{
    char path[512];
    snprintf(path, sizeof path, "%s/lcm_%s", dir, phc_lcm_type_name(t));
    mkdir(path, 0755);
    snprintf(path, sizeof path, "%s/lcm_%s/%s", dir, phc_lcm_type_name(t), name);
    FILE *f = fopen(path, "wb");
    int ok = f && fwrite(p, 1, (size_t)n, f) == (size_t)n;
    if (f)
        ok = fclose(f) == 0 && ok;
    if (!ok)
        fprintf(stderr, "lcm_seeds: cannot write %s\n", path);
    return ok ? 0 : 1;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: lcm_seeds CORPUS_DIR\n");
        return 2;
    }
    int bad = 0;
    for (int t = 0; t < PHC_NTYPES; t++) {
        int len;
        uint8_t *buf = sample_encode(t, &len);
        bad += write_seed(argv[1], t, "sample", buf, len);
        free(buf);
    }
    physarum_blob_t b = sample_blob(1);
    b.nabsorbed = 0;
    physarum_blobs_t bs = {1, 2, 150, 0, 1, &b};
    uint8_t one[256];
    int len = physarum_blobs_t_encode(one, 0, sizeof one, &bs);
    bad += write_seed(argv[1], PHC_BLOBS, "one_blob", one, len);
    return bad ? 1 : 0;
}
