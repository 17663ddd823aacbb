/* endpoint.c - loopback or exposed, the way libzmq resolves a bind (see endpoint.h). */
#include "endpoint.h"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

typedef enum {
    REACH_LOOPBACK,  /* a loopback address or interface */
    REACH_ANY,       /* every interface: '*', 0.0.0.0, :: */
    REACH_ADDRESS,   /* an address of the network */
    REACH_INTERFACE, /* an interface that is not loopback */
    REACH_UNKNOWN,   /* nothing libzmq would bind */
} reach;

static reach address_reach(const struct sockaddr *sa)
{
    if (sa->sa_family == AF_INET) {
        uint32_t a = ntohl(((const struct sockaddr_in *)sa)->sin_addr.s_addr);
        return a >> 24 == 127 ? REACH_LOOPBACK : a == INADDR_ANY ? REACH_ANY : REACH_ADDRESS;
    }
    if (sa->sa_family != AF_INET6)
        return REACH_UNKNOWN;
    const struct in6_addr *a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
    if (IN6_IS_ADDR_LOOPBACK(a) || (IN6_IS_ADDR_V4MAPPED(a) && a->s6_addr[12] == 127))
        return REACH_LOOPBACK;
    return IN6_IS_ADDR_UNSPECIFIED(a) ? REACH_ANY : REACH_ADDRESS;
}

/* by_interface: HOST as an interface name, which libzmq tries before addresses. */
static reach by_interface(const char *host)
{
    struct ifaddrs *all = NULL;
    reach r = REACH_UNKNOWN;
    if (getifaddrs(&all) != 0)
        return r;
    for (const struct ifaddrs *i = all; i && r == REACH_UNKNOWN; i = i->ifa_next)
        if (i->ifa_name && !strcmp(i->ifa_name, host))
            r = (i->ifa_flags & IFF_LOOPBACK) ? REACH_LOOPBACK : REACH_INTERFACE;
    freeifaddrs(all);
    return r;
}

/* by_address: HOST as a numeric address, parsed as libzmq parses it (no name lookup). */
static reach by_address(const char *host)
{
    struct addrinfo hints, *res = NULL;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_NUMERICHOST | AI_PASSIVE;
    if (getaddrinfo(host, NULL, &hints, &res) != 0 || !res)
        return REACH_UNKNOWN;
    reach r = address_reach(res->ai_addr);
    freeaddrinfo(res);
    return r;
}

/* tcp_reach classifies the HOST of tcp://HOST:PORT (rest is what follows tcp://). */
static reach tcp_reach(const char *rest)
{
    char host[256];
    const char *colon = strrchr(rest, ':'); /* libzmq splits at the last colon */
    size_t n = colon ? (size_t)(colon - rest) : 0;
    if (n >= 2 && rest[0] == '[' && rest[n - 1] == ']')
        rest++, n -= 2;
    if (n == 0 || n >= sizeof host)
        return REACH_UNKNOWN;
    memcpy(host, rest, n);
    host[n] = 0;
    if (!strcmp(host, "*"))
        return REACH_ANY;
    reach r = by_interface(host);
    return r != REACH_UNKNOWN ? r : by_address(host);
}

bool endpoint_exposed(const char *endpoint, char *why, size_t cap)
{
    static const char *const whys[] = {
        [REACH_ANY] = "it binds every interface",
        [REACH_ADDRESS] = "it binds an address of the network",
        [REACH_INTERFACE] = "it binds an interface that is not loopback",
        [REACH_UNKNOWN] = "what it binds is unknown",
    };
    if (!strncmp(endpoint, "ipc://", 6) || !strncmp(endpoint, "inproc://", 9))
        return false;
    reach r = strncmp(endpoint, "tcp://", 6) ? REACH_UNKNOWN : tcp_reach(endpoint + 6);
    if (r == REACH_LOOPBACK)
        return false;
    snprintf(why, cap, "%s", whys[r]);
    return true;
}

/* tcp_valid checks the HOST:PORT of tcp://HOST:PORT. */
static bool tcp_valid(const char *rest, char *why, size_t cap)
{
    const char *colon = strrchr(rest, ':');
    if (!colon || colon == rest) {
        snprintf(why, cap, "a tcp endpoint is tcp://HOST:PORT");
        return false;
    }
    const char *port = colon + 1;
    size_t digits = strspn(port, "0123456789");
    long v = digits && digits <= 5 ? strtol(port, NULL, 10) : 0;
    if (digits == 0 || port[digits] || v < 1 || v > 65535) {
        snprintf(why, cap, "the port \"%s\" must be a number from 1 to 65535", port);
        return false;
    }
    return true;
}

bool endpoint_valid(const char *endpoint, char *why, size_t cap)
{
    if (!strncmp(endpoint, "tcp://", 6))
        return tcp_valid(endpoint + 6, why, cap);
    const char *path = !strncmp(endpoint, "ipc://", 6)       ? endpoint + 6
                       : !strncmp(endpoint, "inproc://", 9) ? endpoint + 9
                                                            : NULL;
    if (!path) {
        snprintf(why, cap, "the transport must be tcp://, ipc:// or inproc://");
        return false;
    }
    if (!*path) {
        snprintf(why, cap, "an ipc or inproc endpoint needs a name");
        return false;
    }
    return true;
}
