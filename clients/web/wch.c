/* wch.c - the channel table, JSON schemas and JSON encodings of physarum-web (wch.h).
 * The daemon's types are walked through field tables (one row per field of msgs/ .lcm)
 * that build the schema and the message alike. */
#include "wch.h"

#include "utf8.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <libwebsockets.h>
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- field tables -------------------------------------------------------------------- */

typedef enum { F_I8, F_BOOL, F_I32, F_I64, F_HEX64, F_F64, F_STR, F_I32S, F_F64S, F_STRUCTS } fkind;

typedef struct field {
    const char *name;
    fkind kind;
    size_t off;       /* of the value, or of the array's pointer */
    size_t count_off; /* arrays: of their int32_t count */
    const struct field *sub; /* F_STRUCTS: the element's table, ended by a NULL name */
    size_t sub_size;
    const char *desc;
} field;

#define FLD(T, n, k, d) {#n, k, offsetof(T, n), 0, NULL, 0, d}
#define ARR(T, n, k, cnt, d) {#n, k, offsetof(T, n), offsetof(T, cnt), NULL, 0, d}
#define SUBS(T, n, cnt, ST, tab, d) {#n, F_STRUCTS, offsetof(T, n), offsetof(T, cnt), tab, sizeof(ST), d}
#define END {NULL, F_I8, 0, 0, NULL, 0, NULL}

#define B physarum_blob_t
static const field blob_fields[] = {
    FLD(B, id, F_I32, "blob id, >= 1"),
    FLD(B, parent, F_I32, "id it split from, 0 if none"),
    FLD(B, count, F_I32, "particles"),
    FLD(B, area, F_I32, "cells of the closed component"),
    FLD(B, cx, F_F64, "centroid of its particles, cells"),
    FLD(B, cy, F_F64, "centroid of its particles, cells"),
    FLD(B, x0, F_I32, "bounding box, inclusive, cells"),
    FLD(B, y0, F_I32, "bounding box, inclusive, cells"),
    FLD(B, x1, F_I32, "bounding box, inclusive, cells"),
    FLD(B, y1, F_I32, "bounding box, inclusive, cells"),
    FLD(B, orientation, F_F64, "major axis, degrees in (-90, 90] from +x"),
    FLD(B, eccentricity, F_F64, "0 = round"),
    FLD(B, major, F_F64, "standard deviation along the major axis, cells"),
    FLD(B, minor, F_F64, "standard deviation along the minor axis, cells"),
    FLD(B, circularity, F_F64, "1 = filled disc"),
    FLD(B, mean_flux, F_F64, "mean trail under its particles"),
    FLD(B, vx, F_F64, "centroid velocity, cells/step"),
    FLD(B, vy, F_F64, "centroid velocity, cells/step"),
    FLD(B, born, F_I64, "step its id appeared"),
    FLD(B, lineage_step, F_I64, "step of its last split or fusion, 0 = none"),
    FLD(B, nabsorbed, F_I32, "length of absorbed"),
    ARR(B, absorbed, F_I32S, nabsorbed, "ids absorbed by fusion, most recent first"),
    END};
#undef B

#define T physarum_blobs_t
static const field blobs_fields[] = {
    FLD(T, utime, F_I64, "microseconds since the epoch, at publication"),
    FLD(T, step, F_I64, "the step analysed"),
    FLD(T, particles, F_I32, "all particles"),
    FLD(T, strays, F_I32, "particles outside listed blobs"),
    FLD(T, nblobs, F_I32, "length of blobs"),
    SUBS(T, blobs, nblobs, physarum_blob_t, blob_fields, "every listed blob"),
    END};
#undef T

#define S physarum_stimulus_t
static const field stimulus_fields[] = {
    FLD(S, id, F_I32, "stimulus id"),
    FLD(S, kind, F_STR, "attract or light"),
    FLD(S, shape, F_STR, "point, disc, rect or polygon"),
    FLD(S, x, F_F64, "point or disc centre; rect corner; polygon first vertex, cells"),
    FLD(S, y, F_F64, "point or disc centre; rect corner; polygon first vertex, cells"),
    FLD(S, w, F_F64, "rect size, cells"),
    FLD(S, h, F_F64, "rect size, cells"),
    FLD(S, r, F_F64, "disc radius, cells"),
    FLD(S, nverts, F_I32, "polygon vertices"),
    ARR(S, vx, F_F64S, nverts, "polygon vertices, x"),
    ARR(S, vy, F_F64S, nverts, "polygon vertices, y"),
    FLD(S, value, F_F64, "attract: trail per cell per step, uncovered"),
    FLD(S, covered, F_F64, "attract: trail per cell per step, covered"),
    FLD(S, capacity, F_F64, "attract: 0 = endless"),
    FLD(S, remaining, F_F64, "attract: capacity left"),
    FLD(S, is_covered, F_BOOL, "attract: a particle stood on it at the last step"),
    FLD(S, weight, F_F64, "light: sample factor in (0, 1)"),
    FLD(S, placed, F_I64, "step of placement"),
    FLD(S, expires, F_I64, "lifetime in steps, 0 = never"),
    FLD(S, owner, F_STR, "the client that placed it"),
    END};
#undef S

#define T physarum_stimuli_t
static const field stimuli_fields[] = {
    FLD(T, utime, F_I64, "microseconds since the epoch, at publication"),
    FLD(T, step, F_I64, "step"),
    FLD(T, count, F_I32, "length of items"),
    SUBS(T, items, count, physarum_stimulus_t, stimulus_fields, "every active stimulus"),
    END};
#undef T

#define T physarum_status_t
static const field status_fields[] = {
    FLD(T, utime, F_I64, "microseconds since the epoch, at publication"),
    FLD(T, step, F_I64, "step"),
    FLD(T, steps_per_s, F_F64, "measured over the last second"),
    FLD(T, target_rate, F_F64, "steps/s asked for; 0 = as fast as possible"),
    FLD(T, mode, F_STR, "running, paused or lockstep"),
    FLD(T, particles, F_I32, "particles"),
    FLD(T, blobs, F_I32, "blobs"),
    FLD(T, clients, F_I32, "clients heard from in the last 60 s"),
    FLD(T, commands_served, F_I64, "commands served"),
    FLD(T, commands_rejected, F_I64, "commands rejected"),
    FLD(T, clients_refused, F_I64, "connections refused by CURVE authentication"),
    FLD(T, stimuli_released, F_I64, "stimuli removed because their client left"),
    FLD(T, messages_sent, F_I64, "LCM messages published"),
    FLD(T, frames_skipped, F_I64, "flux frames not published: larger than frame_max_bytes"),
    FLD(T, publish_errors, F_I64, "LCM publications that failed"),
    FLD(T, seed, F_I64, "seed"),
    FLD(T, config_hash, F_HEX64, "16 hex digits"),
    FLD(T, state_hash, F_HEX64, "16 hex digits"),
    FLD(T, instance_id, F_HEX64, "16 hex digits, random at each start of the daemon"),
    FLD(T, prefix, F_STR, "telemetry.prefix: the channels are PREFIX + FLUX, BLOBS, ..."),
    FLD(T, endpoint, F_STR, "the command endpoint as configured"),
    FLD(T, auth, F_STR, "curve or none"),
    FLD(T, width, F_I32, "the lattice's width, cells"),
    FLD(T, height, F_I32, "the lattice's height, cells"),
    FLD(T, durable_step, F_I64, "the step of the last journal record on disk; -1: no persistence"),
    FLD(T, journal_bytes, F_I64, "the current journal's size, bytes"),
    FLD(T, last_snapshot, F_STR, "the last snapshot written; empty: none yet"),
    FLD(T, persistence_error, F_STR, "persistence's last error; empty: none"),
    END};
#undef T

#define T physarum_event_t
static const field event_fields[] = {
    FLD(T, utime, F_I64, "microseconds since the epoch, at publication"),
    FLD(T, step, F_I64, "the step boundary at which it took effect"),
    FLD(T, client, F_STR, "the client's name"),
    FLD(T, command, F_STR, "the command"),
    FLD(T, args, F_STR, "the request, briefly, as JSON"),
    FLD(T, result, F_STR, "ok or the error code"),
    FLD(T, message, F_STR, "the error message, or what was created"),
    END};
#undef T

/* ---- schemas ------------------------------------------------------------------------- */

static cJSON *typed(const char *type, const char *desc)
{
    cJSON *o = cJSON_CreateObject();
    cJSON_AddStringToObject(o, "type", type);
    if (desc)
        cJSON_AddStringToObject(o, "description", desc);
    return o;
}

static cJSON *array_of(cJSON *items, const char *desc)
{
    cJSON *o = typed("array", desc);
    cJSON_AddItemToObject(o, "items", items);
    return o;
}

static cJSON *table_schema(const field *t, const char *title)
{
    cJSON *o = typed("object", NULL), *props = cJSON_AddObjectToObject(o, "properties");
    if (title)
        cJSON_AddStringToObject(o, "title", title);
    for (; t->name; t++) {
        cJSON *p;
        switch (t->kind) {
        case F_BOOL:
            p = typed("boolean", t->desc);
            break;
        case F_I8:
        case F_I32:
        case F_I64:
            p = typed("integer", t->desc);
            break;
        case F_F64:
            p = typed("number", t->desc);
            break;
        case F_STR:
        case F_HEX64:
            p = typed("string", t->desc);
            break;
        case F_I32S:
            p = array_of(typed("integer", NULL), t->desc);
            break;
        case F_F64S:
            p = array_of(typed("number", NULL), t->desc);
            break;
        default:
            p = array_of(table_schema(t->sub, NULL), t->desc);
        }
        cJSON_AddItemToObject(props, t->name, p);
    }
    return o;
}

static cJSON *time_schema(void)
{
    cJSON *o = typed("object", "timestamp"), *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddStringToObject(o, "title", "time");
    cJSON_AddItemToObject(p, "sec", typed("integer", NULL));
    cJSON_AddItemToObject(p, "nsec", typed("integer", NULL));
    return o;
}

static cJSON *point2_schema(const char *desc)
{
    cJSON *o = typed("object", desc), *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddStringToObject(o, "title", "foxglove.Point2");
    cJSON_AddItemToObject(p, "x", typed("number", NULL));
    cJSON_AddItemToObject(p, "y", typed("number", NULL));
    return o;
}

static cJSON *color_schema(const char *desc)
{
    cJSON *o = typed("object", desc), *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddStringToObject(o, "title", "foxglove.Color");
    const char *c[] = {"r", "g", "b", "a"};
    for (int i = 0; i < 4; i++)
        cJSON_AddItemToObject(p, c[i], typed("number", "between 0 and 1"));
    return o;
}

static cJSON *kv_array_schema(const char *desc)
{
    cJSON *o = typed("object", NULL), *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddStringToObject(o, "title", "foxglove.KeyValuePair");
    cJSON_AddItemToObject(p, "key", typed("string", NULL));
    cJSON_AddItemToObject(p, "value", typed("string", NULL));
    return array_of(o, desc);
}

/* foxglove.RawImage (schemas/jsonschema/RawImage.json of Foxglove's schemas), and our
 * metadata array. */
static cJSON *image_schema(void)
{
    cJSON *o = typed("object", "A raw image"), *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddStringToObject(o, "title", "foxglove.RawImage");
    cJSON_AddItemToObject(p, "timestamp", time_schema());
    cJSON_AddItemToObject(p, "frame_id", typed("string", "frame of reference"));
    cJSON_AddItemToObject(p, "width", typed("integer", "image width"));
    cJSON_AddItemToObject(p, "height", typed("integer", "image height"));
    cJSON_AddItemToObject(p, "encoding", typed("string", "mono8"));
    cJSON_AddItemToObject(p, "step", typed("integer", "byte length of a row"));
    cJSON *d = typed("string", "raw image data");
    cJSON_AddStringToObject(d, "contentEncoding", "base64");
    cJSON_AddItemToObject(p, "data", d);
    cJSON_AddItemToObject(
        p, "metadata",
        kv_array_schema("physarum: scale (trail shown as 255), sim_step, kind, crop_x0, "
                        "crop_y0, downsample, auto_scale, utime (publication, microseconds)"));
    return o;
}

static cJSON *annotations_schema(void)
{
    cJSON *o = typed("object", "Array of annotations for a 2D image");
    cJSON_AddStringToObject(o, "title", "foxglove.ImageAnnotations");
    cJSON *p = cJSON_AddObjectToObject(o, "properties");
    cJSON *circle = typed("object", "A circle annotation on a 2D image");
    cJSON_AddStringToObject(circle, "title", "foxglove.CircleAnnotation");
    cJSON *cp = cJSON_AddObjectToObject(circle, "properties");
    cJSON_AddItemToObject(cp, "timestamp", time_schema());
    cJSON_AddItemToObject(cp, "position", point2_schema("centre, image pixels"));
    cJSON_AddItemToObject(cp, "diameter", typed("number", "pixels"));
    cJSON_AddItemToObject(cp, "thickness", typed("number", "pixels"));
    cJSON_AddItemToObject(cp, "fill_color", color_schema("fill"));
    cJSON_AddItemToObject(cp, "outline_color", color_schema("outline"));
    cJSON_AddItemToObject(p, "circles", array_of(circle, "circle annotations"));
    cJSON *pts = typed("object", "An array of points on a 2D image");
    cJSON_AddStringToObject(pts, "title", "foxglove.PointsAnnotation");
    cJSON *pp = cJSON_AddObjectToObject(pts, "properties");
    cJSON_AddItemToObject(pp, "timestamp", time_schema());
    cJSON_AddItemToObject(pp, "type", typed("integer", "1 POINTS, 2 LINE_LOOP, 3 LINE_STRIP, "
                                                       "4 LINE_LIST"));
    cJSON_AddItemToObject(pp, "points", array_of(point2_schema(NULL), "image pixels"));
    cJSON_AddItemToObject(pp, "outline_color", color_schema("outline"));
    cJSON_AddItemToObject(pp, "outline_colors", array_of(color_schema(NULL), "per point"));
    cJSON_AddItemToObject(pp, "fill_color", color_schema("fill"));
    cJSON_AddItemToObject(pp, "thickness", typed("number", "pixels"));
    cJSON_AddItemToObject(p, "points", array_of(pts, "points annotations"));
    cJSON *text = typed("object", "A text label on a 2D image");
    cJSON_AddStringToObject(text, "title", "foxglove.TextAnnotation");
    cJSON *tp = cJSON_AddObjectToObject(text, "properties");
    cJSON_AddItemToObject(tp, "timestamp", time_schema());
    cJSON_AddItemToObject(tp, "position", point2_schema("bottom-left, image pixels"));
    cJSON_AddItemToObject(tp, "text", typed("string", NULL));
    cJSON_AddItemToObject(tp, "font_size", typed("number", "pixels"));
    cJSON_AddItemToObject(tp, "text_color", color_schema("text"));
    cJSON_AddItemToObject(tp, "background_color", color_schema("background"));
    cJSON_AddItemToObject(p, "texts", array_of(text, "text annotations"));
    return o;
}

static cJSON *bridge_schema(void)
{
    cJSON *o = typed("object", "physarum-web's own health, once a second");
    cJSON_AddStringToObject(o, "title", "physarum.bridge");
    cJSON *p = cJSON_AddObjectToObject(o, "properties");
    cJSON_AddItemToObject(p, "utime", typed("integer", "microseconds since the epoch"));
    cJSON_AddItemToObject(p, "browsers", typed("integer", "WebSocket clients connected"));
    cJSON_AddItemToObject(p, "read_only", typed("boolean", "commands are refused"));
    cJSON_AddItemToObject(p, "telemetry_age_ms",
                          typed("number", "since the last telemetry message; -1: none yet"));
    cJSON_AddItemToObject(p, "lcm_rejected",
                          typed("integer", "datagrams that failed the checks of phc_lcm_decode"));
    cJSON_AddItemToObject(p, "commands_waiting", typed("integer", "service calls queued"));
    cJSON_AddItemToObject(p, "dropped",
                          typed("integer", "telemetry messages dropped for browsers that read "
                                           "too slowly (those connected now)"));
    cJSON_AddItemToObject(p, "queued_bytes_max",
                          typed("integer", "bytes waiting for the browser with the most"));
    return o;
}

/* ---- the channel table --------------------------------------------------------------- */

typedef struct {
    const char *topic, *schema_name;
    const field *fields; /* the daemon's types; NULL for the others */
    cJSON *(*schema)(void);
} channel;

static const channel channels[WCH_N] = {
    [WCH_FLUX] = {"/physarum/flux", "foxglove.RawImage", NULL, image_schema},
    [WCH_WALLS] = {"/physarum/walls", "foxglove.RawImage", NULL, image_schema},
    [WCH_ANNOTATIONS] = {"/physarum/annotations", "foxglove.ImageAnnotations", NULL,
                         annotations_schema},
    [WCH_BLOBS] = {"/physarum/blobs", "physarum.blobs_t", blobs_fields, NULL},
    [WCH_STIMULI] = {"/physarum/stimuli", "physarum.stimuli_t", stimuli_fields, NULL},
    [WCH_STATUS] = {"/physarum/status", "physarum.status_t", status_fields, NULL},
    [WCH_EVENTS] = {"/physarum/events", "physarum.event_t", event_fields, NULL},
    [WCH_BRIDGE] = {"/physarum/bridge", "physarum.bridge", NULL, bridge_schema},
};

const char *wch_topic(wch_id c)
{
    return (unsigned)c < WCH_N ? channels[c].topic : "";
}

const char *wch_schema_name(wch_id c)
{
    return (unsigned)c < WCH_N ? channels[c].schema_name : "";
}

char *wch_advertise(void)
{
    cJSON *m = cJSON_CreateObject();
    cJSON_AddStringToObject(m, "op", "advertise");
    cJSON *list = cJSON_AddArrayToObject(m, "channels");
    for (int c = 0; c < WCH_N; c++) {
        const channel *ch = &channels[c];
        cJSON *s = ch->fields ? table_schema(ch->fields, ch->schema_name) : ch->schema();
        char *text = cJSON_PrintUnformatted(s);
        cJSON_Delete(s);
        cJSON *a = cJSON_CreateObject();
        cJSON_AddNumberToObject(a, "id", WCH_FOX_ID(c));
        cJSON_AddStringToObject(a, "topic", ch->topic);
        cJSON_AddStringToObject(a, "encoding", "json");
        cJSON_AddStringToObject(a, "schemaName", ch->schema_name);
        cJSON_AddStringToObject(a, "schema", text ? text : "{}");
        cJSON_AddStringToObject(a, "schemaEncoding", "jsonschema");
        free(text);
        cJSON_AddItemToArray(list, a);
    }
    char *out = cJSON_PrintUnformatted(m);
    cJSON_Delete(m);
    return out;
}

/* ---- encoding ------------------------------------------------------------------------ */

static int32_t i32_at(const void *base, size_t off)
{
    int32_t v;
    memcpy(&v, (const char *)base + off, sizeof v);
    return v;
}

static const void *ptr_at(const void *base, size_t off)
{
    const void *p;
    memcpy(&p, (const char *)base + off, sizeof p);
    return p;
}

/* num is a JSON number, or null for what JSON cannot say (the daemon sends only finite
 * values; a spoofed datagram passed phc_lcm_decode but may still hold NaN). */
static cJSON *num(double v)
{
    return isfinite(v) ? cJSON_CreateNumber(v) : cJSON_CreateNull();
}

/* text_value is a string of telemetry as JSON text: anyone on the group may send bytes
 * that are not UTF-8 (cJSON passes them on as they are, and a strict client such as
 * Python's json then refuses the whole message), so each such byte, and each C1 control,
 * becomes U+FFFD. */
/* utf8_prefix: how many of b[0..n) are text_value's to keep as they are. */
static size_t utf8_prefix(const unsigned char *b, size_t n)
{
    size_t i = 0, len;
    while (i < n && (len = b[i] >= 0x80 ? utf8_seq(b + i, n - i) : 1))
        i += len;
    return i;
}

static cJSON *text_value(const char *s)
{
    if (!s)
        return cJSON_CreateString("");
    size_t n = strlen(s), k = 0;
    if (utf8_prefix((const unsigned char *)s, n) == n)
        return cJSON_CreateString(s); /* the daemon's own: no copy */
    char *t = malloc(3 * n + 1);
    if (!t)
        return NULL;
    const unsigned char *b = (const unsigned char *)s;
    for (size_t i = 0; i < n;) {
        size_t len = b[i] >= 0x80 ? utf8_seq(b + i, n - i) : 1;
        if (len) {
            memcpy(t + k, b + i, len), k += len, i += len;
        } else {
            memcpy(t + k, "\xef\xbf\xbd", 3), k += 3, i++;
        }
    }
    t[k] = 0;
    cJSON *v = cJSON_CreateString(t);
    free(t);
    return v;
}

static cJSON *encode_table(const field *t, const void *base);

static cJSON *encode_field(const field *t, const void *base)
{
    const char *at = (const char *)base + t->off;
    int64_t i64;
    double f64;
    switch (t->kind) {
    case F_I8:
        return cJSON_CreateNumber(*(const int8_t *)at);
    case F_BOOL:
        return cJSON_CreateBool(*(const int8_t *)at != 0);
    case F_I32:
        return cJSON_CreateNumber(i32_at(base, t->off));
    case F_I64:
        memcpy(&i64, at, sizeof i64);
        return cJSON_CreateNumber((double)i64);
    case F_HEX64: {
        char hex[17];
        memcpy(&i64, at, sizeof i64);
        snprintf(hex, sizeof hex, "%016" PRIx64, (uint64_t)i64);
        return cJSON_CreateString(hex);
    }
    case F_F64:
        memcpy(&f64, at, sizeof f64);
        return num(f64);
    case F_STR:
        return text_value(ptr_at(base, t->off));
    default:
        break;
    }
    int32_t n = i32_at(base, t->count_off);
    const char *p = ptr_at(base, t->off);
    cJSON *a = cJSON_CreateArray();
    for (int32_t i = 0; p && i < n; i++) {
        if (t->kind == F_I32S)
            cJSON_AddItemToArray(a, cJSON_CreateNumber(((const int32_t *)(const void *)p)[i]));
        else if (t->kind == F_F64S)
            cJSON_AddItemToArray(a, num(((const double *)(const void *)p)[i]));
        else
            cJSON_AddItemToArray(a, encode_table(t->sub, p + (size_t)i * t->sub_size));
    }
    return a;
}

static cJSON *encode_table(const field *t, const void *base)
{
    cJSON *o = cJSON_CreateObject();
    for (; t->name; t++)
        cJSON_AddItemToObject(o, t->name, encode_field(t, base));
    return o;
}

/* printed is o's JSON text; it frees o. */
static char *printed(cJSON *o, size_t *len)
{
    char *s = o ? cJSON_PrintUnformatted(o) : NULL;
    cJSON_Delete(o);
    if (s)
        *len = strlen(s);
    return s;
}

char *wch_blobs_json(const physarum_blobs_t *b, size_t *len)
{
    return printed(encode_table(blobs_fields, b), len);
}

char *wch_stimuli_json(const physarum_stimuli_t *s, size_t *len)
{
    return printed(encode_table(stimuli_fields, s), len);
}

char *wch_status_json(const physarum_status_t *s, size_t *len)
{
    return printed(encode_table(status_fields, s), len);
}

char *wch_event_json(const physarum_event_t *e, size_t *len)
{
    return printed(encode_table(event_fields, e), len);
}

/* ---- images -------------------------------------------------------------------------- */

wch_geom wch_geom_of(const physarum_flux_frame_t *f)
{
    wch_geom g = {f->crop_x0,  f->crop_y0, f->crop_width, f->crop_height,
                  f->downsample > 0 ? f->downsample : 1, f->width, f->height};
    return g;
}

static void add_time(cJSON *o, int64_t utime)
{
    cJSON *t = cJSON_AddObjectToObject(o, "timestamp");
    if (utime < 0)
        utime = 0;
    cJSON_AddNumberToObject(t, "sec", (double)(utime / 1000000));
    cJSON_AddNumberToObject(t, "nsec", (double)(utime % 1000000 * 1000));
}

static void add_kv(cJSON *list, const char *key, const char *fmt, double v)
{
    char value[40];
    snprintf(value, sizeof value, fmt, v);
    cJSON *kv = cJSON_CreateObject();
    cJSON_AddStringToObject(kv, "key", key);
    cJSON_AddStringToObject(kv, "value", value);
    cJSON_AddItemToArray(list, kv);
}

char *wch_image_json(const physarum_flux_frame_t *f, const char *frame_id, size_t *len)
{
    size_t n = (size_t)f->size, cap = 4 * (n / 3 + 2) + 1;
    char *b64 = malloc(cap);
    if (!b64 || (n && lws_b64_encode_string((const char *)f->data, (int)n, b64, (int)cap) < 0)) {
        free(b64);
        return NULL;
    }
    if (!n)
        b64[0] = 0;
    cJSON *o = cJSON_CreateObject();
    add_time(o, f->utime);
    cJSON_AddStringToObject(o, "frame_id", frame_id);
    cJSON_AddNumberToObject(o, "width", f->width);
    cJSON_AddNumberToObject(o, "height", f->height);
    cJSON_AddStringToObject(o, "encoding", "mono8");
    cJSON_AddNumberToObject(o, "step", f->width);
    cJSON_AddItemToObject(o, "data", cJSON_CreateStringReference(b64));
    cJSON *md = cJSON_AddArrayToObject(o, "metadata");
    add_kv(md, "scale", "%.17g", isfinite(f->scale) ? f->scale : 0);
    add_kv(md, "sim_step", "%.0f", (double)f->step);
    add_kv(md, "kind", "%.0f", f->kind);
    add_kv(md, "crop_x0", "%.0f", f->crop_x0);
    add_kv(md, "crop_y0", "%.0f", f->crop_y0);
    add_kv(md, "downsample", "%.0f", f->downsample);
    add_kv(md, "auto_scale", "%.0f", f->auto_scale ? 1 : 0);
    add_kv(md, "utime", "%.0f", (double)f->utime);
    char *s = printed(o, len);
    free(b64);
    return s;
}

/* ---- annotations --------------------------------------------------------------------- */

typedef struct {
    double r, g, b, a;
} rgba;

static const rgba BLOB = {0.10, 0.35, 0.95, 1}, LIGHT_FILL = {1.0, 0.85, 0.0, 0.3},
                  LIGHT_LINE = {0.9, 0.7, 0.0, 0.9}, FOOD = {0.1, 0.7, 0.2, 1},
                  FOOD_FILL = {0.1, 0.7, 0.2, 0.35}, NONE = {0, 0, 0, 0};

static cJSON *color(rgba c)
{
    cJSON *o = cJSON_CreateObject();
    cJSON_AddNumberToObject(o, "r", c.r);
    cJSON_AddNumberToObject(o, "g", c.g);
    cJSON_AddNumberToObject(o, "b", c.b);
    cJSON_AddNumberToObject(o, "a", c.a);
    return o;
}

/* Lattice cell centre (x, y) to image pixels: the cell's pixel spans ds cells. */
static cJSON *point(const wch_geom *g, double x, double y)
{
    cJSON *o = cJSON_CreateObject();
    cJSON_AddItemToObject(o, "x", num((x - g->x0 + 0.5) / g->ds));
    cJSON_AddItemToObject(o, "y", num((y - g->y0 + 0.5) / g->ds));
    return o;
}

static void add_circle(cJSON *list, const wch_geom *g, double x, double y, double diam_cells,
                   rgba fill, rgba line, int64_t utime)
{
    cJSON *c = cJSON_CreateObject();
    add_time(c, utime);
    cJSON_AddItemToObject(c, "position", point(g, x, y));
    cJSON_AddItemToObject(c, "diameter", num(diam_cells / g->ds));
    cJSON_AddNumberToObject(c, "thickness", 1.5);
    cJSON_AddItemToObject(c, "fill_color", color(fill));
    cJSON_AddItemToObject(c, "outline_color", color(line));
    cJSON_AddItemToArray(list, c);
}

/* loop adds a closed polygon of n lattice points. */
static void loop(cJSON *list, const wch_geom *g, const double *xs, const double *ys, int n,
                 rgba fill, rgba line, int64_t utime)
{
    cJSON *p = cJSON_CreateObject();
    add_time(p, utime);
    cJSON_AddNumberToObject(p, "type", 2); /* LINE_LOOP */
    cJSON *pts = cJSON_AddArrayToObject(p, "points");
    for (int i = 0; i < n; i++)
        cJSON_AddItemToArray(pts, point(g, xs[i], ys[i]));
    cJSON_AddItemToObject(p, "outline_color", color(line));
    cJSON_AddItemToObject(p, "fill_color", color(fill));
    cJSON_AddNumberToObject(p, "thickness", 1.5);
    cJSON_AddItemToArray(list, p);
}

static void label(cJSON *list, const wch_geom *g, double x, double y, const char *s,
                  int64_t utime)
{
    cJSON *t = cJSON_CreateObject();
    add_time(t, utime);
    cJSON_AddItemToObject(t, "position", point(g, x, y));
    cJSON_AddStringToObject(t, "text", s);
    cJSON_AddNumberToObject(t, "font_size", 12);
    cJSON_AddItemToObject(t, "text_color", color(BLOB));
    cJSON_AddItemToObject(t, "background_color", color((rgba){1, 1, 1, 0.7}));
    cJSON_AddItemToArray(list, t);
}

#define ELLIPSE_POINTS 24

/* A blob: its 2-sigma ellipse (the outline of its particles' spread), its centroid and
 * its id. */
static void draw_blob(cJSON *circles, cJSON *points, cJSON *texts, const wch_geom *g,
                      const physarum_blob_t *b, int64_t utime)
{
    double xs[ELLIPSE_POINTS], ys[ELLIPSE_POINTS], a = b->orientation * M_PI / 180;
    double ma = 2 * b->major, mi = 2 * b->minor;
    for (int i = 0; i < ELLIPSE_POINTS; i++) {
        double t = 2 * M_PI * i / ELLIPSE_POINTS, u = ma * cos(t), v = mi * sin(t);
        xs[i] = b->cx + u * cos(a) - v * sin(a);
        ys[i] = b->cy + u * sin(a) + v * cos(a);
    }
    loop(points, g, xs, ys, ELLIPSE_POINTS, NONE, BLOB, utime);
    add_circle(circles, g, b->cx, b->cy, 3.0 * g->ds, BLOB, BLOB, utime);
    char id[16];
    snprintf(id, sizeof id, "%d", b->id);
    label(texts, g, b->cx + 3.0 * g->ds, b->cy - 3.0 * g->ds, id, utime);
}

static void draw_stimulus(cJSON *circles, cJSON *points, const wch_geom *g,
                          const physarum_stimulus_t *s, int64_t utime)
{
    bool light = !strcmp(s->kind, "light");
    rgba fill = light ? LIGHT_FILL : FOOD_FILL, line = light ? LIGHT_LINE : FOOD;
    if (!strcmp(s->shape, "rect")) {
        double xs[4] = {s->x - 0.5, s->x + s->w - 0.5, s->x + s->w - 0.5, s->x - 0.5};
        double ys[4] = {s->y - 0.5, s->y - 0.5, s->y + s->h - 0.5, s->y + s->h - 0.5};
        loop(points, g, xs, ys, 4, fill, line, utime);
    } else if (!strcmp(s->shape, "polygon")) {
        loop(points, g, s->vx, s->vy, s->nverts, fill, line, utime);
    } else {
        double d = !strcmp(s->shape, "disc") ? 2 * s->r : 3; /* a point is 3x3 cells */
        add_circle(circles, g, s->x, s->y, d, fill, line, utime);
    }
}

char *wch_annotations_json(const wch_geom *g, const physarum_blobs_t *b,
                           const physarum_stimuli_t *s, int64_t utime, size_t *len)
{
    cJSON *o = cJSON_CreateObject();
    cJSON *circles = cJSON_AddArrayToObject(o, "circles");
    cJSON *points = cJSON_AddArrayToObject(o, "points");
    cJSON *texts = cJSON_AddArrayToObject(o, "texts");
    for (int i = 0; s && i < s->count; i++)
        draw_stimulus(circles, points, g, &s->items[i], utime);
    for (int i = 0; b && i < b->nblobs; i++)
        draw_blob(circles, points, texts, g, &b->blobs[i], utime);
    return printed(o, len);
}
