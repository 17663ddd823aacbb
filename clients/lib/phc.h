/* phc.h - the client library of physarumd: what physarum-ctl, physarum-steer,
 * physarum-snap and physarum-keygen share, and what any other client in C needs.
 *
 *   keys   (phc_keys.c)  CURVE key files, read as untrusted input and written
 *   link   (phc_link.c)  a DEALER connection, CURVE on request, its handshake watched
 *   req    (phc_req.c)   msgpack requests, strict replies, replies as JSON
 *   lcm    (phc_lcm.c)   telemetry decoded only after its lengths were checked
 *   text   (phc_text.c)  strings from the network made safe for a terminal; did-you-mean
 *   logs   (phc_log.c)   lcm-logger logs read with their lengths checked
 *
 * Trust: the command channel can be authenticated (CURVE); telemetry cannot. Anybody on
 * the multicast group can publish on PHYSARUM_*, so every datagram is checked against
 * its type's layout before a decoder sees it (msgs/PROTOCOL.md "Trust").
 * Errors are the project's ph_err codes with a sentence in a caller-owned ph_msg.
 */
#ifndef PHC_H
#define PHC_H

#include "ph_err.h"

#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <lcm/lcm.h>
#include <msgpack.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* ---- keys ---------------------------------------------------------------------------- */

#define PHC_Z85_LEN 40
/* The first line of what physarum-keygen writes: a public key is told from a secret one
 * by it, so that a .pub file given as --key is refused instead of failing the handshake. */
#define PHC_SECRET_MARK "# physarum CURVE secret key: keep it private"
#define PHC_PUBLIC_MARK "# physarum CURVE public key"

typedef struct {
    char z85[PHC_Z85_LEN + 1];
} phc_key;

/* phc_key_parse accepts exactly one Z85 key (surrounding blanks allowed). */
bool phc_key_parse(const char *text, phc_key *out);

/* phc_key_read reads a key file: a regular file of at most 4 KiB holding one key.
 * secret: it must not be readable by group or others, nor marked as a public key.
 * Fails with PH_EIO, PH_EFORMAT or PH_EDENIED, msg naming the file and why. */
ph_err phc_key_read(const char *path, bool secret, phc_key *out, ph_msg *msg);

/* phc_key_arg takes a public key from a command line: the key itself, or its file. */
ph_err phc_key_arg(const char *arg, phc_key *out, ph_msg *msg);

/* phc_key_write creates path (never over an existing file) holding z85 under its mark,
 * mode 0600 for a secret key, 0644 for a public one. */
ph_err phc_key_write(const char *path, bool secret, const char *z85, ph_msg *msg);

/* ---- requests and replies ------------------------------------------------------------ */

typedef struct phc_req phc_req;
typedef struct phc_reply phc_reply;

/* phc_req_new starts a request map whose "cmd" is cmd (NULL: the caller adds "cmd" as a
 * field). NULL when out of memory. phc_req_free(NULL) is harmless. */
phc_req *phc_req_new(const char *cmd);
void phc_req_free(phc_req *r);

/* phc_req_key adds a field and returns the packer its one value must be packed with. */
msgpack_packer *phc_req_key(phc_req *r, const char *key);
void phc_req_num(phc_req *r, const char *key, double v);
void phc_req_int(phc_req *r, const char *key, int64_t v);
void phc_req_str(phc_req *r, const char *key, const char *v);

/* phc_req_bytes appends r, the map header then its fields, to out (initialised). */
void phc_req_bytes(const phc_req *r, msgpack_sbuffer *out);

/* phc_pack_str packs a C string as msgpack str. */
void phc_pack_str(msgpack_packer *pk, const char *s);

/* phc_reply_parse unpacks data[0..len) (copied) as a reply: exactly one map, nothing
 * after it. NULL with msg when it is not; phc_reply_free(NULL) is harmless. */
phc_reply *phc_reply_parse(const void *data, size_t len, ph_msg *msg);
void phc_reply_free(phc_reply *r);

/* phc_reply_map is the reply's map; it lives as long as the reply. */
const msgpack_object *phc_reply_map(const phc_reply *r);

/* phc_reply_ok is true when the reply says "ok": true; otherwise it copies the daemon's
 * "message" (or "refused") into msg. */
bool phc_reply_ok(const phc_reply *r, ph_msg *msg);

/* phc_field is the value of key in map, or NULL (also when map is not a map). */
const msgpack_object *phc_field(const msgpack_object *map, const char *key);

/* phc_obj_str copies a str or bin without NUL bytes into out; false otherwise or when it
 * does not fit. phc_obj_num reads a finite integer or float. */
bool phc_obj_str(const msgpack_object *o, char *out, size_t cap);
bool phc_obj_num(const msgpack_object *o, double *out);

/* phc_num is phc_obj_num of the field key of map, false when absent. */
bool phc_num(const msgpack_object *map, const char *key, double *out);

/* phc_print_json writes o as compact JSON: bin as base64, control characters escaped. */
void phc_print_json(FILE *f, const msgpack_object *o);

/* phc_json_text is phc_print_json into a new NUL-terminated string (caller frees), its
 * length in *len; NULL when out of memory. */
char *phc_json_text(const msgpack_object *o, size_t *len);

/* phc_pack_json packs a cJSON value as msgpack: objects as maps (keys as str, in order,
 * duplicates kept for the daemon to refuse), integral numbers below 2^53 as integers,
 * other numbers as floats, null as nil. */
struct cJSON;
void phc_pack_json(msgpack_packer *pk, const struct cJSON *j);

/* phc_json_strict parses p[0..n) as exactly one JSON value, as physarum-ctl raw and
 * physarum-web take a request: NULL, with why (of cap) naming the byte, for text that is
 * not JSON, holds bytes after the value, a NUL (raw, or \u0000 in a string or key, which
 * would cut a C string short: {"SO\u0000x":9} would set SO), or a number beyond 2^53.
 * Free the result with cJSON_Delete. */
struct cJSON *phc_json_strict(const char *p, size_t n, char *why, size_t cap);

/* phc_print_json_str writes the C string s as a JSON string, escaped likewise. */
void phc_print_json_str(FILE *f, const char *s);

/* ---- the command link ---------------------------------------------------------------- */

typedef struct phc_link phc_link;

typedef struct {
    const char *endpoint;   /* e.g. tcp://127.0.0.1:7700 */
    const char *name;       /* ZMQ_ROUTING_ID, the daemon's name for us; NULL: its own */
    const char *server_key; /* CURVE: the daemon's public key, Z85 or its file; NULL: off */
    const char *key;        /* CURVE: this client's secret key file */
    /* Tag every request with an "id" of the link's own (the request must have none) and
     * take only the reply that echoes it: a call given up on (timed out, or interrupted
     * by a signal) leaves its reply behind, which must not pass for the next call's. */
    bool tag_ids;
} phc_link_opts;

/* phc_default_name writes "PROGRAM-HOST-PID" into out (host name bytes outside
 * [A-Za-z0-9._-] become '_'): a name no other client on the network has, as the daemon
 * tells clients apart by name (PROTOCOL.md "Names"). Returns out. */
char *phc_default_name(const char *program, char *out, size_t cap);

/* phc_link_open connects a DEALER (CURVE when server_key is given) and watches its
 * handshakes. NULL with msg on bad keys or endpoint. phc_link_close(NULL) is harmless. */
phc_link *phc_link_open(const phc_link_opts *o, ph_msg *msg);
void phc_link_close(phc_link *l);

/* phc_link_socket and phc_link_monitor are the link's DEALER and the PAIR that receives
 * its failed handshakes, for a client that pipelines requests itself rather than through
 * phc_call (physarum-web's command thread). They stay the link's. */
void *phc_link_socket(phc_link *l);
void *phc_link_monitor(phc_link *l);

/* phc_call sends r and waits up to timeout_ms for its reply (caller frees). Fails with
 * PH_EDENIED when the daemon refused our handshake, PH_EIO when nothing answered,
 * PH_EINTR when a signal interrupted the wait, PH_EFORMAT for a reply that is not one
 * map; msg says which, in words for a user. */
ph_err phc_call(phc_link *l, const phc_req *r, long timeout_ms, phc_reply **out, ph_msg *msg);

/* ---- telemetry ----------------------------------------------------------------------- */

#define PHC_LCM_TYPES(X)                                                                           \
    X(PHC_FLUX_FRAME, flux_frame_t)                                                                \
    X(PHC_BLOB, blob_t)                                                                            \
    X(PHC_BLOBS, blobs_t)                                                                          \
    X(PHC_STIMULUS, stimulus_t)                                                                    \
    X(PHC_STIMULI, stimuli_t)                                                                      \
    X(PHC_STATUS, status_t)                                                                        \
    X(PHC_EVENT, event_t)

typedef enum {
#define PHC_TYPE_ENUM(e, t) e,
    PHC_LCM_TYPES(PHC_TYPE_ENUM)
#undef PHC_TYPE_ENUM
        PHC_NTYPES
} phc_type;

/* Room for a decoded message of any type, for callers of phc_lcm_decode. */
typedef union {
    physarum_flux_frame_t flux_frame;
    physarum_blob_t blob;
    physarum_blobs_t blobs;
    physarum_stimulus_t stimulus;
    physarum_stimuli_t stimuli;
    physarum_status_t status;
    physarum_event_t event;
} phc_msg;

/* The largest message accepted: a 64 MiB frame (commands.max_frame_bytes) and more. */
#define PHC_LCM_MAX_BYTES ((size_t)65 << 20)
/* The largest lattice side (README "Arena images"): bounds centroids and frames. */
#define PHC_LATTICE_MAX 4096
#define PHC_MAX_VERTICES 64 /* polygon vertices the daemon sends at most (SHAPE_MAX_VERTICES) */
#define PHC_MAX_ABSORBED 8  /* ids a blob lists as absorbed at most (BLOB_MAX_ABSORBED) */
#define PHC_MAX_BLOBS 256   /* blobs a BLOBS message lists at most (BLOB_MAX_LISTED) */

/* phc_lcm_check walks data[0..len) as an encoded message of type t without allocating:
 * the fingerprint, then every field; each count must be >= 0 and the bytes left must
 * hold count elements; strings end in their only NUL; nothing may follow. PH_EFORMAT
 * (msg says where) when it does not hold, PH_ELIMIT above PHC_LCM_MAX_BYTES. */
ph_err phc_lcm_check(phc_type t, const void *data, size_t len, ph_msg *msg);

/* phc_lcm_decode checks, decodes into out (a physarum_<t> the caller provides) and checks
 * the invariants the daemon keeps (a frame's size is width x height; blobs' counts add
 * up, their centroids are finite and on a lattice of at most PHC_LATTICE_MAX).
 * On success release out with phc_lcm_release; on failure out holds nothing. */
ph_err phc_lcm_decode(phc_type t, const void *data, size_t len, void *out, ph_msg *msg);
void phc_lcm_release(phc_type t, void *out);

/* phc_lcm_open is lcm_create(url) for a receiver: on udpm it also puts a kernel filter on
 * liblcm's receive socket that drops the datagrams liblcm 1.3.1 mishandles (fragment
 * offsets that wrap, short fragments, channel names that do not end in the datagram)
 * and fragmented messages larger than PHC_LCM_MAX_BYTES (phc_udpm.c). NULL, with msg
 * saying why, if LCM does not start or the socket cannot be guarded. Call it before the
 * first subscription. */
lcm_t *phc_lcm_open(const char *url, ph_msg *msg);

/* The longest channel prefix a daemon takes (its config's telemetry.prefix: 1 to 31
 * bytes; physarumd --prefix at most 20). */
#define PHC_PREFIX_MAX 31

/* phc_prefix_ok: whether a --prefix can be a daemon's (at most PHC_PREFIX_MAX bytes,
 * printable ASCII); the clients refuse others as bad usage rather than cut them short. */
bool phc_prefix_ok(const char *prefix);

/* phc_channel_pattern writes the lcm_subscribe pattern (a POSIX extended regex, which
 * liblcm anchors) of the channels named prefix then `rest`: the prefix literally, its
 * regex characters escaped (a prefix is any text: "(" was an invalid regex, and "."
 * matched any character), `rest` as a pattern ("BLOBS", ".*"). False when it does not
 * fit in cap bytes. */
bool phc_channel_pattern(char *out, size_t cap, const char *prefix, const char *rest);

/* phc_lcm_type_name is "blobs_t" for PHC_BLOBS, and so on. */
const char *phc_lcm_type_name(phc_type t);

/* A handler gets each message that decoded: a const physarum_<t> *. */
typedef void (*phc_handler)(const char *channel, const void *msg, void *user);
typedef struct phc_sub phc_sub;

/* phc_subscribe hands every message on channel (a regex, as lcm_subscribe) that passes
 * phc_lcm_decode as type t to h; the others are counted and dropped. NULL when out of
 * memory. phc_unsubscribe frees it (NULL is harmless). */
phc_sub *phc_subscribe(lcm_t *lcm, const char *channel, phc_type t, phc_handler h, void *user);
void phc_unsubscribe(lcm_t *lcm, phc_sub *s);

/* phc_sub_dropped counts the messages that did not decode. */
long phc_sub_dropped(const phc_sub *s);

/* ---- logs (phc_log.c) ------------------------------------------------------------- */

/* An lcm-logger log, read as untrusted input: a regular file only (a FIFO, /dev/zero or
 * a directory is refused at open, without blocking), each event's lengths checked against
 * the bytes the file holds before anything is allocated, data of at most
 * PHC_LCM_MAX_BYTES. */
#define PHC_LOG_MAX_CHANNEL 999 /* liblcm's own bound on a logged channel's length */
typedef struct phc_log phc_log;

/* One event: channel (NUL-terminated, no NUL inside) and data stay valid until the next
 * phc_log_next or phc_log_close. */
typedef struct {
    const char *channel;
    const uint8_t *data;
    size_t len;
    int64_t timestamp; /* microseconds, as the logger wrote it */
} phc_log_event;

/* phc_log_open opens the log at path; NULL with msg saying why (PH_EIO: cannot open, not
 * a regular file; PH_ENOMEM). */
phc_log *phc_log_open(const char *path, ph_msg *msg);

/* phc_log_next reads the next event into *ev: 1, or 0 at the end of the log. A header
 * that cannot be an event's (a channel of 0 or more than PHC_LOG_MAX_CHANNEL bytes, a
 * negative length) is searched past; an event whose channel holds a NUL or whose data
 * is larger than PHC_LCM_MAX_BYTES is skipped; both are counted by phc_log_skipped. An
 * event that claims more bytes than the file holds is searched past too: skipped when
 * an event follows, else the log was cut inside it (phc_log_cut). */
int phc_log_next(phc_log *l, phc_log_event *ev);
long phc_log_skipped(const phc_log *l);
bool phc_log_cut(const phc_log *l);
void phc_log_close(phc_log *l);

/* ---- text ---------------------------------------------------------------------------- */

/* phc_escape copies s into out for a terminal: every byte outside printable ASCII
 * (control characters, DEL, bytes >= 0x80) as \xHH text, and '\' as \\; truncated to
 * fit cap (>= 1). Returns out. */
char *phc_escape(const char *s, char *out, size_t cap);

/* phc_missing_value: whether an option's value v is missing (NULL, the end of the
 * arguments) or is the next option instead ("--endpoint --timeout 5": a forgotten value,
 * not an endpoint of that name; no value a client takes begins with "--"). Says which on
 * stderr, as prog's. */
bool phc_missing_value(const char *prog, const char *option, const char *v);

/* phc_closest is the one of names[0..n) the user most likely meant by word: one that
 * differs only in case, else the nearest within an edit or two (one for words of up to
 * four letters); NULL when none is that near. */
const char *phc_closest(const char *word, const char *const *names, size_t n);

#endif
