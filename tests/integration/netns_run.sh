#!/usr/bin/env bash
# netns_run.sh CMD... - run CMD in a private network namespace that has only loopback,
# with a multicast route on it, so LCM udpm traffic never leaves this test (NOTES.md).
set -euo pipefail
exec unshare -n sh -c 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$@"' netns "$@"
