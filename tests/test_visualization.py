"""Meshcat visualisation: the server is reachable on localhost only; a short run writes a
non-blank report figure and a self-contained replay; the replay renders in a headless browser."""
import os
import re
import shutil
import socket
import subprocess
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from tanview_drake.cli import commands
from tanview_drake.viz import meshcat as visualization
from tanview_drake.sim.scenario import load_scenario

SMALL = "camera: {width: 160, height: 120}\nstrategy: {step8_range_deg: 10.0}\ncontroller: {max_updates: 4}"


def _port(url: str) -> int:
    return int(re.search(r":(\d+)", url.split("//", 1)[1]).group(1))


def _non_loopback_ipv4():
    """This host's IPv4 addresses other than 127.0.0.0/8 (from its name, then from `ip`)."""
    found = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            found.add(info[4][0])
    except OSError:
        pass
    if shutil.which("ip"):
        try:
            out = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, timeout=5).stdout
            found.update(re.findall(r"inet (\d+\.\d+\.\d+\.\d+)", out))
        except (OSError, subprocess.SubprocessError):
            pass
    return sorted(a for a in found if not a.startswith("127."))


def _get(url: str) -> bytes:
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never via a proxy
    with opener.open(url, timeout=10) as resp:
        assert resp.status == 200
        return resp.read()


def test_meshcat_answers_on_localhost_only():
    m = visualization.start_meshcat()
    url = m.web_url()
    assert re.match(r"http://(localhost|127\.0\.0\.1):\d+", url), url
    port = _port(url)
    assert b"meshcat" in _get(url).lower()
    assert b"meshcat" in _get(f"http://127.0.0.1:{port}/").lower()
    addrs = _non_loopback_ipv4()
    if not addrs:
        pytest.skip("this host has no non-loopback IPv4 address to check Meshcat is not exposed on")
    for a in addrs:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(2.0)
            assert s.connect_ex((a, port)) != 0, f"Meshcat on port {port} is reachable on {a}"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("vis")
    summary = commands.reorient_and_report(load_scenario(data=SMALL), out)
    return out, summary


def test_short_run_writes_report_and_replay(small_run):
    out, summary = small_run
    png = out / "report.png"
    assert png.is_file() and png.stat().st_size > 0
    img = cv2.imread(str(png))
    assert img is not None and img.std() > 0
    html = out / "replay.html"
    assert html.is_file()
    assert html.stat().st_size > 100_000
    text = html.read_text(errors="replace")
    assert "meshcat" in text.lower()
    assert summary.get("replay") == "replay.html"


def _chromium():
    for c in ("chromium", "/usr/bin/chromium", "chromium-browser"):
        p = shutil.which(c) or (c if os.path.isabs(c) and os.access(c, os.X_OK) else None)
        if p:
            return p
    return None


def test_replay_renders_in_headless_browser(small_run, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium (make browser installs it with apt-get when apt is available)")
    out, _ = small_run
    shot = tmp_path / "replay.png"
    profile = tmp_path / "profile"
    profile.mkdir()
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", "--window-size=800,600", "--virtual-time-budget=8000",
           f"--screenshot={shot}", Path(out / "replay.html").resolve().as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert shot.is_file(), f"chromium wrote no screenshot (rc {proc.returncode}): {proc.stderr[-500:]}"
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (600, 800)
    assert img.std() > 5.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    # The scene itself was drawn, not just the empty viewer: below Meshcat's control bar an empty
    # viewer has no near-black pixels; the camera-image panel and the arm are near black.
    assert np.mean(np.all(img[30:] <= 40, axis=2)) > 0.01
