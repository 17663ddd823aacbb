#!/usr/bin/python3
"""mutant_table.py - which broken model each paper check catches, for the report.

Runs the experiment suite (paper.py, in a private network namespace) on the real model
and on each mutant of tests/mutants/run_mutants.py (a copy of the tree with one edit to
the model's code, server/core/sim*.c, built from scratch), then replaces the section "Which broken model
each check catches" of REPORT.md with the table. About two minutes per model.

Usage: mutant_table.py SOURCE_DIR BUILD_DIR REPORT_MD [--seeds N]
"""
import os
import re
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "mutants"))
from run_mutants import MUTANTS, apply_mutant  # noqa: E402

SHORT = ["no-osc", "whole-light", "deposit-always", "turn-away", "no-attract", "round-down",
         "no-damping"]
LINE = re.compile(r"^(PASS|FAIL) fig (\S+) (\S+): ")
TITLE = "## Which broken model each check catches"


def suite(source, build, seeds):
    """Runs paper.py; returns [(fig, metric, passed)] in the suite's order."""
    netns = os.path.join(source, "tests", "integration", "netns_run.sh")
    p = subprocess.run([netns, "/usr/bin/python3", os.path.join(source, "tests", "experiments",
                                                                "paper.py"),
                        build, source, "--seeds", str(seeds)],
                       capture_output=True, text=True)
    rows = [(m[2], m[3], m[1] == "PASS") for m in map(LINE.match, p.stdout.splitlines()) if m]
    if not rows:
        sys.exit("mutant_table: the suite printed no checks:\n" + p.stdout[-2000:] + p.stderr[-2000:])
    return rows


def mutant_suite(source, original, broken, seeds):
    with tempfile.TemporaryDirectory() as tmp:
        work = os.path.join(tmp, "tree")
        shutil.copytree(source, work, ignore=shutil.ignore_patterns("build*", ".git"))
        wrong = apply_mutant(source, work, original, broken)
        if wrong:
            sys.exit(f"mutant_table: {wrong}")
        build = os.path.join(work, "build")
        for cmd in (["cmake", "-S", work, "-B", build, "-DCMAKE_BUILD_TYPE=Release"],
                    ["cmake", "--build", build, "-j2", "--target", "physarumd", "physarum-steer"]):
            subprocess.run(cmd, check=True, capture_output=True)
        return suite(work, build, seeds)


def main():
    args = sys.argv[1:]
    seeds = 3
    if "--seeds" in args:
        i = args.index("--seeds")
        seeds = int(args[i + 1])
        del args[i:i + 2]
    if len(args) != 3:
        sys.exit(__doc__)
    source, build, report = (os.path.abspath(a) for a in args)
    real = suite(source, build, seeds)
    caught = {}
    for short, (name, original, broken, _) in zip(SHORT, MUTANTS):
        print(f"mutant {short} ({name})", flush=True)
        for fig, metric, ok in mutant_suite(source, original, broken, seeds):
            caught.setdefault((fig, metric), [])
            if not ok:
                caught[(fig, metric)].append(short)
    fails = {s: sum(s in v for v in caught.values()) for s in SHORT}
    lines = [TITLE, "",
             f"The same suite ({seeds} seeds) run on seven deliberately broken models, each one "
             "edit to the model's code, `server/core/sim*.c` (the mutants of `tests/mutants/run_mutants.py`): "
             "**no-osc** (oscillatory mode disabled), **whole-light** (light weighting applied "
             "to whole particles, not per sample), **deposit-always** (deposits on failed moves "
             "too), **turn-away** (particles turn away from the strongest sensor), "
             "**no-attract** (attractants not projected into the trail), **round-down** (moves "
             "rounded down instead of to the nearest cell), **no-damping** (diffusion without "
             "its damping). Made by "
             f"`tests/experiments/mutant_table.py`. The real model fails "
             f"{sum(not ok for _, _, ok in real)} of {len(real)} checks; the mutants fail "
             + ", ".join(f"{s} {fails[s]}" for s in SHORT) + ".", "",
             "| figure | metric | real model | fails under |", "|---|---|---|---|"]
    for fig, metric, ok in real:
        by = caught.get((fig, metric), [])
        lines.append(f"| {fig} | {metric} | {'pass' if ok else 'FAIL'} | "
                     f"{', '.join(by) if by else '(none)'} |")
    text = open(report).read()
    head = text.split(TITLE)[0].rstrip("\n")
    open(report, "w").write(head + "\n\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
