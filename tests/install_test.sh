#!/usr/bin/env bash
# install_test.sh BUILD VERSION - `cmake --install BUILD --prefix P` gives a usable prefix:
# every program, the jars, the configs, the .lcm types and the docs where README
# "Install" says; the installed daemon says its version, prints its default config
# (the installed configs/default.json, byte for byte), accepts every installed config,
# and serves the installed physarum-ctl; the clients print their usage; the installed
# physarum-spy finds the installed jars (and names them when one is missing), also
# after the prefix is moved. Run in a private network namespace (netns_run.sh): the
# daemon binds its default endpoint and publishes telemetry there.
set -euo pipefail
build=$1 version=$2
tmp=$(mktemp -d)
daemon=
cleanup() {
  [ -n "$daemon" ] && kill "$daemon" 2>/dev/null
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() { echo "install_test: FAIL: $*" >&2; exit 1; }
ok() { echo "ok $*"; }

p=$tmp/prefix
cmake --install "$build" --prefix "$p" > "$tmp/install.log" || { cat "$tmp/install.log"; fail "cmake --install"; }
ok "cmake --install into $p ($(grep -c 'Installing:' "$tmp/install.log") files)"

spy_built=0
[ -f "$build/clients/physarum_spy.jar" ] && spy_built=1
want=(bin/physarumd bin/physarum-ctl bin/physarum-steer bin/physarum-snap bin/physarum-keygen
      bin/physarum-netns share/physarumd/configs/default.json share/physarumd/configs/fig8a_channel.json
      share/physarumd/configs/arenas/channel.pgm share/physarumd/configs/paper/fig8b.json
      share/physarumd/lcm/flux_frame_t.lcm share/physarumd/lcm/event_t.lcm
      share/doc/physarumd/README.md share/doc/physarumd/PROTOCOL.md
      share/doc/physarumd/examples/controller.py)
[ $spy_built = 1 ] && want+=(bin/physarum-spy share/physarumd/java/physarum_types.jar
                             share/physarumd/java/physarum_spy.jar)
for f in "${want[@]}"; do
  [ -f "$p/$f" ] || fail "$f not installed"
  case $f in bin/*) [ -x "$p/$f" ] || fail "$f not executable" ;; esac
done
ok "${#want[@]} files in place"

out=$("$p/bin/physarumd" --version)
[ "$out" = "physarumd $version" ] || fail "physarumd --version says '$out', want 'physarumd $version'"
ok "physarumd --version: $out"
"$p/bin/physarumd" --print-default-config | cmp - "$p/share/physarumd/configs/default.json" \
  || fail "--print-default-config differs from the installed configs/default.json"
ok "physarumd --print-default-config is the installed default.json"
n=0
while IFS= read -r c; do
  "$p/bin/physarumd" --check-config "$c" > "$tmp/check.log" 2>&1 || {
    cat "$tmp/check.log" >&2; fail "--check-config ${c#"$p"/}"; }
  n=$((n + 1))
done < <(find "$p/share/physarumd/configs" -name '*.json' | sort)
[ $n -ge 10 ] || fail "only $n configs installed"
ok "physarumd --check-config accepts the $n installed configs"

for c in physarum-ctl physarum-steer physarum-keygen physarum-snap; do
  out=$("$p/bin/$c" --help 2>/dev/null) || fail "$c --help exited with status $?"
  case $out in "usage: $c"*) ;; *) fail "$c --help printed on stdout: ${out:0:80}" ;; esac
done
rc=0
out=$("$p/bin/physarum-snap" 2>&1 >/dev/null) || rc=$? # no mode: its usage on stderr, status 2
[ $rc = 2 ] || fail "physarum-snap without arguments exited with status $rc, want 2"
case $out in "usage: physarum-snap"*) ;; *) fail "physarum-snap printed: ${out:0:80}" ;; esac
ok "ctl, steer, keygen, snap --help; snap's usage without a mode"
(cd "$tmp" && "$p/bin/physarum-keygen" installed >/dev/null) || fail "physarum-keygen"
if [ ! -s "$tmp/installed.key" ] || [ ! -s "$tmp/installed.pub" ]; then
  fail "physarum-keygen wrote no key pair"
fi
ok "physarum-keygen wrote installed.key and installed.pub"

# The installed daemon, in lockstep on the installed default config, and the installed ctl.
"$p/bin/physarumd" --config "$p/share/physarumd/configs/default.json" --mode lockstep \
  2> "$tmp/daemon.log" &
daemon=$!
for _ in $(seq 50); do
  "$p/bin/physarum-ctl" --timeout 1 status > /dev/null 2>&1 && break
  kill -0 "$daemon" 2>/dev/null || { cat "$tmp/daemon.log" >&2; fail "physarumd exited"; }
  sleep 0.2
done
"$p/bin/physarum-ctl" step 25 > "$tmp/step.log" || { cat "$tmp/step.log" >&2; fail "ctl step 25"; }
"$p/bin/physarum-ctl" status > "$tmp/status.log" || fail "ctl status"
grep -Eq '"step": ?25\b' "$tmp/status.log" || { cat "$tmp/status.log" >&2; fail "status is not at step 25"; }
kill -TERM "$daemon"
rc=0
wait "$daemon" || rc=$?
daemon=
[ $rc = 0 ] || { cat "$tmp/daemon.log" >&2; fail "physarumd exited with status $rc on SIGTERM"; }
ok "installed physarumd served installed physarum-ctl (step 25, status), exited 0 on SIGTERM"

if [ $spy_built = 0 ]; then
  echo "install_test: no JDK at configure time: physarum-spy and its jars not built, not checked"
  exit 0
fi
# spy_says PREFIX: physarum-spy's one line without a display, and its status.
spy_says() {
  local rc=0
  env -u DISPLAY -u PHYSARUM_TYPES_JAR -u PHYSARUM_SPY_JAR "$1/bin/physarum-spy" \
    > "$tmp/spy.out" 2> "$tmp/spy.err" || rc=$?
  [ $rc = 1 ] || fail "physarum-spy exited with status $rc, want 1 (no display)"
  if [ "$(wc -l < "$tmp/spy.err")" != 1 ] || [ -s "$tmp/spy.out" ]; then
    fail "physarum-spy said more than one line"
  fi
  cat "$tmp/spy.err"
}
msg=$(spy_says "$p")
case $msg in "physarum-spy: no display"*) ;; *) fail "physarum-spy: $msg" ;; esac
ok "installed physarum-spy finds its jars: $msg"
jar=$p/share/physarumd/java/physarum_types.jar
mv "$jar" "$jar.away"
msg=$(spy_says "$p")
mv "$jar.away" "$jar"
case $msg in "physarum-spy: missing $p/bin/../share/physarumd/java/physarum_types.jar"*) ;;
  *) fail "without the installed types jar, physarum-spy said: $msg" ;; esac
ok "and looks for them in the prefix: $msg"
# The installed jars hold the types and the plugins: SpyRenderTest's plugin check on them.
if [ -f "$build/clients/java/SpyRenderTest.class" ]; then
  java -Djava.awt.headless=true \
    -cp "/usr/share/java/lcm.jar:$jar:$p/share/physarumd/java/physarum_spy.jar:$build/clients/java" \
    SpyRenderTest --plugins > "$tmp/render.log" 2>&1 || { cat "$tmp/render.log" >&2; fail "SpyRenderTest --plugins on the installed jars"; }
  ok "SpyRenderTest --plugins passes on the installed jars"
fi
mv "$p" "$tmp/moved"
msg=$(spy_says "$tmp/moved")
case $msg in "physarum-spy: no display"*) ;; *) fail "after the move, physarum-spy: $msg" ;; esac
ok "after the prefix moved, physarum-spy still finds its jars"
