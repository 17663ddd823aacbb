#!/usr/bin/python3
"""schedulers.py - the paper's suite under two motor-stage schedulers, compared metric by
metric.

    schedulers.py BUILD_DIR SOURCE_DIR [--full] [--seeds 5] [--first-seed 1] [--only 3a,4] [--out FILE]
                  [--schedulers serial,strips] [--threads N] [--jobs 1]

Runs tests/experiments/paper.py once per scheduler (PAPER_SCHEDULER=NAME, and with
--threads PAPER_THREADS=N for every scheduler but serial), each inside its own private
network namespace (tests/integration/netns_run.sh, as the README runs the suite), parses
its per-seed lines ("fig X seed N (T s): metric value, ...", or "... the experiment
failed: ...") and its PASS/FAIL lines, and writes FILE (default
SOURCE_DIR/tests/experiments/report/SCHEDULERS.md): for every figure and metric each
scheduler's mean +- sd over the seeds, Welch's two-sample t-test and the Mann-Whitney U
test p-values, each check's result and how many seeds pass it, then the metrics with
p < 0.05. Each run's raw output goes beside FILE (FILE's stem + .NAME.log).

The scheduler name `default` leaves PAPER_SCHEDULER unset (the daemon's own default and
a config without run.scheduler: the suite as it runs today). The same name twice (e.g.
serial,serial, to check this script) is allowed; the runs are then labelled serial#1 and
serial#2. --jobs 2 runs the two suites at once (each uses about one core).

The last line printed is a one-line summary. Exit status 0 once the report is written,
1 if a suite did not finish (no "N passed, N failed" line), 2 on bad arguments.
"""
import argparse
import concurrent.futures
import datetime
import math
import os
import re
import shlex
import statistics
import subprocess
import sys
import threading
import time
import warnings

from scipy import stats

SEED = re.compile(r"^fig (\S+) seed (\d+) \(([\d.]+) s\): (.*)$")
FAILED = re.compile(r"^fig (\S+) seed (\d+): the experiment failed: ?(.*)$")
CHECK = re.compile(r"^(PASS|FAIL) fig (\S+) (\S+): ")
TOTAL = re.compile(r"^(\d+) passed, (\d+) failed$")
ALPHA = 0.05
_print_lock = threading.Lock()


# ---- running the suites ----------------------------------------------------------------

def suite_command(a):
    """The paper.py command line each run uses (inside its network namespace)."""
    cmd = [os.path.join(a.source, "tests", "integration", "netns_run.sh"), "/usr/bin/python3",
           os.path.join(a.source, "tests", "experiments", "paper.py"), a.build, a.source,
           "--seeds", str(a.seeds), "--first-seed", str(a.first_seed)]
    if a.full:
        cmd.append("--full")
    if a.only:
        cmd += ["--only", a.only]
    return cmd


def run_env(name, threads):
    """The environment of one run: the scheduler (none for `default`) and its threads.
    serial runs on one thread: PAPER_THREADS is not given to it, so that the same
    --threads can ask for a thread pool for the other scheduler only."""
    env = {k: v for k, v in os.environ.items() if k not in ("PAPER_SCHEDULER", "PAPER_THREADS")}
    if name != "default":
        env["PAPER_SCHEDULER"] = name
    if threads and name not in ("serial", "default"):
        env["PAPER_THREADS"] = str(threads)
    return env


def run_suite(label, name, a):
    """Runs the suite under scheduler `name`, echoing its lines prefixed by the label (two
    runs at once stay readable), and returns (output lines, exit status, seconds)."""
    t = time.time()
    p = subprocess.Popen(suite_command(a), env=run_env(name, a.threads), cwd=a.source,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in p.stdout:
        lines.append(line.rstrip("\n"))
        with _print_lock:
            print(f"[{label}] {lines[-1]}", flush=True)
    return lines, p.wait(), time.time() - t


def labels(names):
    """Run labels: the scheduler's name, numbered when a name appears twice."""
    return [f"{n}#{i + 1}" if names.count(n) > 1 else n for i, n in enumerate(names)]


# ---- parsing their output --------------------------------------------------------------

def parse_metrics(text):
    """'name value, name value, ...' -> {name: float}; a value that is not a number
    (none today) is left out rather than failing the whole report."""
    out = {}
    for item in text.split(", "):
        name, _, value = item.strip().rpartition(" ")
        try:
            out[name] = float(value)
        except ValueError:
            pass
    return out


def parse(lines):
    """One suite's output -> {"seeds": {fig: {seed: metrics}}, "failed": {fig: [(seed,
    why)]}, "checks": {(fig, metric): passed}, "order": [(fig, metric)] in order of first
    appearance, "total": (passed, failed) or None}."""
    r = {"seeds": {}, "failed": {}, "checks": {}, "order": [], "total": None}
    for line in lines:
        m = SEED.match(line)
        if m:
            metrics = parse_metrics(m[4])
            r["seeds"].setdefault(m[1], {})[int(m[2])] = metrics
            r["order"] += [(m[1], k) for k in metrics]
            continue
        m = FAILED.match(line)
        if m:
            r["failed"].setdefault(m[1], []).append((int(m[2]), m[3]))
            continue
        m = CHECK.match(line)
        if m:
            r["checks"][(m[2], m[3])] = m[1] == "PASS"
            r["order"].append((m[2], m[3]))
            continue
        m = TOTAL.match(line)
        if m:
            r["total"] = (int(m[1]), int(m[2]))
    return r


# ---- statistics ------------------------------------------------------------------------

def mean_sd(xs):
    """Mean and sample standard deviation (n - 1); NaN where undefined."""
    if not xs:
        return math.nan, math.nan
    return statistics.mean(xs), statistics.stdev(xs) if len(xs) > 1 else math.nan


def tests(a, b):
    """(Welch p, Mann-Whitney p, note). Equal constant samples give p = 1 (the tests'
    own arithmetic is 0/0 there); constant but different ones p = 0, which is Welch's
    limit; fewer than two values on a side, NaN."""
    if len(a) < 2 or len(b) < 2:
        return math.nan, math.nan, "n < 2"
    if len(set(a)) == 1 and len(set(b)) == 1:
        return (1.0, 1.0, "equal constants") if a[0] == b[0] else (0.0, 0.0, "constants")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # near-identical samples: scipy warns, p is right
        welch = stats.ttest_ind(a, b, equal_var=False).pvalue
        mw = stats.mannwhitneyu(a, b, alternative="two-sided").pvalue
    return float(welch), float(mw), ""


def judged(fig, metric, per_seed, checks):
    """Seeds whose values pass the check named `metric` (paper.py's predicate, on the
    printed values), or None when no such check exists or it cannot be judged."""
    pred = checks.get((fig, metric))
    if pred is None:
        return None
    n = 0
    for m in per_seed.values():
        try:
            n += bool(pred(m))
        except (KeyError, TypeError, ZeroDivisionError):
            pass
    return n


def paper_checks(source):
    """{(fig, metric): predicate} of paper.py's CHECKS, for per-seed pass counts; {} if
    paper.py cannot be imported (the counts are then left out)."""
    sys.path.insert(0, os.path.join(source, "tests", "experiments"))
    try:
        import paper
        return {(fig, metric): pred for fig, (_, _, checks) in paper.CHECKS.items()
                for metric, _, pred in checks}
    except (Exception, SystemExit):  # msgpack or zmq missing: only those counts are lost
        return {}
    finally:
        sys.path.pop(0)


# ---- the report ------------------------------------------------------------------------

def fmt(x, digits=3):
    """x to `digits` significant digits, without an exponent below 10^6 (a spread of 300
    steps reads 300, not 3e+02)."""
    if x is None or math.isnan(x):
        return "n/a"
    s = f"{x:.{digits}g}"
    if "e+" in s and abs(x) < 1e6:
        s = f"{float(s):.0f}"
    return s


def fmt_p(p, note):
    s = "n/a" if math.isnan(p) else ("< 0.001" if p < 0.001 else f"{p:.3f}")
    return f"{s} ({note})" if note else s


def rows(runs, checks):
    """One row per (figure, metric) either run printed: the values of both, the tests,
    the check results. Figures in the suite's order, metrics in their printed order."""
    order = []
    for r in runs:
        for key in r["order"]:
            if key not in order:
                order.append(key)
    figs = []
    for fig, _ in order:
        if fig not in figs:
            figs.append(fig)
    out = []
    for fig in figs:
        for f, metric in order:
            if f != fig:
                continue
            vals = [[m[metric] for _, m in sorted(r["seeds"].get(fig, {}).items())
                     if metric in m and math.isfinite(m[metric])] for r in runs]
            # a picture check is one verdict per run (seed 1), not a sample to test
            welch, mw, note = (math.nan, math.nan, "") if metric == "picture" else tests(*vals)
            out.append({"fig": fig, "metric": metric, "vals": vals, "welch": welch, "mw": mw,
                        "note": note, "checked": [r["checks"].get((fig, metric)) for r in runs],
                        "seeds_ok": [judged(fig, metric, r["seeds"].get(fig, {}), checks)
                                     for r in runs]})
    return out


def cell_check(ok, seeds_ok, n_seeds):
    if ok is None:
        return "reported"
    s = "pass" if ok else "FAIL"
    return s if seeds_ok is None else f"{s} ({seeds_ok}/{n_seeds})"


def significant(table):
    """Rows with either test below ALPHA."""
    return [x for x in table if (not math.isnan(x["welch"]) and x["welch"] < ALPHA) or
            (not math.isnan(x["mw"]) and x["mw"] < ALPHA)]


def summary(tested, sig):
    """The report's summary: the metrics below ALPHA, and how many chance alone gives
    (over the metrics that vary: equal constants, such as a 0/1 outcome every seed
    reached under both, cannot fall below it)."""
    same = sum(x["note"] == "equal constants" for x in tested)
    n = len(tested) - same
    text = (f"{len(tested)} metrics compared (those with at least two values a side)" +
            (f", {same} of them the same constant under both" if same else "") + ". ")
    if sig:
        text += f"With p < {ALPHA} in either test: " + ", ".join(
            f"{x['fig']}.{x['metric']} (Welch {fmt_p(x['welch'], '')}, Mann-Whitney "
            f"{fmt_p(x['mw'], '')})" for x in sig) + "."
    else:
        text += f"None has p < {ALPHA} in either test."
    if n:
        # Many tests at once: isolated small p-values are what chance gives.
        text += (f" Even if the schedulers were statistically identical, about {ALPHA * n:.1f} "
                 f"of the {n} that vary would fall below {ALPHA} in each test by chance (and "
                 f"many are correlated: several are measured on the same run), so a few "
                 f"isolated p < {ALPHA} are expected; a real difference shows as a metric far "
                 f"below it (p < {ALPHA / n:.2g} is {ALPHA} after a Bonferroni correction) or "
                 f"as related metrics below it together, and is worth re-running on more seeds.")
    return text


def shown_path(a, c):
    """A path of the suite's command as the reader would type it: relative to SOURCE."""
    inside = os.path.isabs(c) and (c == a.source or c.startswith(a.source + os.sep))
    return os.path.relpath(c, a.source) if inside else c


def header(a, names, labs, results):
    """The report's opening: how it was made, and each run's outcome."""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    commit = subprocess.run(["git", "-C", a.source, "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "unknown"
    made = shlex.join(["tests/experiments/schedulers.py"] + sys.argv[1:])
    env = ["PAPER_SCHEDULER=NAME"] + (["PAPER_THREADS=N"] if a.threads else [])
    out = [f"# The paper's suite under two schedulers: {labs[0]} against {labs[1]}\n",
           f"Made by `{made}` on {now} (commit {commit}): "
           f"{'the paper' if a.full else 'reduced'} scale, seeds {a.first_seed} to {a.first_seed + a.seeds - 1}" +
           (f", figures {a.only}" if a.only else "") +
           (f", threads {a.threads} (not for serial)" if a.threads else "") + ".\n",
           "Each suite ran as `" + shlex.join(env + [shown_path(a, c) for c in suite_command(a)])
           + "`:\n"]
    for lab, name, res in zip(labs, names, results):
        r = res["parsed"]
        total = ("did not finish" if r["total"] is None else
                 f"{r['total'][0]} passed, {r['total'][1]} failed")
        why = [w.replace("`", "'") for v in r["failed"].values() for _, w in v]
        out.append(f"- {lab} (PAPER_SCHEDULER={'unset' if name == 'default' else name}): "
                   f"{total}; failed experiment runs: {len(why)}; exit {res['rc']}; "
                   f"{res['seconds'] / 60:.1f} min" +
                   (f"; the first failure: `{why[0][:300]}`" if why else ""))
    out.append(f"\nValues are those paper.py prints per seed (3 significant digits); sd is the "
               f"sample standard deviation (n - 1); n is the number of seeds that gave the "
               f"metric as a finite number. p: Welch's two-sample t-test and the Mann-Whitney "
               f"U test (two-sided; with {a.seeds} seeds a side its smallest possible p is "
               f"{2 / math.comb(2 * a.seeds, a.seeds):.2g}). Check: the suite's verdict (a "
               f"check passes when every seed does) and, in brackets, how many seeds pass its "
               f"predicate on the printed values; `reported`: no check is named after the "
               f"metric (some are used by one). `picture` rows are the seed-1 montage checks, "
               f"1 = pass.\n")
    return out


def figure_heading(fig, runs, labs):
    """A figure's heading, its failed experiment runs, and its table's header."""
    out = [f"\n## Fig {fig}\n"]
    failed = [", ".join(f"seed {s}" for s, _ in r["failed"].get(fig, [])) for r in runs]
    if any(failed):
        out.append("Failed experiment runs: " + "; ".join(
            f"{lab}: {s or 'none'}" for lab, s in zip(labs, failed)) + "\n")
    out.append(f"| metric | {labs[0]} mean ± sd (n) | {labs[1]} mean ± sd (n) | Welch p | "
               f"Mann-Whitney p | check {labs[0]} | check {labs[1]} |")
    out.append("|---|---|---|---|---|---|---|")
    return out


def table_row(x, seeds):
    """One metric's row; a picture check's is its verdict under each run."""
    if x["metric"] == "picture":
        cells = [fmt(float(c)) if c is not None else "n/a" for c in x["checked"]]
        checks = [cell_check(c, None, seeds) for c in x["checked"]]
    else:
        cells = []
        for v in x["vals"]:
            m, sd = mean_sd(v)
            cells.append(f"{fmt(m)} ± {fmt(sd, 2)} ({len(v)})" if v else "n/a (0)")
        checks = [cell_check(c, k, seeds) for c, k in zip(x["checked"], x["seeds_ok"])]
    return (f"| {x['metric']} | {cells[0]} | {cells[1]} | {fmt_p(x['welch'], x['note'])} | "
            f"{fmt_p(x['mw'], x['note'])} | {checks[0]} | {checks[1]} |")


def write_report(a, names, labs, results, table, path):
    """Writes the report; returns (the rows with p < ALPHA, the rows tested)."""
    runs = [res["parsed"] for res in results]
    tested = [x for x in table if not math.isnan(x["welch"])]
    sig = significant(table)
    lines, fig = header(a, names, labs, results), None
    for x in table:
        if x["fig"] != fig:
            fig = x["fig"]
            lines += figure_heading(fig, runs, labs)
        lines.append(table_row(x, a.seeds))
    lines.append("\n## Summary\n\n" + summary(tested, sig))
    fails = sum(len(v) for r in runs for v in r["failed"].values())
    if fails:
        lines.append(f"\nFailed experiment runs: {fails} (listed per figure above). A failed "
                     f"run gives no values (n counts the others), and the suite fails every "
                     f"check of its figure.")
    lines.append("\nRaw output: " + ", ".join(f"`{os.path.basename(res['log'])}` ({lab})"
                                             for lab, res in zip(labs, results)) +
                 ", beside this file.")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return sig, tested


# ---- main --------------------------------------------------------------------------------

def arguments():
    ap = argparse.ArgumentParser(description="the paper's suite under two schedulers, compared")
    ap.add_argument("build")
    ap.add_argument("source")
    ap.add_argument("--full", action="store_true", help="the paper's scale")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=1,
                    help="paper.py's --first-seed: seeds the checks' thresholds were not set on")
    ap.add_argument("--only", default="", help="figures, e.g. 3a,4 (paper.py's --only)")
    ap.add_argument("--out", default="", help="the report (default "
                    "SOURCE/tests/experiments/report/SCHEDULERS.md)")
    ap.add_argument("--schedulers", default="serial,strips",
                    help="A,B: PAPER_SCHEDULER of the two runs (default: leave it unset)")
    ap.add_argument("--threads", type=int, default=0,
                    help="PAPER_THREADS for the schedulers other than serial")
    ap.add_argument("--jobs", type=int, default=1, choices=(1, 2),
                    help="suites run at once")
    a = ap.parse_args()
    a.build, a.source = os.path.abspath(a.build), os.path.abspath(a.source)
    a.out = os.path.abspath(a.out or os.path.join(a.source, "tests", "experiments", "report",
                                                  "SCHEDULERS.md"))
    names = [n.strip() for n in a.schedulers.split(",")]
    if len(names) != 2 or not all(names) or a.seeds < 1:
        ap.error("--schedulers takes two names, A,B; --seeds at least 1")
    return a, names


def main():
    a, names = arguments()
    labs = labels(names)
    stem = os.path.splitext(a.out)[0]
    os.makedirs(os.path.dirname(a.out), exist_ok=True)

    def one(i):
        lines, rc, secs = run_suite(labs[i], names[i], a)
        log = f"{stem}.{labs[i].replace('#', '-')}.log"
        with open(log, "w") as f:
            f.write("\n".join(lines) + "\n")
        return {"parsed": parse(lines), "rc": rc, "seconds": secs, "log": log}

    with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as pool:
        results = list(pool.map(one, range(2)))
    table = rows([res["parsed"] for res in results], paper_checks(a.source))
    sig, tested = write_report(a, names, labs, results, table, a.out)
    totals = [res["parsed"]["total"] for res in results]
    fails = [sum(len(v) for v in res["parsed"]["failed"].values()) for res in results]
    print(f"{labs[0]} vs {labs[1]}, {'full' if a.full else 'reduced'} scale, {a.seeds} seeds: "
          f"{len(tested)} metrics compared, {len(sig)} with p < {ALPHA}"
          + (f" ({', '.join(x['fig'] + '.' + x['metric'] for x in sig)})" if sig else "")
          + "; checks " + ", ".join(f"{lab} {t[0]}/{t[0] + t[1]}" if t else f"{lab} unfinished"
                                   for lab, t in zip(labs, totals))
          + "; failed experiment runs " + ", ".join(f"{lab} {n}" for lab, n in zip(labs, fails))
          + f"; wrote {a.out}", flush=True)
    return 0 if all(totals) else 1


if __name__ == "__main__":
    sys.exit(main())
