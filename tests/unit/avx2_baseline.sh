#!/usr/bin/env bash
# avx2_baseline.sh CLONES BASELINE - the AVX2 and baseline builds of the core give the
# same bits. CLONES and BASELINE are core_hashes (core_hashes.c) linked with the core
# as built (diffusion with an AVX2 clone and the sensory stage with an AVX2 loop, which
# the CPU picks at run time) and with the core built without them (PHYSARUM_NO_CLONES).
# Fails when their hashes differ, or when the builds are not what they claim (an AVX2
# clone or loop missing from CLONES, or present in BASELINE); exits 77 (ctest: skipped),
# saying so, when the CPU has no AVX2, since both would then run the same code.
set -euo pipefail
clones=$1 baseline=$2
fail() { echo "avx2_baseline: FAIL: $*" >&2; exit 1; }

# The compilers name the clones diffuse.avx2.N (gcc) or diffuse.avx2 (clang).
syms_clones=$(nm "$clones") syms_baseline=$(nm "$baseline")
grep -q 'diffuse\.avx2' <<< "$syms_clones" || fail "$clones has no AVX2 clone of diffuse"
if grep -q 'diffuse\.avx2' <<< "$syms_baseline"; then
  fail "$baseline has an AVX2 clone of diffuse"
fi
# The sensory stage's AVX2 loop (sim_settle.c, sense8): in the one, not in the other.
grep -qw 'sense8' <<< "$syms_clones" || fail "$clones has no AVX2 sensory loop (sense8)"
if grep -qw 'sense8' <<< "$syms_baseline"; then
  fail "$baseline has the AVX2 sensory loop (sense8)"
fi

a=$("$clones") || fail "$clones exited with status $?"
b=$("$baseline") || fail "$baseline exited with status $?"
printf '%s\n%s\n' "$a" "$b"
case $(head -1 <<< "$a") in
  *"cpu avx2 yes") ;;
  *)
    echo "avx2_baseline: SKIPPED: this CPU has no AVX2, so the clones build ran its" \
         "baseline clone and there is nothing to compare" >&2
    exit 77 ;;
esac
runs_a=$(tail -n +2 <<< "$a") runs_b=$(tail -n +2 <<< "$b")
[ "$(wc -l <<< "$runs_a")" -ge 5 ] || fail "fewer runs than expected"
if [ "$runs_a" != "$runs_b" ]; then
  diff <(echo "$runs_a") <(echo "$runs_b") >&2 || true
  fail "the AVX2 and baseline builds disagree (above: AVX2 <, baseline >)"
fi
echo "avx2_baseline: the AVX2 clone ran; $(wc -l <<< "$runs_a") runs, same hashes in both builds"
