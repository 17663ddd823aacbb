#!/usr/bin/env python3
"""run_mutants.py - proves that the core's tests and the paper's experiments can fail.

Each mutant is a deliberately broken model: one edit to the model's code (the sim
module, server/core/sim*.c), made in every variant of the code it breaks (the sensory stage's scalar and AVX2 loops). The script
copies the tree, applies the edit, builds, and runs the unit tests that must catch it,
under each motor-stage scheduler (PHYSARUM_TEST_SCHEDULER: serial and strips).
It passes only if every mutant is caught by the named cases, and, with --experiments,
if the paper's experiment suite (tests/experiments/paper.py, one seed) fails on it
beyond the checks known not to reproduce. A mutation point that is
no longer in the source is an error: update the mutant together with the code.

Usage: run_mutants.py SOURCE_DIR [--experiments [KNOWN_FAILURES]]
"""
import os
import shutil
import subprocess
import sys
import tempfile

MUTANTS = [
    # (name, original text, broken text, {test program: [cases that must fail]}); the
    # texts may be tuples: one edit each, all made
    ("oscillatory mode disabled",
     "    return s->par.oscillatory;",
     "    return (void)s, false;",
     {"sim_test": ["blocked_oscillatory_keeps_heading"],
      "behaviour_test": ["oscillatory_moves_more"]}),
    ("light weighting whole particles instead of per sample",
     ("f *= light[i0], fl *= light[il], fr *= light[ir];",
      "_mm256_i32gather_ps(s->light, i, 4)"),
     ("f *= light[c], fl *= light[c], fr *= light[c];",
      "_mm256_i32gather_ps(s->light, c, 4)"),
     {"behaviour_test": ["half_lit_blob_leaves_light"]}),
    ("deposits on failed moves",
     "        trail[to] += dep;\n    }\n    return c;",
     "        trail[to] += dep;\n    } else if (c != SIM_WALL) {\n        trail[to] += dep;\n"
     "    }\n    return c;",
     {"sim_test": ["deposit_equals_moves"]}),
    ("particles turn away from the strongest sensor",
     ("q->heading = hd + (uint32_t)t * ra;",
      "_mm256_add_epi32(hd, _mm256_sign_epi32(ra, turn8(f, fl, fr)))"),
     ("q->heading = hd - (uint32_t)t * ra;",
      "_mm256_sub_epi32(hd, _mm256_sign_epi32(ra, turn8(f, fl, fr)))"),
     {"behaviour_test": ["nonoscillatory_stays_round_and_in_place"]}),
    ("attractants not projected into the trail",
     "    stim_project(s->stim, s->cell, s->trail);",
     "    (void)stim_project;",
     {"behaviour_test": ["attractant_draws_centroid"],
      "sim_test": ["attractant_capacity_and_expiry"]}),
    ("moves rounded down instead of to the nearest cell",
     "    return (int)(v + 1.5f) - 1;",
     "    return (int)(v + 1.0f) - 1;",
     {"behaviour_test": ["nonoscillatory_stays_round_and_in_place"]}),
    ("diffusion without damping",
     "s->keep = (float)((1.0 - s->par.damping) / 9.0);",
     "s->keep = (float)(1.0 / 9.0);",
     {"sim_test": ["diffusion_keeps_one_minus_damping"]}),
]


def run(cmd, cwd):
    return subprocess.run(cmd, cwd=cwd, shell=True, capture_output=True, text=True)


def model_files(src):
    """The sim module's sources, by name: the model's code, where the mutants edit."""
    core = os.path.join(src, "server", "core")
    return sorted(f for f in os.listdir(core) if f.startswith("sim") and f.endswith(".c"))


def apply_mutant(src, work, original, broken):
    """Writes into the copy `work` the model's files of `src` with the mutant's edits;
    returns None, or what is wrong (a mutation point not found exactly once)."""
    core = os.path.join(src, "server", "core")
    texts = {f: open(os.path.join(core, f)).read() for f in model_files(src)}
    originals = original if isinstance(original, tuple) else (original,)
    brokens = broken if isinstance(broken, tuple) else (broken,)
    assert isinstance(original, tuple) == isinstance(broken, tuple) and \
        len(originals) == len(brokens), "as many broken texts as originals"
    for o, b in zip(originals, brokens):
        where = [f for f, t in texts.items() if o in t]
        if len(where) != 1 or texts[where[0]].count(o) != 1:
            return f"mutation point {o!r} not found exactly once in server/core/sim*.c"
        texts[where[0]] = texts[where[0]].replace(o, b)
    for f, t in texts.items():
        with open(os.path.join(work, "server", "core", f), "w") as out:
            out.write(t)
    return None


def check_mutant(src, work, name, original, broken, expect):
    wrong = apply_mutant(src, work, original, broken)
    if wrong:
        print(f"not ok {name}: {wrong}")
        return False
    targets = "--target sim_test behaviour_test" + (" physarumd physarum-steer"
                                                    if KNOWN is not None else "")
    b = run("cmake -S . -B build -DPHYSARUM_WERROR=OFF >/dev/null && "
            f"cmake --build build -j2 {targets} >/dev/null", work)
    if b.returncode != 0:
        print(f"not ok {name}: mutant does not build\n{b.stderr[-2000:]}")
        return False
    ok = True
    for prog, cases in expect.items():
        for case in cases:
            for sched in SCHEDULERS:  # the unit cases must catch it under either scheduler
                r = run(f"PHYSARUM_TEST_SCHEDULER={sched} ./build/tests/unit/{prog} {case}", work)
                caught = r.returncode == 1
                print(f"{'ok' if caught else 'not ok'} {name}: {prog} {case} ({sched}) "
                      f"{'fails' if caught else 'still passes'}")
                ok = ok and caught
    if KNOWN is not None:
        netns = os.path.join(src, "tests", "integration", "netns_run.sh")
        known = f" --known-failures {KNOWN}" if KNOWN else ""
        r = run(f"{netns} /usr/bin/python3 tests/experiments/paper.py build . --seeds 1{known}",
                work)
        # Caught: the suite fails, on checks it printed (not on a crash of its own), and
        # with a list of known failures, on others than those.
        fails = [x.split(":")[0][5:] for x in r.stdout.splitlines() if x.startswith("FAIL fig")]
        lines = [x for x in r.stdout.splitlines() if x.startswith("unexpected failures")]
        caught = r.returncode == 1 and bool(fails) and (not KNOWN or "none" not in lines[-1])
        verdict = "ok" if caught else "not ok"
        if fails:
            shown = ", ".join(fails[:6]) + (", ..." if len(fails) > 6 else "")
            print(f"{verdict} {name}: paper experiments: {len(fails)} checks fail ({shown})")
        else:
            print(f"{verdict} {name}: paper experiments: no check failed\n"
                  f"{r.stdout[-300:]}{r.stderr[-300:]}")
        ok = ok and caught
    return ok


KNOWN = None
SCHEDULERS = ("serial", "strips")


def main():
    global KNOWN
    src = os.path.abspath(sys.argv[1])
    if len(sys.argv) >= 3 and sys.argv[2] == "--experiments":
        KNOWN = sys.argv[3] if len(sys.argv) == 4 else ""
    with tempfile.TemporaryDirectory() as tmp:
        work = os.path.join(tmp, "tree")
        shutil.copytree(src, work, ignore=shutil.ignore_patterns("build*", ".git", "Testing"))
        results = [check_mutant(src, work, *m) for m in MUTANTS]
    caught = sum(results)
    print(f"{caught} of {len(results)} mutants caught")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
