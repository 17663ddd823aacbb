/* proto.h - the msgpack side of the command protocol: decoding a request into a map,
 * reading its fields with strict types, and building replies.
 *
 * Every byte from a client is hostile: proto_parse refuses anything but exactly one map
 * with string keys (str or bin), no duplicate keys, no trailing bytes; the field readers
 * refuse wrong types, NaN, infinity and out-of-range values, naming the field.
 */
#ifndef PROTO_H
#define PROTO_H

#include "ph_err.h"

#include <msgpack.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* An error destined for a reply: the stable code, the field at fault (may be empty) and
 * a human message. */
typedef struct {
    ph_err code;
    char field[48];
    ph_msg msg;
} proto_error;

/* proto_fail fills e and returns code, like ph_fail. */
ph_err proto_fail(proto_error *e, ph_err code, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* proto_parse unpacks data[0..len) into u (which the caller initialised with
 * msgpack_unpacked_init and destroys) and points *map at the request map. */
ph_err proto_parse(const char *data, size_t len, msgpack_unpacked *u, const msgpack_object **map,
                   proto_error *e);

/* proto_check_request makes proto_parse's checks of the request object itself (a map,
 * string keys, no duplicates), for requests built in process (cmd_run). */
ph_err proto_check_request(const msgpack_object *req, proto_error *e);

/* proto_field returns the value of key in map, or NULL when absent. */
const msgpack_object *proto_field(const msgpack_object *map, const char *key);

/* proto_check_fields refuses keys of map not listed in allowed (NULL-terminated). */
ph_err proto_check_fields(const msgpack_object *map, const char *const *allowed, proto_error *e);

/* proto_str_refused refuses o, which proto_obj_str would not take as a string of at most
 * cap - 1 bytes, saying which fault it has: another type (PH_ETYPE), too long (PH_ERANGE)
 * or a NUL byte (PH_EINVAL). label names it in the message ("field 'name'"), field in the
 * reply's "field". */
ph_err proto_str_refused(proto_error *e, const char *field, const char *label,
                         const msgpack_object *o, size_t cap);

/* Typed readers. With required = false an absent field leaves *out unchanged and
 * succeeds. Strings accept msgpack str and bin; numbers accept integers and floats. */
ph_err proto_get_str(const msgpack_object *map, const char *key, bool required, char *out,
                     size_t cap, proto_error *e);
ph_err proto_get_num(const msgpack_object *map, const char *key, bool required, double lo,
                     double hi, double *out, proto_error *e);
ph_err proto_get_int(const msgpack_object *map, const char *key, bool required, int64_t lo,
                     int64_t hi, int64_t *out, proto_error *e);
ph_err proto_get_bool(const msgpack_object *map, const char *key, bool required, bool *out,
                      proto_error *e);

/* proto_obj_str copies a str or bin object into out (NUL-terminated); false if it is
 * neither or does not fit. */
bool proto_obj_str(const msgpack_object *o, char *out, size_t cap);

/* proto_obj_num reads an integer or float object; false otherwise or if not finite. */
bool proto_obj_num(const msgpack_object *o, double *out);

/* A reply under construction: a map whose entries are counted as they are added. */
typedef struct {
    msgpack_sbuffer body;
    msgpack_packer pk;
    uint32_t n;
} proto_reply;

void proto_reply_init(proto_reply *r);
void proto_reply_destroy(proto_reply *r);

/* proto_key starts an entry; the caller packs its value with r->pk next. */
void proto_key(proto_reply *r, const char *key);
void proto_kv_int(proto_reply *r, const char *key, int64_t v);
void proto_kv_num(proto_reply *r, const char *key, double v);
void proto_kv_bool(proto_reply *r, const char *key, bool v);
void proto_kv_str(proto_reply *r, const char *key, const char *v);

/* proto_pack_str packs a string value. */
void proto_pack_str(msgpack_packer *pk, const char *s);

/* proto_finish writes the complete reply map into out (initialised by the caller):
 * "ok", "step", "instance" (the daemon's instance id as 16 hex digits, so a client sees
 * a restart in any reply), the echoed "id" if the request had one (id may be NULL), then
 * r's entries; for an error (e != NULL) "error", "message" and "field" first (an error
 * reply may carry entries too, such as an interrupted step's steps_done). */
void proto_finish(msgpack_sbuffer *out, const proto_reply *r, const proto_error *e, int64_t step,
                  uint64_t instance, const msgpack_object *id);

/* proto_to_json renders a msgpack object as compact JSON into out (for event logs and
 * for physarum-ctl): bin values become base64 strings; truncates with "..." when it does
 * not fit. */
void proto_to_json(const msgpack_object *o, char *out, size_t cap);

struct cJSON;
/* proto_pack_json packs a cJSON value as msgpack (integral numbers as integers), leaving
 * out the object key `skip` (may be NULL) at the top level. */
void proto_pack_json(msgpack_packer *pk, const struct cJSON *j, const char *skip);

#endif
