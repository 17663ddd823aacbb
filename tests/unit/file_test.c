/* file_test.c - file_read, file_read_checked and file_check: regular files of at most the
 * limit are read whole (a head check first sees their first bytes and size); FIFOs
 * (without blocking), devices, directories, symlinks to them and files too large are
 * refused with PH_EIO naming the path. */
#include "file.h"
#include "tcase.h"

#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static char dir[] = "/tmp/file_test.XXXXXX";

static const char *at(const char *name)
{
    static char path[256];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    return path;
}

static void write_file(const char *name, const char *text, size_t n)
{
    FILE *f = fopen(at(name), "wb");
    fwrite(text, 1, n, f);
    fclose(f);
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void test_regular_files_read_whole(void)
{
    write_file("a", "hello\0world", 11);
    file_data f;
    ph_msg m;
    CHECK(file_read(at("a"), "test file", 11, &f, &m) == PH_OK);
    CHECK(f.len == 11 && !memcmp(f.data, "hello\0world", 11) && f.data[11] == 0);
    file_free(&f);
    CHECK(file_read(at("a"), "test file", 10, &f, &m) == PH_EIO);
    CHECK(strstr(m.text, at("a")) && strstr(m.text, "more than the 10"));
    CHECK(f.data == NULL);
    chmod(at("a"), 0640);
    CHECK(file_read(at("a"), "test file", 100, &f, &m) == PH_OK && f.mode == 0640);
    file_free(&f);
    write_file("empty", "", 0);
    CHECK(file_read(at("empty"), "test file", 100, &f, &m) == PH_OK && f.len == 0);
    file_free(&f);
    CHECK(file_check(at("a"), "test file", 11, &m) == PH_OK);
}

/* refused: file_read and file_check refuse path at once, naming it and `why`. */
static void refused(const char *path, const char *why)
{
    file_data f;
    ph_msg m;
    double t0 = now_s();
    CHECKF(file_read(path, "test file", 1 << 20, &f, &m) == PH_EIO, "%s", path);
    CHECKF(strstr(m.text, path) && strstr(m.text, why), "%s: %s", path, m.text);
    CHECKF(file_check(path, "test file", 1 << 20, &m) == PH_EIO, "%s", path);
    CHECKF(now_s() - t0 < 0.5, "%s took %.3f s", path, now_s() - t0);
}

static void test_what_is_not_a_regular_file(void)
{
    char fifo[256];
    snprintf(fifo, sizeof fifo, "%s", at("fifo"));
    CHECK(mkfifo(fifo, 0600) == 0);
    refused(fifo, "a FIFO");
    CHECK(symlink(fifo, at("to_fifo")) == 0);
    refused(at("to_fifo"), "a FIFO");
    refused("/dev/zero", "a character device");
    CHECK(symlink("/dev/zero", at("to_zero")) == 0);
    refused(at("to_zero"), "a character device");
    refused(dir, "a directory");
    refused(at("nothing"), "cannot open");
}

static void test_too_large(void)
{
    FILE *f = fopen(at("big"), "wb");
    CHECK(f && ftruncate(fileno(f), (1 << 20) + 1) == 0); /* sparse */
    fclose(f);
    refused(at("big"), "more than the 1048576");
}

/* What a head check saw, and whether it lets the file be read. */
typedef struct {
    char head[8];
    size_t n;
    uint64_t size;
    bool pass;
} seen;

static ph_err note_head(const void *head, size_t n, uint64_t size, void *ctx, ph_msg *msg)
{
    seen *s = ctx;
    memcpy(s->head, head, n < sizeof s->head ? n : sizeof s->head);
    s->n = n, s->size = size;
    return s->pass ? PH_OK : ph_fail(msg, PH_EFORMAT, "the head says no");
}

/* file_read_checked shows the check the first bytes and fstat's size before it reads on:
 * a refusal is the check's, after the kind and path, and reads nothing more; a file
 * shorter than the head shows what it has. */
static void test_head_checked_first(void)
{
    write_file("a", "hello\0world", 11);
    file_data f;
    ph_msg m;
    seen s = {.pass = true};
    CHECK(file_read_checked(at("a"), "test file", 100, 4, note_head, &s, &f, &m) == PH_OK);
    CHECK(s.n == 4 && !memcmp(s.head, "hell", 4) && s.size == 11);
    CHECK(f.len == 11 && !memcmp(f.data, "hello\0world", 11));
    file_free(&f);
    s.pass = false;
    CHECK(file_read_checked(at("a"), "test file", 100, 4, note_head, &s, &f, &m) == PH_EFORMAT);
    CHECKF(strstr(m.text, "test file") && strstr(m.text, at("a")) &&
           strstr(m.text, "the head says no") && f.data == NULL, "%s", m.text);
    s.pass = true;
    CHECK(file_read_checked(at("a"), "test file", 100, 64, note_head, &s, &f, &m) == PH_OK);
    CHECK(s.n == 11 && s.size == 11);
    file_free(&f);
    /* the file's own checks come first: a FIFO is refused without a wait, unseen */
    s.n = 99;
    CHECK(mkfifo(at("fifo2"), 0600) == 0);
    CHECK(file_read_checked(at("fifo2"), "test file", 100, 4, note_head, &s, &f, &m) == PH_EIO);
    CHECK(s.n == 99 && strstr(m.text, "a FIFO"));
}

static const tcase cases[] = {
    {"regular_files_read_whole", test_regular_files_read_whole},
    {"what_is_not_a_regular_file", test_what_is_not_a_regular_file},
    {"too_large", test_too_large},
    {"head_checked_first", test_head_checked_first},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    if (!mkdtemp(dir))
        return 2;
    int rc = tcase_main(cases, argc, argv);
    const char *names[] = {"a", "empty", "fifo", "to_fifo", "to_zero", "big", "fifo2"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        unlink(at(names[i]));
    rmdir(dir);
    return rc;
}
