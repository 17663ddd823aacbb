/* replay.c - runs a fuzz target's entry point over files, without libFuzzer: the normal
 * build replays the seed corpus and every kept reproducer as a regression test.
 *
 *   replay_TARGET [FILE_OR_DIR...] [--expected FILE_OR_DIR...]
 *
 * Inputs before --expected need only run. Those after it are reproducers: each NAME has
 * NAME.expect beside it, one line, the outcome the target must report for it
 * (fuzz_outcome: e.g. "bad_format" or "accepted"), run on a fresh target (fuzz_fresh),
 * so that a fix that changes what the input gets, not only whether it crashes, is seen.
 * A reproducer without its .expect fails too. Directories are read in name order, and
 * .expect files are never inputs. Exit 0 when every input ran and every outcome matched.
 */
#include "fuzz.h"

#include <dirent.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#define EXPECT_SUFFIX ".expect"

static bool is_expectation(const char *name)
{
    size_t n = strlen(name), k = strlen(EXPECT_SUFFIX);
    return n >= k && !strcmp(name + n - k, EXPECT_SUFFIX);
}

/* read_expectation reads PATH.expect's first line into out; false when there is none. */
static bool read_expectation(const char *path, char *out, size_t cap)
{
    char name[4200];
    snprintf(name, sizeof name, "%s%s", path, EXPECT_SUFFIX);
    FILE *f = fopen(name, "r");
    if (!f)
        return false;
    bool got = fgets(out, (int)cap, f) != NULL;
    fclose(f);
    out[strcspn(out, "\r\n")] = 0;
    return got && out[0];
}

/* run_file runs one input; returns the number of failures (0 or 1). */
static int run_file(const char *path, bool expected)
{
    char want[128] = "";
    if (expected && !read_expectation(path, want, sizeof want)) {
        fprintf(stderr, "replay: %s has no outcome recorded in %s%s\n", path, path, EXPECT_SUFFIX);
        return 1;
    }
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "replay: cannot open %s\n", path);
        return 1;
    }
    static unsigned char buf[1 << 20];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    if (expected)
        fuzz_fresh();
    LLVMFuzzerTestOneInput(buf, n);
    if (expected && strcmp(fuzz_outcome(), want)) {
        fprintf(stderr, "replay: %s: outcome \"%s\", recorded \"%s\"\n", path, fuzz_outcome(),
                want);
        return 1;
    }
    return 0;
}

/* run_dir runs every input in dir, in name order; counts them into *ran. */
static int run_dir(const char *dir, bool expected, int *ran)
{
    struct dirent **list;
    int n = scandir(dir, &list, NULL, alphasort), bad = 0;
    if (n < 0) {
        fprintf(stderr, "replay: cannot read %s\n", dir);
        return 1;
    }
    for (int i = 0; i < n; i++) {
        const char *name = list[i]->d_name;
        if (name[0] != '.' && !is_expectation(name)) {
            char path[4096];
            snprintf(path, sizeof path, "%s/%s", dir, name);
            bad += run_file(path, expected), ++*ran;
        }
        free(list[i]);
    }
    free(list);
    return bad;
}

int main(int argc, char **argv)
{
    int ran = 0, bad = 0, checked = 0;
    bool expected = false;
    for (int i = 1; i < argc; i++) {
        struct stat st;
        int before = ran;
        if (!strcmp(argv[i], "--expected")) {
            expected = true;
            continue;
        }
        if (stat(argv[i], &st) == 0 && S_ISDIR(st.st_mode))
            bad += run_dir(argv[i], expected, &ran);
        else
            bad += run_file(argv[i], expected), ran++;
        if (expected)
            checked += ran - before;
    }
    printf("replayed %d inputs (%d against their recorded outcome), %d failed\n", ran, checked,
           bad);
    return bad || ran == 0;
}
