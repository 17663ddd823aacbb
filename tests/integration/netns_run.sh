#!/usr/bin/env bash
# netns_run.sh CMD... - run CMD in a private network namespace that has only loopback,
# with a multicast route on it, so LCM udpm traffic never leaves this test (NOTES.md).
#
# CMD also gets a PID namespace of its own (with its own /proc, hence a mount namespace):
# when CMD ends, or is killed by ctest's timeout, the kernel kills whatever it left
# behind, so a failed test's daemon cannot go on stealing a core from the next tests.
# sh stays the namespace's first process (not exec'd into CMD): CMD keeps the usual
# signal behaviour, and sh's exit (CMD's status) is what ends the namespace.
set -euo pipefail
exec unshare -n -p -f -m --mount-proc --kill-child \
  sh -c 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && "$@"' netns "$@"
