#!/usr/bin/python3
"""web_test.py - physarum-web against the real daemon, with real clients: the npm
@foxglove/ws-protocol client under node (tests/web/fox.js) and headless Chromium
through Selenium (browser_test.py).

Run inside a private network namespace (tests/integration/netns_run.sh):
    web_test.py BUILD_DIR SOURCE_DIR MODE
MODE: client, hostile, admission, load, browser, perf (perf prints figures; README
"physarum-web" gives its command).
"""
import json
import os
import re
import signal
import subprocess
import sys
import time

BUILD, SOURCE, MODE = sys.argv[1:4]
sys.path.insert(0, os.path.join(SOURCE, "tests", "integration"))
import harness  # noqa: E402

WEB = os.path.join(BUILD, "clients", "web", "physarum-web")
FOX = os.path.join(SOURCE, "tests", "web", "fox.js")
NODE_DIR = os.path.join(BUILD, "tests", "web")
harness.setup(os.path.join(BUILD, "server", "physarumd"))


def default_config(**telemetry):
    with open(os.path.join(SOURCE, "configs", "default.json")) as f:
        cfg = json.load(f)
    cfg["telemetry"].update(telemetry)
    return cfg


class Bridge:
    """A physarum-web for daemon d; url is what it printed, with its token."""

    def __init__(self, d, *args, port=8088):
        self.port = port
        self.err = open(os.path.join(d.tmp.name, f"web{port}.err"), "w+")
        self.proc = subprocess.Popen(
            [WEB, "--listen", f"127.0.0.1:{port}", "--endpoint", d.endpoint, "--prefix", d.prefix,
             "--lcm-url", harness.LCM_URL] + list(args),
            stdout=subprocess.PIPE, stderr=self.err, text=True)
        self.out = []
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError("physarum-web did not start: " + self.stderr())
            self.out.append(line)
            m = re.search(r"open (http://\S+)", line)
            if m:
                self.page_url = m.group(1)
                self.token = self.page_url.split("token=")[1]
                self.url = f"ws://127.0.0.1:{port}/?token={self.token}"
            if "Foxglove:" in line:
                return

    def stderr(self):
        self.err.flush()
        self.err.seek(0)
        return self.err.read()

    def rss_kib(self):
        with open(f"/proc/{self.proc.pid}/status") as f:
            return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))

    def cpu_s(self):
        with open(f"/proc/{self.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self):
        """SIGTERM; the bridge must exit 0 by itself, and have printed its token once."""
        assert self.proc.poll() is None, "physarum-web died: " + self.stderr()
        self.proc.send_signal(signal.SIGTERM)
        rest, _ = self.proc.communicate(timeout=10)
        assert self.proc.returncode == 0, f"exit {self.proc.returncode}: {self.stderr()}"
        printed = "".join(self.out) + rest
        assert printed.count(self.token) == 2, "the token is printed once, with each URL: " + printed
        assert self.token not in self.stderr(), "the token never goes to the log"


def npm_setup():
    """@foxglove/ws-protocol and ws into the build tree (what .ci/setup does)."""
    if not os.path.isdir(os.path.join(NODE_DIR, "node_modules", "@foxglove", "ws-protocol")):
        # Inside the test's namespace there is no network: fail in seconds, not at ctest's
        # timeout, when .ci/setup (or npm_setup.sh BUILD) has not installed them.
        subprocess.run(["bash", os.path.join(SOURCE, "tests", "web", "npm_setup.sh"), BUILD],
                       check=True, timeout=30)


def fox(*args, timeout=120):
    env = dict(os.environ, NODE_PATH=os.path.join(NODE_DIR, "node_modules"))
    p = subprocess.run(["node", FOX] + [str(a) for a in args], capture_output=True, text=True,
                       timeout=timeout, env=env)
    sys.stdout.write(p.stdout)
    assert p.returncode == 0, f"fox.js {args[0]} failed: {p.stderr}{p.stdout[-2000:]}"
    return p.stdout


def run_client(d):
    b = Bridge(d)
    fox("client", b.url)
    b.stop()


def run_hostile(d):
    b = Bridge(d)
    fox("hostile", b.url)
    assert b.proc.poll() is None
    b.stop()


def run_admission(d):
    b = Bridge(d)
    fox("admission", b.url)
    err = b.stderr()
    assert "origin 'http://evil.example' is not allowed" in err, err
    assert "no token, or a wrong one" in err, err
    b.stop()
    ro = Bridge(d, "--read-only", port=8089)
    fox("readonly", ro.url)
    ro.stop()
    full = Bridge(d, "--max-clients", "3", port=8090)
    fox("full", full.url, 3)
    full.stop()
    # Not loopback (in this namespace every address is this test's): a loud warning.
    wide = subprocess.Popen([WEB, "--listen", "0.0.0.0:8091", "--endpoint", d.endpoint,
                             "--lcm-url", harness.LCM_URL], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines = [wide.stdout.readline() for _ in range(3)]
    wide.send_signal(signal.SIGTERM)
    out, err = wide.communicate(timeout=10)
    assert "open http://0.0.0.0:8091/?token=" in "".join(lines), lines
    assert err.count("WARNING") >= 3 and "NOT loopback" in err, err
    print("ok: --listen 0.0.0.0: served, with a loud warning")
    for bad, why in [(["--listen", "127.0.0.1"], "HOST:PORT"), (["--listen", "host:80"], "numeric"),
                     (["--key", "k"], "both --server-key and --key"), (["--bogus"], "unknown option")]:
        p = subprocess.run([WEB] + bad, capture_output=True, text=True, timeout=10)
        assert p.returncode == 2 and why in p.stderr, (bad, p.returncode, p.stderr)
    print("ok: bad options exit 2 naming the option")
    http_checks()


def http_checks():
    """The page over plain HTTP: its assets, JavaScript as JavaScript, no CDN, the CSP."""
    import http.client
    ro = subprocess.Popen([WEB, "--listen", "127.0.0.1:8092", "--lcm-url", harness.LCM_URL],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for _ in range(3):
        ro.stdout.readline()
    try:
        page = os.path.join(SOURCE, "clients", "web", "page")
        for name in sorted(os.listdir(page)):
            c = http.client.HTTPConnection("127.0.0.1", 8092, timeout=5)
            c.request("GET", "/" + name)
            r = c.getresponse()
            body = r.read()
            assert r.status == 200, (name, r.status)
            with open(os.path.join(page, name), "rb") as f:
                assert body == f.read(), name
            if name.endswith(".js"):
                assert "javascript" in r.getheader("content-type"), r.getheader("content-type")
                assert not re.search(rb"(import|from)\s*['\"]https?:", body), name + " imports a URL"
            if name.endswith(".html"):
                csp = r.getheader("content-security-policy") or ""
                assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp, csp
                assert not re.search(rb"(src|href)=\"https?:", body), name + " loads a URL"
        c = http.client.HTTPConnection("127.0.0.1", 8092, timeout=5)
        c.request("GET", "/../../../etc/passwd")
        r = c.getresponse()
        assert r.status in (400, 403, 404) and b"root:" not in r.read(), r.status
        print(f"ok: the page's {len(os.listdir(page))} files served as they are, with the CSP")
    finally:
        ro.send_signal(signal.SIGTERM)
        ro.wait(10)


def run_load(d, clients=20, seconds=8, hz=20):
    """20 clients, one of which never reads. Each reader must get the frames the daemon
    published meanwhile (counted on LCM by lcm_tap), the non-reader's queue stays small,
    and the bridge's memory does not grow."""
    harness.LCM_TAP = os.path.join(BUILD, "tests", "lcm_tap")
    tap = harness.Tap(prefix=d.prefix, seconds=60)
    b = Bridge(d)
    env = dict(os.environ, NODE_PATH=os.path.join(NODE_DIR, "node_modules"))
    p = subprocess.Popen(["node", FOX, "load", b.url, str(clients), str(seconds)],
                         stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout.readline().strip() == "ready"
    rss, marks = [], {}
    import threading

    def read():
        for line in p.stdout:
            if line.strip() in ("start", "end"):
                marks[line.strip()] = tap.mark()
            else:
                marks["out"] = line

    t = threading.Thread(target=read, daemon=True)
    t.start()
    while p.poll() is None:
        rss.append(b.rss_kib())
        time.sleep(0.25)
    t.join(5)
    tap.stop()
    assert p.returncode == 0 and "out" in marks, marks
    with tap.lock:
        published = sum(1 for m in tap.lines[marks["start"]:marks["end"]]
                        if m["channel"] == d.prefix + "FLUX")
    result = json.loads(marks["out"])
    got, bridge = result["flux"], result["bridge"]
    print(f"flux frames per client in {seconds} s at {hz} Hz: {got}; published meanwhile: "
          f"{published}")
    print(f"bridge RSS: first {rss[0]} KiB, max {max(rss)} KiB, last {rss[-1]} KiB; "
          f"bridge says: {bridge}")
    sanitized = bool(os.environ.get("PHYSARUM_SOAK_RSS_REPORT_ONLY"))
    if not sanitized:  # under ASan the daemon itself publishes fewer
        assert published >= 0.8 * hz * seconds, f"the daemon published {published} frames"
    slow = [n for n in got[1:] if n < 0.9 * published - 2]
    assert not slow, f"readers got fewer than 90% of the {published} frames published: {got}"
    assert got[0] < published / 2, f"the client that never reads was not held back: {got[0]}"
    assert bridge["browsers"] == clients and bridge["dropped"] > 0, bridge
    # the largest queue, the non-reader's: its newest frame and a few small messages
    assert bridge["queued_bytes_max"] < 1 << 20, bridge
    # Bounded: the non-reader costs at most its queue, nothing that grows with time.
    if sanitized:  # ASan's quarantine grows it by design
        print("RSS reported, not judged (PHYSARUM_SOAK_RSS_REPORT_ONLY)")
    else:
        assert max(rss) < 96 * 1024, f"RSS {max(rss)} KiB"
        # after the first 2 s (the kernel's buffers of the non-reader fill meanwhile)
        assert max(rss) - rss[8] < 5 * 1024, f"RSS grew from {rss[8]} to {max(rss)} KiB"
    print(f"ok: {clients - 1} readers got the frames published, the non-reader dropped "
          "alone, RSS bounded")
    b.stop()


def main():
    npm_setup() if MODE in ("client", "hostile", "admission", "load") else None
    hz = {"load": 20, "perf": 20, "browser": 10}.get(MODE, 5)
    cfg = default_config(frame_hz=hz)
    if MODE == "perf":  # README "physarum-web": 256 x 256 frames, whole (downsample 1)
        cfg["arena"] = {"width": 256, "height": 256}
        cfg["setup"] = [{"cmd": "add_walls", "x": 0, "y": 0, "w": 256, "h": 16},
                        {"cmd": "add_walls", "x": 0, "y": 240, "w": 256, "h": 16},
                        {"cmd": "add_walls", "x": 0, "y": 16, "w": 16, "h": 224},
                        {"cmd": "add_walls", "x": 240, "y": 16, "w": 16, "h": 224},
                        {"cmd": "add_blob", "x": 128, "y": 128, "n": 3000}]
        cfg["telemetry"]["frame_max_bytes"] = 70000
    d = harness.Daemon(config=cfg)
    try:
        if MODE == "browser" or MODE == "perf":
            sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
            import browser_test
            browser_test.run(d, Bridge, BUILD, SOURCE, perf=MODE == "perf")
        else:
            {"client": run_client, "hostile": run_hostile, "admission": run_admission,
             "load": run_load}[MODE](d)
    finally:
        d.stop()
    print(f"web {MODE}: passed")


if __name__ == "__main__":
    main()
