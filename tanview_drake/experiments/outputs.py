"""Writing results: every file is written to a temporary name and renamed into place, so an
interrupted or failed run never leaves a half-written file nor clobbers an earlier good one."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable
    from typing import Any

    from matplotlib.figure import Figure

    from ..sim.scenario import Scenario


class OutputError(RuntimeError):
    pass


def prepare_dir(path: str | Path) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"output path exists and is not a directory: {p}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output directory {p}: {exc.strerror}") from None
    if not os.access(p, os.W_OK):
        raise OutputError(f"output directory is not writable: {p}")
    return p


def _atomic(path: Path, write: Callable[[Path], None]) -> Path:
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror}") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None:
            # A full disk or a quota met mid-run: one line naming the file, not a traceback (the
            # file itself is not half-written: the temporary is gone, an earlier one untouched).
            raise OutputError(f"cannot write {path}: {exc.strerror}") from None
        raise
    return path


def _jsonable(x: Any):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str | Path, data: Any) -> Path:
    text = json.dumps(_jsonable(data), indent=2, allow_nan=False).encode()
    return _atomic(Path(path), lambda f: f.write(text))


def write_png(path: str | Path, rgb_or_rgba: np.ndarray) -> Path:
    import cv2

    img = np.asarray(rgb_or_rgba)
    bgr = cv2.cvtColor(img[:, :, :3].astype(np.uint8), cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise OutputError(f"cannot encode PNG for {path}")
    return _atomic(Path(path), lambda f: f.write(buf.tobytes()))


def write_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    return _atomic(Path(path), lambda f: np.savez_compressed(f, **arrays))


def write_bytes(path: str | Path, data: bytes) -> Path:
    return _atomic(Path(path), lambda f: f.write(data))


def save_figure(path: str | Path, fig: Figure) -> Path:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------------------------------
# One run per output directory, and where each run came from (issue 13: reproducible outputs)

#: Every file a `tanview` command writes into its --out directory (glob patterns), and the hidden
#: temporary names `_atomic` uses while writing them. `--force` clears exactly these, nothing else.
RUN_FILES = (
    "scenario.yaml",
    "render.png",
    "render.json",
    "summary.json",
    "initial.png",
    "final.png",
    "report.png",
    "replay.html",
    "fig4.json",
    "fig4_*.npz",
    "fig4_*.png",
    "accuracy.json",
    "accuracy_runs.jsonl",
    "fig4j.png",
    "explore.json",
    "explore.png",
    "curvature.png",
    # `tanview sweep`'s own (experiments/sweep.py): a run pointed at a sweep's folder is refused
    # like any other, and its --force clears the whole sweep, not its summary alone.
    "results.jsonl",
    "sweep_spec.json",
    "sweep_*.png",
)


def run_files(path: str | Path) -> list[Path]:
    """The files in `path` that a `tanview` run wrote (RUN_FILES, and their leftover temporaries)."""
    p = Path(path)
    if not p.is_dir():
        return []
    found = set()
    for pattern in RUN_FILES:
        found.update(f for f in p.glob(pattern) if f.is_file())
        found.update(f for f in p.glob(f".{pattern}.*") if f.is_file())
    return sorted(found)


def prepare_run_dir(path: str | Path, force: bool = False) -> Path:
    """The output directory of a new run (created if missing). A directory that holds another run's
    files is refused, so that a run never leaves them beside its own, unless `force`: then those
    files (run_files) are deleted and every other file is left alone."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"output path exists and is not a directory: {p}")
    stale = run_files(p)
    if stale and not force:
        names = ", ".join(f.name for f in stale[:4]) + (", ..." if len(stale) > 4 else "")
        raise OutputError(
            f"--out {p} holds another run's files ({names}); choose another directory or add --force to delete them"
        )
    p = prepare_dir(p)
    for f in stale:
        try:
            f.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputError(f"cannot delete {f} (--force): {exc.strerror}") from None
    return p


def versions() -> dict[str, str | None]:
    """The versions a run's figures depend on: this package, Drake, Python, numpy (and OpenCV,
    whose rendering-free image processing the tracker uses)."""
    import platform
    from importlib import metadata

    def dist(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    import cv2

    return {
        "tanview_drake": dist("tanview_drake"),
        "drake": dist("drake"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "platform": platform.platform(),
    }


def provenance(argv: list[str] | None, seed: int | None, started: float) -> dict:
    """The `provenance` block of a command's JSON: its command line (`argv` as given to `tanview`,
    None when called from Python), the versions, the seed and the start time (`started`: a
    `time.time()`), so that a result can be traced back and re-run (with the `scenario.yaml` beside it)."""
    import datetime
    import shlex
    import sys

    return {
        "command_line": None if argv is None else shlex.join(["tanview", *argv]),
        "argv": None if argv is None else list(argv),
        "cwd": os.getcwd(),
        "versions": versions(),
        "seed": seed,
        "started_utc": datetime.datetime.fromtimestamp(started, datetime.timezone.utc).isoformat(timespec="seconds"),
        "python_executable": sys.executable,
        "scenario_file": "scenario.yaml",
    }


def write_scenario(out: str | Path, s: Scenario) -> Path:
    """scenario.yaml: the resolved scenario of the run (every key, as `tanview scenario --show`),
    loadable with `--scenario` to run it again."""
    from ..sim.scenario import dump_scenario

    text = "# The resolved scenario of this run; `--scenario` loads it again.\n" + dump_scenario(s)
    return write_bytes(Path(out) / "scenario.yaml", text.encode())


def read_json(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())
