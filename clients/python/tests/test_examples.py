"""test_examples.py - the examples of clients/python/examples keep working: steer.py arrives
within its step budget on three seeds (and pulling on one), sweep.py prints the same
table twice over ten seeds, and the notebook runs headless (jupyter nbconvert --execute)
with its pictures."""
import json
import math
import os
import subprocess
import sys
import tempfile

import pytest

from conftest import LCM_URL, SOURCE

EXAMPLES = os.path.join(SOURCE, "clients", "python", "examples")
BUDGET = 1500  # steps; push arrives in 440 to 520 on seeds 1 to 3 (README)


def example(name, *args, env=None, timeout=120):
    p = subprocess.run([sys.executable, os.path.join(EXAMPLES, name)] + list(args),
                       capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, **(env or {})))
    return p.returncode, p.stdout, p.stderr


@pytest.mark.parametrize("seed,strategy", [(1, "push"), (2, "push"), (3, "push"), (1, "pull")])
def test_steer_arrives_within_its_budget(daemon, seed, strategy):
    d = daemon(None, args=("--seed", str(seed), "--rate", "500"), prefix="EX_")
    rc, out, err = example("steer.py", "--endpoint", d.endpoint, "--prefix", "EX_",
                           "--lcm-url", LCM_URL,
                           "--goal", "180,120", "--strategy", strategy,
                           "--budget", str(BUDGET))
    summary = json.loads(out.strip().splitlines()[-1])
    print(seed, strategy, summary)
    assert rc == 0 and summary["result"] == "arrived", (summary, err[-2000:])
    assert summary["steps"] <= BUDGET
    b = max(d.call(cmd="blobs")["blobs"], key=lambda b: b["count"])
    assert math.hypot(b["cx"] - 180, b["cy"] - 120) < 14  # the daemon agrees, give or take
    assert d.call(cmd="list")["stimuli"] == []  # it took its light away


def test_steer_says_when_no_telemetry_comes(daemon):
    d = daemon(None, args=("--mode", "paused"), prefix="EX_")
    rc, out, _ = example("steer.py", "--endpoint", d.endpoint, "--prefix", "EX_", "--wait", "1")
    assert rc == 1 and "no EX_BLOBS" in json.loads(out.strip().splitlines()[-1])["result"]


def test_sweep_over_ten_seeds_is_deterministic(daemon):
    d = daemon(None, args=("--mode", "lockstep", "--no-telemetry"))
    runs = []
    for seeds in ("10", "3"):  # the first three seeds again: the same steps
        rc, out, err = example("sweep.py", "--endpoint", d.endpoint, "--json", "--seeds", seeds)
        assert rc == 0, err
        runs.append(json.loads(out.strip().splitlines()[-1]))
    print(out)
    table = runs[0]
    assert {w: v[:3] for w, v in table.items()} == runs[1]
    assert all(len(v) == 10 and None not in v for v in table.values())
    mean = {float(w): sum(v) / len(v) for w, v in table.items()}
    assert mean[0.2] < mean[0.8]  # a weaker light (higher weight) holds the blob longer
    assert "seed" in out and "mean" in out


def test_the_notebook_runs_headless(daemon):
    d = daemon(None, args=("--rate", "300"), prefix="NB_")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "live.out.ipynb")
        p = subprocess.run(["/usr/bin/jupyter-nbconvert", "--to", "notebook", "--execute",
                            os.path.join(EXAMPLES, "live.ipynb"), "--output", out,
                            "--ExecutePreprocessor.timeout=60"],
                           capture_output=True, text=True, timeout=180,
                           env=dict(os.environ, PHYSARUM_ENDPOINT=d.endpoint,
                                    PHYSARUM_PREFIX="NB_", PHYSARUM_LCM_URL=LCM_URL,
                                    PHYSARUM_SECONDS="3",
                                    PYDEVD_DISABLE_FILE_VALIDATION="1"))
        assert p.returncode == 0, p.stderr[-3000:]
        with open(out) as f:
            nb = json.load(f)
    outputs = [o for c in nb["cells"] if c["cell_type"] == "code" for o in c["outputs"]]
    assert not [o for o in outputs if o["output_type"] == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    text = "".join("".join(o.get("text", "")) for o in outputs)
    assert len(images) >= 3, text  # the live frame, the montage, the track
    frames = int(text.split(" frames,")[0].split()[-1])
    assert frames >= 5 and "uint8" in text and "Row(step=" in text
