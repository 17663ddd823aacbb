/* phc_udpm.c - LCM with a guard on its receive socket (phc_lcm_open).
 *
 * liblcm 1.3.1 (Debian 12's, and upstream's to this day) reads every datagram on the
 * group before any code of ours sees it, and trusts three things in its headers:
 * - a fragment's offset: it checks `offset + size > message size` in 32 bits, so an
 *   offset near 2^32 wraps and the fragment is copied far outside the message's buffer
 *   (two 50-byte datagrams killed every receiver of the project with SIGSEGV);
 * - that a datagram holds a whole fragment header (20 bytes): a shorter one makes the
 *   fragment's size wrap;
 * - that the channel name ends within the datagram: it runs strlen over the ring buffer
 *   the datagram was read into, and what lies past the datagram is an earlier one's.
 * The fix cannot go into liblcm, so a classic BPF filter on its receive socket drops such
 * datagrams in the kernel: what remains is what liblcm's own checks handle. It also drops
 * fragmented messages claiming more than PHC_LCM_MAX_BYTES, which liblcm would otherwise
 * hold (up to 256 MB each) until the message completes or is evicted.
 *
 * The filter goes on before the first subscription. liblcm's receive thread starts when
 * its socket joins the group, a little before the filter is on; what arrived meanwhile
 * is still queued unfiltered, and would reach liblcm after the first subscription, so it
 * is read off and discarded (nobody had subscribed: liblcm would have dropped it too),
 * and the guard waits a little for a datagram already in liblcm's hands. */
#include "phc_int.h"

#include <dirent.h>
#include <errno.h>
#include <time.h>
#include <linux/filter.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

/* A UDP socket's filter sees the datagram from its UDP header on. */
#define UDP_HDR 8
#define MAGIC_SHORT 0x4c433032u /* "LC02": a whole message */
#define MAGIC_LONG 0x4c433033u  /* "LC03": a fragment */
#define SHORT_HDR 8             /* magic, sequence number; then the channel */
#define LONG_HDR 20             /* magic, seqno, size, offset, fragment_no, count */
#define CHANNEL_MAX 64          /* LCM's 63 characters and the NUL */
#define FILTER_MAX 300

typedef struct {
    struct sock_filter ins[FILTER_MAX];
    unsigned n;
} program;

static unsigned emit(program *p, uint16_t code, uint8_t jt, uint8_t jf, uint32_t k)
{
    p->ins[p->n] = (struct sock_filter){code, jt, jf, k};
    return p->n++;
}

/* jump_to points instruction `at`'s true (or false) branch at instruction `to`. */
static void jump_to(program *p, unsigned at, bool when_true, unsigned to)
{
    unsigned d = to - at - 1; /* a jump's reach is 255 instructions: ours are shorter */
    if (when_true)
        p->ins[at].jt = (uint8_t)d;
    else
        p->ins[at].jf = (uint8_t)d;
}

/* emit_nul_search accepts the datagram if one of the CHANNEL_MAX bytes from `from` is a
 * NUL, and drops it otherwise; a load past the datagram's end drops it too (that is
 * what a filter does when it reads out of bounds). */
static void emit_nul_search(program *p, uint32_t from)
{
    unsigned tests[CHANNEL_MAX];
    for (uint32_t i = 0; i < CHANNEL_MAX; i++) {
        emit(p, BPF_LD | BPF_B | BPF_ABS, 0, 0, UDP_HDR + from + i);
        tests[i] = emit(p, BPF_JMP | BPF_JEQ | BPF_K, 0, 0, 0);
    }
    unsigned drop = emit(p, BPF_RET | BPF_K, 0, 0, 0);
    unsigned accept = emit(p, BPF_RET | BPF_K, 0, 0, 0xffffffffu);
    for (uint32_t i = 0; i < CHANNEL_MAX; i++) {
        jump_to(p, tests[i], true, accept);
        jump_to(p, tests[i], false, i + 1 < CHANNEL_MAX ? tests[i] + 1 : drop);
    }
}

/* build_filter writes the program described at the top of this file. */
static void build_filter(program *p)
{
    p->n = 0;
    emit(p, BPF_LD | BPF_W | BPF_ABS, 0, 0, UDP_HDR);
    unsigned is_short = emit(p, BPF_JMP | BPF_JEQ | BPF_K, 0, 0, MAGIC_SHORT);
    unsigned is_long = emit(p, BPF_JMP | BPF_JEQ | BPF_K, 0, 0, MAGIC_LONG);
    unsigned other = emit(p, BPF_RET | BPF_K, 0, 0, 0); /* liblcm ignores other magic */
    jump_to(p, is_long, false, other);
    jump_to(p, is_short, true, p->n);
    emit_nul_search(p, SHORT_HDR);
    jump_to(p, is_long, true, p->n);
    /* a whole header, a size within the cap, an offset within the size */
    emit(p, BPF_LD | BPF_W | BPF_LEN, 0, 0, 0);
    unsigned whole = emit(p, BPF_JMP | BPF_JGE | BPF_K, 0, 0, UDP_HDR + LONG_HDR);
    emit(p, BPF_LD | BPF_W | BPF_ABS, 0, 0, UDP_HDR + 8);
    unsigned capped = emit(p, BPF_JMP | BPF_JGT | BPF_K, 0, 0, (uint32_t)PHC_LCM_MAX_BYTES);
    emit(p, BPF_MISC | BPF_TAX, 0, 0, 0);
    emit(p, BPF_LD | BPF_W | BPF_ABS, 0, 0, UDP_HDR + 12);
    unsigned within = emit(p, BPF_JMP | BPF_JGT | BPF_X, 0, 0, 0);
    /* fragment 0 carries the channel: at offset 0, its name ending in the datagram */
    emit(p, BPF_LD | BPF_H | BPF_ABS, 0, 0, UDP_HDR + 16);
    unsigned first = emit(p, BPF_JMP | BPF_JEQ | BPF_K, 0, 0, 0);
    unsigned later = emit(p, BPF_RET | BPF_K, 0, 0, 0xffffffffu);
    emit(p, BPF_LD | BPF_W | BPF_ABS, 0, 0, UDP_HDR + 12);
    unsigned at_zero = emit(p, BPF_JMP | BPF_JEQ | BPF_K, 0, 0, 0);
    unsigned drop = emit(p, BPF_RET | BPF_K, 0, 0, 0);
    jump_to(p, whole, false, drop), jump_to(p, whole, true, whole + 1);
    jump_to(p, capped, true, drop), jump_to(p, capped, false, capped + 1);
    jump_to(p, within, true, drop), jump_to(p, within, false, within + 1);
    jump_to(p, first, false, later), jump_to(p, first, true, later + 1);
    jump_to(p, at_zero, false, drop), jump_to(p, at_zero, true, p->n);
    emit_nul_search(p, LONG_HDR);
}

/* url_port is the port of a udpm URL (LCM's default 7667 when it names none), or -1
 * when the URL is not udpm. */
static int url_port(const char *url)
{
    if (!url || !*url)
        return 7667; /* liblcm's default provider */
    if (strncmp(url, "udpm://", 7) != 0)
        return -1;
    const char *host = url + 7, *colon = strchr(host, ':'), *query = strchr(host, '?');
    if (!colon || (query && colon > query))
        return 7667;
    return atoi(colon + 1);
}

/* guard_sockets attaches the filter to every IPv4 datagram socket of this process bound
 * to port; returns how many. */
static int guard_sockets(int port, const struct sock_fprog *prog)
{
    DIR *d = opendir("/proc/self/fd");
    if (!d)
        return 0;
    int guarded = 0, self = dirfd(d);
    for (struct dirent *e; (e = readdir(d));) {
        int fd = atoi(e->d_name), type = 0;
        struct sockaddr_in a;
        socklen_t tl = sizeof type, al = sizeof a;
        if (fd == self || e->d_name[0] < '0' || e->d_name[0] > '9' ||
            getsockopt(fd, SOL_SOCKET, SO_TYPE, &type, &tl) != 0 || type != SOCK_DGRAM ||
            getsockname(fd, (struct sockaddr *)&a, &al) != 0 || a.sin_family != AF_INET ||
            ntohs(a.sin_port) != port)
            continue;
        if (setsockopt(fd, SOL_SOCKET, SO_ATTACH_FILTER, prog, sizeof *prog) == 0) {
            char byte;
            while (recv(fd, &byte, 1, MSG_DONTWAIT) >= 0 || errno == EINTR) {
            } /* what was queued before the filter: discarded */
            guarded++;
        }
    }
    closedir(d);
    return guarded;
}

lcm_t *phc_lcm_open(const char *url, ph_msg *msg)
{
    int port = url_port(url);
    lcm_t *lcm = lcm_create(url);
    if (!lcm) {
        ph_fail(msg, PH_EIO, "LCM could not start on %s", url ? url : "(default)");
        return NULL;
    }
    if (port < 0)
        return lcm; /* memq:// or file://: no datagrams from anyone */
    /* lcm_get_fileno opens the receive socket (udpm opens it at the first subscription or
     * this, whichever comes first). */
    program p;
    build_filter(&p);
    struct sock_fprog prog = {(unsigned short)p.n, p.ins};
    if (lcm_get_fileno(lcm) < 0 || guard_sockets(port, &prog) < 1) {
        lcm_destroy(lcm);
        ph_fail(msg, PH_EIO, "could not guard LCM's receive socket on %s", url);
        return NULL;
    }
    nanosleep(&(struct timespec){0, 5000000}, NULL); /* one read by liblcm, in its hands */
    return lcm;
}
