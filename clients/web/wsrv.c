/* wsrv.c - physarum-web's libwebsockets side (web.h): the page as static files, the
 * Foxglove WebSocket with its admission checks, and one bounded queue per browser. */
#include "web.h"

#include <fcntl.h>
#include <linux/tcp.h>
#include <malloc.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

/* Each telemetry channel's cap on the messages waiting for one browser: a flux frame
 * waits alone (a newer one replaces it), events are kept longer. wq.h explains. */
static const size_t chan_cap[WCH_N + 1] = {
    [WCH_FLUX] = 1,   [WCH_WALLS] = 1,  [WCH_ANNOTATIONS] = 1, [WCH_BLOBS] = 4,
    [WCH_STIMULI] = 2, [WCH_STATUS] = 2, [WCH_EVENTS] = 64,    [WCH_BRIDGE] = 1,
    [WEB_STATUS_CHAN] = 16};

struct conn {
    web *w;
    struct lws *wsi;
    uint64_t serial; /* names the connection to the command worker, never reused */
    wsp_sess *sess;
    wq *q;
    int calls;       /* service calls waiting for the daemon */
    uint8_t *rx;     /* a message being assembled from its fragments */
    size_t rxlen;
    bool rx_over;    /* it passed WEB_MAX_MESSAGE: discarded to its end */
    size_t rx_total;
    bool closing;
    double busy_told;  /* when it was last told the shared budget is spent */
    double rx_left;    /* bytes it may still send before it is not read (WEB_RX_BYTES_S) */
    bool rx_paused;
    uint64_t rx_wire;  /* the socket's bytes received (TCP_INFO) at the last tick */
    double rx_charged; /* what receive() charged of them since */
    uint64_t dropped_told;
    conn *next;
};

typedef struct {
    conn *c;
} pss;

/* ---- sending ------------------------------------------------------------------------- */

/* close_soon closes a connection the bridge gives up on, at the next turn of the loop:
 * not at its next writeable callback, which a peer that never reads never gets (it
 * would keep its slot, its queue and its calls). From here on its queue is empty and
 * its messages are ignored; replies still coming for its calls find no connection. */
static void close_soon(conn *c, const char *why)
{
    if (c->closing)
        return;
    lwsl_user("physarum-web: closing a browser connection: %s\n", why);
    c->closing = true;
    bool big = wq_bytes(c->q) >= (1u << 20);
    wq_clear(c->q);
    if (big) /* hand the queue's megabytes back: glibc keeps freed heap otherwise */
        malloc_trim(0);
    lws_set_timeout(c->wsi, PENDING_TIMEOUT_USER_OK, LWS_TO_KILL_ASYNC);
}

static void send_control(conn *c, const char *json)
{
    if (c->closing)
        return;
    if (!json || !wq_push(c->q, WQ_CONTROL, 0, false, NULL, 0, json, strlen(json)))
        close_soon(c, "it does not read what it is sent");
    lws_callback_on_writable(c->wsi);
}

static void send_status(conn *c, int level, const char *text)
{
    if (c->closing)
        return;
    char *m = wsp_status(level, text, NULL);
    if (m)
        wq_push(c->q, WEB_STATUS_CHAN, chan_cap[WEB_STATUS_CHAN], false, NULL, 0, m, strlen(m));
    free(m);
    lws_callback_on_writable(c->wsi);
}

static void send_data(conn *c, uint32_t sub, wch_id ch, const web_cache *m)
{
    uint8_t head[WSP_DATA_HEADER];
    wsp_data_header(head, sub, m->time_ns);
    wq_push(c->q, (int)ch, chan_cap[ch], true, head, sizeof head, m->json, m->len);
    lws_callback_on_writable(c->wsi);
}

void wsrv_publish(web *w, wch_id ch, char *json, size_t len)
{
    web_cache *m = &w->cache[ch];
    free(m->json);
    *m = (web_cache){json, len, web_wall_ns()};
    if (!json)
        return;
    for (conn *c = w->conns; c; c = c->next) {
        uint32_t sub;
        if (!c->closing && wsp_subscription(c->sess, WCH_FOX_ID(ch), &sub))
            send_data(c, sub, ch, m);
    }
}

/* ---- the protocol's callbacks (wsp_out) ---------------------------------------------- */

static void out_status(void *u, int level, const char *text)
{
    send_status(u, level, text);
}

static void out_failure(void *u, uint32_t call, const char *text)
{
    char *m = wsp_call_failure(call, text);
    send_control(u, m);
    free(m);
}

static bool out_call(void *u, uint32_t call, phc_req *req, char *why, size_t cap)
{
    conn *c = u;
    if (c->calls >= WEB_CALLS_PER_CONN) {
        phc_req_free(req);
        snprintf(why, cap, "busy: %d calls of this client are waiting for physarumd; wait for "
                           "their replies", c->calls);
        return false;
    }
    if (!wcmd_submit(c->w->cmd, c->serial, call, req)) {
        snprintf(why, cap, "busy: %d calls of all clients are waiting for physarumd",
                 WEB_CALLS_TOTAL);
        return false;
    }
    c->calls++;
    return true;
}

/* A new subscriber gets the channel's latest message at once: the walls and a paused
 * run's last frame would otherwise come late or never. */
static void out_subscribed(void *u, unsigned fox_id, uint32_t sub)
{
    conn *c = u;
    wch_id ch = (wch_id)(fox_id - 1);
    if (ch != WCH_EVENTS && c->w->cache[ch].json)
        send_data(c, sub, ch, &c->w->cache[ch]);
}

static const wsp_out outs = {out_status, out_failure, out_call, out_subscribed};

/* ---- replies from the daemon --------------------------------------------------------- */

static conn *find(web *w, uint64_t serial)
{
    for (conn *c = w->conns; c; c = c->next)
        if (c->serial == serial)
            return c;
    return NULL;
}

static void deliver(web *w, wcmd_done *d)
{
    conn *c = find(w, d->conn);
    if (c)
        c->calls--;
    if (c && !c->closing) {
        if (d->ok && d->len > WEB_MAX_REPLY) {
            snprintf(d->why, sizeof d->why,
                     "the daemon's reply is %zu bytes as JSON; the bridge forwards at most %u "
                     "(ask for a smaller frame)",
                     d->len, WEB_MAX_REPLY);
            d->ok = false;
        }
        if (d->ok) {
            uint8_t head[WSP_RESPONSE_HEADER];
            wsp_response_header(head, d->call);
            if (!wq_push(c->q, WQ_CONTROL, 0, true, head, sizeof head, d->json, d->len))
                close_soon(c, "it does not read its replies");
            else
                lws_callback_on_writable(c->wsi);
        } else {
            out_failure(c, d->call, d->why);
        }
    }
    free(d->json);
}

static void drain_replies(web *w)
{
    wcmd_done d;
    while (wcmd_take(w->cmd, &d)) {
        if (d.conn == WCMD_OWN)
            wtele_reply(w, d.call, d.reply, d.ok ? NULL : d.why);
        else
            deliver(w, &d);
        phc_reply_free(d.reply);
    }
}

bool wsrv_own_call(web *w, uint32_t call, phc_req *req)
{
    return wcmd_submit(w->cmd, WCMD_OWN, call, req);
}

/* ---- admission ----------------------------------------------------------------------- */

static bool same_text(const char *a, const char *b)
{
    /* constant time in the length of the token, whatever matches */
    size_t n = strlen(b), m = strlen(a);
    unsigned diff = (unsigned)(n ^ m);
    for (size_t i = 0; i < n; i++)
        diff |= (unsigned)(unsigned char)b[i] ^ (unsigned)(unsigned char)(i < m ? a[i] : 0);
    return diff == 0;
}

/* loopback_host: a Host header naming this machine's loopback (no DNS: a rebinding
 * attack's name resolves to 127.0.0.1 but is not spelt like it). */
static bool loopback_host(const char *host)
{
    static const char *const names[] = {"127.0.0.1", "localhost", "[::1]"};
    for (size_t i = 0; i < 3; i++) {
        size_t n = strlen(names[i]);
        if (!strncasecmp(host, names[i], n) && (host[n] == ':' || !host[n]))
            return true;
    }
    return false;
}

/* origin_ok: no Origin (not a browser: browsers always send one), one of --allow-origin,
 * or the page's own origin: http:// and the Host the browser asked, on a loopback name
 * when the bridge is bound to loopback. */
static bool origin_ok(const web *w, struct lws *wsi, char *origin, size_t cap)
{
    char host[128];
    origin[0] = 0;
    if (lws_hdr_copy(wsi, origin, (int)cap, WSI_TOKEN_ORIGIN) <= 0)
        return lws_hdr_total_length(wsi, WSI_TOKEN_ORIGIN) == 0;
    for (int i = 0; i < w->norigins; i++)
        if (!strcmp(origin, w->origins[i]))
            return true;
    if (lws_hdr_copy(wsi, host, sizeof host, WSI_TOKEN_HOST) <= 0)
        return false;
    if (w->loopback && !loopback_host(host))
        return false;
    return !strncmp(origin, "http://", 7) && !strcasecmp(origin + 7, host);
}

static void note_refusal(long *count, const char *fmt, const char *what)
{
    if (++*count <= 20 || *count % 1000 == 0) {
        char shown[96];
        fprintf(stderr, "physarum-web: refused a WebSocket (%ld so far): ", *count);
        fprintf(stderr, fmt, phc_escape(what, shown, sizeof shown));
        fputc('\n', stderr);
    }
}

/* admit checks a WebSocket upgrade; 0 lets it in. A refusal is answered 403 (or 503
 * when full) with the reason in the body. */
static int admit(web *w, struct lws *wsi)
{
    char origin[256], token[80];
    const char *why = NULL;
    int status = HTTP_STATUS_FORBIDDEN;
    if (!origin_ok(w, wsi, origin, sizeof origin)) {
        note_refusal(&w->refused_origin, "origin '%s' is not allowed (see --allow-origin)",
                     origin);
        why = "this origin may not connect (physarum-web --allow-origin)";
    } else if (lws_get_urlarg_by_name(wsi, "token=", token, sizeof token) == NULL ||
               !same_text(token + strlen("token="), w->token)) {
        note_refusal(&w->refused_token, "%s", "no token, or a wrong one");
        why = "a token is required: open the URL physarum-web printed (?token=...)";
    } else if (w->nconns >= w->max_clients) {
        note_refusal(&w->refused_full, "%s", "--max-clients reached");
        why = "too many clients (--max-clients)";
        status = HTTP_STATUS_SERVICE_UNAVAILABLE;
    }
    if (!why)
        return 0;
    lws_return_http_status(wsi, (unsigned)status, why);
    return -1;
}

/* ---- connections that say nothing ----------------------------------------------------
 * lws holds at most max_sockets; past that it stops accepting, and idle connections
 * (opened and silent, or kept alive after a request) would keep the page from everyone
 * until lws's own timeout (WEB_IDLE_S). So once three quarters are taken, each new
 * connection makes room: the HTTP connection silent longest, if silent for a second or
 * more, is closed (WebSockets are bounded by --max-clients and never shed here). */

typedef struct {
    struct lws *wsi;
    double last; /* its last request, or its accept */
    bool ws;     /* upgraded to the Foxglove WebSocket */
} sock_slot;

static sock_slot *socks;
static unsigned nsocks, cap_socks;
static long shed_count;

static sock_slot *slot_of(const struct lws *wsi)
{
    for (unsigned i = 0; i < nsocks; i++)
        if (socks[i].wsi == wsi)
            return &socks[i];
    return NULL;
}

static bool shed_one(double now)
{
    sock_slot *old = NULL;
    for (unsigned i = 0; i < nsocks; i++)
        if (!socks[i].ws && now - socks[i].last >= 1.0 && (!old || socks[i].last < old->last))
            old = &socks[i];
    if (!old)
        return false;
    if (++shed_count <= 20 || shed_count % 1000 == 0)
        fprintf(stderr, "physarum-web: closed an HTTP connection silent for %.1f s to make "
                        "room (%ld so far): %u of %u connections are open\n",
                now - old->last, shed_count, nsocks, cap_socks);
    lws_set_timeout(old->wsi, PENDING_TIMEOUT_USER_OK, LWS_TO_KILL_ASYNC);
    old->ws = true; /* closing: not a candidate again */
    return true;
}

/* shed_idle, once a second, brings the open connections down to half of what lws may
 * hold, when more than three quarters are open: all of them may have come within one
 * second, when none was yet silent long enough; and a peer's backlog of connections
 * waits in the kernel ahead of a browser's, so each second makes room for many. */
static void shed_idle(void)
{
    double now = web_now();
    if (nsocks < cap_socks - cap_socks / 4)
        return;
    for (unsigned n = nsocks; n > cap_socks / 2 && shed_one(now); n--) {
    }
}

static void sock_opened(struct lws *wsi)
{
    double now = web_now();
    if (nsocks < cap_socks)
        socks[nsocks++] = (sock_slot){wsi, now, false};
    if (nsocks >= cap_socks - cap_socks / 4)
        shed_one(now);
}

static void sock_spoke(struct lws *wsi, bool ws)
{
    sock_slot *s = slot_of(wsi);
    if (s)
        s->last = web_now(), s->ws |= ws;
}

static void sock_closed(struct lws *wsi)
{
    sock_slot *s = slot_of(wsi);
    if (s)
        *s = socks[--nsocks];
}

/* ---- connections --------------------------------------------------------------------- */

/* wire_bytes: what the socket has received in all (TCP_INFO), or 0 when unknown. */
static uint64_t wire_bytes(conn *c)
{
    struct tcp_info ti;
    socklen_t n = sizeof ti;
    memset(&ti, 0, sizeof ti);
    int fd = (int)lws_get_socket_fd(c->wsi);
    if (fd < 0 || getsockopt(fd, IPPROTO_TCP, TCP_INFO, &ti, &n) != 0 ||
        n < offsetof(struct tcp_info, tcpi_bytes_received) + sizeof ti.tcpi_bytes_received)
        return 0;
    return ti.tcpi_bytes_received;
}


static conn *open_conn(web *w, struct lws *wsi)
{
    wsp_conf pc = {WCH_N, w->read_only, WEB_MAX_MESSAGE, 50, 200};
    conn *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->w = w, c->wsi = wsi, c->serial = ++w->next_serial, c->busy_told = -1e300;
    c->rx_left = WEB_RX_BURST;
    c->rx_wire = wire_bytes(c); /* the handshake's bytes are not the budget's */
    c->sess = wsp_create(&pc);
    c->q = wq_create(LWS_PRE, WEB_QUEUE_ITEMS, WEB_QUEUE_BYTES);
    c->rx = malloc(WEB_MAX_MESSAGE);
    if (!c->sess || !c->q || !c->rx) {
        wsp_destroy(c->sess), wq_destroy(c->q), free(c->rx), free(c);
        return NULL;
    }
    c->next = w->conns, w->conns = c, w->nconns++;
    char *m[3] = {wsp_server_info("physarum-web", w->read_only, w->link.endpoint, w->session),
                  wch_advertise(), wsp_advertise_services(w->read_only)};
    for (int i = 0; i < 3; i++) {
        send_control(c, m[i]);
        free(m[i]);
    }
    return c;
}

static void close_conn(web *w, conn *c)
{
    for (conn **p = &w->conns; *p; p = &(*p)->next)
        if (*p == c) {
            *p = c->next;
            w->nconns--;
            break;
        }
    wsp_destroy(c->sess);
    wq_destroy(c->q);
    free(c->rx);
    free(c);
}

/* shared_budget spends len bytes of what all browsers' larger messages may cost
 * together (WEB_SHARED_BYTES_S); false when they have spent it. */
static bool shared_budget(web *w, size_t len)
{
    if (len <= WEB_SHARED_FROM)
        return true;
    double now = web_now();
    w->shared_left += (now - w->shared_at) * WEB_SHARED_BYTES_S;
    w->shared_at = now;
    if (w->shared_left > WEB_SHARED_BURST)
        w->shared_left = WEB_SHARED_BURST;
    if (w->shared_left < (double)len)
        return false;
    w->shared_left -= (double)len;
    return true;
}

static void refuse_busy(conn *c)
{
    double now = web_now();
    if (now - c->busy_told < 1.0)
        return;
    c->busy_told = now;
    char text[200];
    snprintf(text, sizeof text, "busy: messages of more than %d bytes from all clients together "
                                "are limited to %u KiB a second; this one and more were ignored",
             WEB_SHARED_FROM, WEB_SHARED_BYTES_S >> 10);
    send_status(c, WSP_ERROR, text);
}

/* receive assembles a message from its fragments and hands it to the protocol. */
static void receive(conn *c, const void *in, size_t len)
{
    if (c->closing) /* what it sends after the decision changes nothing */
        return;
    /* A frame costs its parsing whatever its payload: empty frames were read at 39 MB/s */
    double cost = (double)len + WEB_RX_FRAME_COST;
    c->rx_left -= cost;
    c->rx_charged += cost;
    if (c->rx_left < 0 && !c->rx_paused) {
        c->rx_paused = true;
        lws_rx_flow_control(c->wsi, 0);
    }
    if (!c->rx_over && c->rxlen + len <= WEB_MAX_MESSAGE) {
        memcpy(c->rx + c->rxlen, in, len);
        c->rxlen += len;
    } else {
        c->rx_over = true;
    }
    c->rx_total += len;
    if (!lws_is_final_fragment(c->wsi) || lws_remaining_packet_payload(c->wsi))
        return;
    if (c->rx_over) {
        char text[160];
        snprintf(text, sizeof text, "a message of %zu bytes was refused: at most %d",
                 c->rx_total, WEB_MAX_MESSAGE);
        send_status(c, WSP_ERROR, text);
    } else if (!shared_budget(c->w, c->rxlen)) {
        refuse_busy(c);
    } else {
        wsp_handle(c->sess, web_now(), lws_frame_is_binary(c->wsi), c->rx, c->rxlen, &outs, c);
    }
    c->rxlen = c->rx_total = 0;
    c->rx_over = false;
}

/* writeable sends the oldest message waiting: one per callback, at the browser's pace. */
static int writeable(conn *c)
{
    if (c->closing) {
        lws_close_reason(c->wsi, LWS_CLOSE_STATUS_POLICY_VIOLATION, (unsigned char *)"too slow",
                         8);
        return -1;
    }
    const wq_item *it = wq_front(c->q);
    if (!it)
        return 0;
    int n = lws_write(c->wsi, it->buf + LWS_PRE, it->len,
                      it->binary ? LWS_WRITE_BINARY : LWS_WRITE_TEXT);
    wq_pop(c->q);
    if (n < 0)
        return -1;
    if (wq_front(c->q))
        lws_callback_on_writable(c->wsi);
    return 0;
}

static int cb_fox(struct lws *wsi, enum lws_callback_reasons reason, void *user, void *in,
                  size_t len)
{
    web *w = lws_context_user(lws_get_context(wsi));
    pss *p = user;
    switch (reason) {
    case LWS_CALLBACK_FILTER_PROTOCOL_CONNECTION:
        return admit(w, wsi);
    case LWS_CALLBACK_ESTABLISHED:
        sock_spoke(wsi, true);
        if (!(p->c = open_conn(w, wsi)))
            return -1;
        break;
    case LWS_CALLBACK_RECEIVE:
        if (p->c)
            receive(p->c, in, len);
        break;
    case LWS_CALLBACK_SERVER_WRITEABLE:
        return p->c ? writeable(p->c) : -1;
    case LWS_CALLBACK_CLOSED:
        if (p->c)
            close_conn(w, p->c);
        p->c = NULL;
        break;
    case LWS_CALLBACK_EVENT_WAIT_CANCELLED:
        drain_replies(w);
        break;
    default:
        break;
    }
    return 0;
}

/* ---- HTTP: the page ------------------------------------------------------------------ */

/* Every asset is the bridge's own: nothing from elsewhere may load, and no other site
 * may frame the page (a framed page could be clicked through to steer the blob). */
static const char csp[] = "default-src 'self'; connect-src 'self'; img-src 'self' data:; "
                          "frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

/* Sent with every HTTP response (lws: context creation info "headers"). */
static const struct lws_protocol_vhost_options hdr_cache = {NULL, NULL, "cache-control:",
                                                            "no-cache"};
static const struct lws_protocol_vhost_options hdr_nosniff = {&hdr_cache, NULL,
                                                              "x-content-type-options:",
                                                              "nosniff"};
static const struct lws_protocol_vhost_options hdr_csp = {&hdr_nosniff, NULL,
                                                          "content-security-policy:", csp};

static int cb_http(struct lws *wsi, enum lws_callback_reasons reason, void *user, void *in,
                   size_t len)
{
    switch (reason) {
    case LWS_CALLBACK_SERVER_NEW_CLIENT_INSTANTIATED:
        sock_opened(wsi);
        break;
    case LWS_CALLBACK_FILTER_HTTP_CONNECTION:
    case LWS_CALLBACK_HTTP_BIND_PROTOCOL:
        sock_spoke(wsi, false);
        break;
    case LWS_CALLBACK_WSI_DESTROY:
        sock_closed(wsi);
        break;
    default:
        break;
    }
    if (reason == LWS_CALLBACK_FILTER_PROTOCOL_CONNECTION) {
        /* a WebSocket that did not ask for foxglove.websocket.v1 */
        lws_return_http_status(wsi, HTTP_STATUS_BAD_REQUEST,
                               "WebSockets here speak the subprotocol " WSP_SUBPROTOCOL);
        return -1;
    }
    return lws_callback_http_dummy(wsi, reason, user, in, len);
}

static int cb_lcm(struct lws *wsi, enum lws_callback_reasons reason, void *user, void *in,
                  size_t len)
{
    if (reason == LWS_CALLBACK_RAW_RX_FILE)
        wtele_handle(lws_context_user(lws_get_context(wsi)));
    return 0;
}

static const struct lws_protocols protocols[] = {
    {"http", cb_http, 0, 0, 0, NULL, 0},
    {WSP_SUBPROTOCOL, cb_fox, sizeof(pss), 16384, 0, NULL, 0},
    {"physarum-lcm", cb_lcm, 0, 0, 0, NULL, 0},
    {NULL, NULL, 0, 0, 0, NULL, 0}};

static struct lws_http_mount mount;

/* emit_log: libwebsockets writes a line per bad request ("Ran out of header data space"),
 * so a peer could fill the log at the rate it connects. Its errors, and the bridge's own
 * lines, are limited as refusals are (note_refusal): the first 20 of each, then one in
 * 1,000, with the count. */
static void emit_log(int level, const char *line)
{
    static long errors, others;
    long *n = level & LLL_ERR ? &errors : &others;
    if (++*n <= 20 || *n % 1000 == 0)
        lwsl_emit_stderr(level, line);
    if (*n == 20 || *n % 1000 == 0)
        fprintf(stderr, "physarum-web: %ld %s lines of libwebsockets so far; from here one "
                        "in 1,000 is shown\n",
                *n, level & LLL_ERR ? "error" : "other");
}

/* The page's files are opened by lws on the one thread that serves everyone: a FIFO in
 * the page directory (or a link to one, or to a device) blocked its open() for ever, and
 * the bridge with it: no page, no frames, for every browser, from one request without a
 * token. page_open opens without blocking and serves regular files only (others are a
 * 404), checked on the descriptor it opened, so nothing can be swapped in between. */
static lws_fop_fd_t (*page_open_default)(const struct lws_plat_file_ops *, const char *, const char *,
                                lws_fop_flags_t *);

static lws_fop_fd_t page_open(const struct lws_plat_file_ops *fops, const char *filename,
                              const char *vpath, lws_fop_flags_t *flags)
{
    lws_fop_flags_t f = *flags | O_NONBLOCK | O_NOCTTY;
    lws_fop_fd_t fd = page_open_default(fops, filename, vpath, &f);
    struct stat st;
    if (fd && (fstat(fd->fd, &st) != 0 || !S_ISREG(st.st_mode))) {
        static long refused; /* logged as refusals are: the first 20, then one in 1,000 */
        if (++refused <= 20 || refused % 1000 == 0) {
            char shown[160];
            fprintf(stderr, "physarum-web: not serving '%s' (%ld so far): not a regular file\n",
                    phc_escape(filename, shown, sizeof shown), refused);
        }
        fd->fops->LWS_FOP_CLOSE(&fd);
        return NULL;
    }
    *flags = f;
    return fd;
}

/* guard_page_files puts page_open before the context's own open (once per context). */
static void guard_page_files(struct lws_context *ctx)
{
    struct lws_plat_file_ops *fops = lws_get_fops(ctx);
    if (fops->LWS_FOP_OPEN != page_open) {
        page_open_default = fops->LWS_FOP_OPEN;
        fops->LWS_FOP_OPEN = page_open;
    }
}

static void rx_check(lws_sorted_usec_list_t *sul);
static web *rx_web;
static lws_sorted_usec_list_t rx_sul;

bool wsrv_start(web *w)
{
    struct lws_context_creation_info info;
    memset(&info, 0, sizeof info);
    memset(&mount, 0, sizeof mount);
    mount.mountpoint = "/";
    mount.mountpoint_len = 1;
    mount.origin = w->page_dir;
    mount.def = "index.html";
    mount.origin_protocol = LWSMPRO_FILE;
    info.port = w->port;
    info.iface = w->host;
    info.protocols = protocols;
    info.mounts = &mount;
    info.headers = &hdr_csp;
    info.user = w;
    info.gid = (gid_t)-1;
    info.uid = (uid_t)-1;
    info.options = 0;
    /* lws stops accepting at this many (the kernel's backlog holds the rest) rather than
     * failing accept() in a loop; connections that say nothing go after WEB_IDLE_S. */
    info.fd_limit_per_thread = w->max_sockets;
    cap_socks = w->max_sockets, nsocks = 0;
    if (!(socks = calloc(cap_socks, sizeof *socks)))
        return false;
    info.timeout_secs = WEB_IDLE_S;
    info.keepalive_timeout = WEB_IDLE_S;
    if (!strchr(w->host, ':'))
        info.options |= LWS_SERVER_OPTION_DISABLE_IPV6;
    lws_set_log_level(LLL_ERR | LLL_USER, emit_log);
    if (!(w->ctx = lws_create_context(&info))) {
        fprintf(stderr, "physarum-web: cannot serve on %s port %d (in use? a bad address?)\n",
                w->host, w->port);
        return false;
    }
    guard_page_files(w->ctx);
    rx_web = w;
    lws_sul_schedule(w->ctx, 0, &rx_sul, rx_check, WEB_RX_CHECK_US);
    w->vh = lws_get_vhost_by_name(w->ctx, "default");
    if (w->vh && w->port == 0)
        w->port = lws_get_vhost_listen_port(w->vh);
    return w->vh != NULL;
}

void wsrv_stop(web *w)
{
    if (w->ctx) {
        lws_sul_cancel(&rx_sul);
        lws_context_destroy(w->ctx);
    }
    w->ctx = NULL;
    free(socks);
    socks = NULL, nsocks = 0;
    for (int c = 0; c < WCH_N; c++)
        free(w->cache[c].json), w->cache[c].json = NULL;
}

/* ---- once a second ------------------------------------------------------------------- */

/* charge_wire charges what the socket took beyond what receive() was given: pings and
 * pongs never reach it (lws answers them itself), and 125-byte pings were read at
 * 39 MB/s, a core. Ten times a second (WEB_RX_CHECK_US), so that a flood between two
 * ticks costs a tenth of a second and is then not read until it is paid for. */
static void charge_wire(conn *c)
{
    uint64_t wire = wire_bytes(c);
    if (wire > c->rx_wire) {
        double unseen = (double)(wire - c->rx_wire) - c->rx_charged;
        if (unseen > 0)
            c->rx_left -= unseen;
        c->rx_wire = wire;
    }
    c->rx_charged = 0;
    if (c->rx_left < 0 && !c->rx_paused && !c->closing) {
        c->rx_paused = true;
        lws_rx_flow_control(c->wsi, 0);
    }
}

static void rx_check(lws_sorted_usec_list_t *sul)
{
    for (conn *c = rx_web->conns; c; c = c->next)
        charge_wire(c);
    lws_sul_schedule(rx_web->ctx, 0, &rx_sul, rx_check, WEB_RX_CHECK_US);
}

/* refill_rx: each second's share of reading, and the socket read again once it has
 * some. */
static void refill_rx(conn *c)
{
    charge_wire(c);
    c->rx_left += WEB_RX_BYTES_S;
    if (c->rx_left > WEB_RX_BURST)
        c->rx_left = WEB_RX_BURST;
    if (c->rx_paused && c->rx_left > 0 && !c->closing) {
        c->rx_paused = false;
        lws_rx_flow_control(c->wsi, 1);
    }
}

static void report_drops(conn *c)
{
    uint64_t d = wq_dropped(c->q);
    if (d == c->dropped_told || c->closing)
        return;
    char text[200];
    snprintf(text, sizeof text,
             "%llu messages dropped for this client so far: it reads more slowly than "
             "they come (the newest of each channel is kept)",
             (unsigned long long)d);
    c->dropped_told = d;
    char *m = wsp_status(WSP_WARNING, text, "drops");
    if (m)
        wq_push(c->q, WEB_STATUS_CHAN, chan_cap[WEB_STATUS_CHAN], false, NULL, 0, m, strlen(m));
    free(m);
    lws_callback_on_writable(c->wsi);
}

void wsrv_tick(web *w)
{
    shed_idle();
    long rejected = 0;
    for (int i = 0; i < 5; i++)
        rejected += phc_sub_dropped(w->subs[i]);
    uint64_t dropped = 0;
    size_t held = 0;
    for (conn *c = w->conns; c; c = c->next)
        dropped += wq_dropped(c->q), held = wq_bytes(c->q) > held ? wq_bytes(c->q) : held;
    char text[400];
    double age = w->tele_at > 0 ? (web_now() - w->tele_at) * 1000 : -1;
    int n = snprintf(text, sizeof text,
                     "{\"utime\":%llu,\"browsers\":%d,\"read_only\":%s,\"telemetry_age_ms\":%.0f,"
                     "\"lcm_rejected\":%ld,\"commands_waiting\":%zu,\"dropped\":%llu,"
                     "\"queued_bytes_max\":%zu}",
                     (unsigned long long)(web_wall_ns() / 1000), w->nconns,
                     w->read_only ? "true" : "false", age, rejected, wcmd_waiting(w->cmd),
                     (unsigned long long)dropped, held);
    char *json = n > 0 && (size_t)n < sizeof text ? strdup(text) : NULL;
    wsrv_publish(w, WCH_BRIDGE, json, json ? (size_t)n : 0);
    for (conn *c = w->conns; c; c = c->next)
        report_drops(c), refill_rx(c);
}
