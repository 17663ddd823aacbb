/* snap.h - the snapshot format's bytes (msgs/SNAPSHOT.md): a growable little-endian
 * writer, a bounds-checked reader, and the file's frame of a header and checksummed
 * sections. No I/O: the modules that own state write and read their own sections
 * (sim_save, stim_save, blob_tracker_save, world_save), the daemon writes the file.
 *
 * Writing is split so that the step loop pays only for copying: the sections are
 * written with their checksums left blank, and snap_seal computes them (and the
 * header's) later, on another thread. Reading checks everything first (snap_open:
 * magic, version, sizes, every checksum, no trailing bytes), then hands out readers of
 * whole sections; a reader that runs past its section's end fails, it never reads on.
 */
#ifndef SNAP_H
#define SNAP_H

#include "ph_err.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define SNAP_MAGIC "PHYSNAP\n" /* 8 bytes; the newline catches text-mode mangling */
#define SNAP_VERSION 1u
#define SNAP_MAX_SECTIONS 16
#define SNAP_HEADER_BYTES 96 /* magic, version, header size, fields, checksum */
#define SNAP_SECTION_HEAD 16 /* tag, checksum, payload length */

/* What the header says, so that a snapshot can be listed without reading it all. */
typedef struct {
    uint32_t version;
    uint64_t step;        /* the model's completed steps */
    uint64_t seed;        /* the model's seed */
    uint64_t config_hash; /* of the config it ran under */
    uint64_t instance;    /* the daemon instance that took it */
    uint64_t ticks;       /* steps the daemon had run (the journal's clock, persist.c) */
    uint64_t generation;  /* the data directory's snapshot sequence number; 0 = none */
    uint32_t width, height, particles, stimuli;
    uint32_t sections;
    uint64_t size; /* of the whole file, bytes */
} snap_header;

/* ---- writing ------------------------------------------------------------------------- */

/* A snapshot being written. On a failed allocation it stops growing and remembers it:
 * check snap_buf_ok once at the end rather than after every value. */
typedef struct {
    uint8_t *p;
    size_t len, cap;
    bool failed;
    uint32_t nsec;
    size_t sec[SNAP_MAX_SECTIONS]; /* offsets of the section heads */
    size_t open;                   /* the section being written, or 0 */
} snap_buf;

/* snap_buf_init starts an empty snapshot with room for its header; expect is a hint of
 * its final size (0: none), so that a large one is allocated once. */
void snap_buf_init(snap_buf *b, size_t expect);
void snap_buf_free(snap_buf *b);
/* snap_buf_reset starts b again as an empty snapshot, keeping its memory. */
void snap_buf_reset(snap_buf *b);
bool snap_buf_ok(const snap_buf *b);

void snap_u8(snap_buf *b, uint8_t v);
void snap_u16(snap_buf *b, uint16_t v);
void snap_u32(snap_buf *b, uint32_t v);
void snap_u64(snap_buf *b, uint64_t v);
void snap_f32(snap_buf *b, float v);
void snap_f64(snap_buf *b, double v);
void snap_bytes(snap_buf *b, const void *data, size_t n);
/* snap_str writes a string of at most 65535 bytes as its length (u16) and its bytes. */
void snap_str(snap_buf *b, const char *s);
/* snap_f32s / snap_u32s write arrays (a copy on a little-endian host). */
void snap_f32s(snap_buf *b, const float *v, size_t n);
void snap_u32s(snap_buf *b, const uint32_t *v, size_t n);
/* snap_space returns n writable bytes at the end (NULL after a failure), for callers
 * that lay out records themselves. */
uint8_t *snap_space(snap_buf *b, size_t n);

/* Little-endian fields of n bytes (1..8), and a CRC-32 (zlib's) of any length: the
 * formats' building blocks, shared with the journal (server/daemon/journal.c). */
void snap_put_le(uint8_t *p, uint64_t v, int n);
uint64_t snap_get_le(const uint8_t *p, int n);
uint32_t snap_crc(uint32_t c, const uint8_t *p, size_t n);
/* snap_crc_shift carries a CRC c over n more bytes that add nothing of their own: the
 * CRC of A then B is snap_crc_shift(crc(A), |B|) ^ crc(B) (zlib's crc32_combine), which
 * lets a reader check the CRC of any range from running CRCs (journal.c). */
uint32_t snap_crc_shift(uint32_t c, size_t n);

/* snap_begin opens a section named by a 4-character tag; snap_end closes it. */
void snap_begin(snap_buf *b, const char tag[4]);
void snap_end(snap_buf *b);

/* snap_finish writes the header (h's fields; version, sections and size are filled
 * in), leaving the checksums blank. */
void snap_finish(snap_buf *b, const snap_header *h);

/* snap_seal computes every section's checksum and then the header's. Safe to call on
 * another thread once the buffer is finished (it only writes inside it). */
void snap_seal(snap_buf *b);

/* ---- reading ------------------------------------------------------------------------- */

typedef struct {
    char tag[5];
    size_t at; /* offset of the payload in the file */
    size_t len;
} snap_section;

/* A snapshot checked whole: its header and where each section lies. Points into the
 * caller's bytes, which must outlive it. */
typedef struct {
    const uint8_t *p;
    size_t len;
    snap_header h;
    uint32_t nsec;
    snap_section sec[SNAP_MAX_SECTIONS];
} snap_file;

/* snap_peek_header reads and checks the first SNAP_HEADER_BYTES bytes of a snapshot as
 * its header (magic, version, checksum), without the file's size: for listing. */
ph_err snap_peek_header(const uint8_t *p, snap_header *h, ph_msg *msg);

/* snap_read_header reads and checks the header alone (magic, version, its checksum, the
 * size it claims against len): for listing. PH_EFORMAT with msg naming the offset. */
ph_err snap_read_header(const uint8_t *p, size_t len, snap_header *h, ph_msg *msg);

/* snap_check_head checks a snapshot file's first n bytes as its header against the
 * file's size (fstat's), before the rest is read: file_read_checked's check (file.h),
 * with ctx unused. A header declaring another size than the file's is refused as
 * snap_read_header refuses it ("trailing bytes", "truncated"). */
ph_err snap_check_head(const void *head, size_t n, uint64_t size, void *ctx, ph_msg *msg);

/* snap_open checks a whole snapshot: the header, that the sections fill the file
 * exactly, that no tag repeats, and every checksum; msg names the offset and, for a
 * bad section, its tag ("section TRAL at offset 4220: checksum mismatch"). */
ph_err snap_open(const uint8_t *p, size_t len, snap_file *f, ph_msg *msg);

/* A reader of one section's payload. A read past its end (or of a string longer than
 * what is left) sets `bad` and returns zeros; check with snap_done. */
typedef struct {
    const uint8_t *p;
    size_t len, off, base; /* base: the payload's offset in the file, for messages */
    char tag[5];
    bool bad;
} snap_reader;

/* snap_section_reader finds the section called tag; PH_EFORMAT naming it when the
 * snapshot has none. */
ph_err snap_section_reader(const snap_file *f, const char tag[4], snap_reader *r, ph_msg *msg);

uint8_t snap_get_u8(snap_reader *r);
uint16_t snap_get_u16(snap_reader *r);
uint32_t snap_get_u32(snap_reader *r);
uint64_t snap_get_u64(snap_reader *r);
float snap_get_f32(snap_reader *r);
double snap_get_f64(snap_reader *r);
/* snap_get_bytes returns n bytes in place, or NULL (and bad) when fewer are left. */
const uint8_t *snap_get_bytes(snap_reader *r, size_t n);
/* snap_get_str reads a snap_str into out (cap bytes with the NUL); bad when it does not
 * fit or holds a NUL. */
void snap_get_str(snap_reader *r, char *out, size_t cap);
void snap_get_f32s(snap_reader *r, float *out, size_t n);
void snap_get_u32s(snap_reader *r, uint32_t *out, size_t n);
/* snap_left: bytes left in the section. */
size_t snap_left(const snap_reader *r);

/* snap_fail formats a refusal of the section's content into msg, naming the tag and the
 * offset reached: "section PART at offset 512: particle 3 stands on a wall". */
ph_err snap_fail(const snap_reader *r, ph_msg *msg, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* snap_done checks that the section was read exactly: not past its end (bad) and not
 * short of it (trailing bytes). */
ph_err snap_done(const snap_reader *r, ph_msg *msg);

#endif
