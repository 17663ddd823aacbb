#!/bin/bash
# version_test.sh PHYSARUMD SOURCE_DIR VERSION - one version everywhere: project(VERSION)
# of CMakeLists.txt (VERSION) is what the daemon says and what the Python package says it
# is (setup.py and physarum.__version__, which nothing else ties to it).
set -u
d=$1 src=$2 want=$3 bad=0
fail() { echo "FAIL: $*" >&2; bad=1; }
out=$("$d" --version) || fail "physarumd --version exited with status $?"
[ "$out" = "physarumd $want" ] || fail "physarumd --version says '$out', want 'physarumd $want'"
py=$(sed -n 's/^ *version="\([^"]*\)",$/\1/p' "$src/clients/python/setup.py")
[ "$py" = "$want" ] || fail "clients/python/setup.py says version '$py', want '$want'"
init=$(sed -n 's/^__version__ = "\([^"]*\)"$/\1/p' "$src/clients/python/physarum/__init__.py")
[ "$init" = "$want" ] || fail "physarum.__version__ is '$init', want '$want'"
[ $bad = 0 ] && echo "one version: $want"
exit $bad
