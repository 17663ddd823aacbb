/* phc_test.c - the client library: safe LCM decoding of every type (round trips, every
 * truncation, lying counts and lengths, the daemon's invariants), key files as untrusted
 * input, strict replies, terminal escaping. Under LeakSanitizer a refused message that
 * leaked would fail it too. */
#include "lcm_samples.h"
#include "phc.h"
#include "tcase.h"

#include <ctype.h>
#include <fcntl.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

static void put32(uint8_t *p, int32_t v)
{
    uint32_t u = (uint32_t)v;
    p[0] = (uint8_t)(u >> 24), p[1] = (uint8_t)(u >> 16), p[2] = (uint8_t)(u >> 8),
    p[3] = (uint8_t)u;
}

static int32_t get32(const uint8_t *p)
{
    return (int32_t)((uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]);
}

static ph_err decode(phc_type t, const uint8_t *buf, size_t len)
{
    phc_msg m;
    ph_err e = phc_lcm_decode(t, buf, len, &m, NULL);
    if (!e)
        phc_lcm_release(t, &m);
    return e;
}

static void test_every_type_round_trips(void)
{
    for (int t = 0; t < PHC_NTYPES; t++) {
        int len;
        uint8_t *buf = sample_encode(t, &len), again[4096];
        phc_msg m;
        ph_msg msg = {""};
        CHECKF(len > 8 && phc_lcm_check(t, buf, (size_t)len, &msg) == PH_OK, "%s: %s",
               phc_lcm_type_name(t), msg.text);
        CHECKF(phc_lcm_decode(t, buf, (size_t)len, &m, &msg) == PH_OK, "%s: %s",
               phc_lcm_type_name(t), msg.text);
        /* The walk and lcm-gen's decoder agree byte for byte: decoded and encoded again,
         * the sample is what it was. */
        CHECKF(sample_reencode(t, &m, again, sizeof again) == len &&
                   !memcmp(buf, again, (size_t)len),
               "%s", phc_lcm_type_name(t));
        phc_lcm_release(t, &m);
        free(buf);
    }
}

static void test_every_truncation_and_extension_is_refused(void)
{
    for (int t = 0; t < PHC_NTYPES; t++) {
        int len;
        uint8_t *buf = sample_encode(t, &len);
        for (int n = 0; n < len; n++)
            CHECKF(decode(t, buf, (size_t)n) == PH_EFORMAT, "%s cut to %d bytes",
                   phc_lcm_type_name(t), n);
        buf[len] = 0;
        CHECKF(decode(t, buf, (size_t)len + 1) == PH_EFORMAT, "%s + 1 byte", phc_lcm_type_name(t));
        free(buf);
    }
}

static void test_lying_counts_and_lengths_are_refused(void)
{
    const int32_t lies[] = {INT32_MAX, INT32_MIN, -1, 0x10000000};
    for (int t = 0; t < PHC_NTYPES; t++) {
        int len;
        uint8_t *buf = sample_encode(t, &len);
        sample_count c[8];
        int n = sample_counts(t, c);
        for (int k = 0; k < n; k++) {
            /* Not a lie if the sample does not hold the honest value there. */
            CHECKF(get32(buf + c[k].offset) == c[k].value, "%s: offset %d holds %d",
                   phc_lcm_type_name(t), c[k].offset, get32(buf + c[k].offset));
            for (size_t l = 0; l < sizeof lies / sizeof lies[0]; l++) {
                put32(buf + c[k].offset, lies[l]);
                CHECKF(decode(t, buf, (size_t)len) != PH_OK, "%s: %d at %d", phc_lcm_type_name(t),
                       lies[l], c[k].offset);
            }
            put32(buf + c[k].offset, c[k].value + 1);
            CHECKF(decode(t, buf, (size_t)len) != PH_OK, "%s: one more at %d", phc_lcm_type_name(t),
                   c[k].offset);
            put32(buf + c[k].offset, c[k].value);
        }
        CHECK(decode(t, buf, (size_t)len) == PH_OK);
        free(buf);
    }
}

/* The datagram: a 168-byte BLOBS with one blob that claims 2^31-1 of them. */
static void test_the_168_byte_blobs_is_refused(void)
{
    physarum_blob_t b = sample_blob(1);
    b.nabsorbed = 0;
    physarum_blobs_t bs = {1, 2, 150, 0, 1, &b};
    uint8_t buf[256];
    int len = physarum_blobs_t_encode(buf, 0, sizeof buf, &bs);
    CHECK(len == 168 && decode(PHC_BLOBS, buf, 168) == PH_OK);
    put32(buf + 32, INT32_MAX);
    ph_msg msg;
    CHECK(phc_lcm_check(PHC_BLOBS, buf, 168, &msg) == PH_EFORMAT);
    CHECKF(strstr(msg.text, "nblobs") || strstr(msg.text, "blobs"), "%s", msg.text);
}

static void test_wrong_fingerprint_and_oversize(void)
{
    int len;
    uint8_t *buf = sample_encode(PHC_BLOBS, &len);
    CHECK(decode(PHC_STATUS, buf, (size_t)len) == PH_EFORMAT); /* another type's bytes */
    buf[3] ^= 1;
    CHECK(decode(PHC_BLOBS, buf, (size_t)len) == PH_EFORMAT);
    CHECK(phc_lcm_check(PHC_BLOBS, buf, PHC_LCM_MAX_BYTES + 1, NULL) == PH_ELIMIT);
    CHECK(phc_lcm_check(PHC_NTYPES, buf, (size_t)len, NULL) == PH_EINVAL);
    free(buf);
}

static void test_strings_end_in_their_only_nul(void)
{
    physarum_status_t s = {3, 423, 1, 1, "running", 400, 2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                           "P_", "tcp://127.0.0.1:7700", "none", 10, 10, -1, 0, "", ""};
    uint8_t buf[512];
    int len = physarum_status_t_encode(buf, 0, sizeof buf, &s);
    CHECK(decode(PHC_STATUS, buf, (size_t)len) == PH_OK);
    buf[44 + 7] = 'x'; /* the NUL of "running" (length at 40, bytes from 44) */
    CHECK(decode(PHC_STATUS, buf, (size_t)len) == PH_EFORMAT);
    buf[44 + 7] = 0, buf[44 + 2] = 0; /* an inner NUL: not something LCM can encode */
    CHECK(decode(PHC_STATUS, buf, (size_t)len) == PH_EFORMAT);
}

/* blobs_verdict encodes bs and decodes it, invariants and all. */
static ph_err blobs_verdict(physarum_blobs_t *bs)
{
    int cap = physarum_blobs_t_encoded_size(bs);
    uint8_t *buf = malloc((size_t)cap);
    int len = buf ? physarum_blobs_t_encode(buf, 0, cap, bs) : -1;
    ph_err e = len > 0 ? decode(PHC_BLOBS, buf, (size_t)len) : PH_ENOMEM;
    free(buf);
    return e;
}

static void test_daemon_invariants_are_kept(void)
{
    physarum_blob_t b[2] = {sample_blob(1), sample_blob(2)};
    physarum_blobs_t bs = {1, 2, 400, 100, 2, b};
    CHECK(blobs_verdict(&bs) == PH_OK);
    bs.particles = 401; /* the counts do not add up */
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    bs.particles = 400, b[1].cx = NAN;
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    b[1].cx = 1e300;
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    b[1] = sample_blob(2), b[1].area = -5;
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    b[1] = sample_blob(2), b[1].id = -3;
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    int32_t nine[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9}; /* the daemon lists 8 at most */
    b[1] = sample_blob(2), b[1].nabsorbed = 9, b[1].absorbed = nine;
    CHECK(blobs_verdict(&bs) == PH_EFORMAT);
    bs.blobs[1].nabsorbed = 8;
    CHECK(blobs_verdict(&bs) == PH_OK);
    physarum_blob_t many[PHC_MAX_BLOBS + 1]; /* the daemon lists 256 at most */
    for (int i = 0; i <= PHC_MAX_BLOBS; i++)
        many[i] = sample_blob(i + 1);
    physarum_blobs_t lots = {1, 2, 0, 0, PHC_MAX_BLOBS, many};
    for (int i = 0; i < PHC_MAX_BLOBS; i++)
        lots.particles += many[i].count;
    CHECK(blobs_verdict(&lots) == PH_OK);
    lots.nblobs++, lots.particles += many[PHC_MAX_BLOBS].count;
    CHECK(blobs_verdict(&lots) == PH_EFORMAT);
    uint8_t px[6] = {0}, buf[256];
    physarum_flux_frame_t f = {2, 422, 0, 0, 0, 6, 4, 2, 3, 2, 40.0, 1, 6, px};
    int len = physarum_flux_frame_t_encode(buf, 0, sizeof buf, &f);
    CHECK(decode(PHC_FLUX_FRAME, buf, (size_t)len) == PH_OK);
    f.width = 1000; /* readers would index 2000 pixels of 6 */
    len = physarum_flux_frame_t_encode(buf, 0, sizeof buf, &f);
    CHECK(decode(PHC_FLUX_FRAME, buf, (size_t)len) == PH_EFORMAT);
    f.width = 3, f.downsample = 0;
    len = physarum_flux_frame_t_encode(buf, 0, sizeof buf, &f);
    CHECK(decode(PHC_FLUX_FRAME, buf, (size_t)len) == PH_EFORMAT);
    /* the crop: on a lattice, and its pixels downsampled (physarum-web asks for walls of
     * it); (x0, y0, crop w, crop h, verdict) */
    static const struct {
        int32_t x0, y0, w, h;
        ph_err want;
    } crops[] = {{10, 20, 6, 4, PH_OK},         {0, 0, 5, 3, PH_OK}, /* 3 x 2, rounded up */
                 {-1, 0, 6, 4, PH_EFORMAT},     {0, 0, 7, 4, PH_EFORMAT},
                 {4093, 0, 6, 4, PH_EFORMAT},   {0, 0, 0, 4, PH_EFORMAT},
                 {0, INT32_MAX, 6, 4, PH_EFORMAT}};
    f.downsample = 2;
    for (size_t i = 0; i < sizeof crops / sizeof *crops; i++) {
        f.crop_x0 = crops[i].x0, f.crop_y0 = crops[i].y0;
        f.crop_width = crops[i].w, f.crop_height = crops[i].h;
        len = physarum_flux_frame_t_encode(buf, 0, sizeof buf, &f);
        CHECKF(decode(PHC_FLUX_FRAME, buf, (size_t)len) == crops[i].want, "crop %zu", i);
    }
}

/* ---- keys ---------------------------------------------------------------------------- */

static const char *write_file(const char *name, const char *text, mode_t mode)
{
    static char path[256];
    snprintf(path, sizeof path, "/tmp/phc_test.%d.%s", (int)getpid(), name);
    unlink(path);
    int fd = open(path, O_WRONLY | O_CREAT | O_EXCL, mode);
    if (fd >= 0) {
        CHECK(write(fd, text, strlen(text)) == (ssize_t)strlen(text));
        close(fd);
        chmod(path, mode);
    }
    return path;
}

static void test_key_files_are_untrusted_input(void)
{
    char pub[41], sec[41], text[200];
    CHECK(zmq_curve_keypair(pub, sec) == 0);
    phc_key k;
    ph_msg msg;
    snprintf(text, sizeof text, "%s\n%s\n", PHC_SECRET_MARK, sec);
    const char *p = write_file("a.key", text, 0600);
    CHECK(phc_key_read(p, true, &k, &msg) == PH_OK && !strcmp(k.z85, sec));
    chmod(p, 0644); /* anyone may read it: refused, saying which file and why */
    CHECK(phc_key_read(p, true, &k, &msg) == PH_EDENIED);
    CHECKF(strstr(msg.text, p) && strstr(msg.text, "mode 0644") && strstr(msg.text, "chmod 600"),
           "%s", msg.text);
    CHECK(phc_key_read(p, false, &k, &msg) == PH_OK); /* a public key may be public */
    unlink(p);
    p = write_file("two.key", "# x\n\nnot a key\n", 0600);
    CHECK(phc_key_read(p, true, &k, &msg) == PH_EFORMAT && strstr(msg.text, "line 3"));
    unlink(p);
    CHECK(phc_key_read("/dev/zero", false, &k, &msg) == PH_EIO); /* no hang */
    CHECK(phc_key_read("/tmp", false, &k, &msg) == PH_EIO);
    char fifo[256];
    snprintf(fifo, sizeof fifo, "/tmp/phc_test.%d.fifo", (int)getpid());
    unlink(fifo);
    CHECK(mkfifo(fifo, 0600) == 0);
    CHECK(phc_key_read(fifo, true, &k, &msg) == PH_EIO); /* no writer: no hang either */
    unlink(fifo);
    char big[8192];
    memset(big, '#', sizeof big - 1), big[sizeof big - 1] = 0;
    p = write_file("big.key", big, 0600);
    CHECK(phc_key_read(p, true, &k, &msg) == PH_ELIMIT);
    unlink(p);
    CHECK(phc_key_parse(pub, &k) && !phc_key_parse("short", &k));
    /* a NUL after the key: the rest went unseen (the daemon and Python refuse such files) */
    p = write_file("nul.key", "", 0600);
    FILE *f = fopen(p, "wb");
    snprintf(text, sizeof text, "%s\n", sec);
    CHECK(f && fwrite(text, 1, strlen(text) + 1, f) == strlen(text) + 1 && fputs("junk\n", f) >= 0);
    if (f)
        fclose(f);
    CHECK(phc_key_read(p, true, &k, &msg) == PH_EFORMAT);
    CHECKF(strstr(msg.text, "NUL byte (at byte 41)"), "%s", msg.text);
    unlink(p);
}

static void test_a_public_key_is_not_a_secret(void)
{
    char pub[41], sec[41], other_pub[41], other_sec[41], text[200], key_path[256];
    CHECK(zmq_curve_keypair(pub, sec) == 0 && zmq_curve_keypair(other_pub, other_sec) == 0);
    phc_key k;
    ph_msg msg;
    /* keygen's NAME.pub (mode 0644) as --key: named for what it is, not for its mode. */
    snprintf(text, sizeof text, "%s\n%s\n", PHC_PUBLIC_MARK, pub);
    const char *p = write_file("b.pub", text, 0644);
    CHECK(phc_key_read(p, true, &k, &msg) == PH_EINVAL);
    CHECKF(strstr(msg.text, "holds a public key"), "%s", msg.text);
    CHECK(phc_key_arg(p, &k, &msg) == PH_OK && !strcmp(k.z85, pub));
    /* The bare public key saved as b.key beside b.pub; then another pair's secret. */
    snprintf(text, sizeof text, "%s\n", pub);
    snprintf(key_path, sizeof key_path, "%s", write_file("b.key", text, 0600));
    CHECK(phc_key_read(key_path, true, &k, &msg) == PH_EINVAL);
    CHECKF(strstr(msg.text, "holds a public key (the one in"), "%s", msg.text);
    snprintf(text, sizeof text, "%s\n", other_sec);
    write_file("b.key", text, 0600);
    CHECK(phc_key_read(key_path, true, &k, &msg) == PH_EINVAL);
    CHECKF(strstr(msg.text, "is not the secret key of"), "%s", msg.text);
    snprintf(text, sizeof text, "%s\n", sec); /* its own pair: fine */
    write_file("b.key", text, 0600);
    CHECK(phc_key_read(key_path, true, &k, &msg) == PH_OK && !strcmp(k.z85, sec));
    unlink(key_path);
    unlink(p);
}

/* ---- replies and text ---------------------------------------------------------------- */

static void test_replies_are_one_map(void)
{
    const char ok[] = "\x82\xa2ok\xc3\xa4step\x05", junk[] = "\x82\xa2ok\xc3\xa4step\x05\x00",
               arr[] = "\x91\x01", trunc[] = "\x82\xa2ok\xc3";
    ph_msg msg;
    phc_reply *r = phc_reply_parse(ok, sizeof ok - 1, &msg);
    double step;
    CHECK(r && phc_reply_ok(r, &msg) && phc_num(phc_reply_map(r), "step", &step) && step == 5);
    phc_reply_free(r);
    CHECK(!phc_reply_parse(junk, sizeof junk - 1, &msg));
    CHECK(!phc_reply_parse(arr, sizeof arr - 1, &msg));
    CHECK(!phc_reply_parse(trunc, sizeof trunc - 1, &msg));
    phc_reply_free(NULL);
}

/* A hostile daemon's reply of nils: msgpack-c holds 24 bytes for each (64 MiB of them
 * held 1.7 GB), so one with more elements than the daemon's densest is refused; the
 * daemon's densest, list's polygons ([x, y] in 19 bytes), and a frame, are not. */
static void test_replies_hold_a_few_times_their_bytes(void)
{
    size_t n = (size_t)16 << 20, len = 0;
    uint8_t *b = malloc(n + 64);
    ph_msg msg;
    CHECK(b != NULL);
    if (!b)
        return;
    memcpy(b, "\x82\xa2ok\xc3\xa1x\xdd", 8), len = 8;
    put32(b + len, (int32_t)n), len += 4;
    memset(b + len, 0xc0, n), len += n;
    CHECK(!phc_reply_parse(b, len, &msg));
    CHECK(strstr(msg.text, "more elements") != NULL);
    /* 2^16 vertices of float64 [x, y]: 19 bytes each */
    size_t v = 1 << 16;
    memcpy(b, "\x82\xa2ok\xc3\xa6points\xdd", 13), len = 13;
    put32(b + len, (int32_t)v), len += 4;
    for (size_t i = 0; i < v; i++) {
        b[len++] = 0x92;
        for (int k = 0; k < 2; k++) {
            b[len] = 0xcb, memset(b + len + 1, 0x40, 8), len += 9;
        }
    }
    phc_reply *r = phc_reply_parse(b, len, &msg);
    CHECK(r != NULL);
    phc_reply_free(r);
    /* a 16 MiB frame */
    memcpy(b, "\x82\xa2ok\xc3\xa4" "data\xc6", 11), len = 11;
    put32(b + len, (int32_t)n), len += 4;
    memset(b + len, 7, n), len += n;
    CHECK((r = phc_reply_parse(b, len, &msg)) != NULL);
    phc_reply_free(r);
    free(b);
}

static void test_escape_keeps_terminal_sequences_out(void)
{
    char out[64];
    CHECK(!strcmp(phc_escape("running", out, sizeof out), "running"));
    CHECK(!strcmp(phc_escape("\x1b]0;x\x07\\", out, sizeof out), "\\x1b]0;x\\x07\\\\"));
    CHECK(!strcmp(phc_escape("\x9b\x7f", out, sizeof out), "\\x9b\\x7f"));
    CHECK(!strcmp(phc_escape("\x1b\x1b", out, 6), "\\x1b")); /* never half an escape */
}

/* JSON output (ctl discover, replies): C0, C1 in both encodings and bytes that are not
 * UTF-8 come out as \u escapes; valid UTF-8 is kept. */
static void test_json_strings_keep_terminal_sequences_out(void)
{
    static const struct {
        const char *in, *out;
    } cases[] = {{"\x1b]0;x", "\"\\u001b]0;x\""},
                 {"a\xc2\x9b" "31m", "\"a\\u009b31m\""},
                 {"a\x9b" "31m", "\"a\\u009b31m\""},
                 {"\xc2\x9d\xff\xc3", "\"\\u009d\\u00ff\\u00c3\""},
                 {"caf\xc3\xa9 \"q\" \\", "\"caf\xc3\xa9 \\\"q\\\" \\\\\""},
                 {"\xe6\x97\xa5\x7f", "\"\xe6\x97\xa5\\u007f\""}};
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        char buf[128] = "";
        FILE *f = fmemopen(buf, sizeof buf - 1, "w");
        phc_print_json_str(f, cases[i].in);
        fclose(f);
        CHECKF(!strcmp(buf, cases[i].out), "case %zu: %s, expected %s", i, buf, cases[i].out);
    }
}

static void test_closest_suggests_what_was_meant(void)
{
    static const char *const names[] = {"SA", "RA", "SO", "pID", "pCD", "oscillatory", "status"};
    size_t n = sizeof names / sizeof names[0];
    CHECK(!strcmp(phc_closest("pid", names, n), "pID"));  /* case only */
    CHECK(!strcmp(phc_closest("PID", names, n), "pID"));
    CHECK(!strcmp(phc_closest("stauts", names, n), "status")); /* two edits */
    CHECK(!strcmp(phc_closest("oscilatory", names, n), "oscillatory"));
    CHECK(!phc_closest("explode", names, n));
    CHECK(!phc_closest("xyzzy", names, n));
    CHECK(!phc_closest("", names, 0));
}

/* Default names: PROGRAM-HOST-PID, with nothing in them the daemon would rewrite. */
static void test_default_name(void)
{
    char a[128], b[8];
    phc_default_name("steer", a, sizeof a);
    CHECK(!strncmp(a, "steer-", 6));
    char want[32];
    snprintf(want, sizeof want, "-%ld", (long)getpid());
    CHECK(strlen(a) > strlen(want) && !strcmp(a + strlen(a) - strlen(want), want));
    for (const char *p = a; *p; p++)
        CHECK(isalnum((unsigned char)*p) || *p == '.' || *p == '-' || *p == '_');
    phc_default_name("steer", b, sizeof b); /* truncated, still terminated */
    CHECK(strlen(b) == sizeof b - 1);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"every_type_round_trips", test_every_type_round_trips},
        {"every_truncation_and_extension_is_refused",
         test_every_truncation_and_extension_is_refused},
        {"lying_counts_and_lengths_are_refused", test_lying_counts_and_lengths_are_refused},
        {"the_168_byte_blobs_is_refused", test_the_168_byte_blobs_is_refused},
        {"wrong_fingerprint_and_oversize", test_wrong_fingerprint_and_oversize},
        {"default_name", test_default_name},
        {"strings_end_in_their_only_nul", test_strings_end_in_their_only_nul},
        {"daemon_invariants_are_kept", test_daemon_invariants_are_kept},
        {"key_files_are_untrusted_input", test_key_files_are_untrusted_input},
        {"a_public_key_is_not_a_secret", test_a_public_key_is_not_a_secret},
        {"replies_are_one_map", test_replies_are_one_map},
        {"replies_hold_a_few_times_their_bytes", test_replies_hold_a_few_times_their_bytes},
        {"escape_keeps_terminal_sequences_out", test_escape_keeps_terminal_sequences_out},
        {"json_strings_keep_terminal_sequences_out", test_json_strings_keep_terminal_sequences_out},
        {"closest_suggests_what_was_meant", test_closest_suggests_what_was_meant},
        {NULL, NULL}};
    return tcase_main(cases, argc, argv);
}
