#!/usr/bin/env python3
"""The setup page end to end in a real headless browser (issue 15 item 3).

Renders the commissioning cell with a person (monitor-make-commissioning), commissions it the
documented way (--learn-background fits the floor, --locate-hazard-marker writes the hazard),
gives it a disc and a box zone, starts `headloc-monitor --setup` on 127.0.0.1 (a free port), and
drives Debian's chromium through the DevTools protocol (python3-websocket): loads the page, checks
that the image, the bird's-eye map, every zone and the person are drawn (the map's pixel under the
person is the person's colour), drags the warning disc's edge and the stop box with mouse events,
checks a save without the token is refused (401), clicks "Save zones", and reads the config file
back: the disc grew and the box moved by the dragged distance (to the centimetre the page snaps
to), CONFIG.bak is the previous file, the event log has "zones_saved", and the file still starts.

The coverage map (issue 15 item 5) on the page: the layer is drawn (a map pixel over a cell out of
the cameras' view has the out-of-view tint, a seen one not, and none with the layer off), the
page's unseen share of the stop zone equals `headloc-monitor --print-coverage`'s; the stop box,
8% out of view at 1.0 m at first (saved with the config's coverage.warn_only only, and the page
says so), is pulled in by its corner until it is seen while it still passes ISO 13855; saved;
then without coverage.warn_only `--print-coverage` passes and the monitor runs the replay to the
end (exit 0): the documented path ends in a config the monitor accepts.

Exit 0: passed; 77: skipped (no chromium or no python3-websocket: scripts/install-deps.sh installs
both); anything else: failed. Every wait is bounded and every process it starts is killed on exit.

  tests/monitor/setup_browser_test.py --build build [--screenshots docs/images] [--keep DIR]
"""
import argparse
import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

SKIP = 77
DEADLINE_S = 150  # the whole test, whatever happens
WINDOW = (1680, 940)

# The cell's zones (floor metres around the hazard's floor point): a warning disc, a slow disc
# and a stop box; ISO 13855 with a 100 ms stopping time gives S = 1.202 m, which the box's
# nearest side (1.4 m) passes before and after the drags below. Dynamic separation is on (no PLC:
# the robot's maximum speed), so the page also draws S_p.
ZONES = """zones:
  - {name: approach, kind: warning, distance_m: 3.0}
  - {name: near, kind: slow, distance_m: 2.2}
  - {name: danger, kind: stop, box: {x: [-1.4, 1.4], y: [-1.4, 1.4]}}
iso13855: {machine_stop_time_ms: 100}
separation: {reaction_time_s: 0.25, stopping_time_s: 0.3, stopping_distance_m: 0.25,
             robot_max_speed_mps: 1.5, speed_timeout_s: 0.2}
coverage: {warn_only: true}   # 8% of the stop box is right of the image's edge (coverage.h)
"""
WARN_ONLY_LINE = "coverage: {warn_only: true}"
# The robot (and the marker at its base) where the tests' cell has it: 0.8 m right of the camera,
# where the right image edge cuts into the stop zone (monitor-make-commissioning's default, 0.4,
# has the stop zone in view).
ROBOT_XY = "0.8,3.6"
DISC_DRAG_M = 0.3  # the warning disc's edge, outwards along +x
BOX_DRAG_M = 0.12  # the stop box, along +x (its nearest side then 1.28 m > S)
# Then the box's corner nearest the camera on its right, (x1, y0), pulled in to about these: the
# cells of x 1.25 and y -1.35 (centres) out, so 4.4% of it is not seen at 1.0 m (5% allowed),
# its reach min(1.28, x1, -y0) still >= S = 1.202 m. The drag moves by whole client pixels
# (1.5-2 cm here), snapped to the centimetre: the test checks the landing is in these windows.
CORNER_TARGET = (1.225, -1.28)
CORNER_X1_WINDOW = (1.21, 1.245)  # >= S + 1 cm, < 1.25 (the next column of cells)
CORNER_Y0_WINDOW = (-1.345, -1.21)


class Failure(Exception):
    pass


def check(condition, message):
    if not condition:
        raise Failure(message)


def run(cmd, **kw):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                       timeout=60, **kw)
    if r.returncode != 0:
        raise Failure("%s: exit %d\n%s" % (" ".join(cmd), r.returncode, r.stdout[-3000:]))
    return r.stdout


class Processes:
    """Every process started here, killed (its whole session) on exit."""

    def __init__(self):
        self.procs = []

    def start(self, cmd, **kw):
        p = subprocess.Popen(cmd, start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def stop_all(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in reversed(self.procs):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)


def read_until(path, pattern, timeout_s, proc):
    """Waits for a line matching pattern in a growing file; returns the match."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with open(path, errors="replace") as f:
            m = re.search(pattern, f.read())
        if m:
            return m
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    with open(path, errors="replace") as f:
        text = f.read()
    raise Failure("no %r within %d s (exit %s):\n%s" % (pattern, timeout_s, proc.poll(), text[-3000:]))


class DevTools:
    """A page target of chromium driven over its DevTools websocket."""

    def __init__(self, websocket, browser_url):
        self.ws_module = websocket
        browser = websocket.create_connection(browser_url, timeout=20, suppress_origin=True)
        self.browser, self.next_id = browser, 0
        target = self._call(browser, "Target.createTarget", {"url": "about:blank"})["targetId"]
        page_url = re.sub(r"/devtools/browser/.*", "/devtools/page/" + target, browser_url)
        self.page = websocket.create_connection(page_url, timeout=20, suppress_origin=True)
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": WINDOW[0], "height": WINDOW[1], "deviceScaleFactor": 1,
                   "mobile": False})
        self.console = []

    def _call(self, ws, method, params=None):
        self.next_id += 1
        ws.send(json.dumps({"id": self.next_id, "method": method, "params": params or {}}))
        while True:
            message = json.loads(ws.recv())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise Failure("%s: %s" % (method, message["error"]))
                return message.get("result", {})
            if message.get("method") == "Runtime.consoleAPICalled":
                self.console.append(" ".join(str(a.get("value", a.get("description", "")))
                                             for a in message["params"]["args"]))
            if message.get("method") == "Runtime.exceptionThrown":
                self.console.append("exception: " + json.dumps(message["params"])[:500])

    def call(self, method, params=None):
        return self._call(self.page, method, params)

    def evaluate(self, expression):
        r = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                           "awaitPromise": True})
        if "exceptionDetails" in r:
            raise Failure("%s: %s" % (expression, r["exceptionDetails"]))
        return r["result"].get("value")

    def wait_for(self, expression, timeout_s, what):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.evaluate(expression):
                return
            time.sleep(0.1)
        texts = self.evaluate("['validation', 'status', 'hazard-status'].map((id) => id + ': ' +"
                              " document.getElementById(id).textContent).join('; ')")
        raise Failure("the page did not show %s within %d s (%s; console: %s)" %
                      (what, timeout_s, texts, self.console[-10:]))

    def mouse(self, kind, x, y, buttons):
        self.call("Input.dispatchMouseEvent",
                  {"type": kind, "x": x, "y": y, "button": "left", "buttons": buttons,
                   "clickCount": 1 if kind != "mouseMoved" else 0})

    def drag(self, start, end, steps=8):
        self.mouse("mouseMoved", start[0], start[1], 0)
        self.mouse("mousePressed", start[0], start[1], 1)
        for i in range(1, steps + 1):
            t = i / steps
            self.mouse("mouseMoved", start[0] + (end[0] - start[0]) * t,
                       start[1] + (end[1] - start[1]) * t, 1)
        self.mouse("mouseReleased", end[0], end[1], 0)

    def click(self, selector):
        box = self.evaluate("(() => { const e = document.querySelector(%s);"
                            " e.scrollIntoView({block: 'center'});"
                            " const r = e.getBoundingClientRect();"
                            " return [r.left + r.width / 2, r.top + r.height / 2]; })()"
                            % json.dumps(selector))
        self.mouse("mouseMoved", box[0], box[1], 0)
        self.mouse("mousePressed", box[0], box[1], 1)
        self.mouse("mouseReleased", box[0], box[1], 0)

    def screenshot(self, path, clip=None, scale=1.0):
        params = {"format": "png"}
        if clip:
            params["clip"] = dict(clip, scale=scale)
        data = self.call("Page.captureScreenshot", params)["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        for ws in (self.page, self.browser):
            try:
                ws.close()
            except Exception:  # noqa: BLE001 (closing a socket that is gone)
                pass


def post(url, body, token=None):
    request = urllib.request.Request(url, data=body.encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    if token:
        request.add_header("Authorization", "Bearer " + token)
    try:
        with urllib.request.urlopen(request, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def zone(config_text, name):
    for line in config_text.splitlines():
        if '"%s"' % name in line or "name: %s," % name in line:
            return line
    raise Failure("no zone %s in the config:\n%s" % (name, config_text))


def numbers(line):
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line.split("kind:")[1])]


def printed_coverage(out, zone_name):
    """From `headloc-monitor --print-coverage`'s output: the zone's cells, its unseen percentage at
    1.0 m and the verdict line."""
    m = re.search(r"zone '%s' \((\d+) cells\): not seen [\d.]+%% at 0\.3 m, ([\d.]+)%% at 1\.0 m"
                  % re.escape(zone_name), out)
    check(m, "no coverage line for %s in:\n%s" % (zone_name, out))
    verdict = re.search(r"^coverage check: .*$", out, re.M)
    check(verdict, "no coverage check line in:\n%s" % out)
    return int(m.group(1)), float(m.group(2)), verdict.group(0)


def map_pixel(dev, row, col):
    return dev.evaluate("(() => { const [u, v] = headlocSetup.coverageCellOnMap(%d, %d);"
                        " return Array.from(document.getElementById('map').getContext('2d')"
                        ".getImageData(Math.round(u), Math.round(v), 1, 1).data); })()"
                        % (row, col))


def blue_tint(rgb):  # the out-of-view tint rgb(40, 80, 255) at 0.75 over the map
    return rgb[2] > 150 and rgb[2] - rgb[0] > 80 and rgb[2] - rgb[1] > 60


def clear_cells(cov, h, code, min_distance_m):
    """Cells of code at height index h, all 8 neighbours the same, farther than min_distance_m
    from the hazard (outside every zone, so no zone's fill or outline is over them) and off the
    map's 1 m grid lines."""
    rows, c = cov["views"][h], cov["cell_m"]
    for r in range(1, cov["rows"] - 1):
        for col in range(1, cov["cols"] - 1):
            if any(rows[r + i][col + j] != code for i in (-1, 0, 1) for j in (-1, 0, 1)):
                continue
            x = cov["x0_m"] + (col + 0.5) * c
            y = cov["y0_m"] + (r + 0.5) * c
            if (x * x + y * y) ** 0.5 < min_distance_m:
                continue
            if min(abs(x - round(x)), abs(y - round(y))) < 0.1:
                continue
            yield r, col


def test(args, procs, tmp):
    import websocket  # python3-websocket (checked in main)
    # The browser first (it starts while the cell is made): its own profile in tmp, its DevTools
    # on loopback, nothing loaded but the monitor's page.
    profile = os.path.join(tmp, "chromium-profile")
    browser_err = os.path.join(tmp, "chromium.err")
    flags = ["--headless=new", "--remote-debugging-port=0", "--remote-debugging-address=127.0.0.1",
             "--user-data-dir=" + profile, "--no-first-run", "--no-default-browser-check",
             "--disable-gpu", "--disable-dev-shm-usage", "--disable-extensions",
             "--disable-background-networking", "--disable-sync", "--mute-audio",
             "--window-size=%d,%d" % WINDOW, "about:blank"]
    if os.geteuid() == 0:
        flags.insert(0, "--no-sandbox")  # chromium refuses to run as root with its sandbox
    # Chromium makes its singleton socket in a directory of its own under TMPDIR, whatever the
    # profile: inside tmp, it goes with tmp (under /tmp it stayed behind after every run).
    env = dict(os.environ, TMPDIR=tmp)
    with open(browser_err, "w") as err:
        procs.start([args.chromium] + flags, stdout=subprocess.DEVNULL, stderr=err, env=env)
    browser = procs.procs[-1]
    bindir = os.path.join(args.build, "bin")
    monitor = os.path.join(bindir, "headloc-monitor")
    cell = os.path.join(tmp, "cell")
    run([os.path.join(bindir, "monitor-make-commissioning"), "--out", cell, "--frames", "3",
         "--person-frames", "4", "--person-xy", "-1.3,3.4", "--robot-xy", ROBOT_XY])
    config = os.path.join(cell, "cell.yml")
    run([monitor, "--config", config, "--replay", os.path.join(cell, "replay"),
         "--learn-background"])
    run([monitor, "--config", config, "--replay", os.path.join(cell, "replay"),
         "--locate-hazard-marker", "7", "--marker-frames", "2"])
    with open(config) as f:
        text = f.read()
    text = re.sub(r"zones:\n(  - .*\n)+", ZONES, text)
    with open(config, "w") as f:
        f.write(text)
    before = text
    # --print-coverage of the cell as it is, beside the monitor's start (it reads the files only).
    printing = procs.start([monitor, "--config", config, "--print-coverage"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    # The monitor with the setup page on a free loopback port; it stays up after the replay.
    events = os.path.join(cell, "events.jsonl")
    out_path, err_path = os.path.join(tmp, "monitor.out"), os.path.join(tmp, "monitor.err")
    with open(out_path, "w") as out, open(err_path, "w") as err:
        mon = procs.start([monitor, "--config", config, "--replay", os.path.join(cell, "people"),
                           "--replay-rate", "5", "--setup", "--view-port", "0",
                           "--events", events], stdout=out, stderr=err)
    port = int(read_until(out_path, r"setup page: http://127\.0\.0\.1:(\d+)/setup/", 30, mon)
               .group(1))
    token = read_until(err_path, r"setup page write token: ([0-9a-f]{32})", 5, mon).group(1)
    base = "http://127.0.0.1:%d/setup/" % port

    # Writes without the token are refused before the browser is involved.
    body = json.dumps({"zones": [{"name": "x", "kind": "stop", "distance_m": 2.0}]})
    stop_cells, stop_unseen_pct, verdict = printed_coverage(printing.communicate(timeout=60)[0],
                                                            "danger")
    check(verdict.startswith("coverage check: WARNS: stop zone 'danger'") and stop_unseen_pct > 5,
          "the cell's stop box should be partly out of view at first: %s (%.1f%%)"
          % (verdict, stop_unseen_pct))
    status, _ = post(base + "zones", body)
    check(status == 401, "a save without the token answered %d, not 401" % status)
    status, _ = post(base + "zones", body, token="0" * 32)
    check(status == 401, "a save with a wrong token answered %d, not 401" % status)
    status, answer = post(base + "zones", "{not json", token=token)
    check(status == 400 and "not valid JSON" in answer, "bad JSON: %d %s" % (status, answer))
    with open(config) as f:
        check(f.read() == before, "a refused save changed the config")

    browser_url = read_until(browser_err, r"DevTools listening on (ws://\S+)", 30,
                             browser).group(1)
    dev = DevTools(websocket, browser_url)
    hazard_error = None
    try:
        dev.call("Page.navigate", {"url": base + "#token=" + token})
        dev.wait_for("window.headlocSetup && headlocSetup.ready()", 20, "its data")
        dev.wait_for("headlocSetup.drawn().image && headlocSetup.drawn().mapPeople > 0 && "
                     "headlocSetup.drawn().imagePeople > 0", 20, "the image and the person")
        drawn = dev.evaluate("headlocSetup.drawn()")
        check(drawn["imageZones"] == 3 and drawn["mapZones"] == 3,
              "zones drawn on the image / the map: %s" % drawn)
        check(drawn["gridLines"] >= 10, "floor grid lines drawn: %s" % drawn)
        check(drawn["mapCells"] > 1000, "bird's-eye cells drawn: %s" % drawn)
        check(drawn["separation"], "S_p of the dynamic separation not drawn: %s" % drawn)
        # The map's pixel under the person's point is the person's colour (#00e5ff).
        rgb = dev.evaluate("(() => { const [u, v] = headlocSetup.personOnMap(0);"
                           " return Array.from(document.getElementById('map').getContext('2d')"
                           ".getImageData(Math.round(u), Math.round(v), 1, 1).data); })()")
        check(abs(rgb[0] - 0) < 40 and abs(rgb[1] - 229) < 40 and abs(rgb[2] - 255) < 40,
              "the map's pixel under the person is %s, not the person's colour" % rgb)
        # The coverage layer at 1.0 m (the default): the page's share of the stop box is
        # --print-coverage's, and a cell out of view is tinted, a seen one not.
        cov = dev.evaluate("headlocSetup.coverage()")
        check(cov["available"] and cov["selected"] == cov["checkHeight"] and
              abs(cov["heights_m"][cov["selected"]] - 1.0) < 1e-9,
              "the coverage layer is not at 1.0 m by default: %s" % cov)
        danger = [z for z in cov["zones"] if z["name"] == "danger"][0]
        check(danger["cells"] == stop_cells and danger["beyond"] == 0 and
              abs(100 * danger["share"] - stop_unseen_pct) <= 0.1,
              "the page's stop zone coverage %s, --print-coverage: %d cells, %.1f%% unseen"
              % (danger, stop_cells, stop_unseen_pct))
        with urllib.request.urlopen(base + "coverage.json", timeout=10) as r:
            cov_json = json.loads(r.read().decode())
        h = cov["checkHeight"]
        # The page refuses a malformed coverage.json (it would not draw it), and takes the real one.
        check(dev.evaluate("headlocSetup.checkCoverage(%s)" % json.dumps(cov_json)) == "",
              "the page refuses the server's coverage.json")
        bad = []
        for mutate in ("c.views[1][3] = c.views[1][3].slice(1)", "c.views[0][0] = 'x' + "
                       "c.views[0][0].slice(1)", "c.views.pop()", "c.col0 = 0.5", "delete c.check",
                       "c.rows = c.rows + 1", "c.cell_m = -0.1", "c.x0_m = 'a'", "c = null",
                       "c.cols = 5e6"):
            bad.append(dev.evaluate("(() => { let c = %s; %s; return headlocSetup.checkCoverage(c);"
                                    " })()" % (json.dumps(cov_json), mutate)))
        check(all(bad), "malformed coverage.json accepted by the page: %s" % bad)
        out_cell = next(clear_cells(cov_json, h, "o", 3.2), None)
        seen_cell = next(clear_cells(cov_json, h, "s", 3.2), None)
        check(out_cell and seen_cell, "no clear out-of-view and seen cells outside the zones")
        dev.wait_for("headlocSetup.drawn().coverageCells > 0", 5, "the coverage layer")
        rgb_out, rgb_seen = map_pixel(dev, *out_cell), map_pixel(dev, *seen_cell)
        check(blue_tint(rgb_out), "the map's pixel over out-of-view cell %s is %s, not the "
              "out-of-view tint" % (out_cell, rgb_out))
        check(not blue_tint(rgb_seen), "the map's pixel over seen cell %s is %s: tinted"
              % (seen_cell, rgb_seen))
        dev.evaluate("(() => { const s = document.getElementById('coverage-height');"
                     " s.value = 'off'; s.dispatchEvent(new Event('change')); })()")
        rgb_off = map_pixel(dev, *out_cell)
        check(not blue_tint(rgb_off) and dev.evaluate("headlocSetup.drawn().coverageCells") == 0,
              "with the coverage layer off the out-of-view cell is still %s" % rgb_off)
        dev.evaluate("(() => { const s = document.getElementById('coverage-height');"
                     " s.value = '%d'; s.dispatchEvent(new Event('change')); })()" % h)
        check("REFUSED" in dev.evaluate("document.getElementById('coverage').textContent"),
              "the page does not mark the blind stop zone REFUSED")
        # The server's verdict: the monitor starts only because of coverage.warn_only.
        dev.wait_for("document.getElementById('validation').textContent.startsWith('WARNING') &&"
                     " document.getElementById('validation').textContent.includes("
                     "\"stop zone 'danger'\")", 10, "the zones' validation (coverage warning)")
        if args.screenshots:
            os.makedirs(args.screenshots, exist_ok=True)
            dev.screenshot(os.path.join(args.screenshots, "setup-page.png"),
                           {"x": 0, "y": 0, "width": 1300, "height": 690}, 0.5)

        # Drag the warning disc's edge outwards along +x, and the stop box along +x.
        scale = dev.evaluate("headlocSetup.mapScale()")  # client px per metre
        check(scale > 20, "map scale %.1f px/m" % scale)
        start = dev.evaluate("headlocSetup.mapToClient(3.0, 0)")
        dx = round(DISC_DRAG_M * scale)
        dev.drag((start["x"], start["y"]), (start["x"] + dx, start["y"]))
        disc_expected = 3.0 + round(dx / scale, 2)
        start = dev.evaluate("headlocSetup.mapToClient(0.3, -0.6)")  # inside the box only
        bx = round(BOX_DRAG_M * scale)
        dev.drag((start["x"], start["y"]), (start["x"] + bx, start["y"]))
        box_expected = round(bx / scale, 2)
        zones = {z["name"]: z for z in dev.evaluate("headlocSetup.zones()")}
        check(abs(zones["approach"]["distance_m"] - disc_expected) < 0.011,
              "the page's disc after the drag: %s, expected %.2f" % (zones["approach"], disc_expected))
        check(abs(zones["danger"]["box"]["x"][0] - (-1.4 + box_expected)) < 0.011,
              "the page's box after the drag: %s, expected +%.2f" % (zones["danger"], box_expected))
        dev.wait_for("document.getElementById('validation').textContent.startsWith('WARNING')", 10,
                     "the dragged zones' validation (still blind)")
        if args.screenshots:
            dev.screenshot(os.path.join(args.screenshots, "setup-page-blind.png"),
                           {"x": 650, "y": 40, "width": WINDOW[0] - 650, "height": 700}, 0.6)
        # Pull the box's corner nearest the camera on its right in, until the box is seen.
        start = dev.evaluate("headlocSetup.mapToClient(%r, -1.4)" % (1.4 + box_expected))
        cx = round((CORNER_TARGET[0] - (1.4 + box_expected)) * scale)
        cy = round((CORNER_TARGET[1] - (-1.4)) * scale)
        dev.drag((start["x"], start["y"]), (start["x"] + cx, start["y"] - cy))
        x1_expected = round(1.4 + box_expected + round(cx / scale, 2), 2)
        y0_expected = round(-1.4 + round(cy / scale, 2), 2)
        check(CORNER_X1_WINDOW[0] <= x1_expected <= CORNER_X1_WINDOW[1] and
              CORNER_Y0_WINDOW[0] <= y0_expected <= CORNER_Y0_WINDOW[1],
              "the corner drag lands at (%.2f, %.2f), outside the windows (scale %.1f px/m)"
              % (x1_expected, y0_expected, scale))
        zones = {z["name"]: z for z in dev.evaluate("headlocSetup.zones()")}
        check(abs(zones["danger"]["box"]["x"][1] - x1_expected) < 0.011 and
              abs(zones["danger"]["box"]["y"][0] - y0_expected) < 0.011,
              "the page's box after the corner drag: %s, expected x1 %.2f y0 %.2f"
              % (zones["danger"], x1_expected, y0_expected))
        dev.wait_for("document.getElementById('validation').textContent.startsWith('valid')", 10,
                     "the pulled-in zones' validation")
        cov = dev.evaluate("headlocSetup.coverage()")
        danger = [z for z in cov["zones"] if z["name"] == "danger"][0]
        server = [z for z in dev.evaluate("headlocSetup.serverCoverage()")["zones"]
                  if z["name"] == "danger"][0]
        check(danger["share"] <= cov["limit"] and danger["beyond"] == 0 and
              danger["cells"] == server["cells"] and
              abs(danger["share"] - server["uncovered_share"][h]) < 1e-4,
              "after the corner drag the page says %s, the server %s" % (danger, server))
        check("OK" in dev.evaluate("document.getElementById('coverage').textContent"),
              "the page does not mark the seen stop zone OK")
        page_share_pct = 100 * danger["share"]
        if args.screenshots:
            dev.screenshot(os.path.join(args.screenshots, "setup-page-coverage.png"),
                           {"x": 650, "y": 40, "width": WINDOW[0] - 650, "height": 700}, 0.6)
        dev.click("#save")
        dev.wait_for("document.getElementById('status').textContent.startsWith('saved')", 10,
                     "'saved'")
        if args.screenshots:
            dev.screenshot(os.path.join(args.screenshots, "setup-page-saved.png"),
                           {"x": 1290, "y": 40, "width": WINDOW[0] - 1290, "height": 700}, 0.7)

        # The hazard by a click on the marker at the robot base: the page asks for the point of
        # the disparity there (a dry run: nothing written) and shows it.
        dev.click("#place-hazard")
        hazard = dev.evaluate("headlocSetup.hazard()")
        at = dev.evaluate("headlocSetup.imageToClient(%s)" % json.dumps(hazard))
        dev.mouse("mouseMoved", at["x"], at["y"], 0)
        dev.mouse("mousePressed", at["x"], at["y"], 1)
        dev.mouse("mouseReleased", at["x"], at["y"], 0)
        dev.wait_for("document.getElementById('hazard-status').textContent.startsWith('hazard at')",
                     10, "the clicked hazard")
        clicked = dev.evaluate("headlocSetup.pendingHazard()")["hazard_left"]
        hazard_error = sum((a - b) ** 2 for a, b in zip(clicked, hazard)) ** 0.5
        check(hazard_error < 0.05, "the clicked hazard %s is %.3f m from the marker's %s"
              % (clicked, hazard_error, hazard))
        dev.evaluate("1")  # collects the events queued meanwhile
        errors = [c for c in dev.console if c.startswith("exception:")]
        check(not errors, "the page threw: %s" % errors)
    finally:
        dev.close()

    # The file: the zones moved by the dragged amounts, the previous file kept, an event.
    with open(config) as f:
        after = f.read()
    with open(config + ".bak") as f:
        check(f.read() == before, "CONFIG.bak is not the previous config")
    disc = numbers(zone(after, "approach"))
    check(abs(disc[0] - disc_expected) < 0.0011,
          "approach written as %s, expected %.3f m" % (disc, disc_expected))
    box = numbers(zone(after, "danger"))
    expected_box = [-1.4 + box_expected, x1_expected, y0_expected, 1.4]
    check(all(abs(a - b) < 0.0011 for a, b in zip(box, expected_box)) and len(box) == 4,
          "danger written as %s, expected %s" % (box, expected_box))
    check(zone(after, "near") and numbers(zone(after, "near")) == [2.2], "near changed")
    for key in ("rig:", "hazard:", "iso13855:", "separation:", "robot_max_speed_mps: 1.5"):
        check(key in after, "the save lost the line %r:\n%s" % (key, after))
    with open(events) as f:
        saved = [json.loads(l) for l in f if '"zones_saved"' in l]
    check(len(saved) == 1 and saved[0]["zones"][0]["distance_m"] == disc_expected and
          saved[0]["coverage_passed"] is True,
          "the event log's zones_saved: %s" % saved)
    # The saved file starts the monitor (its start-up checks pass) without coverage.warn_only.
    run([monitor, "--config", config, "--print-iso13855"])
    check(after.count(WARN_ONLY_LINE) == 1, "the save lost %r" % WARN_ONLY_LINE)
    with open(config, "w") as f:
        f.write("".join(l for l in after.splitlines(True) if not l.startswith(WARN_ONLY_LINE)))
    cells_after, unseen_after, verdict = printed_coverage(
        run([monitor, "--config", config, "--print-coverage"]), "danger")
    check(verdict.startswith("coverage check: passes") and
          abs(unseen_after - page_share_pct) <= 0.1,
          "--print-coverage after the save: %s, %.1f%% (the page %.2f%%)"
          % (verdict, unseen_after, page_share_pct))
    replay_out = run([monitor, "--config", config, "--replay", os.path.join(cell, "replay")])
    check("end of replay" in replay_out, "the replay did not run to its end:\n%s" % replay_out)
    print("setup page: drew 3 zones, the floor grid, %d map cells and the person; dragged the disc "
          "by %.2f m and the box by %.2f m; saved, read back, CONFIG.bak kept; a click on the "
          "marker gave a hazard %.1f mm from the marker's" % (drawn["mapCells"],
                                                             disc_expected - 3.0, box_expected,
                                                             1000 * hazard_error))
    print("coverage: the stop box %.1f%% unseen at 1.0 m at first (page and --print-coverage, %d "
          "cells); its corner pulled in to x1 %.2f, y0 %.2f: %.1f%% (%d cells), --print-coverage "
          "passes, the replay ran to its end without coverage.warn_only"
          % (stop_unseen_pct, stop_cells, x1_expected, y0_expected, unseen_after, cells_after))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--build", required=True, help="the build folder (programs in bin/)")
    parser.add_argument("--screenshots", help="write the page's screenshots (PNG) here")
    parser.add_argument("--keep", help="keep the cell, the logs and the config in this folder")
    parser.add_argument("--chromium", default=shutil.which("chromium") or
                        shutil.which("chromium-browser"))
    args = parser.parse_args()
    if not args.chromium:
        print("SKIP: chromium is not installed (apt-get install chromium; scripts/install-deps.sh)")
        return SKIP
    try:
        import websocket  # noqa: F401
    except ImportError:
        print("SKIP: python3-websocket is not installed (apt-get install python3-websocket)")
        return SKIP
    procs = Processes()

    def on_alarm(signum, frame):
        raise Failure("the test ran past its %d s deadline" % DEADLINE_S)

    signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(DEADLINE_S)
    tmp = tempfile.mkdtemp(prefix="headloc_setup_browser_")
    try:
        test(args, procs, tmp)
        return 0
    except Failure as e:
        print("FAILED: %s" % e)
        for name in ("monitor.out", "monitor.err", "chromium.err"):
            path = os.path.join(tmp, name)
            if os.path.exists(path):
                with open(path, errors="replace") as f:
                    print("--- %s (end)\n%s" % (name, f.read()[-2000:]))
        return 1
    finally:
        signal.alarm(0)
        procs.stop_all()
        if args.keep:
            shutil.rmtree(args.keep, ignore_errors=True)
            shutil.copytree(tmp, args.keep, ignore=shutil.ignore_patterns("chromium-profile"))
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
