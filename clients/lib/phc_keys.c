/* phc_keys.c - CURVE key files on the client side. A key file is one Z85 key (40
 * characters) on a line of its own, '#' lines being comments (physarum-keygen's format,
 * which the daemon's keys.c reads too). A path given on a command line may name anything:
 * a FIFO, /dev/zero, another user's file; so it is opened without blocking, must be a
 * regular file of a few bytes, and a secret key nobody else may read.
 */
#include "phc.h"

#include <errno.h>
#include <fcntl.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#define PHC_KEY_FILE_MAX 4096

bool phc_key_parse(const char *text, phc_key *out)
{
    text += strspn(text, " \t");
    size_t n = strcspn(text, " \t\r\n");
    uint8_t raw[32];
    char z[PHC_Z85_LEN + 1];
    if (n != PHC_Z85_LEN || text[n + strspn(text + n, " \t\r\n")])
        return false;
    memcpy(z, text, n);
    z[n] = 0;
    /* zmq_z85_decode checks the alphabet: a typo is caught here, not at the handshake. */
    if (!zmq_z85_decode(raw, z))
        return false;
    memcpy(out->z85, z, sizeof z);
    return true;
}

/* slurp reads all of a small regular file into buf (NUL-terminated), and its mode. */
static ph_err slurp(const char *path, char *buf, size_t cap, mode_t *mode, ph_msg *msg)
{
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0)
        return ph_fail(msg, PH_EIO, "cannot open key file \"%s\": %s", path, strerror(errno));
    struct stat st;
    ph_err e = PH_OK;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode))
        e = ph_fail(msg, PH_EIO, "key file \"%s\" is not a regular file", path);
    else if (st.st_size >= (off_t)cap)
        e = ph_fail(msg, PH_ELIMIT, "key file \"%s\" is %lld bytes, more than a key file holds",
                    path, (long long)st.st_size);
    *mode = st.st_mode;
    ssize_t n = e ? 0 : read(fd, buf, cap - 1);
    if (!e && n < 0)
        e = ph_fail(msg, PH_EIO, "cannot read key file \"%s\": %s", path, strerror(errno));
    /* The text is read as a C string: what follows a NUL would go unseen (the daemon's
     * key files and the Python package refuse it too). */
    const char *nul = !e && n > 0 ? memchr(buf, 0, (size_t)n) : NULL;
    if (nul)
        e = ph_fail(msg, PH_EFORMAT, "key file \"%s\" holds a NUL byte (at byte %zu): not a key file",
                    path, (size_t)(nul - buf));
    close(fd);
    buf[n > 0 ? n : 0] = 0;
    return e;
}

/* only_key finds the one key of a file's text; *marked_public when keygen's comment for
 * a public key precedes it. */
static ph_err only_key(const char *path, char *text, phc_key *out, bool *marked_public, ph_msg *msg)
{
    int keys = 0, lineno = 0;
    *marked_public = false;
    for (char *line = text, *next; line; line = next) {
        if ((next = strchr(line, '\n')))
            *next++ = 0;
        lineno++;
        const char *p = line + strspn(line, " \t\r");
        if (!strncmp(p, PHC_PUBLIC_MARK, strlen(PHC_PUBLIC_MARK)))
            *marked_public = true;
        if (*p == '#' || !*p)
            continue;
        if (!phc_key_parse(p, out))
            return ph_fail(msg, PH_EFORMAT, "%s: line %d: not a Z85 CURVE key (40 characters)",
                           path, lineno);
        keys++;
    }
    if (keys != 1)
        return ph_fail(msg, PH_EFORMAT, "%s: must hold exactly one key, holds %d", path, keys);
    return PH_OK;
}

/* not_its_pair refuses a secret key file beside which keygen's NAME.pub holds another
 * pair's key, or this very key: a public key saved as NAME.key. */
static ph_err not_its_pair(const char *path, const phc_key *secret, ph_msg *msg)
{
    char pub_path[4096];
    size_t n = strlen(path);
    phc_key pub, derived;
    ph_msg ignored;
    if (n < 4 || strcmp(path + n - 4, ".key") || n >= sizeof pub_path)
        return PH_OK;
    snprintf(pub_path, sizeof pub_path, "%.*s.pub", (int)(n - 4), path);
    if (phc_key_read(pub_path, false, &pub, &ignored) != PH_OK)
        return PH_OK; /* no pair beside it to judge by */
    if (!strcmp(pub.z85, secret->z85))
        return ph_fail(msg, PH_EINVAL, "\"%s\" holds a public key (the one in %s)", path, pub_path);
    if (zmq_curve_public(derived.z85, secret->z85) == 0 && strcmp(derived.z85, pub.z85))
        return ph_fail(msg, PH_EINVAL, "\"%s\" is not the secret key of %s beside it", path,
                       pub_path);
    return PH_OK;
}

ph_err phc_key_read(const char *path, bool secret, phc_key *out, ph_msg *msg)
{
    char text[PHC_KEY_FILE_MAX];
    bool marked_public;
    mode_t mode = 0;
    ph_err e = slurp(path, text, sizeof text, &mode, msg);
    if (!e)
        e = only_key(path, text, out, &marked_public, msg);
    if (e || !secret)
        return e;
    /* A public key first: its file is rightly readable by all, and that is not the news. */
    if (marked_public)
        return ph_fail(msg, PH_EINVAL,
                       "\"%s\" holds a public key (its comment says so); --key takes the "
                       "secret .key file of physarum-keygen",
                       path);
    if (mode & (S_IRWXG | S_IRWXO))
        return ph_fail(msg, PH_EDENIED,
                       "\"%s\" has mode %04o: the secret key is readable or writable by "
                       "group/others, so anyone who reads it can act as this client; chmod 600 it",
                       path, (unsigned)(mode & 07777));
    return not_its_pair(path, out, msg);
}

ph_err phc_key_arg(const char *arg, phc_key *out, ph_msg *msg)
{
    return phc_key_parse(arg, out) ? PH_OK : phc_key_read(arg, false, out, msg);
}

ph_err phc_key_write(const char *path, bool secret, const char *z85, ph_msg *msg)
{
    int fd = open(path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, secret ? 0600 : 0644);
    if (fd < 0)
        return ph_fail(msg, PH_EIO, "cannot create %s: %s", path, strerror(errno));
    char text[256];
    int n =
        snprintf(text, sizeof text, "%s\n%s\n", secret ? PHC_SECRET_MARK : PHC_PUBLIC_MARK, z85);
    bool ok = write(fd, text, (size_t)n) == n;
    ok = close(fd) == 0 && ok;
    return ok ? PH_OK : ph_fail(msg, PH_EIO, "cannot write %s: %s", path, strerror(errno));
}
