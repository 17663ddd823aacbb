/* keygen.c - physarum-keygen: makes a CURVE key pair for physarumd or its clients.
 *
 *   physarum-keygen NAME      writes NAME.key (secret, mode 0600) and NAME.pub
 *
 * The daemon names its secret key in the config's "curve.secret_key_file" and lists
 * the clients' public keys in "curve.allowed_keys" or "curve.allowed_keys_file"; a
 * client passes --server-key SERVER.pub --key NAME.key. Existing files are never
 * overwritten: a lost secret key is a lost identity.
 */
#include "phc.h"

#include <stdio.h>
#include <string.h>
#include <unistd.h>
#include <zmq.h>

static int usage(FILE *f, int rc)
{
    fprintf(f, "usage: physarum-keygen NAME\n"
               "writes NAME.key (the secret key, mode 0600) and NAME.pub (the public key)\n");
    return rc;
}

int main(int argc, char **argv)
{
    if (argc == 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")))
        return usage(stdout, 0);
    if (argc != 2 || !argv[1][0] || argv[1][0] == '-')
        return usage(stderr, 2);
    char pub[PHC_Z85_LEN + 1], sec[PHC_Z85_LEN + 1];
    if (zmq_curve_keypair(pub, sec) != 0) {
        fprintf(stderr, "physarum-keygen: %s\n", zmq_strerror(zmq_errno()));
        return 1;
    }
    char kpath[4096], ppath[4096];
    if (snprintf(kpath, sizeof kpath, "%s.key", argv[1]) >= (int)sizeof kpath ||
        snprintf(ppath, sizeof ppath, "%s.pub", argv[1]) >= (int)sizeof ppath) {
        fprintf(stderr, "physarum-keygen: NAME too long\n");
        return 2;
    }
    if (access(kpath, F_OK) == 0 || access(ppath, F_OK) == 0) {
        fprintf(stderr, "physarum-keygen: %s or %s exists; not overwriting\n", kpath, ppath);
        return 1;
    }
    ph_msg m;
    if (phc_key_write(kpath, true, sec, &m) || phc_key_write(ppath, false, pub, &m)) {
        fprintf(stderr, "physarum-keygen: %s\n", m.text);
        unlink(kpath);
        return 1;
    }
    printf("%s\n", pub);
    return 0;
}
