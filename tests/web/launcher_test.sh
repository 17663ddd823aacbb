#!/usr/bin/env bash
# launcher_test.sh BUILD SOURCE - clients/physarum-web-netns as the README runs it: the
# daemon and physarum-web in a named namespace of this test's own (deleted at the end),
# reached from outside it through the launcher's socat forward: the page over HTTP and
# a command over the WebSocket, with the token printed. Run inside netns_run.sh, so
# "outside" is this test's private namespace, never the machine's network.
set -euo pipefail
build=$1 src=$2
export PHYSARUM_NETNS="physarum-web-test-$$" PHYSARUM_BUILD="$build"
bash "$src/tests/web/npm_setup.sh" "$build" # the ws client, when this build tree lacks it
out=$(mktemp) err=$(mktemp)
cleanup() {
  [ -n "${pid:-}" ] && kill -TERM "$pid" 2>/dev/null && wait "$pid" || true
  ip netns delete "$PHYSARUM_NETNS" 2>/dev/null || true
  rm -f "$out" "$err"
}
trap cleanup EXIT
bash "$src/clients/physarum-web-netns" >"$out" 2>"$err" &
pid=$!
for _ in $(seq 100); do grep -q 'token=' "$out" && break; sleep 0.1; done
url=$(grep -o 'http://127.0.0.1:8088/?token=[0-9a-f]*' "$out" | head -1)
[ -n "$url" ] || { cat "$out" "$err" >&2; echo "FAIL: no URL printed" >&2; exit 1; }
/usr/bin/python3 - "$url" <<'PY'
import sys, urllib.request
body = urllib.request.urlopen(sys.argv[1], timeout=5).read()
assert b"physarum-web" in body and b"main.js" in body, body[:200]
print("ok: the page through the forward")
PY
NODE_PATH="$build/tests/web/node_modules" node "$src/tests/web/fox.js" ping \
  "ws://127.0.0.1:8088/?token=${url#*token=}"
grep -q "forwarding 127.0.0.1:8088" "$err"
echo "web launcher: passed"
