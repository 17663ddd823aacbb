/* ph_err.h - the one error vocabulary of physarumd.
 *
 * Every fallible function of the core returns a ph_err and, when the caller passes a
 * ph_msg, writes a human sentence naming what was wrong. The same codes travel in the
 * daemon's protocol error replies, so their numbers are stable: append, never renumber.
 */
#ifndef PH_ERR_H
#define PH_ERR_H

#include <stddef.h>

#define PH_ERR_MAP(X)                                                                              \
    X(PH_OK, 0, "ok", "success")                                                                   \
    X(PH_EINVAL, 1, "invalid_argument", "invalid argument")                                        \
    X(PH_ERANGE, 2, "out_of_range", "value out of range")                                          \
    X(PH_ENOMEM, 3, "no_memory", "out of memory")                                                  \
    X(PH_ENOSPACE, 4, "no_space", "not enough free cells")                                         \
    X(PH_ENOTFOUND, 5, "not_found", "no such object")                                              \
    X(PH_EIO, 6, "io_error", "input/output error")                                                 \
    X(PH_EFORMAT, 7, "bad_format", "malformed input")                                              \
    X(PH_ELIMIT, 8, "limit_exceeded", "a configured limit was exceeded")                           \
    X(PH_EUNKNOWN, 9, "unknown_name", "unknown name")                                              \
    X(PH_ETYPE, 10, "wrong_type", "wrong type")                                                    \
    X(PH_EMISSING, 11, "missing_field", "missing field")                                           \
    X(PH_ESTATE, 12, "bad_state", "not possible in the current state")                             \
    X(PH_EDENIED, 13, "denied", "not allowed")                                                     \
    X(PH_EINTR, 14, "interrupted", "stopped before it was done")

typedef enum {
#define PH_ERR_ENUM(name, num, code, text) name = num,
    PH_ERR_MAP(PH_ERR_ENUM)
#undef PH_ERR_ENUM
} ph_err;

/* A caller-owned buffer for the human message that accompanies an error. */
typedef struct {
    char text[256];
} ph_msg;

/* ph_strerror returns a short English description of err (never NULL). */
const char *ph_strerror(ph_err err);

/* ph_errcode returns the stable snake_case code of err, as used in protocol replies. */
const char *ph_errcode(ph_err err);

/* ph_fail formats a message into msg (which may be NULL) and returns err, so that a
 * failing path reads `return ph_fail(msg, PH_ERANGE, "SA must be in [0, 180]");`. */
ph_err ph_fail(ph_msg *msg, ph_err err, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

#endif
