"""benchmarks/baseline.py: an earlier revision's detector loads with its own vision siblings."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture
def baseline():  # noqa: ANN201
    sys.path.insert(0, str(BENCH))
    try:
        import baseline as mod

        yield mod
    finally:
        sys.path.remove(str(BENCH))


def test_detection_at_a_revision_imports_its_own_fxaa(baseline) -> None:  # noqa: ANN001
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=BENCH, capture_output=True, check=False).returncode:
        pytest.skip("not a git checkout")
    from tanview_drake.vision import detection

    old = baseline.load_detection("HEAD")
    assert old.__name__.startswith("baseline_vision_")
    assert old.detect_blobs is not detection.detect_blobs
    # Its relative import resolved inside the revision's package, not the working tree's.
    assert old.fxaa_sphere_centres.__module__ == old.__name__.replace(".detection", ".fxaa")


def test_unknown_revision_is_one_line(baseline) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit, match="no revision"):
        baseline.load_detection("no-such-revision-xyz")
