/* wsp.c - the Foxglove WebSocket protocol v1 for physarum-web (wsp.h): client messages
 * checked and acted on, and the server's messages built. */
#include "wsp.h"

#include "jnum.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    bool on;
    uint32_t id;
} sub_slot;

struct wsp_sess {
    wsp_conf conf;
    sub_slot *subs; /* [nchannels], index channel - 1 */
    double tokens, last;
    uint64_t ignored;
    double told_at;
};

/* A service request's text is at most this (the daemon's default max_message_bytes). */
#define WSP_MAX_REQUEST 65536

wsp_sess *wsp_create(const wsp_conf *c)
{
    wsp_sess *s = calloc(1, sizeof *s);
    if (!s || !(s->subs = calloc(c->nchannels ? c->nchannels : 1, sizeof *s->subs))) {
        free(s);
        return NULL;
    }
    s->conf = *c;
    s->tokens = c->burst;
    s->last = s->told_at = -1e300;
    return s;
}

void wsp_destroy(wsp_sess *s)
{
    if (!s)
        return;
    free(s->subs);
    free(s);
}

bool wsp_subscription(const wsp_sess *s, unsigned channel, uint32_t *sub)
{
    if (channel < 1 || channel > s->conf.nchannels || !s->subs[channel - 1].on)
        return false;
    *sub = s->subs[channel - 1].id;
    return true;
}

uint64_t wsp_ignored(const wsp_sess *s)
{
    return s->ignored;
}

static void say(const wsp_out *o, void *u, int level, const char *fmt, ...)
{
    char text[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    o->status(u, level, text);
}

static void fail(const wsp_out *o, void *u, uint32_t call, const char *fmt, ...)
{
    char text[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    o->failure(u, call, text);
}

/* ---- the budget ---------------------------------------------------------------------- */

/* admit spends a message's cost of the budget: one unit, and one more for each
 * WSP_COST_BYTES, since parsing and acting on a message costs time in its size (a
 * 65,440-byte unsubscribe of 32,700 ids took 5 ms: at 50 messages a second, four
 * clients kept a core busy). A client over it is told once a second how many of its
 * messages were ignored. */
static bool admit(wsp_sess *s, double now, size_t len, const wsp_out *o, void *u)
{
    double cost = 1.0 + (double)(len / WSP_COST_BYTES);
    if (s->last > -1e299)
        s->tokens += (now - s->last) * s->conf.rate;
    s->last = now;
    if (s->tokens > s->conf.burst)
        s->tokens = s->conf.burst;
    if (s->tokens >= cost) {
        s->tokens -= cost;
        return true;
    }
    s->ignored++;
    if (now - s->told_at >= 1.0) {
        say(o, u, WSP_ERROR,
            "too many messages: %llu ignored so far (at most %.0f a second, %.0f at once; a "
            "message counts one more for each %d bytes)",
            (unsigned long long)(s->ignored), s->conf.rate, s->conf.burst, WSP_COST_BYTES);
        s->told_at = now;
    }
    return false;
}

/* ---- text messages ------------------------------------------------------------------- */

/* uint32_of reads a JSON number that is an integer in [0, 2^32). */
static bool uint32_of(const cJSON *j, uint32_t *out)
{
    if (!cJSON_IsNumber(j) || !isfinite(j->valuedouble) || j->valuedouble < 0 ||
        j->valuedouble > 4294967295.0 || j->valuedouble != floor(j->valuedouble))
        return false;
    *out = (uint32_t)j->valuedouble;
    return true;
}

static bool id_in_use(const wsp_sess *s, uint32_t id)
{
    for (unsigned c = 0; c < s->conf.nchannels; c++)
        if (s->subs[c].on && s->subs[c].id == id)
            return true;
    return false;
}

/* subscribe_one applies one {id, channelId}; NULL or the reason it was refused. */
static const char *subscribe_one(wsp_sess *s, const cJSON *e, char *why, size_t cap,
                                 unsigned *chan, uint32_t *id)
{
    uint32_t ch;
    if (!cJSON_IsObject(e) ||
        !uint32_of(cJSON_GetObjectItemCaseSensitive(e, "id"), id) ||
        !uint32_of(cJSON_GetObjectItemCaseSensitive(e, "channelId"), &ch))
        return "each subscription must be {\"id\": uint32, \"channelId\": uint32}";
    if (ch < 1 || ch > s->conf.nchannels) {
        snprintf(why, cap, "no channel %u (channels are 1 to %u)", ch, s->conf.nchannels);
        return why;
    }
    if (s->subs[ch - 1].on) {
        snprintf(why, cap, "channel %u is already subscribed, as subscription %u", ch,
                 s->subs[ch - 1].id);
        return why;
    }
    if (id_in_use(s, *id)) {
        snprintf(why, cap, "subscription id %u is already in use", *id);
        return why;
    }
    s->subs[ch - 1] = (sub_slot){true, *id};
    *chan = ch;
    return NULL;
}

static void on_subscribe(wsp_sess *s, const cJSON *m, const wsp_out *o, void *u)
{
    const cJSON *list = cJSON_GetObjectItemCaseSensitive(m, "subscriptions"), *e;
    if (!cJSON_IsArray(list)) {
        say(o, u, WSP_ERROR, "subscribe needs \"subscriptions\": an array of {id, channelId}");
        return;
    }
    int bad = 0, n = 0;
    char why[160], first[160] = "";
    for (e = list->child; e; e = e->next) {
        unsigned ch;
        uint32_t id;
        if (++n > (int)s->conf.nchannels * 4 + 16) { /* more than could ever apply */
            bad++;
            continue;
        }
        const char *r = subscribe_one(s, e, why, sizeof why, &ch, &id);
        if (r && !bad++)
            snprintf(first, sizeof first, "%s", r);
        else if (!r && o->subscribed)
            o->subscribed(u, ch, id);
    }
    if (bad)
        say(o, u, WSP_ERROR, "subscribe: %d of %d refused: %s", bad, n,
            first[0] ? first : "too many subscriptions in one message");
}

static void on_unsubscribe(wsp_sess *s, const cJSON *m, const wsp_out *o, void *u)
{
    const cJSON *list = cJSON_GetObjectItemCaseSensitive(m, "subscriptionIds"), *e;
    if (!cJSON_IsArray(list)) {
        say(o, u, WSP_ERROR, "unsubscribe needs \"subscriptionIds\": an array of numbers");
        return;
    }
    int bad = 0, n = 0;
    for (e = list->child; e; e = e->next) {
        uint32_t id;
        bool found = false;
        n++;
        for (unsigned c = 0; uint32_of(e, &id) && c < s->conf.nchannels; c++)
            if (s->subs[c].on && s->subs[c].id == id)
                s->subs[c].on = false, found = true;
        bad += !found;
    }
    if (bad)
        say(o, u, WSP_ERROR, "unsubscribe: %d of %d ids name no subscription of this client", bad,
            n);
}

/* Operations of the protocol that need a capability this server does not offer. */
static const char *const unoffered[][2] = {
    {"advertise", "clientPublish"},
    {"unadvertise", "clientPublish"},
    {"getParameters", "parameters"},
    {"setParameters", "parameters"},
    {"subscribeParameterUpdates", "parametersSubscribe"},
    {"unsubscribeParameterUpdates", "parametersSubscribe"},
    {"subscribeConnectionGraph", "connectionGraph"},
    {"unsubscribeConnectionGraph", "connectionGraph"},
    {"fetchAsset", "assets"},
};

static void on_text(wsp_sess *s, const char *data, size_t len, const wsp_out *o, void *u)
{
    char why[200];
    cJSON *m = phc_json_strict(data, len, why, sizeof why);
    if (!m) {
        say(o, u, WSP_ERROR, "%s", why);
        return;
    }
    const cJSON *op = cJSON_GetObjectItemCaseSensitive(m, "op");
    if (!cJSON_IsObject(m) || !cJSON_IsString(op)) {
        say(o, u, WSP_ERROR, "a text message must be a JSON object with a string \"op\"");
    } else if (!strcmp(op->valuestring, "subscribe")) {
        on_subscribe(s, m, o, u);
    } else if (!strcmp(op->valuestring, "unsubscribe")) {
        on_unsubscribe(s, m, o, u);
    } else {
        const char *cap = NULL;
        for (size_t i = 0; i < sizeof unoffered / sizeof unoffered[0]; i++)
            if (!strcmp(op->valuestring, unoffered[i][0]))
                cap = unoffered[i][1];
        char shown[64];
        phc_escape(op->valuestring, shown, sizeof shown);
        if (cap)
            say(o, u, WSP_ERROR, "op '%s' needs the capability %s, which this server does not offer",
                shown, cap);
        else
            say(o, u, WSP_ERROR, "unknown op '%s' (this server takes subscribe and unsubscribe)",
                shown);
    }
    cJSON_Delete(m);
}

/* ---- binary messages ----------------------------------------------------------------- */

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* Commands that change nothing: all a read-only bridge passes on. */
static bool is_query(const char *cmd)
{
    static const char *const q[] = {"status", "get", "list", "blobs"};
    for (size_t i = 0; i < sizeof q / sizeof q[0]; i++)
        if (!strcmp(cmd, q[i]))
            return true;
    return false;
}

/* request turns a JSON request into a daemon request; NULL with why when it is not one. */
static phc_req *request(const wsp_sess *s, const uint8_t *p, size_t n, char *why, size_t cap)
{
    char bad[200];
    cJSON *j = phc_json_strict((const char *)p, n, bad, sizeof bad), *v;
    const cJSON *cmd = j ? cJSON_GetObjectItemCaseSensitive(j, "cmd") : NULL;
    phc_req *r = NULL;
    char shown[64];
    if (!j)
        snprintf(why, cap, "the request was refused: %s", bad);
    else if (!cJSON_IsObject(j) || !cJSON_IsString(cmd))
        snprintf(why, cap, "the request must be a JSON object with a string \"cmd\" "
                           "(msgs/PROTOCOL.md), e.g. {\"cmd\": \"status\"}");
    else if (s->conf.read_only && !is_query(cmd->valuestring))
        snprintf(why, cap, "this bridge is read-only (--read-only): '%s' is refused; only "
                           "status, get, list and blobs are passed on",
                 phc_escape(cmd->valuestring, shown, sizeof shown));
    else if (!(r = phc_req_new(NULL)))
        snprintf(why, cap, "out of memory");
    else
        for (v = j->child; v; v = v->next)
            phc_pack_json(phc_req_key(r, v->string ? v->string : ""), v);
    cJSON_Delete(j);
    return r;
}

static void on_call(wsp_sess *s, const uint8_t *p, size_t len, const wsp_out *o, void *u)
{
    if (len < 13) {
        say(o, u, WSP_ERROR, "a service call request needs 13 header bytes, got %zu", len);
        return;
    }
    uint32_t service = le32(p + 1), call = le32(p + 5), elen = le32(p + 9);
    if (elen > len - 13) {
        say(o, u, WSP_ERROR, "service call %u: its encoding length %u passes the message's end",
            call, elen);
        return;
    }
    const uint8_t *payload = p + 13 + elen;
    size_t n = len - 13 - elen;
    char why[400];
    if (service != WSP_SERVICE_ID) {
        fail(o, u, call, "no service %u (the one service is %u, %s)", service, WSP_SERVICE_ID,
             WSP_SERVICE_NAME);
        return;
    }
    if (elen != 4 || memcmp(p + 13, "json", 4)) {
        fail(o, u, call, "service call encoding must be \"json\"");
        return;
    }
    if (n > WSP_MAX_REQUEST) {
        fail(o, u, call, "the request is %zu bytes: at most %d", n, WSP_MAX_REQUEST);
        return;
    }
    phc_req *r = request(s, payload, n, why, sizeof why);
    if (!r)
        o->failure(u, call, why);
    else if (!o->call(u, call, r, why, sizeof why))
        o->failure(u, call, why);
}

static void on_binary(wsp_sess *s, const uint8_t *p, size_t len, const wsp_out *o, void *u)
{
    if (!len)
        say(o, u, WSP_ERROR, "an empty binary message has no opcode");
    else if (p[0] == 0x02)
        on_call(s, p, len, o, u);
    else if (p[0] == 0x01)
        say(o, u, WSP_ERROR, "client message data needs the capability clientPublish, which "
                             "this server does not offer");
    else
        say(o, u, WSP_ERROR, "unknown binary opcode 0x%02x (this server takes 0x02, service "
                             "call requests)",
            p[0]);
}

void wsp_handle(wsp_sess *s, double now_s, bool binary, const void *data, size_t len,
                const wsp_out *o, void *u)
{
    if (!admit(s, now_s, len, o, u))
        return;
    if (len > s->conf.max_message) {
        say(o, u, WSP_ERROR, "a message of %zu bytes was refused: at most %zu", len,
            s->conf.max_message);
        return;
    }
    if (binary)
        on_binary(s, data, len, o, u);
    else
        on_text(s, data, len, o, u);
}

/* ---- server messages ----------------------------------------------------------------- */

static char *print(cJSON *m)
{
    char *s = m ? cJSON_PrintUnformatted(m) : NULL;
    cJSON_Delete(m);
    return s;
}

char *wsp_server_info(const char *name, bool read_only, const char *endpoint,
                      const char *session_id)
{
    cJSON *m = cJSON_CreateObject();
    cJSON_AddStringToObject(m, "op", "serverInfo");
    cJSON_AddStringToObject(m, "name", name);
    cJSON *caps = cJSON_AddArrayToObject(m, "capabilities");
    cJSON_AddItemToArray(caps, cJSON_CreateString("services"));
    cJSON *enc = cJSON_AddArrayToObject(m, "supportedEncodings");
    cJSON_AddItemToArray(enc, cJSON_CreateString("json"));
    cJSON *md = cJSON_AddObjectToObject(m, "metadata");
    cJSON_AddStringToObject(md, "read_only", read_only ? "true" : "false");
    cJSON_AddStringToObject(md, "endpoint", endpoint);
    cJSON_AddStringToObject(m, "sessionId", session_id);
    return print(m);
}

static cJSON *schema_part(const char *name, const char *schema)
{
    cJSON *d = cJSON_CreateObject();
    cJSON_AddStringToObject(d, "encoding", "json");
    cJSON_AddStringToObject(d, "schemaName", name);
    cJSON_AddStringToObject(d, "schemaEncoding", "jsonschema");
    cJSON_AddStringToObject(d, "schema", schema);
    return d;
}

char *wsp_advertise_services(bool read_only)
{
    static const char req[] =
        "{\"title\":\"physarum.command_request\",\"type\":\"object\",\"required\":[\"cmd\"],"
        "\"description\":\"one physarumd request, as in msgs/PROTOCOL.md\","
        "\"properties\":{\"cmd\":{\"type\":\"string\",\"description\":\"the command\"},"
        "\"id\":{\"description\":\"echoed in the reply\"}}}";
    static const char rep[] =
        "{\"title\":\"physarum.command_reply\",\"type\":\"object\","
        "\"description\":\"the daemon's reply, as in msgs/PROTOCOL.md\","
        "\"properties\":{\"ok\":{\"type\":\"boolean\"},\"step\":{\"type\":\"integer\"},"
        "\"instance\":{\"type\":\"string\"},\"error\":{\"type\":\"string\"},"
        "\"message\":{\"type\":\"string\"},\"field\":{\"type\":\"string\"}}}";
    cJSON *m = cJSON_CreateObject();
    cJSON_AddStringToObject(m, "op", "advertiseServices");
    cJSON *list = cJSON_AddArrayToObject(m, "services");
    cJSON *svc = cJSON_CreateObject();
    cJSON_AddNumberToObject(svc, "id", WSP_SERVICE_ID);
    cJSON_AddStringToObject(svc, "name", WSP_SERVICE_NAME);
    cJSON_AddStringToObject(svc, "type", read_only ? "physarum.query" : "physarum.command");
    cJSON_AddItemToObject(svc, "request", schema_part("physarum.command_request", req));
    cJSON_AddItemToObject(svc, "response", schema_part("physarum.command_reply", rep));
    cJSON_AddItemToArray(list, svc);
    return print(m);
}

char *wsp_status(int level, const char *text, const char *id)
{
    cJSON *m = cJSON_CreateObject();
    cJSON_AddStringToObject(m, "op", "status");
    cJSON_AddNumberToObject(m, "level", level);
    cJSON_AddStringToObject(m, "message", text);
    if (id)
        cJSON_AddStringToObject(m, "id", id);
    return print(m);
}

char *wsp_call_failure(uint32_t call_id, const char *text)
{
    cJSON *m = cJSON_CreateObject();
    cJSON_AddStringToObject(m, "op", "serviceCallFailure");
    cJSON_AddNumberToObject(m, "serviceId", WSP_SERVICE_ID);
    cJSON_AddNumberToObject(m, "callId", call_id);
    cJSON_AddStringToObject(m, "message", text);
    return print(m);
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

size_t wsp_data_header(uint8_t out[WSP_DATA_HEADER], uint32_t sub, uint64_t time_ns)
{
    out[0] = 0x01;
    put32(out + 1, sub);
    put32(out + 5, (uint32_t)time_ns);
    put32(out + 9, (uint32_t)(time_ns >> 32));
    return WSP_DATA_HEADER;
}

size_t wsp_response_header(uint8_t out[WSP_RESPONSE_HEADER], uint32_t call_id)
{
    out[0] = 0x03;
    put32(out + 1, WSP_SERVICE_ID);
    put32(out + 5, call_id);
    put32(out + 9, 4);
    memcpy(out + 13, "json", 4);
    return WSP_RESPONSE_HEADER;
}
