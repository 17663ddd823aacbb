/* endpoint.h - whether a command endpoint is reachable from other machines, decided by
 * what libzmq binds for it, not by how it is spelt.
 *
 * libzmq 4.3 binds tcp://HOST:PORT by trying HOST as '*' (every interface), then as an
 * interface name (tcp://lo:7700 binds lo's address), then as a numeric address only
 * (getaddrinfo with AI_NUMERICHOST: 127.1 and 2130706433 are 127.0.0.1; names such as
 * localhost are not looked up, so they do not bind). endpoint_exposed does the same.
 */
#ifndef ENDPOINT_H
#define ENDPOINT_H

#include <stdbool.h>
#include <stddef.h>

/* endpoint_exposed returns false for an endpoint only this machine can reach: ipc://,
 * inproc://, and tcp:// on a loopback address (127.0.0.0/8, ::1, ::ffff:127.x) or a
 * loopback interface (IFF_LOOPBACK). Otherwise true, with why (cap bytes) saying what
 * it binds: every interface, an interface or address of the network, or something it
 * cannot tell (then it is treated as exposed). */
bool endpoint_exposed(const char *endpoint, char *why, size_t cap);

/* endpoint_valid checks what libzmq would take loosely: a tcp:// endpoint's port must be
 * 1 to 65535 in decimal digits and nothing after (libzmq read 99999 as 34463, -1 as
 * 65535, 0 as a port of its choosing, and ignored a trailing space); ipc:// and
 * inproc:// need a path; no other transport serves a ROUTER here. False, with why. */
bool endpoint_valid(const char *endpoint, char *why, size_t cap);

#endif
