/* file.c - bounded reading of regular files (see file.h). */
#include "file.h"

#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char *kind_of(mode_t m)
{
    if (S_ISFIFO(m))
        return "a FIFO";
    if (S_ISDIR(m))
        return "a directory";
    if (S_ISCHR(m))
        return "a character device";
    if (S_ISBLK(m))
        return "a block device";
    if (S_ISSOCK(m))
        return "a socket";
    return "not a plain file";
}

/* refusal fails with why the opened file may not be read; PH_OK when it may. */
static ph_err refusal(const char *path, const char *what, size_t limit, int fd, struct stat *st,
                      ph_msg *msg)
{
    if (fstat(fd, st) != 0)
        return ph_fail(msg, PH_EIO, "cannot stat %s \"%s\": %s", what, path, strerror(errno));
    if (!S_ISREG(st->st_mode))
        return ph_fail(msg, PH_EIO, "%s \"%s\" is not a regular file (%s)", what, path,
                       kind_of(st->st_mode));
    if ((unsigned long long)st->st_size > limit)
        return ph_fail(msg, PH_EIO, "%s \"%s\" is %lld bytes, more than the %zu allowed", what,
                       path, (long long)st->st_size, limit);
    return PH_OK;
}

/* open_checked opens path without blocking (open itself blocks on a FIFO without a
 * writer) and returns the descriptor of a regular file of at most limit bytes, or -1. */
static int open_checked(const char *path, const char *what, size_t limit, struct stat *st,
                        ph_msg *msg)
{
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) {
        ph_fail(msg, PH_EIO, "cannot open %s \"%s\": %s", what, path, strerror(errno));
        return -1;
    }
    if (refusal(path, what, limit, fd, st, msg)) {
        close(fd);
        return -1;
    }
    return fd;
}

/* read_all reads to the end of the file, up to limit + 1 bytes (which tells a file that
 * grew past the limit since fstat), into a buffer that grows as needed: fstat's size
 * may be stale, and is 0 for files the kernel makes up as they are read. Returns the
 * byte count, -1 on a read error (errno set), -2 without memory. */
static ssize_t read_all(int fd, size_t size_hint, size_t limit, char **out)
{
    size_t cap = (size_hint < limit ? size_hint : limit) + 1, n = 0;
    char *buf = malloc(cap + 1); /* + the NUL */
    *out = buf;
    if (!buf)
        return -2;
    for (;;) {
        if (n == cap) { /* full: grow, unless limit + 1 bytes are in already */
            if (cap > limit)
                return (ssize_t)n;
            size_t bigger = cap > limit / 2 ? limit + 1 : 2 * cap;
            char *p = realloc(buf, bigger + 1);
            if (!p)
                return -2;
            *out = buf = p, cap = bigger;
        }
        ssize_t r = read(fd, buf + n, cap - n);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0)
            return r < 0 ? -1 : (ssize_t)n;
        n += (size_t)r;
    }
}

/* read_open reads the file open on fd (checked by open_checked into *st) and closes it. */
static ph_err read_open(int fd, const char *path, const char *what, size_t limit,
                        const struct stat *st, file_data *out, ph_msg *msg)
{
    char *buf = NULL;
    ssize_t n = read_all(fd, (size_t)st->st_size, limit, &buf);
    int err = errno;
    close(fd);
    ph_err e = PH_OK;
    if (n == -2)
        e = ph_fail(msg, PH_ENOMEM, "no memory to read %s \"%s\"", what, path);
    else if (n < 0)
        e = ph_fail(msg, PH_EIO, "cannot read %s \"%s\": %s", what, path, strerror(err));
    else if ((size_t)n > limit)
        e = ph_fail(msg, PH_EIO, "%s \"%s\" is more than the %zu bytes allowed", what, path, limit);
    if (e) {
        free(buf);
        return e;
    }
    buf[n] = 0;
    *out = (file_data){buf, (size_t)n, (unsigned)(st->st_mode & 07777)};
    return PH_OK;
}

ph_err file_read(const char *path, const char *what, size_t limit, file_data *out, ph_msg *msg)
{
    struct stat st;
    memset(out, 0, sizeof *out);
    int fd = open_checked(path, what, limit, &st, msg);
    if (fd < 0)
        return PH_EIO;
    return read_open(fd, path, what, limit, &st, out, msg);
}

/* read_head reads up to n bytes from the start of the file; the count read, -1 on error. */
static ssize_t read_head(int fd, char *buf, size_t n)
{
    size_t got = 0;
    while (got < n) {
        ssize_t r = read(fd, buf + got, n - got);
        if (r < 0 && errno == EINTR)
            continue;
        if (r < 0)
            return -1;
        if (r == 0)
            break;
        got += (size_t)r;
    }
    return (ssize_t)got;
}

/* head_refusal runs the caller's check of the file's first bytes against its size. */
static ph_err head_refusal(int fd, const char *path, const char *what, size_t head,
                           const struct stat *st, file_head_check check, void *ctx, ph_msg *msg)
{
    char *buf = malloc(head ? head : 1);
    if (!buf)
        return ph_fail(msg, PH_ENOMEM, "no memory to read %s \"%s\"", what, path);
    ssize_t n = read_head(fd, buf, head);
    int err = errno;
    ph_err e = PH_OK;
    ph_msg m;
    if (n < 0)
        e = ph_fail(msg, PH_EIO, "cannot read %s \"%s\": %s", what, path, strerror(err));
    else if ((e = check(buf, (size_t)n, (uint64_t)st->st_size, ctx, &m)))
        ph_fail(msg, e, "%s \"%s\": %s", what, path, m.text);
    free(buf);
    return e;
}

ph_err file_read_checked(const char *path, const char *what, size_t limit, size_t head,
                         file_head_check check, void *ctx, file_data *out, ph_msg *msg)
{
    struct stat st;
    memset(out, 0, sizeof *out);
    int fd = open_checked(path, what, limit, &st, msg);
    if (fd < 0)
        return PH_EIO;
    ph_err e = head_refusal(fd, path, what, head, &st, check, ctx, msg);
    if (!e && lseek(fd, 0, SEEK_SET) != 0)
        e = ph_fail(msg, PH_EIO, "cannot read %s \"%s\": %s", what, path, strerror(errno));
    if (e) {
        close(fd);
        return e;
    }
    /* Then the whole, from the start, as file_read reads it: the file may have changed
     * since fstat, so the caller checks what the head said again on what was read. */
    return read_open(fd, path, what, limit, &st, out, msg);
}

ph_err file_check(const char *path, const char *what, size_t limit, ph_msg *msg)
{
    struct stat st;
    int fd = open_checked(path, what, limit, &st, msg);
    if (fd < 0)
        return PH_EIO;
    close(fd);
    return PH_OK;
}

void file_free(file_data *f)
{
    if (f) {
        free(f->data);
        f->data = NULL;
        f->len = 0;
    }
}
