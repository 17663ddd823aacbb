/* keys.c - reading and checking CURVE key files. */
#include "keys.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

#define KEYS_MAX_LINES 100000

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

int keys_read_list(const char *path, keys_key **out, int max, ph_msg *msg)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        ph_fail(msg, PH_EIO, "cannot open key file \"%s\": %s", path, strerror(errno));
        return -1;
    }
    keys_key *keys = calloc((size_t)max, sizeof *keys);
    char line[256];
    int n = 0, lineno = 0;
    bool ok = keys != NULL;
    if (!ok)
        ph_fail(msg, PH_ENOMEM, "no memory for the keys of \"%s\"", path);
    while (ok && fgets(line, sizeof line, f)) {
        /* A bound on lines, not only on keys: a path like /dev/zero must not hang. */
        if (++lineno > KEYS_MAX_LINES) {
            ok = false;
            ph_fail(msg, PH_ELIMIT, "%s: more than %d lines", path, KEYS_MAX_LINES);
            break;
        }
        const char *p = line + strspn(line, " \t");
        if (*p == '#' || *p == '\n' || *p == '\r' || !*p)
            continue;
        if (n == max) {
            ok = false;
            ph_fail(msg, PH_ELIMIT, "%s: more than %d keys", path, max);
        } else if (!keys_parse(p, &keys[n])) {
            ok = false;
            ph_fail(msg, PH_EFORMAT, "%s: line %d: not a Z85 CURVE key (40 characters)", path,
                    lineno);
        } else {
            n++;
        }
    }
    fclose(f);
    if (!ok) {
        free(keys);
        return -1;
    }
    *out = keys;
    return n;
}

ph_err keys_read_one(const char *path, keys_key *out, ph_msg *msg)
{
    keys_key *keys = NULL;
    int n = keys_read_list(path, &keys, 2, msg);
    if (n < 0)
        return PH_EFORMAT;
    if (n == 1)
        *out = keys[0];
    free(keys);
    if (n != 1)
        return ph_fail(msg, PH_EFORMAT, "%s: must hold exactly one key, holds %d", path, n);
    return PH_OK;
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
        (e = keys_read_one(secret_file, &secret, msg)) || (e = keys_public(&secret, &pub, msg)))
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
