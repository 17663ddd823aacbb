/* proto.c - strict msgpack decoding and reply building for the command protocol. */
#include "proto.h"

#include "dupkey.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

ph_err proto_fail(proto_error *e, ph_err code, const char *field, const char *fmt, ...)
{
    e->code = code;
    snprintf(e->field, sizeof e->field, "%s", field ? field : "");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e->msg.text, sizeof e->msg.text, fmt, ap);
    va_end(ap);
    return code;
}

static bool key_is(const msgpack_object *k, const char *key)
{
    size_t n = strlen(key);
    /* An empty str or bin comes with a NULL pointer, which memcmp may not see even for
     * zero bytes (found by fuzz_command). */
    if (k->type == MSGPACK_OBJECT_STR)
        return k->via.str.size == n && (n == 0 || memcmp(k->via.str.ptr, key, n) == 0);
    if (k->type == MSGPACK_OBJECT_BIN)
        return k->via.bin.size == n && (n == 0 || memcmp(k->via.bin.ptr, key, n) == 0);
    return false;
}

bool proto_obj_str(const msgpack_object *o, char *out, size_t cap)
{
    const char *p;
    size_t n;
    if (o->type == MSGPACK_OBJECT_STR)
        p = o->via.str.ptr, n = o->via.str.size;
    else if (o->type == MSGPACK_OBJECT_BIN)
        p = o->via.bin.ptr, n = o->via.bin.size;
    else
        return false;
    if (n >= cap || (n && memchr(p, 0, n)))
        return false;
    if (n) /* an empty string may come with a NULL pointer */
        memcpy(out, p, n);
    out[n] = 0;
    return true;
}

bool proto_obj_num(const msgpack_object *o, double *out)
{
    switch (o->type) {
    case MSGPACK_OBJECT_POSITIVE_INTEGER:
        *out = (double)o->via.u64;
        return true;
    case MSGPACK_OBJECT_NEGATIVE_INTEGER:
        *out = (double)o->via.i64;
        return true;
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64:
        *out = o->via.f64;
        return isfinite(*out);
    default:
        return false;
    }
}

/* key_span points at a str or bin key's bytes; false for other keys. */
static bool key_span(const msgpack_object *k, dupkey_span *out)
{
    if (k->type == MSGPACK_OBJECT_STR)
        out->p = k->via.str.ptr, out->n = k->via.str.size;
    else if (k->type == MSGPACK_OBJECT_BIN)
        out->p = k->via.bin.ptr, out->n = k->via.bin.size;
    else
        return false;
    return true;
}

/* first_repeat returns the index of the first string key of map that repeats an
 * earlier one, or DUPKEY_NONE or DUPKEY_NOMEM. Other keys (possible in nested maps)
 * are not compared. */
static size_t first_repeat(const msgpack_object *map)
{
    uint32_t n = map->via.map.size, m = 0;
    dupkey_span small[DUPKEY_SMALL] = {{NULL, 0, 0}};
    dupkey_span *keys = n <= DUPKEY_SMALL ? small : malloc(n * sizeof *keys);
    if (!keys)
        return DUPKEY_NOMEM;
    for (uint32_t i = 0; i < n; i++)
        if (key_span(&map->via.map.ptr[i].key, &keys[m]))
            keys[m++].at = i;
    size_t at = dupkey_first(keys, m);
    if (keys != small)
        free(keys);
    return at;
}

/* repeat_error names the repeated key at index `at` of map: a request key as the field,
 * a nested one (which may be long) after the request field it is in. */
static ph_err repeat_error(const msgpack_object *map, size_t at, const char *field, proto_error *e)
{
    if (at == DUPKEY_NOMEM)
        return proto_fail(e, PH_ENOMEM, field, "no memory to check the request's keys");
    if (!*field) {
        char name[48]; /* already checked to be short and without NUL */
        proto_obj_str(&map->via.map.ptr[at].key, name, sizeof name);
        return proto_fail(e, PH_EFORMAT, name, "duplicate key '%s'", name);
    }
    dupkey_span k = {"", 0, 0};
    key_span(&map->via.map.ptr[at].key, &k);
    return proto_fail(e, PH_EFORMAT, field, "duplicate key '%.*s' in field '%s'",
                      k.n > 40 ? 40 : (int)k.n, k.n ? k.p : "", field);
}

/* check_nested refuses duplicate keys in any map inside o (a value of field). Depth is
 * bounded by msgpack-c (32 levels), the work by the size of the request. */
static ph_err check_nested(const msgpack_object *o, const char *field, proto_error *e)
{
    ph_err err = PH_OK;
    if (o->type == MSGPACK_OBJECT_ARRAY) {
        for (uint32_t i = 0; !err && i < o->via.array.size; i++)
            err = check_nested(&o->via.array.ptr[i], field, e);
    } else if (o->type == MSGPACK_OBJECT_MAP) {
        size_t at = first_repeat(o);
        if (at != DUPKEY_NONE)
            return repeat_error(o, at, field, e);
        for (uint32_t i = 0; !err && i < o->via.map.size; i++)
            if (!(err = check_nested(&o->via.map.ptr[i].key, field, e)))
                err = check_nested(&o->via.map.ptr[i].val, field, e);
    }
    return err;
}

/* check_keys: every key a string, none twice, here or in any map of a field's value. */
static ph_err check_keys(const msgpack_object *map, proto_error *e)
{
    const msgpack_object_kv *kv = map->via.map.ptr;
    uint32_t n = map->via.map.size;
    char name[48];
    for (uint32_t i = 0; i < n; i++)
        if (!proto_obj_str(&kv[i].key, name, sizeof name))
            return proto_fail(e, PH_EFORMAT, "", "request keys must be strings under 48 bytes");
    size_t at = first_repeat(map);
    if (at != DUPKEY_NONE)
        return repeat_error(map, at, "", e);
    ph_err err = PH_OK;
    for (uint32_t i = 0; !err && i < n; i++) {
        proto_obj_str(&kv[i].key, name, sizeof name);
        err = check_nested(&kv[i].val, name, e);
    }
    return err;
}

/* be reads an n-byte big-endian length at p. */
static uint64_t be(const unsigned char *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v = v << 8 | p[i];
    return v;
}

/* prescan walks the msgpack bytes without allocating and checks that every length and
 * element count fits in what is left of the message. msgpack-c allocates a container's
 * declared size before reading it, so without this a 6-byte request claiming 2^31
 * elements asks for tens of gigabytes. Returns 0 when sound, -1 when truncated or lying. */
static int prescan(const unsigned char *p, size_t len)
{
    uint64_t pending = 1;
    size_t pos = 0;
    while (pending > 0) {
        if (pos >= len)
            return -1;
        unsigned t = p[pos++];
        uint64_t skip = 0, objects = 0;
        int lenbytes = 0;
        if (t <= 0x7f || t >= 0xe0 || (t >= 0xc0 && t <= 0xc3 && t != 0xc1))
            skip = 0;
        else if (t >= 0x80 && t <= 0x8f)
            objects = 2 * (t & 0x0f);
        else if (t >= 0x90 && t <= 0x9f)
            objects = t & 0x0f;
        else if (t >= 0xa0 && t <= 0xbf)
            skip = t & 0x1f;
        else if (t == 0xc4 || t == 0xd9)
            lenbytes = 1;
        else if (t == 0xc5 || t == 0xda)
            lenbytes = 2;
        else if (t == 0xc6 || t == 0xdb)
            lenbytes = 4;
        else if (t >= 0xc7 && t <= 0xc9)
            lenbytes = t == 0xc7 ? 1 : t == 0xc8 ? 2 : 4, skip = 1; /* + the ext type */
        else if (t == 0xca || t == 0xce || t == 0xd2)
            skip = 4;
        else if (t == 0xcb || t == 0xcf || t == 0xd3)
            skip = 8;
        else if (t == 0xcc || t == 0xd0)
            skip = 1;
        else if (t == 0xcd || t == 0xd1)
            skip = 2;
        else if (t >= 0xd4 && t <= 0xd8)
            skip = 1 + (1u << (t - 0xd4));
        else if (t == 0xdc || t == 0xde)
            lenbytes = 2;
        else if (t == 0xdd || t == 0xdf)
            lenbytes = 4;
        else
            return -1; /* 0xc1 is never used */
        if (lenbytes) {
            if (len - pos < (size_t)lenbytes)
                return -1;
            uint64_t n = be(p + pos, lenbytes);
            pos += (size_t)lenbytes;
            if (t >= 0xdc && t <= 0xdf)
                objects = t >= 0xde ? 2 * n : n;
            else
                skip += n;
        }
        if (skip > len - pos)
            return -1;
        pos += (size_t)skip;
        /* Every element takes at least one byte, so no honest count exceeds what is left. */
        pending = pending - 1 + objects;
        if (pending > len - pos)
            return -1;
    }
    return 0;
}

ph_err proto_parse(const char *data, size_t len, msgpack_unpacked *u, const msgpack_object **map,
                   proto_error *e)
{
    if (prescan((const unsigned char *)data, len))
        return proto_fail(e, PH_EFORMAT, "",
                          "not msgpack, or truncated, or a length larger than the message");
    size_t off = 0;
    msgpack_unpack_return rc = msgpack_unpack_next(u, data, len, &off);
    if (rc == MSGPACK_UNPACK_CONTINUE)
        return proto_fail(e, PH_EFORMAT, "", "truncated msgpack: the request ends mid-object");
    if (rc == MSGPACK_UNPACK_NOMEM_ERROR) /* also what msgpack-c says past 32 levels */
        return proto_fail(e, PH_EFORMAT, "", "nested deeper than 32 levels (or no memory)");
    if (rc != MSGPACK_UNPACK_SUCCESS)
        return proto_fail(e, PH_EFORMAT, "", "not msgpack");
    if (off != len)
        return proto_fail(e, PH_EFORMAT, "", "%zu trailing bytes after the request", len - off);
    ph_err err = proto_check_request(&u->data, e);
    if (!err)
        *map = &u->data;
    return err;
}

ph_err proto_check_request(const msgpack_object *req, proto_error *e)
{
    if (req->type != MSGPACK_OBJECT_MAP)
        return proto_fail(e, PH_EFORMAT, "", "a request must be a msgpack map");
    return check_keys(req, e);
}

const msgpack_object *proto_field(const msgpack_object *map, const char *key)
{
    for (uint32_t i = 0; i < map->via.map.size; i++)
        if (key_is(&map->via.map.ptr[i].key, key))
            return &map->via.map.ptr[i].val;
    return NULL;
}

ph_err proto_check_fields(const msgpack_object *map, const char *const *allowed, proto_error *e)
{
    for (uint32_t i = 0; i < map->via.map.size; i++) {
        const msgpack_object *k = &map->via.map.ptr[i].key;
        bool known = false;
        for (const char *const *a = allowed; *a && !known; a++)
            known = key_is(k, *a);
        if (!known) {
            char name[48] = "?";
            proto_obj_str(k, name, sizeof name);
            return proto_fail(e, PH_EUNKNOWN, name, "unknown field '%s'", name);
        }
    }
    return PH_OK;
}

static ph_err absent(const char *key, bool required, proto_error *e)
{
    return required ? proto_fail(e, PH_EMISSING, key, "missing field '%s'", key) : PH_OK;
}

ph_err proto_str_refused(proto_error *e, const char *field, const char *label,
                         const msgpack_object *o, size_t cap)
{
    /* Say which of the three it is: a type, a length or a byte. */
    if (o->type != MSGPACK_OBJECT_STR && o->type != MSGPACK_OBJECT_BIN)
        return proto_fail(e, PH_ETYPE, field, "%s must be a string", label);
    const char *p = o->type == MSGPACK_OBJECT_STR ? o->via.str.ptr : o->via.bin.ptr;
    size_t n = o->type == MSGPACK_OBJECT_STR ? o->via.str.size : o->via.bin.size;
    if (n >= cap)
        return proto_fail(e, PH_ERANGE, field, "%s is %zu bytes, at most %zu", label, n, cap - 1);
    return proto_fail(e, PH_EINVAL, field, "%s holds a NUL byte (at byte %zu)", label,
                      (size_t)((const char *)memchr(p, 0, n) - p));
}

ph_err proto_get_str(const msgpack_object *map, const char *key, bool required, char *out,
                     size_t cap, proto_error *e)
{
    const msgpack_object *o = proto_field(map, key);
    if (!o)
        return absent(key, required, e);
    if (proto_obj_str(o, out, cap))
        return PH_OK;
    char label[80];
    snprintf(label, sizeof label, "field '%s'", key);
    return proto_str_refused(e, key, label, o, cap);
}

ph_err proto_get_num(const msgpack_object *map, const char *key, bool required, double lo,
                     double hi, double *out, proto_error *e)
{
    const msgpack_object *o = proto_field(map, key);
    double v;
    if (!o)
        return absent(key, required, e);
    if (o->type == MSGPACK_OBJECT_FLOAT32 || o->type == MSGPACK_OBJECT_FLOAT64) {
        if (!isfinite(o->via.f64))
            return proto_fail(e, PH_ERANGE, key, "field '%s' must be finite", key);
    }
    if (!proto_obj_num(o, &v))
        return proto_fail(e, PH_ETYPE, key, "field '%s' must be a number", key);
    if (v < lo || v > hi)
        return proto_fail(e, PH_ERANGE, key, "field '%s' must be in [%g, %g], got %g", key, lo, hi,
                          v);
    *out = v;
    return PH_OK;
}

ph_err proto_get_int(const msgpack_object *map, const char *key, bool required, int64_t lo,
                     int64_t hi, int64_t *out, proto_error *e)
{
    const msgpack_object *o = proto_field(map, key);
    if (!o)
        return absent(key, required, e);
    int64_t v;
    if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER) {
        if (o->via.u64 > (uint64_t)INT64_MAX)
            return proto_fail(e, PH_ERANGE, key, "field '%s' must be in [%" PRId64 ", %" PRId64 "]",
                              key, lo, hi);
        v = (int64_t)o->via.u64;
    } else if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER) {
        v = o->via.i64;
    } else if (o->type == MSGPACK_OBJECT_FLOAT64 || o->type == MSGPACK_OBJECT_FLOAT32) {
        /* JSON-born clients send 3.0 for 3. NaN, infinity and floats too large to be
         * exact integers are out of range, as for numbers; 2.5 is not an integer. */
        double f = o->via.f64;
        if (!isfinite(f) || fabs(f) >= 9.0e15)
            return proto_fail(e, PH_ERANGE, key, "field '%s' must be a finite integer in "
                              "[%" PRId64 ", %" PRId64 "]", key, lo, hi);
        if (f != floor(f))
            return proto_fail(e, PH_ETYPE, key, "field '%s' must be an integer", key);
        v = (int64_t)f;
    } else {
        return proto_fail(e, PH_ETYPE, key, "field '%s' must be an integer", key);
    }
    if (v < lo || v > hi)
        return proto_fail(e, PH_ERANGE, key,
                          "field '%s' must be in [%" PRId64 ", %" PRId64 "], got %" PRId64, key, lo,
                          hi, v);
    *out = v;
    return PH_OK;
}

ph_err proto_get_bool(const msgpack_object *map, const char *key, bool required, bool *out,
                      proto_error *e)
{
    const msgpack_object *o = proto_field(map, key);
    if (!o)
        return absent(key, required, e);
    if (o->type != MSGPACK_OBJECT_BOOLEAN)
        return proto_fail(e, PH_ETYPE, key, "field '%s' must be true or false", key);
    *out = o->via.boolean;
    return PH_OK;
}

/* ---- replies ------------------------------------------------------------------------- */

void proto_reply_init(proto_reply *r)
{
    msgpack_sbuffer_init(&r->body);
    msgpack_packer_init(&r->pk, &r->body, msgpack_sbuffer_write);
    r->n = 0;
}

void proto_reply_destroy(proto_reply *r)
{
    msgpack_sbuffer_destroy(&r->body);
}

void proto_pack_str(msgpack_packer *pk, const char *s)
{
    size_t n = strlen(s);
    msgpack_pack_str(pk, n);
    msgpack_pack_str_body(pk, s, n);
}

void proto_key(proto_reply *r, const char *key)
{
    proto_pack_str(&r->pk, key);
    r->n++;
}

void proto_kv_int(proto_reply *r, const char *key, int64_t v)
{
    proto_key(r, key);
    msgpack_pack_int64(&r->pk, v);
}

void proto_kv_num(proto_reply *r, const char *key, double v)
{
    proto_key(r, key);
    msgpack_pack_double(&r->pk, v);
}

void proto_kv_bool(proto_reply *r, const char *key, bool v)
{
    proto_key(r, key);
    if (v)
        msgpack_pack_true(&r->pk);
    else
        msgpack_pack_false(&r->pk);
}

void proto_kv_str(proto_reply *r, const char *key, const char *v)
{
    proto_key(r, key);
    proto_pack_str(&r->pk, v);
}

void proto_finish(msgpack_sbuffer *out, const proto_reply *r, const proto_error *e, int64_t step,
                  uint64_t instance, const msgpack_object *id)
{
    msgpack_packer pk;
    msgpack_packer_init(&pk, out, msgpack_sbuffer_write);
    uint32_t n = 3 + (id ? 1 : 0) + (e ? 3 : 0) + (r ? r->n : 0);
    char hex[20];
    msgpack_pack_map(&pk, n);
    proto_pack_str(&pk, "ok");
    if (e)
        msgpack_pack_false(&pk);
    else
        msgpack_pack_true(&pk);
    proto_pack_str(&pk, "step");
    msgpack_pack_int64(&pk, step);
    snprintf(hex, sizeof hex, "%016" PRIx64, instance);
    proto_pack_str(&pk, "instance");
    proto_pack_str(&pk, hex);
    if (id) {
        proto_pack_str(&pk, "id");
        msgpack_pack_object(&pk, *id);
    }
    if (e) {
        proto_pack_str(&pk, "error");
        proto_pack_str(&pk, ph_errcode(e->code));
        proto_pack_str(&pk, "message");
        proto_pack_str(&pk, e->msg.text);
        proto_pack_str(&pk, "field");
        proto_pack_str(&pk, e->field);
    }
    if (r && r->body.size)
        msgpack_sbuffer_write(out, r->body.data, r->body.size);
}

void proto_pack_json(msgpack_packer *pk, const cJSON *j, const char *skip)
{
    if (cJSON_IsObject(j)) {
        uint32_t n = 0;
        for (const cJSON *v = j->child; v; v = v->next)
            n += !(skip && !strcmp(v->string, skip));
        msgpack_pack_map(pk, n);
        for (const cJSON *v = j->child; v; v = v->next) {
            if (skip && !strcmp(v->string, skip))
                continue;
            size_t len = strlen(v->string);
            msgpack_pack_str(pk, len);
            msgpack_pack_str_body(pk, v->string, len);
            proto_pack_json(pk, v, NULL);
        }
    } else if (cJSON_IsArray(j)) {
        msgpack_pack_array(pk, (size_t)cJSON_GetArraySize(j));
        for (const cJSON *v = j->child; v; v = v->next)
            proto_pack_json(pk, v, NULL);
    } else if (cJSON_IsString(j)) {
        size_t len = strlen(j->valuestring);
        msgpack_pack_str(pk, len);
        msgpack_pack_str_body(pk, j->valuestring, len);
    } else if (cJSON_IsBool(j)) {
        cJSON_IsTrue(j) ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
    } else if (cJSON_IsNumber(j)) {
        double d = j->valuedouble;
        if (d == floor(d) && fabs(d) <= 9007199254740992.0) /* 2^53: every integer exact */
            msgpack_pack_int64(pk, (int64_t)d);
        else
            msgpack_pack_double(pk, d);
    } else {
        msgpack_pack_nil(pk);
    }
}

/* ---- JSON rendering ------------------------------------------------------------------ */

typedef struct {
    char *p;
    size_t left;
    bool full;
} jbuf;

static void jput(jbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void jput(jbuf *b, const char *fmt, ...)
{
    if (b->full)
        return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(b->p, b->left, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= b->left) {
        b->full = true;
        return;
    }
    b->p += n, b->left -= (size_t)n;
}

static void jstr(jbuf *b, const char *s, size_t n)
{
    jput(b, "\"");
    for (size_t i = 0; i < n && !b->full; i++) {
        unsigned char c = (unsigned char)s[i];
        if (c == '"' || c == '\\')
            jput(b, "\\%c", c);
        else if (c < 0x20)
            jput(b, "\\u%04x", c);
        else
            jput(b, "%c", c);
    }
    jput(b, "\"");
}

/* jbase64: binary values (frame pixels) become base64 strings. */
static void jbase64(jbuf *b, const unsigned char *p, size_t n)
{
    static const char t[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    jput(b, "\"");
    for (size_t i = 0; i < n && !b->full; i += 3) {
        uint32_t v =
            (uint32_t)p[i] << 16 | (i + 1 < n ? p[i + 1] << 8 : 0) | (i + 2 < n ? p[i + 2] : 0);
        jput(b, "%c%c%c%c", t[v >> 18], t[(v >> 12) & 63], i + 1 < n ? t[(v >> 6) & 63] : '=',
             i + 2 < n ? t[v & 63] : '=');
    }
    jput(b, "\"");
}

static void jobj(jbuf *b, const msgpack_object *o, int depth)
{
    if (depth > 16) {
        jput(b, "null");
        return;
    }
    switch (o->type) {
    case MSGPACK_OBJECT_NIL:
        jput(b, "null");
        break;
    case MSGPACK_OBJECT_BOOLEAN:
        jput(b, o->via.boolean ? "true" : "false");
        break;
    case MSGPACK_OBJECT_POSITIVE_INTEGER:
        jput(b, "%" PRIu64, o->via.u64);
        break;
    case MSGPACK_OBJECT_NEGATIVE_INTEGER:
        jput(b, "%" PRId64, o->via.i64);
        break;
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64:
        if (isfinite(o->via.f64))
            jput(b, "%.17g", o->via.f64);
        else
            jput(b, "null");
        break;
    case MSGPACK_OBJECT_STR:
        jstr(b, o->via.str.ptr, o->via.str.size);
        break;
    case MSGPACK_OBJECT_BIN:
        jbase64(b, (const unsigned char *)o->via.bin.ptr, o->via.bin.size);
        break;
    case MSGPACK_OBJECT_ARRAY:
        jput(b, "[");
        for (uint32_t i = 0; i < o->via.array.size && !b->full; i++) {
            jput(b, i ? "," : "");
            jobj(b, &o->via.array.ptr[i], depth + 1);
        }
        jput(b, "]");
        break;
    case MSGPACK_OBJECT_MAP:
        jput(b, "{");
        for (uint32_t i = 0; i < o->via.map.size && !b->full; i++) {
            jput(b, i ? "," : "");
            const msgpack_object *k = &o->via.map.ptr[i].key;
            if (k->type == MSGPACK_OBJECT_STR || k->type == MSGPACK_OBJECT_BIN)
                jobj(b, k, depth + 1);
            else
                jput(b, "\"?\"");
            jput(b, ":");
            jobj(b, &o->via.map.ptr[i].val, depth + 1);
        }
        jput(b, "}");
        break;
    default:
        jput(b, "null");
    }
}

void proto_to_json(const msgpack_object *o, char *out, size_t cap)
{
    if (cap == 0)
        return;
    jbuf b = {out, cap, false};
    out[0] = 0;
    jobj(&b, o, 0);
    if (b.full && cap >= 4)
        strcpy(out + cap - 4, "...");
}
