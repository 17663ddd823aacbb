#!/bin/sh
# controller_run.sh PHYSARUMD SOURCE_DIR [controller args] - runs the example controller
# of msgs/PROTOCOL.md (clients/examples/controller.py) against a real daemon, so that the
# example cannot rot. Run inside tests/integration/netns_run.sh (its own namespace).
D=$1; SRC=$2; shift 2
LOG=$(mktemp)
"$D" --config "$SRC/configs/open_arena.json" --endpoint tcp://127.0.0.1:7791 --no-telemetry \
    --seed 3 2>"$LOG" &
P=$!
/usr/bin/python3 "$SRC/clients/examples/controller.py" --endpoint tcp://127.0.0.1:7791 "$@"
rc=$?
kill -TERM $P; wait $P || { cat "$LOG"; rc=1; }
rm -f "$LOG"
exit $rc
