/* keys.h - CURVE key files, shared by the daemon and its clients.
 *
 * A key file holds one Z85-encoded 32-byte key (40 characters) on a line of its own;
 * lines starting with '#' are comments. physarum-keygen writes NAME.key (the secret,
 * mode 0600) and NAME.pub (the public key). A list of allowed keys is the same format
 * with one key per line. A key file is read as file.h says: a regular file of at most
 * KEYS_MAX_FILE bytes.
 */
#ifndef KEYS_H
#define KEYS_H

#include "ph_err.h"

#include <stdbool.h>
#include <stdint.h>

#define KEYS_Z85_LEN 40
#define KEYS_MAX_FILE (1u << 20) /* the largest key file, bytes (4,096 keys need 168 KB) */

typedef struct {
    char z85[KEYS_Z85_LEN + 1];
} keys_key;

/* keys_parse accepts exactly one Z85 key (surrounding space allowed). */
bool keys_parse(const char *text, keys_key *out);

/* keys_read_list reads every key of a file into *out (malloc'd, caller frees); at most
 * max keys. Returns the count, or -1 with msg naming the file and line. */
int keys_read_list(const char *path, keys_key **out, int max, ph_msg *msg);

/* keys_read_one reads a file holding exactly one key. */
ph_err keys_read_one(const char *path, keys_key *out, ph_msg *msg);

/* keys_read_secret reads a file holding exactly one secret key, and refuses (naming the
 * file and why) one that group or others may access ("chmod 600"), and a public key
 * given as the secret: a .pub file, a file whose comments call it public (as
 * physarum-keygen writes them), or one holding the key of its NAME.pub sibling or not
 * matching it (checked with the public key derived from the secret). */
ph_err keys_read_secret(const char *path, keys_key *out, ph_msg *msg);

/* keys_public derives the public key of a secret key. */
ph_err keys_public(const keys_key *secret, keys_key *pub, ph_msg *msg);

/* keys_arg takes a key given on a command line: the key itself, or a file holding it. */
ph_err keys_arg(const char *arg, keys_key *out, ph_msg *msg);

/* keys_client sets up a ZeroMQ socket as a CURVE client of the server whose public key
 * is server_key, with the secret key in secret_file. */
ph_err keys_client(void *sock, const char *server_key, const char *secret_file, ph_msg *msg);

/* keys_monitor watches a client socket's handshakes, so that a client refused by the
 * daemon can say so instead of timing out silently; NULL if monitoring fails. */
void *keys_monitor(void *ctx, void *sock);

/* keys_refusal says why the monitored socket's handshake failed, for a client that got
 * no reply: its CURVE key refused when it has one (curve), else the daemon wanting CURVE.
 * NULL when no handshake failed; it does not wait. */
const char *keys_refusal(void *monitor, bool curve);

#endif
