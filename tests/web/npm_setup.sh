#!/usr/bin/env bash
# npm_setup.sh BUILD_DIR - install the test-only npm packages of tests/web/package.json
# (package-lock.json pins them) into BUILD_DIR/tests/web/node_modules. Run by .ci/setup,
# and by web_test.py when they are missing.
set -euo pipefail
src="$(cd "$(dirname "$0")" && pwd)"
dst="$1/tests/web"
mkdir -p "$dst"
if cmp -s "$src/package-lock.json" "$dst/package-lock.json" &&
   [ -f "$dst/node_modules/@foxglove/ws-protocol/package.json" ]; then
  exit 0 # installed already, from this lock
fi
cp "$src/package.json" "$src/package-lock.json" "$dst/"
cd "$dst"
npm ci --no-audit --no-fund --loglevel=error >/dev/null
