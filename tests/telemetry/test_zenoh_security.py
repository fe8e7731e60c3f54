"""Telemetry on a lab network as the README sets it up: a router with mutual TLS and access control
(scripts/zenoh_certs.sh, certificates made here for 127.0.0.1), a robot, a viewer, a client without
credentials and clients with the wrong credentials, each a `cableloop` process."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

from cableloop.config import TelemetrySection  # noqa: E402
from cableloop.errors import ConfigError  # noqa: E402
from cableloop.telemetry.session import open_session  # noqa: E402
from tests.conftest import CONFIGS, ROOT  # noqa: E402
from tests.telemetry.helpers import free_port, wait_for  # noqa: E402

BIN = str(Path(sys.executable).with_name("cableloop"))
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


def _certs(tmp_path: Path, port: int) -> Path:
    d = tmp_path / "tls"
    subprocess.run(["bash", str(ROOT / "scripts/zenoh_certs.sh"), str(d), "127.0.0.1", "labA,labB", "viewer"],
                   check=True, capture_output=True, env={**os.environ, "ZENOH_PORT": str(port)})
    (d / "anonymous.json5").write_text(json.dumps({  # trusts the CA, has no certificate of its own
        "connect": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "transport": {"link": {"tls": {"root_ca_certificate": str(d / "ca.pem")}}}}))
    return d


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=timeout)


def _events(path: Path, marker: str) -> list[str]:
    return [json.dumps(
        {"rx": 1000.0 + 0.01 * k, "key": f"cableloop/labA/{kind}",
         "payload": json.dumps({"v": 1, "t": 0.0, "wall": 0.0, "robot": "labA", "kind": "estop", "info": marker})})
        for k, kind in enumerate(["events", "state", "events"] * 10)]


def test_only_the_robot_publishes_under_its_keys_and_only_credentialed_viewers_see_them(tmp_path):
    port = free_port()
    d = _certs(tmp_path, port)
    router = subprocess.Popen([BIN, "router", "--zenoh-config", str(d / "router.json5"), "--duration", "300"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rec_out = tmp_path / "viewer.jsonl"
    client = ["--zenoh-mode", "client"]
    viewer = None
    try:
        assert wait_for(lambda: _port_open(port), 15), router.stderr
        viewer = subprocess.Popen([BIN, "record", str(rec_out), "--zenoh-config", str(d / "viewer.json5"), *client,
                                   "--duration", "240", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        assert wait_for(lambda: rec_out.exists(), 15)
        # without credentials: plain tcp to a TLS-only router, and TLS without a client certificate
        plain = _run("echo", "--zenoh-connect", f"tcp/127.0.0.1:{port}", *client, "--duration", "2", "--json")
        anon = _run("echo", "--zenoh-config", str(d / "anonymous.json5"), *client, "--duration", "2", "--json")
        for r in (plain, anon):
            assert r.returncode == 2 and "cannot open a zenoh session" in json.loads(r.stdout)["error"], r.stdout
            assert "Traceback" not in r.stderr
        # the wrong credentials: the viewer and another robot try to publish into labA's keys
        fake = tmp_path / "fake.jsonl"
        fake.write_text("\n".join(_events(fake, "forged")) + "\n")
        for who in ("viewer", "labB"):
            r = _run("replay", str(fake), "--speed", "10", "--zenoh-config", str(d / f"{who}.json5"), *client,
                     "--json")
            assert r.returncode == 0, r.stderr  # it connects (valid certificate); the router drops what it puts
        # the robot itself
        hil = _run("hil", str(CONFIGS / "planar.toml"), "--periods", "3", "--robot", "labA",
                   "--zenoh-config", str(d / "labA.json5"), *client, "--json")
        assert hil.returncode == 0, hil.stderr
        assert json.loads(hil.stdout)["telemetry"]["published"] > 100
        # labB publishing under its own name is seen: the rule is per robot, not deny-all
        own = tmp_path / "own.jsonl"
        own.write_text("\n".join(x.replace("labA", "labB") for x in _events(own, "labB-own")) + "\n")
        assert _run("replay", str(own), "--speed", "10", "--zenoh-config", str(d / "labB.json5"), *client,
                    "--json").returncode == 0
        assert wait_for(lambda: "labB-own" in rec_out.read_text(), 10)
        viewer.terminate()  # a clean stop (SIGTERM), the recording closed
        vo, ve = viewer.communicate(timeout=60)
        assert viewer.returncode == 0, ve
    finally:
        for p in (viewer, router):
            if p is not None and p.poll() is None:
                p.terminate()
                p.communicate(timeout=20)
    rows = [json.loads(x) for x in rec_out.read_text().splitlines() if x.strip()]
    keys = {r["key"].split("/")[1] for r in rows}
    assert keys == {"labA", "labB"}, keys
    assert sum(r["key"] == "cableloop/labA/state" for r in rows) > 50  # the robot's data reached the viewer
    assert not [r for r in rows if "forged" in r["payload"]], "a forged sample reached the viewer"
    assert [r for r in rows if "labB-own" in r["payload"]]


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_a_tls_endpoint_without_certificates_is_named_before_anything_opens():
    with pytest.raises(ConfigError, match="needs certificates"):
        open_session(TelemetrySection(enabled=True, listen=("tls/127.0.0.1:7447",)))


def test_a_bad_zenoh_config_file_is_exit_2_naming_it(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ transport: { link: { tls: { no_such_key: 1 } } } ")
    r = _run("echo", "--zenoh-config", str(bad), "--duration", "1", "--json")
    assert r.returncode == 2 and "bad.json5" in json.loads(r.stdout)["error"], r.stdout
    r = _run("echo", "--zenoh-config", str(tmp_path / "missing.json5"), "--duration", "1", "--json")
    assert r.returncode == 2 and "no such file" in json.loads(r.stdout)["error"]


def test_a_config_file_without_endpoints_listens_nowhere(tmp_path):
    """zenoh's own default would listen on every interface; a file that names no endpoint gets none."""
    f = tmp_path / "empty.json5"
    f.write_text("{}")
    from cableloop.telemetry.session import zenoh_config

    c = zenoh_config(TelemetrySection(enabled=True, zenoh_config=str(f)))
    assert json.loads(c.get_json("listen/endpoints")) == [] and json.loads(c.get_json("connect/endpoints")) == []
    c = zenoh_config(TelemetrySection(enabled=True, zenoh_config=str(f), connect=("tcp/127.0.0.1:1",)))
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]


def test_a_viewer_without_endpoints_says_what_it_is_waiting_for():
    r = _run("echo", "--duration", "0.5")
    assert r.returncode == 0 and "no zenoh endpoint" in r.stderr and "--zenoh-listen" in r.stderr
    r = _run("echo", "--duration", "0.5", "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}")
    assert "no zenoh endpoint" not in r.stderr
