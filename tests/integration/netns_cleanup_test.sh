#!/usr/bin/env bash
# netns_cleanup_test.sh - netns_run.sh leaves nothing running: a command that starts a
# background process and fails (as a failing test leaves its daemon) must take it along.
set -uo pipefail
here=$(dirname "$0")
marker="netns-cleanup-$$-$RANDOM"
# The left-behind process is a sleep whose argv carries the marker (exec -a).
"$here/netns_run.sh" bash -c "(exec -a $marker sleep 600) & sleep 0.2; exit 3"
rc=$?
[ "$rc" = 3 ] || { echo "netns_run.sh returned $rc, not the command's 3" >&2; exit 1; }
sleep 0.2
if pgrep -f "$marker" >/dev/null; then
  pkill -f "$marker"
  echo "a process the command started outlived netns_run.sh" >&2
  exit 1
fi
echo "netns_run.sh: the command's status came back and nothing it started is left"
