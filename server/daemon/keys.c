/* keys.c - reading and checking CURVE key files. */
#include "keys.h"

#include "file.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

bool keys_parse(const char *text, keys_key *out)
{
    while (*text == ' ' || *text == '\t')
        text++;
    size_t n = strcspn(text, " \t\r\n");
    const char *rest = text + n;
    while (*rest && strchr(" \t\r\n", *rest))
        rest++;
    uint8_t raw[32];
    char z[KEYS_Z85_LEN + 1];
    if (n != KEYS_Z85_LEN || *rest)
        return false;
    memcpy(z, text, n);
    z[n] = 0;
    /* zmq_z85_decode checks the alphabet, so a typo is caught here, not at handshake. */
    if (!zmq_z85_decode(raw, z))
        return false;
    memcpy(out->z85, z, sizeof z);
    return true;
}

/* next_line copies the line starting at *p into line (NUL-terminated; false if it does
 * not fit or holds a NUL byte) and moves *p past it. */
static bool next_line(const char **p, const char *end, char *line, size_t cap)
{
    const char *nl = memchr(*p, '\n', (size_t)(end - *p));
    size_t n = (size_t)((nl ? nl : end) - *p);
    bool ok = n < cap && !memchr(*p, 0, n);
    if (ok) {
        memcpy(line, *p, n);
        line[n] = 0;
    }
    *p = nl ? nl + 1 : end;
    return ok;
}

/* parse_keys reads the keys of f into keys[0..max); the count, or -1 with msg. */
static int parse_keys(const char *path, const file_data *f, keys_key *keys, int max, ph_msg *msg)
{
    const char *p = f->data, *end = f->data + f->len;
    char line[256];
    int n = 0;
    for (int lineno = 1; p < end; lineno++) {
        bool fits = next_line(&p, end, line, sizeof line);
        const char *t = line + strspn(line, " \t");
        if (fits && (*t == '#' || *t == '\r' || !*t))
            continue;
        if (fits && n == max) {
            ph_fail(msg, PH_ELIMIT, "%s: more than %d keys", path, max);
            return -1;
        }
        if (!fits || !keys_parse(t, &keys[n])) {
            ph_fail(msg, PH_EFORMAT, "%s: line %d: not a Z85 CURVE key (40 characters)", path,
                    lineno);
            return -1;
        }
        n++;
    }
    return n;
}

/* load_keys reads the key file at path into *f (the caller frees it) and its keys into
 * *out (malloc'd), *n of them. */
static ph_err load_keys(const char *path, file_data *f, keys_key **out, int max, int *n,
                        ph_msg *msg)
{
    ph_err e = file_read(path, "key file", KEYS_MAX_FILE, f, msg);
    if (e)
        return e;
    keys_key *keys = calloc((size_t)max, sizeof *keys);
    if (!keys)
        return ph_fail(msg, PH_ENOMEM, "no memory for the keys of \"%s\"", path);
    if ((*n = parse_keys(path, f, keys, max, msg)) < 0) {
        free(keys);
        return PH_EFORMAT;
    }
    *out = keys;
    return PH_OK;
}

int keys_read_list(const char *path, keys_key **out, int max, ph_msg *msg)
{
    file_data f;
    int n = -1;
    if (load_keys(path, &f, out, max, &n, msg))
        n = -1;
    file_free(&f);
    return n;
}

/* one_key reads a key file that must hold exactly one key; *f as for load_keys. */
static ph_err one_key(const char *path, file_data *f, keys_key *out, ph_msg *msg)
{
    keys_key *keys = NULL;
    int n = 0;
    ph_err e = load_keys(path, f, &keys, 2, &n, msg);
    if (e)
        return e;
    if (n == 1)
        *out = keys[0];
    free(keys);
    if (n != 1)
        return ph_fail(msg, PH_EFORMAT, "%s: must hold exactly one key, holds %d", path, n);
    return PH_OK;
}

ph_err keys_read_one(const char *path, keys_key *out, ph_msg *msg)
{
    file_data f;
    ph_err e = one_key(path, &f, out, msg);
    file_free(&f);
    return e;
}

/* ---- secret keys --------------------------------------------------------------------- */

static bool ends_with(const char *s, const char *tail)
{
    size_t n = strlen(s), k = strlen(tail);
    return n >= k && strcmp(s + n - k, tail) == 0;
}

/* says_public: the file's comments call its key public and never secret, as
 * physarum-keygen's NAME.pub does. */
static bool says_public(const file_data *f)
{
    bool pub = false, secret = false;
    const char *p = f->data, *end = f->data + f->len;
    char line[256];
    while (p < end)
        if (next_line(&p, end, line, sizeof line) && line[strspn(line, " \t")] == '#') {
            pub |= strstr(line, "public") != NULL;
            secret |= strstr(line, "secret") != NULL || strstr(line, "private") != NULL;
        }
    return pub && !secret;
}

/* sibling_says compares the key with the public key in the .pub file beside a .key
 * file, if there is one: a key that is that public key, or whose public key is not
 * it, is refused. */
static ph_err sibling_says(const char *path, const keys_key *k, ph_msg *msg)
{
    char pub_path[4096];
    keys_key pub, derived;
    ph_msg ignored;
    if (!ends_with(path, ".key") ||
        snprintf(pub_path, sizeof pub_path, "%.*s.pub", (int)strlen(path) - 4, path) >=
            (int)sizeof pub_path ||
        keys_read_one(pub_path, &pub, &ignored) || keys_public(k, &derived, &ignored))
        return PH_OK; /* no readable sibling: nothing to compare with */
    if (!strcmp(pub.z85, k->z85))
        return ph_fail(msg, PH_EINVAL,
                       "%s holds a public key (the one in %s), not a secret key: give the "
                       "secret key that physarum-keygen wrote",
                       path, pub_path);
    if (strcmp(pub.z85, derived.z85))
        return ph_fail(msg, PH_EINVAL,
                       "%s is not the secret key of %s (its public key is %s): the two are "
                       "from different key pairs",
                       path, pub_path, derived.z85);
    return PH_OK;
}

/* secret_refusal refuses a secret key file that is a public key, or that others may
 * read: a CURVE identity is only as private as its file. */
static ph_err secret_refusal(const char *path, const file_data *f, const keys_key *k, ph_msg *msg)
{
    if (ends_with(path, ".pub") || says_public(f))
        return ph_fail(msg, PH_EINVAL,
                       "%s holds a public key (%s), not a secret key: give NAME.key, not "
                       "NAME.pub",
                       path,
                       ends_with(path, ".pub") ? "its name ends in .pub" : "its comment says so");
    ph_err e = sibling_says(path, k, msg);
    if (e)
        return e;
    if (f->mode & 077)
        return ph_fail(msg, PH_EDENIED,
                       "%s: mode %04o: the secret key is %s by group/others; chmod 600 %s", path,
                       f->mode, f->mode & 044 ? "readable" : "writable or executable", path);
    return PH_OK;
}

ph_err keys_read_secret(const char *path, keys_key *out, ph_msg *msg)
{
    file_data f;
    keys_key k;
    ph_err e = one_key(path, &f, &k, msg);
    if (!e && !(e = secret_refusal(path, &f, &k, msg)))
        *out = k;
    file_free(&f);
    return e;
}

ph_err keys_public(const keys_key *secret, keys_key *pub, ph_msg *msg)
{
    if (zmq_curve_public(pub->z85, secret->z85) != 0)
        return ph_fail(msg, PH_EINVAL, "cannot derive a public key: %s", zmq_strerror(zmq_errno()));
    return PH_OK;
}

ph_err keys_arg(const char *arg, keys_key *out, ph_msg *msg)
{
    if (keys_parse(arg, out))
        return PH_OK;
    return keys_read_one(arg, out, msg);
}

ph_err keys_client(void *sock, const char *server_key, const char *secret_file, ph_msg *msg)
{
    keys_key server, secret, pub;
    ph_err e;
    if ((e = keys_arg(server_key, &server, msg)) ||
        (e = keys_read_secret(secret_file, &secret, msg)) || (e = keys_public(&secret, &pub, msg)))
        return e;
    if (zmq_setsockopt(sock, ZMQ_CURVE_SERVERKEY, server.z85, KEYS_Z85_LEN + 1) ||
        zmq_setsockopt(sock, ZMQ_CURVE_PUBLICKEY, pub.z85, KEYS_Z85_LEN + 1) ||
        zmq_setsockopt(sock, ZMQ_CURVE_SECRETKEY, secret.z85, KEYS_Z85_LEN + 1))
        return ph_fail(msg, PH_EINVAL, "cannot set CURVE keys: %s", zmq_strerror(zmq_errno()));
    return PH_OK;
}

void *keys_monitor(void *ctx, void *sock)
{
    char ep[64];
    snprintf(ep, sizeof ep, "inproc://keys.monitor.%p", sock);
    if (zmq_socket_monitor(sock, ep,
                           ZMQ_EVENT_HANDSHAKE_FAILED_AUTH | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL))
        return NULL;
    void *mon = zmq_socket(ctx, ZMQ_PAIR);
    if (mon && zmq_connect(mon, ep) != 0) {
        zmq_close(mon);
        return NULL;
    }
    return mon;
}

const char *keys_refusal(void *monitor, bool curve)
{
    bool refused = false;
    zmq_msg_t m;
    zmq_msg_init(&m);
    while (monitor && zmq_msg_recv(&m, monitor, ZMQ_DONTWAIT) >= 0) {
        refused |= zmq_msg_size(&m) == 6; /* the event frame; only failures are watched */
        while (zmq_msg_more(&m) && zmq_msg_recv(&m, monitor, 0) >= 0) {
        }
    }
    zmq_msg_close(&m);
    if (!refused)
        return NULL;
    return curve ? "refused this client's CURVE key (or the server key is wrong)"
                 : "failed the handshake: a daemon with CURVE on needs --server-key and --key "
                   "(or it is not physarumd)";
}
