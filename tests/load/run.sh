#!/bin/sh
# run.sh - start physarumd on the load or soak config and run the tool against it.
#   tests/integration/netns_run.sh tests/load/run.sh load BUILD_DIR [physarum-load options]
#   tests/integration/netns_run.sh tests/load/run.sh soak BUILD_DIR [physarum-soak options]
# Inside a private network namespace: the daemon binds loopback, LCM multicasts on it.
set -eu
what=$1 build=$2
shift 2
here=$(cd "$(dirname "$0")" && pwd)
endpoint=tcp://127.0.0.1:7760
url='udpm://239.255.76.67:7667?ttl=0'
log=$(mktemp)
"$build/server/physarumd" --config "$here/$what.json" --endpoint $endpoint --lcm-url "$url" \
    --prefix LOAD_ 2>"$log" &
pid=$!
trap 'kill $pid 2>/dev/null; wait $pid 2>/dev/null; rm -f "$log"' EXIT
sleep 1
if [ "$what" = soak ]; then
    set -- --pid $pid "$@"
fi
rc=0
"$build/tests/load/physarum-$what" --endpoint $endpoint --lcm-url "$url&recv_buf_size=4194304" --prefix LOAD_ "$@" || rc=$?
if ! kill -0 $pid 2>/dev/null; then
    echo "run.sh: physarumd died during the run:" >&2
    cat "$log" >&2
    exit 1
fi
# A clean shutdown is part of the test (and, under LeakSanitizer, the leak check).
kill -TERM $pid
drc=0
wait $pid || drc=$?
trap 'rm -f "$log"' EXIT
if [ $drc -ne 0 ]; then
    echo "run.sh: physarumd exited with status $drc:" >&2
    cat "$log" >&2
    exit 1
fi
exit $rc
