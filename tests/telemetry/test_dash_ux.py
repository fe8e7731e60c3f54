"""The dashboard as a lab uses it, in headless Chromium: two robots at once, one of them e-stopped
by a broken cable, the other completing its run; the e-stop banner with its reason, the nodes'
real end states, legends and time axes, pause and zoom, the run summary, and a page opened after
the runs that starts from the dashboard's history. Screenshots land in out/test-artifacts/."""

from __future__ import annotations

import json
import time
import urllib.request

import pytest

pytest.importorskip("zenoh")

from tests.conftest import CONFIGS  # noqa: E402
from tests.telemetry.helpers import endpoint, free_port, wait_for  # noqa: E402
from tests.telemetry.test_tools import ARTIFACTS, _browser, _http_ok, _popen, _stop  # noqa: E402


def test_two_robots_one_estopped_banner_nodes_summary_pause_zoom_and_history():
    from selenium.webdriver.common.by import By

    zport, hport = free_port(), free_port()
    dash = _popen("dash", "--port", str(hport), "--zenoh-listen", endpoint(zport), "--duration", "400")
    url = f"http://127.0.0.1:{hport}/"
    browser = None
    robots = []
    try:
        assert wait_for(lambda: _http_ok(url), 30)
        browser = _browser()
        browser.get(url)

        def text(ident: str) -> str:
            els = browser.find_elements(By.ID, ident)
            return els[0].text if els else ""

        def shown(ident: str) -> bool:
            els = browser.find_elements(By.ID, ident)
            return bool(els) and els[0].is_displayed()

        assert wait_for(lambda: "listening on tcp/127.0.0.1" in text("waiting"), 20)  # says what it waits for
        ok = _popen("hil", str(CONFIGS / "planar.toml"), "--periods", "40", "--robot", "labOK",
                    "--zenoh-connect", endpoint(zport), "--json")
        robots.append(ok)
        assert wait_for(lambda: text("samples-labOK").isdigit() and int(text("samples-labOK")) > 300, 300)
        stop = _popen("hil", str(CONFIGS / "planar.toml"), "--periods", "20", "--robot", "labStop",
                      "--fault", "break:cable=a1,at=1.0", "--zenoh-connect", endpoint(zport), "--json")
        robots.append(stop)
        assert wait_for(lambda: shown("banner-labStop") and "E-STOP" in text("banner-labStop"), 300)
        assert wait_for(lambda: "FAULT" in text("nodes-labStop") and "completed no" in text("summary-labStop"), 60)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(ARTIFACTS / "dashboard_two_robots.png"))
        browser.find_element(By.ID, "robot-labStop").screenshot(str(ARTIFACTS / "dashboard_estopped.png"))
        banner, alarm = text("banner-labStop"), text("alarm")
        nodes_stop = text("nodes-labStop")
        assert "node_fault" in banner and "STROKE_LIMIT" in banner  # the reason and its detail, as text
        assert "labStop" in alarm and "labOK" not in alarm
        assert "node 1 FAULT STROKE_LIMIT" in nodes_stop and "ENABLED" not in nodes_stop
        assert "mode e-stopped" in text("state-labStop") or "mode ended" in text("state-labStop")
        assert not shown("banner-labOK")  # the other robot runs on, unaffected
        assert "ENABLED" in text("nodes-labOK")
        legend = text("legend-cables-labOK")
        assert all(s in legend for s in ("a1", "a2", "b1", "b2", "margin"))
        assert "fm1" in text("legend-forces-labOK") and "fm2" in text("legend-forces-labOK")

        # Pause freezes the view while samples keep arriving; the wheel zooms the time window.
        browser.find_element(By.ID, "pause").click()
        t_paused = text("t-labOK")
        time.sleep(1.0)
        assert text("t-labOK") == t_paused and "paused" in text("viewinfo")
        span0 = text("span")
        browser.execute_script("document.getElementById('cables-labOK').dispatchEvent("
                               "new WheelEvent('wheel', {deltaY: -100, bubbles: true, cancelable: true}))")
        assert wait_for(lambda: text("span") != span0, 5)
        browser.find_element(By.ID, "pause").click()
        assert "live" in text("viewinfo")

        assert wait_for(lambda: "RUN COMPLETED" in text("banner-labOK"), 300)
        assert "completed yes" in text("summary-labOK")
        browser.save_screenshot(str(ARTIFACTS / "dashboard_ended.png"))
        outs = [r.communicate(timeout=300) for r in robots]
        assert robots[0].returncode == 0 and json.loads(outs[0][0])["completed"]
        assert robots[1].returncode != 0 and json.loads(outs[1][0])["estop"]["reason"] == "node_fault"

        # A page opened after both runs starts from the dashboard's history and the runs' ends.
        browser.get(url)
        assert wait_for(lambda: "RUN COMPLETED" in text("banner-labOK") and "E-STOP" in text("banner-labStop"), 30)
        assert int(text("samples-labOK")) > 500
        assert browser.execute_script("return robots.labOK.pulleys.length") == 4  # the config came first
        drawn = browser.execute_script(
            "const c = document.getElementById('cables-labOK');"
            "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
            "let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) n++; return n;")
        assert drawn > 1000
        browser.save_screenshot(str(ARTIFACTS / "dashboard_reopened.png"))
        status = json.loads(urllib.request.urlopen(url + "api/status", timeout=5).read())
        assert sorted(status["heard"]) == ["labOK", "labStop"]
    finally:
        for r in robots:
            if r.poll() is None:
                r.kill()
        if browser is not None:
            browser.quit()
        _stop(dash)
