/* journal.h - the command journal's bytes (msgs/SNAPSHOT.md "The journal"): a header,
 * then records, each with its length and a checksum. No I/O: persist.c writes the
 * files, and the reader here is what recovery, replay and the fuzzer use.
 *
 * A record says what changed the world between two steps, and where: the world's ticks
 * (world_ticks: steps run, never going back), the model's step, and the schedule's
 * position, so that a replay applies it at exactly the point it was applied live:
 *   JOURNAL_COMMAND  a client's request that succeeded (its msgpack bytes);
 *   JOURNAL_RELEASE  a client's stimuli released (it left or fell silent);
 *   JOURNAL_MARK     a step reached (free-running, every mark_s; a lockstep step's reply);
 *   JOURNAL_ANALYSIS a blob analysis ran (they decide blob ids).
 * A load or a restore replaces the world: it begins a generation whose journal does
 * not continue the one before (journal_header.continues).
 */
#ifndef JOURNAL_H
#define JOURNAL_H

#include "ph_err.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define JOURNAL_MAGIC "PHYJRNL\n"
#define JOURNAL_VERSION 1u
#define JOURNAL_HEADER_BYTES 72
#define JOURNAL_RECORD_HEAD 8    /* length, checksum */
#define JOURNAL_RECORD_FIXED 21 /* kind, ticks, step, schedule position */
/* The largest record a reader accepts: a request of the largest max_message_bytes and
 * the longest client name, with room to spare. */
#define JOURNAL_MAX_RECORD ((16u << 20) + 4096)

typedef enum {
    JOURNAL_COMMAND = 1,
    JOURNAL_RELEASE = 2,
    JOURNAL_MARK = 3,
    JOURNAL_ANALYSIS = 4,
} journal_kind;

typedef struct {
    uint64_t generation;  /* the snapshot it continues (snap-GENERATION) */
    uint64_t base_ticks;  /* the world's ticks at that snapshot */
    uint64_t base_step;   /* and its model step */
    uint64_t config_hash; /* the config it was written under */
    uint64_t instance;
    bool continues;      /* its snapshot is where the generation before ended (no load, no
                            restore between): a replay may run on into it from that one */
    uint64_t prev_bytes; /* ... whose journal then had this many bytes */
} journal_header;

/* One record as read: text fields point into the journal's bytes (not NUL-terminated). */
typedef struct {
    journal_kind kind;
    uint64_t ticks, step;
    uint32_t schedule_next;
    const char *client; /* COMMAND, RELEASE: the client */
    size_t client_len;
    const char *data; /* COMMAND: the request (msgpack); RELEASE: why */
    size_t data_len;
    size_t offset; /* of the record in the file */
    size_t size;   /* its bytes, head included */
} journal_record;

/* journal_header_write fills JOURNAL_HEADER_BYTES bytes at out. */
void journal_header_write(const journal_header *h, uint8_t *out);

/* journal_record_size: the bytes a record with these text lengths takes. */
size_t journal_record_size(size_t client_len, size_t data_len);

/* journal_record_write lays r out at out (journal_record_size bytes), with its
 * checksum; r's offset and size are ignored. */
void journal_record_write(const journal_record *r, uint8_t *out);

/* How a scan ended. */
typedef enum {
    JOURNAL_CLEAN,   /* every byte was a good record */
    JOURNAL_TORN,    /* a bad record (partial, or failing its checksum) with no whole
                        record at any offset after it: a torn tail, cut it */
    JOURNAL_CORRUPT, /* a bad record with a whole record after it (damage in the middle),
                        a whole record of an unknown kind, or a tail where a whole record
                        could not be ruled out in bounded time */
    JOURNAL_BAD_HEADER,
} journal_end;

typedef struct {
    journal_header h;
    journal_end end;
    size_t good;     /* bytes up to the end of the last good record */
    uint64_t records; /* good records seen */
    ph_msg why;      /* for TORN, CORRUPT and BAD_HEADER: what and at which offset */
} journal_scan;

/* journal_read checks the header and walks the records of p[0..len), calling visit
 * (may be NULL) for each good one, in order, until it returns false (then the scan
 * stops there, as CLEAN). A record is whole when its length is plausible, it lies
 * wholly in p, its text lengths fill it and its checksum holds, and good when it is
 * whole and of a known kind. The first record that is not good ends the walk: as
 * CORRUPT when it is whole (an unknown kind); else as TORN when no whole record starts
 * at any later offset (checked in one pass over the rest, at a cost linear in it), and
 * CORRUPT when one does. */
void journal_read(const uint8_t *p, size_t len, bool (*visit)(void *ctx, const journal_record *r),
                  void *ctx, journal_scan *out);

#endif
