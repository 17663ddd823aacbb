#!/usr/bin/env bash
# cli_test.sh - physarumd's command line: deterministic runs, clear errors for bad flags.
set -u
bin="$1"
fail=0
check() { if eval "$2"; then echo "ok $1"; else echo "not ok $1"; fail=1; fi; }

hash_of() { "$bin" --seed "$1" --steps 300 2>&1 | sed -n 's/.*state hash \([0-9a-f]*\).*/\1/p'; }
h1=$(hash_of 5); h2=$(hash_of 5); h3=$(hash_of 6)
check "same seed, same state hash" '[ -n "$h1" ] && [ "$h1" = "$h2" ]'
check "different seed, different hash" '[ "$h1" != "$h3" ]'

out=$("$bin" --seed -4 2>&1); rc=$?
check "negative seed rejected with status 2" '[ $rc -eq 2 ] && echo "$out" | grep -q -- "--seed"'
out=$("$bin" --steps 12abc 2>&1); rc=$?
check "malformed step count rejected" '[ $rc -eq 2 ] && echo "$out" | grep -q "12abc"'
out=$("$bin" --frobnicate 2>&1); rc=$?
check "unknown flag named" '[ $rc -eq 2 ] && echo "$out" | grep -q -- "--frobnicate"'
check "--version" '"$bin" --version | grep -q "^physarumd [0-9]"'
check "--help" '"$bin" --help | grep -q "usage: physarumd"'

"$bin" >/dev/null 2>&1 & pid=$!
sleep 1.5; kill -TERM $pid; wait $pid; rc=$?
check "SIGTERM stops it cleanly with status 0" '[ $rc -eq 0 ]'
exit $fail
