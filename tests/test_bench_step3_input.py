"""`benchmarks/bench_step3.py` checks every scenario before it renders: a bad file or an unknown
name is one line and exit 2, nothing measured and no table printed."""

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_step3.py"


@pytest.mark.parametrize("case", ["bad_file", "unknown_name"])
def test_bad_scenario_is_one_line(tmp_path, case):
    bad = tmp_path / "neg.yaml"
    bad.write_text("image_noise_std: -3\n")
    name = str(bad) if case == "bad_file" else "no_such_scenario"
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--only", "default", name], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    last = proc.stderr.strip().splitlines()[-1]
    assert "Traceback" not in proc.stderr and ("image_noise_std" in last or "no_such_scenario" in last)
