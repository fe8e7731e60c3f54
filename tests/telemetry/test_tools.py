"""Router with two robots and a viewer as zenoh clients; echo, record/replay; the
dashboard in real headless Chromium. Subprocesses talk only to 127.0.0.1."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

from tests.conftest import CONFIGS, ROOT  # noqa: E402
from tests.telemetry.helpers import endpoint, free_port, wait_for  # noqa: E402

BIN = str(Path(sys.executable).with_name("cableloop"))
ARTIFACTS = ROOT / "out" / "test-artifacts"


def _popen(*args: str) -> subprocess.Popen:
    return subprocess.Popen([BIN, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(p: subprocess.Popen, timeout: float = 20) -> tuple[str, str]:
    if p.poll() is None:
        p.terminate()
    return p.communicate(timeout=timeout)


def test_router_two_robots_and_a_viewer_each_under_its_own_keys(tmp_path):
    port = free_port()
    router = _popen("router", "--listen", endpoint(port))
    try:
        time.sleep(1.0)
        client = ["--zenoh-connect", endpoint(port), "--zenoh-mode", "client"]
        echo = _popen("echo", "cableloop/*/state", *client, "--json", "--duration", "25")
        rec = _popen("record", str(tmp_path / "rec.jsonl"), "--keyexpr", "cableloop/**", *client, "--duration", "25")
        time.sleep(1.5)
        robots = [_popen("hil", str(CONFIGS / "planar.toml"), "--periods", "3", "--robot", "labA", *client, "--json"),
                  _popen("hil", str(CONFIGS / "spatial.toml"), "--periods", "3", "--robot", "labB", *client, "--json")]
        outs = [r.communicate(timeout=120) for r in robots]
        for r, (o, e) in zip(robots, outs):
            assert r.returncode == 0, e
            assert json.loads(o)["telemetry"]["published"] > 100
        time.sleep(1.0)
        eo, ee = _stop(echo)
        _stop(rec)
    finally:
        _stop(router)
    lines = [json.loads(x) for x in eo.splitlines() if x.strip()]
    by_robot: dict[str, set[int]] = {}
    for x in lines:
        robot = x["key"].split("/")[1]
        assert x["msg"]["robot"] == robot  # the payload names the robot of its key
        by_robot.setdefault(robot, set()).add(len(x["msg"]["p_est"]))
    assert by_robot == {"labA": {2}, "labB": {3}}  # planar data under labA, spatial under labB
    # The recording replays into a fresh viewer (here: an echo on a direct peer link).
    rows = (tmp_path / "rec.jsonl").read_text().splitlines()
    assert len(rows) > 500
    short = tmp_path / "short.jsonl"
    short.write_text("\n".join(rows[:200]) + "\n")
    p2 = free_port()
    echo2 = _popen("echo", "cableloop/**", "--zenoh-listen", endpoint(p2), "--json", "--duration", "20",
                   "--count", "200")
    time.sleep(1.0)
    rep = subprocess.run([BIN, "replay", str(short), "--speed", "20", "--zenoh-connect", endpoint(p2), "--json"],
                         capture_output=True, text=True, timeout=60)
    assert rep.returncode == 0, rep.stderr
    o2, _ = echo2.communicate(timeout=30)
    assert len([x for x in o2.splitlines() if x.strip()]) == 200


def _browser():
    """Debian's chromium through its chromedriver (selenium), headless, no downloads."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chrome is None or driver is None:
        pytest.fail("the dashboard test needs Debian's chromium and chromium-driver "
                    "(scripts/test.sh installs them when run as root)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for f in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--no-first-run", "--window-size=1400,1000"):
        opts.add_argument(f)
    return webdriver.Chrome(service=Service(driver), options=opts)


@contextlib.contextmanager
def _dash_page(config: str, robot: str, samples: int):
    """``dash`` with a page open in headless Chromium and a ``hil`` robot publishing into it, once
    the page shows ``samples`` of the robot's samples: yields (text of an element id, browser,
    zenoh port, page URL)."""
    from selenium.webdriver.common.by import By

    zport, hport = free_port(), free_port()
    dash = _popen("dash", "--port", str(hport), "--zenoh-listen", endpoint(zport), "--duration", "120")
    url = f"http://127.0.0.1:{hport}/"
    browser = None
    try:
        assert wait_for(lambda: _http_ok(url), 15)
        browser = _browser()
        browser.get(url)
        hil = _popen("hil", str(CONFIGS / config), "--periods", "60", "--robot", robot, "--zenoh-connect",
                     endpoint(zport))
        try:
            def text(ident: str) -> str:
                els = browser.find_elements(By.ID, ident)
                return els[0].text if els else ""

            assert wait_for(lambda: text(f"samples-{robot}").isdigit() and int(text(f"samples-{robot}")) > samples, 40)
            yield text, browser, zport, url
        finally:
            _stop(hil)
    finally:
        if browser is not None:
            browser.quit()
        _stop(dash)


def test_dashboard_shows_live_changing_data_in_headless_chromium():
    with _dash_page("spatial.toml", "labDash", 300) as (text, browser, _, _):
        s1, t1 = int(text("samples-labDash")), float(text("t-labDash"))
        time.sleep(1.5)
        s2, t2 = int(text("samples-labDash")), float(text("t-labDash"))
        nodes = text("nodes-labDash")
        conn = text("conn")
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shot = ARTIFACTS / "dashboard.png"
        browser.save_screenshot(str(shot))
        drawn = browser.execute_script(
            "const c = document.getElementById('cables-labDash');"
            "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
            "let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) n++; return n;")
    assert conn == "live"
    assert s2 > s1 > 300 and t2 > t1 > 0  # live: samples keep arriving and the robot's clock moves
    assert "node 1 ENABLED" in nodes
    assert drawn > 1000  # the tension plot has pixels on it
    assert shot.stat().st_size > 20_000


def _http_ok(url: str) -> bool:
    try:
        return urllib.request.urlopen(url, timeout=1).status == 200
    except OSError:
        return False


def test_a_recording_on_a_full_disk_stops_writing_and_the_robot_runs_on(tmp_path):
    """`record` to /dev/full (every write fails with ENOSPC) while a robot publishes to it: the
    recorder stops writing and says so, exit 0; the run completes untouched."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    port = free_port()
    rec = _popen("record", "/dev/full", "--keyexpr", "cableloop/**", "--zenoh-listen", endpoint(port),
                 "--duration", "20", "--json")
    try:
        time.sleep(1.5)
        robot = subprocess.run([BIN, "hil", str(CONFIGS / "planar.toml"), "--periods", "2", "--zenoh-connect",
                                endpoint(port), "--json"], capture_output=True, text=True, timeout=120)
        time.sleep(0.5)
    finally:
        ro, re_ = _stop(rec)
    assert robot.returncode == 0, robot.stderr
    assert json.loads(robot.stdout)["completed"]
    assert rec.returncode == 0, re_
    out = json.loads(ro)
    assert out["recorded"] == 0 and out["dropped"] > 10 and "No space" in out["error"]
    assert "Traceback" not in re_


HOSTILE = "<img src=x onerror=\"window.__pwned=1\"><script>window.__pwned=2</script>"


def _hostile_samples() -> list[tuple[str, bytes]]:
    """What an attacker on the zenoh network publishes: markup and script in robot names, event
    kinds, node states and faults; javascript: URLs; huge strings; invalid UTF-8; NaN and ∞;
    nesting past any parser; wrong types where numbers belong."""
    ok = b'{"v":1,"t":1.0,"robot":"x"'
    deep = b'{"v":1,"t":1.0,"info":' + b"[" * 200_000 + b"]" * 200_000 + b"}"
    huge = json.dumps({"v": 1, "t": 1.0, "kind": "x" * 3_000_000}).encode()
    return [
        (f"cableloop/{HOSTILE}/state", ok + b',"p_est":[0,0],"p_plan":[0,0]}'),
        ("cableloop/javascript:window.__pwned=3/events", ok + b',"kind":"estop","info":{}}'),
        ("cableloop/evil/events", json.dumps({"v": 1, "t": 1.0, "kind": HOSTILE,
                                              "info": {"href": "javascript:window.__pwned=4", "x": HOSTILE}}).encode()),
        ("cableloop/evil/actuators/1", json.dumps({"v": 1, "t": 1.0, "node": 1, "state": HOSTILE, "fault": HOSTILE,
                                                   "lm": "<b>", "fm": None}).encode()),
        ("cableloop/evil/state", b'{"v":1,"t":NaN,"p_est":[Infinity,-Infinity],"mode":"<i>","tau":"x"}'),
        ("cableloop/evil/timing", b'{"v":1,"t":2.0,"period_p50_us":"<script>window.__pwned=5</script>"}'),
        ("cableloop/evil/config",
         json.dumps({"v": 1, "t": 1.0, "config": {"mechanism": {"pulleys_a": HOSTILE}}}).encode()),
        ("cableloop/evil/cables", b'\xff\xfe{"v":1,"t":1.0}'),
        ("cableloop/evil/cables", deep),
        ("cableloop/evil/events", huge),
    ]


def test_hostile_keys_and_payloads_run_no_script_and_the_honest_robot_stays_live():
    """A page open while an attacker floods the key space with markup, script, huge and broken
    payloads: no script of theirs runs (the globals their payloads would set stay unset), the page
    keeps updating the honest robot, the hostile strings appear only as text, and the server
    counts what it refused."""
    import zenoh

    from cableloop.telemetry.session import open_session
    from tests.telemetry.helpers import connector

    with _dash_page("planar.toml", "honest", 100) as (text, browser, zport, url):
        with open_session(connector(zport)) as s:
            token = s.liveliness().declare_token(f"cableloop/{HOSTILE}/controller")
            for _ in range(3):
                for k, payload in _hostile_samples():  # blocking: every sample arrives, none is dropped
                    s.put(k, payload, congestion_control=zenoh.CongestionControl.BLOCK)
                time.sleep(0.3)
            s1 = int(text("samples-honest"))
            time.sleep(1.5)
            s2 = int(text("samples-honest"))
            token.undeclare()
        pwned = browser.execute_script("return window.__pwned === undefined ? null : window.__pwned;")
        events = text("events-evil")
        nodes = text("nodes-evil")
        cards = browser.execute_script(
            "return [...document.querySelectorAll('.robot h2')].map(h => h.textContent);")
        scripts = browser.execute_script("return document.querySelectorAll('script').length;")
        status = json.loads(urllib.request.urlopen(url + "api/status", timeout=5).read())
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(ARTIFACTS / "dashboard_hostile.png"))
    assert pwned is None
    assert s2 > s1 > 100  # the honest robot kept updating through the flood
    assert "<img src=x" in events and "javascript:window.__pwned=4" in events  # shown, as text
    assert "<img src=x" in nodes
    assert scripts == 1  # only the page's own
    assert sorted(c.split(" ")[0] for c in cards) == ["evil", "honest"]  # no card for the hostile names
    assert status["rejected_names"] >= 6 and status["rejected_payloads"] >= 9, status


def test_requests_naming_another_host_or_origin_are_refused():
    """DNS rebinding and cross-site reads: a Host or Origin that is not this machine's is 403."""
    zport, hport = free_port(), free_port()
    dash = _popen("dash", "--port", str(hport), "--zenoh-listen", endpoint(zport), "--duration", "60",
                  "--allow-host", "lab-viewer.local")
    base = f"http://127.0.0.1:{hport}"
    try:
        assert wait_for(lambda: _http_ok(base + "/"), 15)

        def status(path: str, **headers: str) -> int:
            req = urllib.request.Request(base + path, headers=headers)
            try:
                return urllib.request.urlopen(req, timeout=5).status
            except urllib.error.HTTPError as e:
                return e.code

        assert status("/", Host=f"evil.example:{hport}") == 403
        assert status("/api/status", Host=f"127.0.0.1:{hport}", Origin="http://evil.example") == 403
        assert status("/", Host=f"127.0.0.1:{hport + 1}") == 403
        assert status("/", Host=f"localhost:{hport}") == 200
        assert status("/", Host=f"lab-viewer.local:{hport}") == 200
        assert status("/api/status", Host=f"127.0.0.1:{hport}", Origin=f"http://127.0.0.1:{hport}") == 200
        refused = json.loads(urllib.request.urlopen(base + "/api/status", timeout=5).read())["rejected_requests"]
    finally:
        _stop(dash)
    assert refused == 3
