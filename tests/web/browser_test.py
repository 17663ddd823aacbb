"""browser_test.py - physarum-web's page in a real browser: Debian's headless Chromium
driven by Selenium (python3-selenium, chromium-driver), against the real daemon and
bridge (run from web_test.py, in a private namespace).

The page is used as a person would: its canvas is read back, and it is clicked, dragged,
right-clicked and typed into. What it did is checked in the daemon (physarum-ctl list,
get, status) and on STIMULI (LCM, through tests/integration/lcm_tap). A screenshot is
saved in BUILD/test-artifacts/.

perf=True measures instead: the latency from the daemon's publication of a frame to the
page drawing it (256 x 256 at 20 Hz, one browser), and the bridge's CPU with 5 browsers.
"""
import json
import math
import os
import statistics
import subprocess
import tempfile
import time

import harness

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys

CTL = None


def browser(tmp, width=1400, height=900):
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    # As root, with no network but loopback: no sandbox, nothing in the background.
    for a in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--window-size={width},{height}", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
              "--disable-extensions", "--disable-default-apps", "--force-device-scale-factor=1",
              f"--user-data-dir={tempfile.mkdtemp(dir=tmp)}"]:
        opts.add_argument(a)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)


def ctl(d, *args):
    p = subprocess.run([CTL, "--endpoint", d.endpoint, "--timeout", "5"] + list(args),
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, (args, p.stdout, p.stderr)
    return json.loads(p.stdout)


def wait(fn, timeout, what):
    end = time.time() + timeout
    while time.time() < end:
        v = fn()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError("timed out waiting for " + what)


class Page:
    def __init__(self, drv, lattice):
        self.drv = drv
        self.W, self.H = lattice
        self.canvas = drv.find_element(By.ID, "overlay")

    def js(self, script, *args):
        return self.drv.execute_script(script, *args)

    def geometry(self):
        """The canvas's size (CSS and backing pixels); the fit the page documents: the
        whole lattice, centred, as large as fits (view.js)."""
        g = self.js("const c = document.getElementById('flux'), r = c.getBoundingClientRect();"
                    "return [c.width, c.height, r.width, r.height];")
        cw, ch, rw, rh = g
        s = min(cw / self.W, ch / self.H)
        return {"cw": cw, "ch": ch, "k": cw / rw, "s": s, "ox": (cw - self.W * s) / 2,
                "oy": (ch - self.H * s) / 2, "rw": rw, "rh": rh}

    def cell_offset(self, x, y):
        """The offset from the canvas's centre (Selenium's origin) of lattice cell (x, y)."""
        g = self.geometry()
        px = ((x + 0.5) * g["s"] + g["ox"]) / g["k"]
        py = ((y + 0.5) * g["s"] + g["oy"]) / g["k"]
        return px - g["rw"] / 2, py - g["rh"] / 2

    def dark_mass(self):
        """The flux canvas read back: how much of it is dark, and where (lattice cells)."""
        r = self.js("""
            const c = document.getElementById('flux'), d = c.getContext('2d')
                .getImageData(0, 0, c.width, c.height).data;
            let m = 0, sx = 0, sy = 0, dark = 0;
            for (let y = 0; y < c.height; y++) for (let x = 0; x < c.width; x++) {
              const v = 255 - d[(y * c.width + x) * 4];
              if (v > 0) dark++;
              m += v; sx += v * x; sy += v * y;
            }
            return [m, sx, sy, dark];""")
        m, sx, sy, dark = r
        g = self.geometry()
        if not m:
            return 0, None
        return dark, ((sx / m + 0.5) - g["ox"]) / g["s"] - 0.5, ((sy / m + 0.5) - g["oy"]) / g["s"] - 0.5

    def click_cell(self, x, y):
        dx, dy = self.cell_offset(x, y)
        ActionChains(self.drv).move_to_element_with_offset(self.canvas, dx, dy).click().perform()

    def drag_cells(self, a, b, shift=False, steps=6):
        ch = ActionChains(self.drv)
        dx, dy = self.cell_offset(*a)
        ch.move_to_element_with_offset(self.canvas, dx, dy)
        if shift:
            ch.key_down(Keys.SHIFT)
        ch.click_and_hold()
        for i in range(1, steps + 1):
            t = i / steps
            ch.move_to_element_with_offset(self.canvas, *self.cell_offset(
                a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t))
        ch.release()
        if shift:
            ch.key_up(Keys.SHIFT)
        ch.perform()

    def right_click_cell(self, x, y):
        dx, dy = self.cell_offset(x, y)
        ActionChains(self.drv).move_to_element_with_offset(self.canvas, dx, dy).context_click().perform()

    def log_text(self):
        return self.drv.find_element(By.ID, "log").text


def stimuli(d):
    return ctl(d, "list")["stimuli"]


def new_stimulus(d, before, kind):
    ids = {s["stimulus"] for s in before}
    got = wait(lambda: [s for s in stimuli(d) if s["stimulus"] not in ids and s["kind"] == kind],
               5, "a new " + kind)
    assert len(got) == 1, got
    return got[0]


def open_page(drv, b, frames=3):
    drv.get(b.page_url)
    wait(lambda: drv.execute_script("return window.physarum && window.physarum.ready && "
                                    f"window.physarum.stats.frames >= {frames}"), 20, "frames drawn")


def run_checks(d, b, build):
    tap = harness.Tap(prefix=d.prefix, seconds=90)
    tmp = tempfile.mkdtemp()
    drv = browser(tmp)
    try:
        st = ctl(d, "status")
        open_page(drv, b)
        page = Page(drv, (st["width"], st["height"]))
        print("ok: the page loaded and drew frames")

        # Dark mass where the daemon says the blob is (paused, so both see one state).
        ctl(d, "pause")
        paused_step = ctl(d, "status")["step"]
        wait(lambda: page.js("return window.physarum.view.frame && "
                             "Number(window.physarum.view.frame.meta.sim_step)") == paused_step,
             10, "a frame of the paused step")
        dark, mx, my = page.dark_mass()
        blob = max(ctl(d, "blobs")["blobs"], key=lambda b_: b_["count"])
        g = page.geometry()
        assert dark > 0.005 * g["cw"] * g["ch"], f"the canvas is blank ({dark} dark pixels)"
        dist = math.hypot(mx - blob["cx"], my - blob["cy"])
        assert dist < 6, f"dark mass at ({mx:.1f}, {my:.1f}), blob at ({blob['cx']:.1f}, {blob['cy']:.1f})"
        print(f"ok: canvas not blank ({dark} dark pixels); its dark mass at ({mx:.1f}, {my:.1f}), "
              f"{dist:.1f} cells from blob {blob['id']}'s centroid ({blob['cx']:.1f}, {blob['cy']:.1f})")

        # Click: an attractant at the clicked cell, in the daemon and on STIMULI.
        cx, cy = int(blob["cx"]) + 45, int(blob["cy"]) - 10
        before = stimuli(d)
        mark = tap.mark()
        page.click_cell(cx, cy)
        s = new_stimulus(d, before, "attract")
        gx, gy = s["geometry"][0], s["geometry"][1]
        assert math.hypot(gx - cx, gy - cy) <= 2, (cx, cy, s)
        tap.wait_for("STIMULI", lambda m: any(i["id"] == s["stimulus"] and abs(i["x"] - cx) <= 2
                                              and abs(i["y"] - cy) <= 2 for i in m["items"]),
                     timeout=5, since=mark)
        wait(lambda: "attract at" in page.log_text() and "ok" in page.log_text(), 5, "the reply shown")
        print(f"ok: click at cell ({cx}, {cy}): attractant {s['stimulus']} at ({gx}, {gy}) in "
              "physarum-ctl list and on STIMULI; the reply shown")

        # Drag: a light rectangle.
        a, z = (int(blob["cx"]) - 40, int(blob["cy"]) - 30), (int(blob["cx"]) - 20, int(blob["cy"]) + 30)
        before = stimuli(d)
        page.drag_cells(a, z)
        light = new_stimulus(d, before, "light")
        lx, ly, lw, lh = light["geometry"][:4]
        assert light["shape"] == "rect" and abs(lx - a[0]) <= 2 and abs(ly - a[1]) <= 2 and \
            abs(lw - (z[0] - a[0] + 1)) <= 2 and abs(lh - (z[1] - a[1] + 1)) <= 2, light
        wait(lambda: page.js("return window.physarum.state.stimuli.some(s => s.id === %d)"
                             % light["stimulus"]), 5, "the light drawn")
        print(f"ok: drag ({a} to {z}): light rect {light['stimulus']} at ({lx}, {ly}) {lw}x{lh}")

        # Drag the light: it moves by the drag.
        mid = (lx + lw / 2, ly + lh / 2)
        page.drag_cells(mid, (mid[0] - 15, mid[1] + 10))
        moved = wait(lambda: [s_ for s_ in stimuli(d) if s_["stimulus"] == light["stimulus"] and
                              s_["geometry"][0] != lx], 5, "the light moved")[0]
        mx2, my2 = moved["geometry"][:2]
        assert abs(mx2 - (lx - 15)) <= 2 and abs(my2 - (ly + 10)) <= 2, moved
        print(f"ok: dragging the light moved it to ({mx2}, {my2})")

        # Shift-drag: a light disc.
        before = stimuli(d)
        c0 = (int(blob["cx"]), int(blob["cy"]) + 50)
        page.drag_cells(c0, (c0[0] + 8, c0[1]), shift=True)
        disc = new_stimulus(d, before, "light")
        dx_, dy_, r_ = disc["geometry"][0], disc["geometry"][1], disc["geometry"][4]
        assert disc["shape"] == "disc" and math.hypot(dx_ - c0[0], dy_ - c0[1]) <= 2 and \
            abs(r_ - 8) <= 2, disc
        print(f"ok: shift-drag: light disc at ({dx_}, {dy_}) r {r_}")

        # Right-click removes; an error shows the daemon's text.
        page.right_click_cell(dx_, dy_)
        wait(lambda: all(s_["stimulus"] != disc["stimulus"] for s_ in stimuli(d)), 5, "the disc removed")
        page.js("document.getElementById('step-n').value = '1000000';")
        ctl(d, "resume")
        drv.find_element(By.ID, "step").click()
        err = wait(lambda: drv.find_element(By.ID, "error").is_displayed() and
                   drv.find_element(By.ID, "error").text, 5, "the error banner")
        assert "bad_state" in err or "limit_exceeded" in err, err
        print(f"ok: right-click removed the disc; a refused step shows the daemon's error: {err!r}")

        # The pID slider: the daemon's range, and get pID follows it.
        before_pid = ctl(d, "get", "pID")["value"]
        rng = drv.find_element(By.CSS_SELECTOR, ".param input[type=range][data-param=pID]")
        shown = drv.find_element(By.XPATH, "//input[@type='range'][@data-param='pID']/..").text
        assert "[0, 1]" in shown, shown
        for _ in range(30):  # the keyboard moves a slider by its step: 30 of 1000
            rng.send_keys(Keys.ARROW_RIGHT)
        want = float(drv.find_element(By.CSS_SELECTOR, "input[type=number][data-param=pID]")
                     .get_attribute("value"))
        got = wait(lambda: (lambda v: v if abs(v - before_pid) > 1e-9 and abs(v - want) < 1e-6 else None)(
            ctl(d, "get", "pID")["value"]), 5, "get pID to change")
        print(f"ok: the pID slider (range [0, 1] from the daemon) moved: get pID {before_pid} -> {got}")

        # Pause: the step stops.
        drv.find_element(By.ID, "pause").click()
        wait(lambda: ctl(d, "status")["mode"] == "paused", 5, "paused")
        s1 = ctl(d, "status")["step"]
        time.sleep(0.6)
        s2 = ctl(d, "status")["step"]
        assert s1 == s2, (s1, s2)
        wait(lambda: drv.find_element(By.ID, "st-mode").text == "paused", 5, "the status bar")
        print(f"ok: Pause: the step stays at {s1}; the status bar says paused")
        drv.find_element(By.ID, "resume").click()
        wait(lambda: ctl(d, "status")["mode"] == "running", 5, "running again")

        # Forged BLOBS (anyone on the group may send them): new ids in each at a step far
        # ahead, then one id at one step again and again. The trails stay bounded (they
        # grew to 39,169 in 10 s, and one trail without end), and the daemon's own, at
        # steps behind the forged one, start again.
        got = page.js("""
            const P = window.physarum, blob = (id) => ({id, cx: 10, cy: 10, count: 30,
                area: 30, vx: 0, vy: 0});
            for (let k = 0; k < 40; k++)
              P.onBlobs({step: 1e15, nblobs: 256,
                         blobs: Array.from({length: 256}, (_, i) => blob(1e6 + k * 256 + i))});
            const ids = P.state.trails.size;
            for (let k = 0; k < 2100; k++) P.onBlobs({step: 1e15, nblobs: 1, blobs: [blob(1e6)]});
            return [ids, P.state.trails.get(1e6) ? P.state.trails.get(1e6).length : 0];""")
        assert got[0] <= 512 and 0 < got[1] <= 2048, got
        wait(lambda: page.js("const t = window.physarum.state.trails; return t.size > 0 && "
                             "[...t.keys()].every(id => id < 1e6)"), 5, "the daemon's own trails")
        print(f"ok: forged BLOBS of 10,240 new ids: {got[0]} trails kept; one id 2,100 times at "
              f"one step: {got[1]} points; the daemon's own trails came back")

        time.sleep(1.5)  # some trajectory and plots for the picture
        art = os.path.join(build, "test-artifacts")
        os.makedirs(art, exist_ok=True)
        shot = os.path.join(art, "physarum-web.png")
        drv.save_screenshot(shot)
        print("ok: screenshot " + shot)
    finally:
        drv.quit()
        tap.stop()


def run_perf(d, Bridge, build, source):
    """Latency at 256 x 256, 20 Hz (one browser), then the bridge's CPU with 5 browsers."""
    tmp = tempfile.mkdtemp()
    b = Bridge(d, port=8095)
    drv = browser(tmp)
    try:
        open_page(drv, b, frames=20)
        drv.execute_script("window.physarum.stats.latencies.length = 0;")
        time.sleep(15)
        lat = drv.execute_script("return window.physarum.stats.latencies.slice();")
        parts = drv.execute_script("const s = window.physarum.stats; "
                                   "return [s.toBridge.slice(), s.toPage.slice()];")
        size = drv.execute_script("const f = window.physarum.view.frame; return [f.w, f.h, f.ds];")
    finally:
        drv.quit()
    lat.sort()
    q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))]
    med = lambda a: statistics.median(a) if a else float("nan")
    print(f"latency publication -> drawn, {size[0]}x{size[1]} (downsample {size[2]}), "
          f"{len(lat)} frames in 15 s: median {q(0.5):.1f} ms, p95 {q(0.95):.1f} ms, "
          f"max {lat[-1]:.1f} ms (median daemon -> bridge {med(parts[0]):.1f} ms, "
          f"bridge -> drawn {med(parts[1]):.1f} ms)")
    drivers = []
    try:
        for _ in range(5):
            drivers.append(browser(tmp, 900, 700))
            open_page(drivers[-1], b, frames=5)
        c0, t0 = b.cpu_s(), time.time()
        time.sleep(20)
        c1, t1 = b.cpu_s(), time.time()
        frames = [x.execute_script("return window.physarum.stats.frames") for x in drivers]
    finally:
        for x in drivers:
            x.quit()
    print(f"bridge CPU with 5 browsers at 20 Hz: {100 * (c1 - c0) / (t1 - t0):.1f}% of one core "
          f"over {t1 - t0:.0f} s (frames drawn per browser so far: {frames})")
    b.stop()


def run(d, Bridge, build, source, perf=False):
    global CTL
    CTL = os.path.join(build, "clients", "physarum-ctl")
    harness.LCM_TAP = os.path.join(build, "tests", "lcm_tap")
    if perf:
        run_perf(d, Bridge, build, source)
        return
    b = Bridge(d)
    run_checks(d, b, build)
    b.stop()
