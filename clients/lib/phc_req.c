/* phc_req.c - the msgpack side of the command protocol for clients: requests built field
 * by field (the map's size is known only at the end, so the fields go to a body buffer
 * and the header is written when the request is sent), replies unpacked strictly, and
 * msgpack rendered as JSON. msgs/PROTOCOL.md describes both.
 */
#include "phc.h"
#include "jnum.h"
#include "phc_int.h"
#include "utf8.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct phc_req {
    msgpack_sbuffer body;
    msgpack_packer pk;
    uint32_t n; /* fields in body */
};

struct phc_reply {
    char *data; /* the bytes the unpacked strings point into */
    msgpack_unpacked u;
};

void phc_pack_str(msgpack_packer *pk, const char *s)
{
    size_t n = strlen(s);
    msgpack_pack_str(pk, n);
    msgpack_pack_str_body(pk, s, n);
}

phc_req *phc_req_new(const char *cmd)
{
    phc_req *r = calloc(1, sizeof *r);
    if (!r)
        return NULL;
    msgpack_sbuffer_init(&r->body);
    msgpack_packer_init(&r->pk, &r->body, msgpack_sbuffer_write);
    if (cmd)
        phc_req_str(r, "cmd", cmd);
    return r;
}

void phc_req_free(phc_req *r)
{
    if (!r)
        return;
    msgpack_sbuffer_destroy(&r->body);
    free(r);
}

msgpack_packer *phc_req_key(phc_req *r, const char *key)
{
    phc_pack_str(&r->pk, key);
    r->n++;
    return &r->pk;
}

void phc_req_num(phc_req *r, const char *key, double v)
{
    msgpack_pack_double(phc_req_key(r, key), v);
}

void phc_req_int(phc_req *r, const char *key, int64_t v)
{
    msgpack_pack_int64(phc_req_key(r, key), v);
}

void phc_req_str(phc_req *r, const char *key, const char *v)
{
    phc_pack_str(phc_req_key(r, key), v);
}

void phc_req_bytes(const phc_req *r, msgpack_sbuffer *out)
{
    msgpack_packer pk;
    msgpack_packer_init(&pk, out, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, r->n);
    msgpack_sbuffer_write(out, r->body.data, r->body.size);
}

void phc_req_bytes_id(const phc_req *r, uint64_t id, msgpack_sbuffer *out)
{
    msgpack_packer pk;
    msgpack_packer_init(&pk, out, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, r->n + 1);
    msgpack_sbuffer_write(out, r->body.data, r->body.size);
    phc_pack_str(&pk, "id");
    msgpack_pack_uint64(&pk, id);
}

/* ---- replies ------------------------------------------------------------------------- */

/* msgpack-c gives every element of an array or map a msgpack_object of 24 bytes (a map
 * entry 48) for as little as one byte on the wire: a 64 MiB reply of nils held 1.7 GB.
 * The daemon's densest replies (list's polygon vertices, [x, y] in 19 bytes; maps of
 * short keys) have about one element per 6 bytes, so a reply may hold one per 6 bytes
 * beyond the first 2^20: at most about 4 times its bytes, plus 24 MiB. */
#define REPLY_ELEMENT_BYTES 6
#define REPLY_ELEMENTS_MIN ((uint64_t)1 << 20)

static uint64_t be_n(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v = v << 8 | p[i];
    return v;
}

/* elements_within walks p[0..len) as msgpack without allocating, counting the elements
 * of its arrays and maps: false when they pass limit. What is not msgpack is left for
 * msgpack_unpack_next to refuse. */
static bool elements_within(const uint8_t *p, size_t len, uint64_t limit)
{
    uint64_t todo = 1, elements = 0;
    size_t off = 0;
    while (todo && off < len) {
        uint8_t b = p[off++];
        uint64_t n = 0, skip = 0, per = 0; /* n entries of per objects */
        todo--;
        if (b <= 0x7f || b >= 0xe0 || b == 0xc0 || b == 0xc2 || b == 0xc3)
            continue;
        if (b <= 0x8f)
            per = 2, n = b & 0x0f;
        else if (b <= 0x9f)
            per = 1, n = b & 0x0f;
        else if (b <= 0xbf)
            skip = b & 0x1f;
        else if (b == 0xc4 || b == 0xc5 || b == 0xc6 || b == 0xd9 || b == 0xda || b == 0xdb) {
            int w = b == 0xc4 || b == 0xd9 ? 1 : b == 0xc5 || b == 0xda ? 2 : 4;
            if (len - off < (size_t)w)
                return true;
            skip = be_n(p + off, w), off += (size_t)w;
        } else if (b >= 0xc7 && b <= 0xc9) {
            int w = 1 << (b - 0xc7);
            if (len - off < (size_t)w)
                return true;
            skip = be_n(p + off, w) + 1, off += (size_t)w;
        } else if (b == 0xca || b == 0xcb)
            skip = b == 0xca ? 4 : 8;
        else if (b >= 0xcc && b <= 0xd3)
            skip = (uint64_t)1 << ((b - 0xcc) & 3);
        else if (b >= 0xd4 && b <= 0xd8)
            skip = 1 + ((uint64_t)1 << (b - 0xd4));
        else if (b >= 0xdc) {
            int w = b == 0xdc || b == 0xde ? 2 : 4;
            if (len - off < (size_t)w)
                return true;
            per = b >= 0xde ? 2 : 1, n = be_n(p + off, w), off += (size_t)w;
        } else
            return true; /* 0xc1: never used */
        if (skip > len - off)
            return true;
        off += skip;
        elements += n * per, todo += n * per;
        if (elements > limit)
            return false;
    }
    return true;
}

phc_reply *phc_reply_parse(const void *data, size_t len, ph_msg *msg)
{
    if (!elements_within(data, len, REPLY_ELEMENTS_MIN + len / REPLY_ELEMENT_BYTES)) {
        ph_fail(msg, PH_EFORMAT,
                "a reply of %zu bytes holding more elements than physarumd sends (one per %d "
                "bytes)",
                len, REPLY_ELEMENT_BYTES);
        return NULL;
    }
    phc_reply *r = calloc(1, sizeof *r);
    if (!r || !(r->data = malloc(len ? len : 1))) {
        free(r);
        ph_fail(msg, PH_ENOMEM, "no memory for a %zu-byte reply", len);
        return NULL;
    }
    memcpy(r->data, data, len);
    msgpack_unpacked_init(&r->u);
    size_t off = 0;
    if (msgpack_unpack_next(&r->u, r->data, len, &off) != MSGPACK_UNPACK_SUCCESS || off != len ||
        r->u.data.type != MSGPACK_OBJECT_MAP) {
        ph_fail(msg, PH_EFORMAT, "the reply is not one msgpack map");
        phc_reply_free(r);
        return NULL;
    }
    return r;
}

void phc_reply_free(phc_reply *r)
{
    if (!r)
        return;
    msgpack_unpacked_destroy(&r->u);
    free(r->data);
    free(r);
}

const msgpack_object *phc_reply_map(const phc_reply *r)
{
    return &r->u.data;
}

bool phc_reply_ok(const phc_reply *r, ph_msg *msg)
{
    const msgpack_object *ok = phc_field(&r->u.data, "ok"), *text;
    if (ok && ok->type == MSGPACK_OBJECT_BOOLEAN && ok->via.boolean)
        return true;
    if (!(text = phc_field(&r->u.data, "message")) ||
        !phc_obj_str(text, msg->text, sizeof msg->text))
        snprintf(msg->text, sizeof msg->text, "refused (no message)");
    return false;
}

/* str_of points at a str or bin object's bytes; false for other types. */
static bool str_of(const msgpack_object *o, const char **p, size_t *n)
{
    if (o->type == MSGPACK_OBJECT_STR)
        *p = o->via.str.ptr, *n = o->via.str.size;
    else if (o->type == MSGPACK_OBJECT_BIN)
        *p = o->via.bin.ptr, *n = o->via.bin.size;
    else
        return false;
    return true;
}

const msgpack_object *phc_field(const msgpack_object *map, const char *key)
{
    size_t klen = strlen(key), n;
    const char *p;
    if (map->type != MSGPACK_OBJECT_MAP)
        return NULL;
    for (uint32_t i = 0; i < map->via.map.size; i++)
        /* An empty str may come with a NULL pointer, which memcmp must not see. */
        if (str_of(&map->via.map.ptr[i].key, &p, &n) && n == klen && (!n || !memcmp(p, key, n)))
            return &map->via.map.ptr[i].val;
    return NULL;
}

bool phc_obj_str(const msgpack_object *o, char *out, size_t cap)
{
    const char *p;
    size_t n;
    if (!str_of(o, &p, &n) || n >= cap || (n && memchr(p, 0, n)))
        return false;
    if (n)
        memcpy(out, p, n);
    out[n] = 0;
    return true;
}

bool phc_obj_num(const msgpack_object *o, double *out)
{
    if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER)
        *out = (double)o->via.u64;
    else if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER)
        *out = (double)o->via.i64;
    else if (o->type == MSGPACK_OBJECT_FLOAT32 || o->type == MSGPACK_OBJECT_FLOAT64)
        *out = o->via.f64;
    else
        return false;
    return isfinite(*out);
}

bool phc_num(const msgpack_object *map, const char *key, double *out)
{
    const msgpack_object *o = phc_field(map, key);
    return o && phc_obj_num(o, out);
}

/* ---- JSON ---------------------------------------------------------------------------- */

/* json_str writes s[0..n) as a JSON string. Telemetry strings are anyone's bytes: control
 * characters, C0 and C1 (0x9b is a terminal's CSI, in either of its encodings) and bytes
 * that are not UTF-8 are written as \u escapes, so none reaches a terminal as it came. */
static void json_str(FILE *f, const char *s, size_t n)
{
    const unsigned char *b = (const unsigned char *)s;
    fputc('"', f);
    for (size_t i = 0; i < n;) {
        size_t k = b[i] >= 0x80 ? utf8_seq(b + i, n - i) : 1;
        if (b[i] == '"' || b[i] == '\\')
            fprintf(f, "\\%c", b[i]);
        else if (k == 1 && b[i] >= 0x20 && b[i] != 0x7f)
            fputc(b[i], f);
        else if (k > 1)
            fwrite(b + i, 1, k, f);
        else if (b[i] == 0xc2 && i + 1 < n && b[i + 1] >= 0x80 && b[i + 1] < 0xa0)
            fprintf(f, "\\u%04x", b[++i]); /* a C1 control, encoded */
        else
            fprintf(f, "\\u%04x", b[i]); /* C0, DEL, or a byte that is not UTF-8 */
        i += k ? k : 1;
    }
    fputc('"', f);
}

/* json_base64: binary values (frame pixels) become base64 strings. */
static void json_base64(FILE *f, const unsigned char *p, size_t n)
{
    static const char t[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    fputc('"', f);
    for (size_t i = 0; i < n; i += 3) {
        uint32_t v = (uint32_t)p[i] << 16 | (i + 1 < n ? (uint32_t)p[i + 1] << 8 : 0) |
                     (i + 2 < n ? p[i + 2] : 0);
        fprintf(f, "%c%c%c%c", t[v >> 18], t[(v >> 12) & 63], i + 1 < n ? t[(v >> 6) & 63] : '=',
                i + 2 < n ? t[v & 63] : '=');
    }
    fputc('"', f);
}

static void json_obj(FILE *f, const msgpack_object *o, int depth);

static void json_container(FILE *f, const msgpack_object *o, int depth)
{
    bool map = o->type == MSGPACK_OBJECT_MAP;
    uint32_t n = map ? o->via.map.size : o->via.array.size;
    fputc(map ? '{' : '[', f);
    for (uint32_t i = 0; i < n; i++) {
        if (i)
            fputc(',', f);
        if (map) {
            const char *p;
            size_t len;
            /* JSON keys are strings: others are shown as "?". */
            if (str_of(&o->via.map.ptr[i].key, &p, &len))
                json_str(f, p, len);
            else
                fputs("\"?\"", f);
            fputc(':', f);
        }
        json_obj(f, map ? &o->via.map.ptr[i].val : &o->via.array.ptr[i], depth + 1);
    }
    fputc(map ? '}' : ']', f);
}

static void json_obj(FILE *f, const msgpack_object *o, int depth)
{
    if (depth > 32) {
        fputs("null", f);
        return;
    }
    switch (o->type) {
    case MSGPACK_OBJECT_BOOLEAN:
        fputs(o->via.boolean ? "true" : "false", f);
        break;
    case MSGPACK_OBJECT_POSITIVE_INTEGER:
        fprintf(f, "%" PRIu64, o->via.u64);
        break;
    case MSGPACK_OBJECT_NEGATIVE_INTEGER:
        fprintf(f, "%" PRId64, o->via.i64);
        break;
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64:
        isfinite(o->via.f64) ? fprintf(f, "%.17g", o->via.f64) : fputs("null", f);
        break;
    case MSGPACK_OBJECT_STR:
        json_str(f, o->via.str.ptr, o->via.str.size);
        break;
    case MSGPACK_OBJECT_BIN:
        json_base64(f, (const unsigned char *)o->via.bin.ptr, o->via.bin.size);
        break;
    case MSGPACK_OBJECT_ARRAY:
    case MSGPACK_OBJECT_MAP:
        json_container(f, o, depth);
        break;
    default:
        fputs("null", f);
    }
}

void phc_print_json(FILE *f, const msgpack_object *o)
{
    json_obj(f, o, 0);
}

char *phc_json_text(const msgpack_object *o, size_t *len)
{
    char *text = NULL;
    size_t n = 0;
    FILE *f = open_memstream(&text, &n);
    if (!f)
        return NULL;
    phc_print_json(f, o);
    if (fclose(f) != 0) {
        free(text);
        return NULL;
    }
    *len = n;
    return text;
}

void phc_pack_json(msgpack_packer *pk, const cJSON *j)
{
    const cJSON *v;
    if (cJSON_IsObject(j) || cJSON_IsArray(j)) {
        size_t n = (size_t)cJSON_GetArraySize(j);
        cJSON_IsObject(j) ? msgpack_pack_map(pk, n) : msgpack_pack_array(pk, n);
        for (v = j->child; v; v = v->next) {
            if (cJSON_IsObject(j))
                phc_pack_str(pk, v->string ? v->string : "");
            phc_pack_json(pk, v);
        }
    } else if (cJSON_IsString(j)) {
        phc_pack_str(pk, j->valuestring);
    } else if (cJSON_IsBool(j)) {
        cJSON_IsTrue(j) ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
    } else if (cJSON_IsNumber(j) && j->valuedouble == floor(j->valuedouble) &&
               fabs(j->valuedouble) < 9.0e15) {
        msgpack_pack_int64(pk, (int64_t)j->valuedouble);
    } else if (cJSON_IsNumber(j)) {
        msgpack_pack_double(pk, j->valuedouble);
    } else {
        msgpack_pack_nil(pk);
    }
}

void phc_print_json_str(FILE *f, const char *s)
{
    json_str(f, s, strlen(s));
}

/* ---- strict JSON --------------------------------------------------------------------- */

/* nul_escape is the offset of the first \u0000 in a parsed text, or n when there is none.
 * After a successful parse a backslash can only open an escape inside a string, so
 * skipping each escape whole finds the NULs and nothing else (\\u0000 is no NUL). */
static size_t nul_escape(const char *p, size_t n)
{
    for (size_t i = 0; i + 1 < n; i++) {
        if (p[i] != '\\')
            continue;
        if (p[i + 1] == 'u' && i + 6 <= n && !memcmp(p + i + 2, "0000", 4))
            return i;
        i++; /* the escaped character, never a backslash that opens another escape */
    }
    return n;
}

/* phc_json_strict (phc.h) parses one JSON value that is the whole of p[0..n): trailing bytes would
 * pass unseen (cJSON stops at the value's end), and a NUL, raw or as \u0000, would cut a
 * C string or key short, so that {"cmd":"get","name\u0000zz":1} reached the daemon as
 * name. NULL with why in every other case. */
cJSON *phc_json_strict(const char *p, size_t n, char *why, size_t cap)
{
    const char *end = NULL, *nul = memchr(p, 0, n);
    size_t at;
    if (nul) {
        snprintf(why, cap, "not JSON: a NUL byte at byte %zu of %zu", (size_t)(nul - p), n);
        return NULL;
    }
    cJSON *j = cJSON_ParseWithLengthOpts(p, n, &end, false);
    if (!j) {
        snprintf(why, cap, "not JSON (the error is at byte %ld of %zu)",
                 end ? (long)(end - p) : 0L, n);
        return NULL;
    }
    while (end < p + n && *end && strchr(" \t\r\n", *end))
        end++;
    if (end < p + n) {
        snprintf(why, cap, "not one JSON value: bytes after its end, from byte %zu of %zu "
                           "(send one value per message)",
                 (size_t)(end - p), n);
    } else if ((at = jnum_beyond(p, n, NULL)) != JNUM_NONE) {
        snprintf(why, cap, "a number beyond 2^53 at byte %zu of %zu: JSON's numbers would "
                           "read it rounded, and no field goes that high",
                 at, n);
    } else if ((at = nul_escape(p, n)) < n) {
        snprintf(why, cap, "\\u0000 at byte %zu of %zu: a NUL may not be part of a string "
                           "or a key (it would cut it short)",
                 at, n);
    } else {
        return j;
    }
    cJSON_Delete(j);
    return NULL;
}
