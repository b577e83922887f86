"""Load an earlier revision's Step 1 detector (vision/detection.py at a git revision) so that a
benchmark can time it against the working tree's in the same run (a loaded machine makes
figures from separate runs incomparable; their ratio in one run is not)."""

from __future__ import annotations

import atexit
import contextlib
import importlib
import inspect
import shutil
import subprocess
import sys
import tempfile
import types
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DETECTION = "tanview_drake/vision/detection.py"
# The names tracking.py takes from detection.py: swapped together so track_frame runs the old code.
_SWAPPED = ("Blobs", "area_flags", "cut_flags", "detect_blobs", "expected_light_radius")


def _revision_package(rev: str, required: str, prefix: str) -> tuple[Path, Path, list[str]]:
    """The vision package's file names at git revision `rev` (which must hold `required`), and an
    empty temporary package to write them to (removed at exit): its root, for sys.path, and its
    folder, named by the revision's short hash. One line and exit 2 if `rev` or `required` is not
    there."""
    commit = subprocess.run(["git", "rev-parse", "--short", rev], cwd=REPO, capture_output=True, text=True, check=False)
    if commit.returncode != 0:
        sys.exit(f"bench: error: no revision {rev!r}: {commit.stderr.strip()}")
    vision = str(Path(DETECTION).parent)
    listed = subprocess.run(
        ["git", "ls-tree", "--name-only", f"{rev}:{vision}"], cwd=REPO, capture_output=True, text=True, check=False
    )
    if listed.returncode != 0 or required not in listed.stdout.split():
        sys.exit(f"bench: error: no {vision}/{required} at revision {rev!r}")
    root = Path(tempfile.mkdtemp(prefix="tanview_baseline_"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    package = root / f"{prefix}_{commit.stdout.strip()}"
    package.mkdir()
    return root, package, listed.stdout.split()


def load_detection(rev: str) -> types.ModuleType:
    """vision/detection.py as it was at git revision `rev`, as a module of its own, with the
    modules of that revision's vision package it imports (`from .fxaa import ...`): they are
    written to a temporary package, so the old detector runs with its own siblings."""
    root, package, names = _revision_package(rev, "detection.py", "baseline_vision")
    vision = str(Path(DETECTION).parent)
    for name in names:
        if name.endswith(".py") and name != "__init__.py":
            src = subprocess.run(["git", "show", f"{rev}:{vision}/{name}"], cwd=REPO, capture_output=True, check=True)
            (package / name).write_bytes(src.stdout)
    (package / "__init__.py").write_text("")
    sys.path.insert(0, str(root))
    try:
        return importlib.import_module(f"{package.name}.detection")
    finally:
        sys.path.remove(str(root))


@contextlib.contextmanager
def tracking_with(detection: types.ModuleType) -> Iterator[None]:
    """Within the block, vision.tracking (and so the LightTracker) detects with `detection`."""
    from tanview_drake.vision import tracking

    saved = {k: getattr(tracking, k) for k in _SWAPPED}
    try:
        for k in _SWAPPED:
            if k == "area_flags" and not hasattr(detection, k):
                # An earlier detector's two flags, each from its own median (the same values).
                def both(areas, mr=1.8, pr=0.55, old=detection):
                    return old.merged_flags(areas, mr), old.partial_flags(areas, pr)

                setattr(tracking, k, both)
                continue
            setattr(tracking, k, getattr(detection, k))
        if "rim_fit" not in inspect.signature(detection.detect_blobs).parameters:
            # An earlier detector always tries the rim fit: that is its cost.
            old = detection.detect_blobs
            tracking.detect_blobs = lambda *a, rim_fit=True, **kw: old(*a, **kw)
        if "fxaa_fit" not in inspect.signature(detection.detect_blobs).parameters:
            # An earlier detector without the FXAA fit: the tracker's at-rest refit has nothing to run.
            inner = tracking.detect_blobs

            def without_fit(*a: object, fxaa_fit: bool = True, **kw: object) -> object:
                blobs = inner(*a, **kw)
                blobs.fxaa_inputs = None
                return blobs

            tracking.detect_blobs = without_fit
        yield
    finally:
        for k, v in saved.items():
            setattr(tracking, k, v)


LIGHT_TRACKER = "tanview_drake/systems/light_tracker.py"
# The relative imports of the old sources that leave the vision package: pointed at today's
# (core.affine and the port types are not what a tracker benchmark compares).
_REDIRECTS = (
    (b"from ..core import", b"from tanview_drake.core import"),
    (b"from ..vision.tracking import", b"from .tracking import"),
    (b"from .port_types import", b"from tanview_drake.systems.port_types import"),
)


def load_tracker(rev: str) -> types.ModuleType:
    """systems/light_tracker.py as it was at git revision `rev`, on that revision's whole vision
    package (tracking.py, detection.py and their siblings), as a module of its own: its
    LightTracker runs the old update end to end, beside today's, in the same process. Unlike
    bench_tracker's `load_tree` (the whole package exported), its port types and core.affine are
    today's (_REDIRECTS), so the old tracker takes today's input values as they are, the affine
    frame that check_tracker_replay feeds included (an exported tree's would be its own class)."""
    root, package, names = _revision_package(rev, "tracking.py", "baseline_tracker")
    vision = str(Path(DETECTION).parent)
    files = [(f"{vision}/{name}", name) for name in names if name.endswith(".py")]
    files.append((LIGHT_TRACKER, "light_tracker.py"))
    for path, name in files:
        src = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=REPO, capture_output=True, check=False)
        if src.returncode != 0:
            sys.exit(f"bench: error: no {path} at revision {rev!r}")
        text = src.stdout
        for old, new in _REDIRECTS:
            text = text.replace(old, new)
        (package / name).write_bytes(text if name != "__init__.py" else b"")
    sys.path.insert(0, str(root))
    try:
        return importlib.import_module(f"{package.name}.light_tracker")
    finally:
        sys.path.remove(str(root))
