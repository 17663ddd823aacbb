/* file.h - reading the files physarumd is given (its config, key files, arena images)
 * without letting the file decide how long that takes or how much it holds.
 *
 * A path may name anything: a FIFO (open blocks until a writer comes; reads block
 * forever), /dev/zero (never ends), a directory, a symlink to any of those, or a file
 * larger than the reader can use. Every file is opened with O_NONBLOCK, must then be a
 * regular file (fstat, after symlinks are followed), and may hold at most a limit of
 * bytes that each kind documents (CFG_MAX_FILE, KEYS_MAX_FILE, IMAGE_MAX_FILE). All
 * else is refused with PH_EIO and a message naming the kind and the path.
 */
#ifndef FILE_H
#define FILE_H

#include "ph_err.h"

#include <stddef.h>
#include <stdint.h>

/* A file's contents, as read by file_read. */
typedef struct {
    char *data; /* len bytes and a NUL after them; owned, released by file_free */
    size_t len;
    unsigned mode; /* the permission bits (st_mode & 07777) */
} file_data;

/* file_read reads the whole regular file at path, of at most limit bytes, into *out.
 * `what` names the kind in messages ("config", "key file", "arena image"). PH_EIO when
 * it cannot be opened at once, is not a regular file, is larger than limit or cannot be
 * read; PH_ENOMEM without memory. *out is zeroed on failure. */
ph_err file_read(const char *path, const char *what, size_t limit, file_data *out, ph_msg *msg);

/* A check of a file's first bytes (n of them: fewer than asked when the file is shorter)
 * against its size by fstat: PH_OK to read the rest, or an error with msg saying why. */
typedef ph_err (*file_head_check)(const void *head, size_t n, uint64_t size, void *ctx,
                                  ph_msg *msg);

/* file_read_checked is file_read for a file whose first `head` bytes say what it must be
 * (a snapshot's header declares its size): check sees them and the file's size before
 * anything else is read, so that a 1 GiB file whose header says 42 KB is refused at
 * once, not read whole first. Its refusal is returned, after `what "path": `. */
ph_err file_read_checked(const char *path, const char *what, size_t limit, size_t head,
                         file_head_check check, void *ctx, file_data *out, ph_msg *msg);

/* file_check makes file_read's checks without reading: for a file that is read later
 * (an arena image, read again at every reset), so that a bad one is named at start-up. */
ph_err file_check(const char *path, const char *what, size_t limit, ph_msg *msg);

/* file_free releases f's data; harmless on a zeroed or freed file_data. */
void file_free(file_data *f);

#endif
