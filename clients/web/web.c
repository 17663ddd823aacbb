/* web.c - physarum-web: watch and steer physarumd from a browser, or from Foxglove.
 *
 *   physarum-web [--listen HOST:PORT] [--endpoint E] [--server-key K --key F] [--name N]
 *                [--lcm-url U] [--prefix P] [--read-only] [--allow-origin O]...
 *                [--max-clients N] [--page DIR] [--timeout S]
 *
 * One bridge, one protocol: the Foxglove WebSocket protocol v1 (wsp.h), whose first
 * client is the page it serves (page/). It subscribes to the daemon's LCM channels and
 * calls its command socket over ZeroMQ with the options of physarum-ctl. It binds
 * loopback unless told otherwise, and says loudly when told. Every WebSocket needs the
 * token printed at start (random each time) and an Origin it trusts.
 * Exit status: 0 after SIGINT or SIGTERM, 1 when it cannot serve (port, LCM, daemon
 * link), 2 bad usage.
 */
#include "web.h"

#include <arpa/inet.h>
#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#ifndef PHYSARUM_WEB_PAGE_DIR
#define PHYSARUM_WEB_PAGE_DIR "page"
#endif

/* The handler only sets the flag: the signal interrupts lws's poll, and the loop
 * (woken at least once a second by its tick) sees it. */
static volatile sig_atomic_t stop;

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: physarum-web [--listen HOST:PORT] [--endpoint E] [--server-key K --key F]\n"
            "                    [--name N] [--timeout S] [--lcm-url U] [--prefix P]\n"
            "                    [--read-only] [--allow-origin ORIGIN]... [--max-clients N]\n"
            "                    [--page DIR]\n"
            "Serves the page and the Foxglove WebSocket (subprotocol " WSP_SUBPROTOCOL ")\n"
            "for one physarumd. It prints the URL to open, with its token, once.\n"
            "Defaults: --listen 127.0.0.1:8088 --endpoint tcp://127.0.0.1:7700\n"
            "  --lcm-url udpm://239.255.76.67:7667?ttl=0 --prefix PHYSARUM_ --name physarum-web\n"
            "  --timeout 10 (seconds for a daemon reply) --max-clients 64\n"
            "--read-only: watching only; the command service passes status, get, list, blobs.\n"
            "--allow-origin: a browser origin besides the page's own (e.g. a Foxglove web app\n"
            "  at https://app.foxglove.dev), repeatable.\n"
            "CURVE: --server-key the daemon's public key (Z85 or its .pub file), --key this\n"
            "  client's secret key file, as for physarum-ctl.\n"
            "Exit: 0 after SIGINT/SIGTERM, 1 cannot serve, 2 bad usage.\n");
}

/* parse_listen splits HOST:PORT (HOST numeric, [v6] or localhost) and says whether it
 * is loopback. */
static bool parse_listen(web *w, const char *arg)
{
    const char *colon = strrchr(arg, ':');
    char host[64];
    if (!colon || colon == arg || (size_t)(colon - arg) >= sizeof host)
        return false;
    memcpy(host, arg, (size_t)(colon - arg));
    host[colon - arg] = 0;
    char *end;
    long port = strtol(colon + 1, &end, 10);
    if (!colon[1] || *end || port < 0 || port > 65535)
        return false;
    w->port = (int)port;
    if (host[0] == '[') { /* [::1] */
        size_t n = strlen(host);
        if (n < 3 || host[n - 1] != ']')
            return false;
        memmove(host, host + 1, n - 2);
        host[n - 2] = 0;
    }
    if (!strcmp(host, "localhost"))
        snprintf(host, sizeof host, "127.0.0.1");
    unsigned char addr[16];
    if (inet_pton(AF_INET, host, addr) != 1 && inet_pton(AF_INET6, host, addr) != 1)
        return false; /* lws would take a word for an interface name */
    snprintf(w->host, sizeof w->host, "%s", host);
    w->loopback = !strncmp(host, "127.", 4) || !strcmp(host, "::1");
    return true;
}

static bool is_dir(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

/* page_dir: --page, else the page installed beside the binary
 * (PREFIX/share/physarum/web), else the source tree's. */
static const char *page_dir(const char *arg)
{
    static char buf[PATH_MAX];
    if (arg)
        return arg;
    ssize_t n = readlink("/proc/self/exe", buf, PATH_MAX - 32);
    if (n > 0) {
        buf[n] = 0;
        char *slash = strrchr(buf, '/');
        if (slash) {
            snprintf(slash, sizeof buf - (size_t)(slash - buf), "/../share/physarum/web");
            if (is_dir(buf))
                return buf;
        }
    }
    return PHYSARUM_WEB_PAGE_DIR;
}

static int parse_args(web *w, int argc, char **argv)
{
    const char *page = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--read-only")) {
            w->read_only = true;
            continue;
        }
        static const char *const valued[] = {"--listen", "--endpoint", "--server-key",
                                             "--key", "--name", "--lcm-url", "--prefix",
                                             "--page", "--allow-origin", "--max-clients",
                                             "--timeout"};
        bool known = false;
        for (size_t k = 0; k < sizeof valued / sizeof valued[0]; k++)
            known |= !strcmp(a, valued[k]);
        if (!known) {
            const char *best = phc_closest(a, valued, sizeof valued / sizeof valued[0]);
            fprintf(stderr, "physarum-web: unknown option '%s'%s%s%s (see --help)\n", a,
                    best ? " (did you mean '" : "", best ? best : "", best ? "'?)" : "");
            return 2;
        }
        if (phc_missing_value("physarum-web", a, i + 1 < argc ? argv[i + 1] : NULL))
            return 2;
        const char *v = argv[++i];
        char *end;
        if (!strcmp(a, "--listen")) {
            if (!parse_listen(w, v)) {
                fprintf(stderr, "physarum-web: --listen needs HOST:PORT with a numeric host "
                                "(or localhost), e.g. 127.0.0.1:8088, got '%s'\n", v);
                return 2;
            }
        } else if (!strcmp(a, "--endpoint")) {
            w->link.endpoint = v;
        } else if (!strcmp(a, "--server-key")) {
            w->link.server_key = v;
        } else if (!strcmp(a, "--key")) {
            w->link.key = v;
        } else if (!strcmp(a, "--name")) {
            w->link.name = v;
        } else if (!strcmp(a, "--lcm-url")) {
            w->lcm_url = v;
        } else if (!strcmp(a, "--prefix")) {
            if (!phc_prefix_ok(v)) {
                fprintf(stderr, "physarum-web: --prefix is a daemon's: at most %d printable "
                                "characters\n", PHC_PREFIX_MAX);
                return 2;
            }
            w->prefix = v;
        } else if (!strcmp(a, "--page")) {
            page = v;
        } else if (!strcmp(a, "--allow-origin")) {
            if (w->norigins >= WEB_MAX_ORIGINS) {
                fprintf(stderr, "physarum-web: at most %d --allow-origin\n", WEB_MAX_ORIGINS);
                return 2;
            }
            w->origins[w->norigins++] = v;
        } else if (!strcmp(a, "--max-clients")) {
            long n = strtol(v, &end, 10);
            if (*end || n < 1 || n > 1000) {
                fprintf(stderr, "physarum-web: --max-clients needs 1 to 1000\n");
                return 2;
            }
            w->max_clients = (int)n;
        } else { /* --timeout */
            w->timeout_s = strtod(v, &end);
            if (*end || !(w->timeout_s > 0 && w->timeout_s <= 3600)) {
                fprintf(stderr, "physarum-web: --timeout needs seconds in (0, 3600]\n");
                return 2;
            }
        }
    }
    if (!w->link.server_key != !w->link.key) {
        fprintf(stderr, "physarum-web: CURVE needs both --server-key and --key\n");
        return 2;
    }
    w->page_dir = page_dir(page);
    char index[PATH_MAX + 128];
    snprintf(index, sizeof index, "%s/index.html", w->page_dir);
    if (access(index, R_OK) != 0) {
        fprintf(stderr, "physarum-web: no page at %s (--page DIR)\n", index);
        return 2;
    }
    return 0;
}

/* make_token: 128 random bits as hex, as Jupyter's. */
static bool make_token(char out[33], char session[20])
{
    unsigned char r[24];
    if (getrandom(r, sizeof r, 0) != (ssize_t)sizeof r)
        return false;
    for (int i = 0; i < 16; i++)
        snprintf(out + 2 * i, 3, "%02x", r[i]);
    for (int i = 0; i < 8; i++)
        snprintf(session + 2 * i, 3, "%02x", r[16 + i]);
    return true;
}

static void warn_exposed(const web *w)
{
    fprintf(stderr,
            "physarum-web: WARNING: ****************************************************\n"
            "physarum-web: WARNING: listening on %s, which is NOT loopback: anyone who can\n"
            "physarum-web: WARNING: reach port %d can load the page, and anyone who learns the\n"
            "physarum-web: WARNING: token can %s the blob. Traffic is not encrypted.\n"
            "physarum-web: WARNING: ****************************************************\n",
            w->host, w->port, w->read_only ? "watch" : "steer");
}

static void wake(void *u)
{
    lws_cancel_service(((web *)u)->ctx);
}

static void tick(lws_sorted_usec_list_t *sul);
static lws_sorted_usec_list_t tick_sul;
static web *tick_web;

static void tick(lws_sorted_usec_list_t *sul)
{
    wsrv_tick(tick_web);
    wtele_tick(tick_web);
    lws_sul_schedule(tick_web->ctx, 0, &tick_sul, tick, LWS_US_PER_SEC);
}

static void announce(const web *w)
{
    char h[80];
    snprintf(h, sizeof h, strchr(w->host, ':') ? "[%s]" : "%s", w->host);
    printf("physarum-web: serving %s port %d for physarumd at %s, telemetry %s* on %s%s\n",
           w->host, w->port, w->link.endpoint, w->prefix, w->lcm_url,
           w->read_only ? " (read-only)" : "");
    printf("physarum-web: open http://%s:%d/?token=%s\n", h, w->port, w->token);
    printf("physarum-web: Foxglove: open connection, Foxglove WebSocket, ws://%s:%d/?token=%s\n", h,
           w->port, w->token);
    fflush(stdout);
}

/* fd_budget raises the descriptor limit to its hard limit (as physarumd does) and
 * returns how many sockets libwebsockets may hold: running out of descriptors made lws
 * spin on a listening socket it could not accept from (84% of a core, the page not
 * served). Each connection may hold a second descriptor (a file it serves), and
 * WEB_FD_RESERVE stay for ZeroMQ, LCM and the rest; at most WEB_MAX_SOCKETS. */
static unsigned fd_budget(void)
{
    struct rlimit rl;
    if (getrlimit(RLIMIT_NOFILE, &rl) != 0)
        return 256;
    if (rl.rlim_cur < rl.rlim_max) {
        rl.rlim_cur = rl.rlim_max;
        if (setrlimit(RLIMIT_NOFILE, &rl) != 0)
            getrlimit(RLIMIT_NOFILE, &rl);
    }
    rlim_t room = rl.rlim_cur > 2 * WEB_FD_RESERVE ? (rl.rlim_cur - WEB_FD_RESERVE) / 2
                                                  : rl.rlim_cur / 4;
    return room > WEB_MAX_SOCKETS ? WEB_MAX_SOCKETS : (unsigned)room;
}

static int serve(web *w)
{
    ph_msg msg;
    w->max_sockets = fd_budget();
    w->shared_left = WEB_SHARED_BURST, w->shared_at = web_now();
    if (!wsrv_start(w))
        return 1;
    if (!(w->cmd = wcmd_create(&w->link, (long)(w->timeout_s * 1000), WEB_CALLS_TOTAL, wake, w,
                               &msg))) {
        fprintf(stderr, "physarum-web: %s\n", msg.text);
        return 1;
    }
    if (!wtele_start(w))
        return 1;
    if (!w->loopback)
        warn_exposed(w);
    announce(w);
    tick_web = w;
    lws_sul_schedule(w->ctx, 0, &tick_sul, tick, LWS_US_PER_SEC);
    while (!stop && lws_service(w->ctx, 0) >= 0) {
    }
    lws_sul_cancel(&tick_sul);
    wtele_cancel(w);
    return 0;
}

int main(int argc, char **argv)
{
    static web w;
    w.link = (phc_link_opts){"tcp://127.0.0.1:7700", "physarum-web", NULL, NULL, false};
    w.lcm_url = "udpm://239.255.76.67:7667?ttl=0";
    w.prefix = "PHYSARUM_";
    w.max_clients = 64;
    w.timeout_s = 10;
    parse_listen(&w, "127.0.0.1:8088");
    int rc = parse_args(&w, argc, argv);
    if (rc)
        return rc;
    if (!make_token(w.token, w.session)) {
        fprintf(stderr, "physarum-web: no randomness for the token: %s\n", strerror(errno));
        return 1;
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    rc = serve(&w);
    wsrv_stop(&w); /* closes the connections before the worker they may wait on */
    wcmd_destroy(w.cmd);
    wtele_stop(&w);
    return rc;
}
