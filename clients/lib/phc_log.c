/* phc_log.c - lcm-logger logs read as untrusted input (phc.h "logs").
 *
 * liblcm 1.3.1's lcm_eventlog_read_next_event trusts an event's lengths: a data length
 * of 2^31 - 1 wraps its calloc(datalen + 1) to a failed allocation that fread then
 * writes to (a 51-byte log killed physarum-snap with SIGSEGV), and any length up to 2 GiB
 * is allocated whole before a byte is read. It also opens the path with fopen, so a FIFO
 * blocked for ever, and searched /dev/zero for a magic number for ever. This reader
 * opens without blocking, takes regular files only, and checks each length against the
 * bytes the file has left and against PHC_LCM_MAX_BYTES before it reads.
 *
 * The format (lcm eventlog): per event, the magic 0xEDA1DA01, int64 event number, int64
 * timestamp (us), int32 channel length, int32 data length (all big-endian), the channel
 * (no NUL), the data.
 */
#include "phc.h"

#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define LOG_MAGIC 0xEDA1DA01u
#define LOG_HEADER 24 /* after the magic: event number, timestamp, the two lengths */

struct phc_log {
    FILE *f;
    uint8_t *data; /* the last event's data, grown up to PHC_LCM_MAX_BYTES */
    size_t cap;
    char channel[PHC_LOG_MAX_CHANNEL + 1];
    uint64_t size; /* the file's size when last looked at (fits) */
    long skipped; /* events read but not handed out (see phc_log_skipped) */
    bool cut;     /* the log ended inside an event */
    bool claimed; /* an event claimed more than the file holds, and none was read since */
};

static const char *kind_of(mode_t m)
{
    return S_ISFIFO(m)   ? "a FIFO"
           : S_ISDIR(m)  ? "a directory"
           : S_ISCHR(m)  ? "a character device"
           : S_ISBLK(m)  ? "a block device"
           : S_ISSOCK(m) ? "a socket"
                         : "not a plain file";
}

phc_log *phc_log_open(const char *path, ph_msg *msg)
{
    /* O_NONBLOCK: open itself waits for a writer on a FIFO. */
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) {
        ph_fail(msg, PH_EIO, "cannot open the log \"%s\": %s", path, strerror(errno));
        return NULL;
    }
    struct stat st = {0};
    bool plain = fstat(fd, &st) == 0 && S_ISREG(st.st_mode);
    if (!plain) {
        ph_fail(msg, PH_EIO, "the log \"%s\" is not a regular file (%s)", path,
                kind_of(st.st_mode));
        close(fd);
        return NULL;
    }
    phc_log *l = calloc(1, sizeof *l);
    if (l && (l->f = fdopen(fd, "rb")))
        return l;
    ph_fail(msg, PH_ENOMEM, "no memory to read the log \"%s\"", path);
    free(l);
    close(fd);
    return NULL;
}

/* fits says whether the file holds n more bytes past the current position: a length
 * beyond it is a lie or a cut log, and is never allocated. The size is looked at again
 * before saying no: the log may be growing (lcm-logger still writing it). */
static bool fits(phc_log *l, uint64_t n)
{
    off_t at = ftello(l->f);
    struct stat st;
    if (at < 0)
        return false;
    if ((uint64_t)at + n <= l->size)
        return true;
    if (fstat(fileno(l->f), &st) != 0)
        return false;
    l->size = (uint64_t)st.st_size;
    return (uint64_t)at + n <= l->size;
}

static uint64_t be(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v = v << 8 | p[i];
    return v;
}

/* find_magic reads up to and including the next magic number: false at the end. A
 * regular file ends, so the search does too. */
static bool find_magic(phc_log *l)
{
    uint32_t w = 0;
    for (int c; (c = getc(l->f)) != EOF;)
        if ((w = w << 8 | (uint32_t)c) == LOG_MAGIC)
            return true;
    return false;
}

/* skip_bytes moves n bytes on (n is within the file: fits() said so). */
static bool skip_bytes(phc_log *l, uint64_t n)
{
    return fseeko(l->f, (off_t)n, SEEK_CUR) == 0;
}

int phc_log_next(phc_log *l, phc_log_event *ev)
{
    uint8_t h[LOG_HEADER];
    while (!l->cut && find_magic(l)) {
        if (fread(h, 1, sizeof h, l->f) != sizeof h) {
            l->cut = true;
            break;
        }
        int64_t clen = (int32_t)be(h + 16, 4), dlen = (int32_t)be(h + 20, 4);
        if (clen < 1 || clen > PHC_LOG_MAX_CHANNEL || dlen < 0) {
            /* not an event's header (a magic number inside someone's data, or damage):
             * search on from the byte after this magic, as liblcm would have given up */
            l->skipped++;
            if (fseeko(l->f, -(off_t)sizeof h, SEEK_CUR) != 0)
                return 0;
            continue;
        }
        if (!fits(l, (uint64_t)clen + (uint64_t)dlen)) {
            /* More than the file holds: the log's last event, cut short, or a damaged
             * length with events after it, which the search past it finds. */
            l->claimed = true;
            if (fseeko(l->f, -(off_t)sizeof h, SEEK_CUR) != 0)
                return 0;
            continue;
        }
        if (fread(l->channel, 1, (size_t)clen, l->f) != (size_t)clen) {
            l->cut = true;
            break;
        }
        l->channel[clen] = 0;
        /* A NUL inside would make a shorter name of it (PHYSARUM_FLUX\0x read as
         * PHYSARUM_FLUX); larger data than a daemon sends cannot decode anyway. */
        if (memchr(l->channel, 0, (size_t)clen) || (uint64_t)dlen > PHC_LCM_MAX_BYTES) {
            l->skipped++;
            if (!skip_bytes(l, (uint64_t)dlen))
                return 0;
            continue;
        }
        if ((size_t)dlen > l->cap) {
            uint8_t *p = realloc(l->data, (size_t)dlen);
            if (!p) {
                l->skipped++;
                if (!skip_bytes(l, (uint64_t)dlen))
                    return 0;
                continue;
            }
            l->data = p, l->cap = (size_t)dlen;
        }
        if (fread(l->data, 1, (size_t)dlen, l->f) != (size_t)dlen) {
            l->cut = true;
            break;
        }
        if (l->claimed)
            l->skipped++, l->claimed = false; /* it was damage: an event came after it */
        *ev = (phc_log_event){l->channel, l->data, (size_t)dlen, (int64_t)be(h + 8, 8)};
        return 1;
    }
    if (l->claimed)
        l->cut = true, l->claimed = false; /* nothing after it: the log ends inside it */
    return 0;
}

long phc_log_skipped(const phc_log *l)
{
    return l->skipped;
}

bool phc_log_cut(const phc_log *l)
{
    return l->cut;
}

void phc_log_close(phc_log *l)
{
    if (!l)
        return;
    fclose(l->f);
    free(l->data);
    free(l);
}
