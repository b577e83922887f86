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
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.viz import meshcat as visualization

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


@pytest.mark.slow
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


@pytest.mark.slow
def test_replay_renders_in_headless_browser(small_run, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium (make browser installs it with apt-get when apt is available)")
    out, _ = small_run
    shot = tmp_path / "replay.png"
    profile = tmp_path / "profile"
    profile.mkdir()
    cmd = [
        exe,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--window-size=800,600",
        "--virtual-time-budget=8000",
        f"--screenshot={shot}",
        Path(out / "replay.html").resolve().as_uri(),
    ]
    # Headless chromium now and then hangs before its screenshot (seen once in a clean-clone CI
    # run that passed just before; alone it takes ~20 s): a second, fresh attempt, not a longer
    # wait. A page that never draws fails both.
    for attempt in range(2):
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=150)
            break
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise
    assert shot.is_file(), f"chromium wrote no screenshot (rc {proc.returncode}): {proc.stderr[-500:]}"
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (600, 800)
    assert img.std() > 5.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    # The scene itself was drawn, not just the empty viewer: below Meshcat's control bar an empty
    # viewer has no near-black pixels; the camera-image panel and the arm are near black.
    assert np.mean(np.all(img[30:] <= 40, axis=2)) > 0.01


def test_figures_leave_matplotlib_alone():
    """Importing the figure modules and drawing a figure loads no pyplot and keeps the backend, so
    nothing global changes and no figure stays open (a fresh interpreter)."""
    import json
    import sys

    code = (
        "import json, sys, matplotlib\n"
        # the raw setting: get_backend() would itself import pyplot to resolve "auto"
        "before = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "from tanview_drake.viz import plots, fig4_figures\n"
        "from tanview_drake.cli import commands\n"
        "fig = plots.run_report({})\n"
        "print(json.dumps({'pyplot': 'matplotlib.pyplot' in sys.modules,\n"
        "                  'backend': [repr(before), repr(dict.__getitem__(matplotlib.rcParams, 'backend'))],\n"
        "                  'axes': len(fig.axes)}))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parent.parent,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["pyplot"] is False
    assert out["backend"][0] == out["backend"][1]
    assert out["axes"] >= 4


def _grid(n=7, m=3):
    from tanview_drake.experiments.fig4 import Fig4Grid

    q5, q6 = np.linspace(80, 100, n), np.linspace(-10, 10, n)
    Q5, Q6 = np.meshgrid(q5, q6, indexing="ij")
    C = np.stack([((Q5 - 90 - 3 * k) ** 2 + (Q6 - k) ** 2) / 400 for k in range(m)])
    reachable = Q5 < 98  # a strip beyond the joint limit, hatched
    C[:, ~reachable] = np.nan
    return Fig4Grid(
        q5,
        q6,
        C,
        C / 2,
        np.sqrt(C),
        -np.sqrt(C),
        reachable,
        np.zeros((m, 2)),
        np.array([0.0, -20.0, 20.0][:m]),
        np.zeros(6),
        None,
        None,
    )


def test_figure4_figures_draw_the_grid_and_the_paths(tmp_path):
    from tanview_drake.experiments import outputs
    from tanview_drake.viz import fig4_figures

    g = _grid()
    image = np.zeros((12, 16, 4), np.uint8)
    run = {
        "history": [[0, 0, 0, np.deg2rad(92.0), np.deg2rad(2.0)], [0, 0, 0, np.deg2rad(90.5), 0.0]],
        "q0_deg": [0, 0, 0, 0, 94.0, 4.0],
        "_image0": image,
        "_image_final": image,
        "rod_angle_deg": 0.1,
    }
    acc = {
        "goal_joints_deg": [0, 0, 0, 0, 90.0, 0.0],
        "runs": [{"run": 0, "start_joints_deg": [0, 0, 0, 0, 95.0, 5.0], "path_deg": [[93.0, 3.0], [90.2, 0.1]]}],
    }
    figs = {
        "ab": fig4_figures.figure_surfaces(g),
        "valleys": fig4_figures.figure_valleys(g),
        "cf": fig4_figures.figure_run(g, run),
        "j": fig4_figures.figure_4j(g, acc),
    }
    assert len(figs["valleys"].axes) == 2 * 3
    for name, fig in figs.items():
        png = outputs.save_figure(tmp_path / f"{name}.png", fig)
        img = cv2.imread(str(png))
        assert img is not None and img.std() > 5.0, name
    # the path is drawn: its end star is on the axes of (j)
    lines = [ln for ln in figs["j"].axes[0].get_lines() if ln.get_label() == "end"]
    assert lines and lines[0].get_xdata()[0] == pytest.approx(90.2)
