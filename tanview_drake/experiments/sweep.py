"""Parameter sweeps of the accuracy experiment (§5, Figure 4(g)-(j)) at scale: where the
re-orientation strategy holds and where it breaks.

A sweep spec (YAML, loaded with pydrake's `yaml_load_typed`) names a base scenario, grids of axes,
the runs per cell and a seed. Each grid is the Cartesian product of its axes; each point of it is a
*cell*, and each cell is run `runs_per_cell` times. One run is a *trial*: one accuracy run (goal
pose from ground truth, a seeded start pose about it, the strategy driven back, the error against
the goal). A trial is a pure function of its scenario and its seed, and its seed derives from
(spec seed, cell index, run index) only, so its result does not depend on where or in what order
it ran: a local process pool and a Dask cluster give the same records.

Spec format::

    scenario_file: ""            # base scenario, relative to the spec; "" = the packaged default
    scenario:                    # inline overrides of the base scenario, key by key (optional)
      controller: {max_updates: 30}
    experiment:                  # the experiment's own settings, unless an axis sets them
      camera_mode: projected     # projected (LightProjector + pixel noise) | rendered
      noise_px: 0.05             # pixel noise of the projected camera
      perturbation_deg: 45.0     # start poses: joints 5, 6 uniform within +-this of the goal
    fixed_image_size: false      # derived-axis rule, see below
    runs_per_cell: 10
    seed: 0
    grids:
      - name: noise
        axes:
          - {field: noise_px, range: {start: 0.0, stop: 0.5, num: 6}}   # np.linspace
          - {field: residual, values: [signed, paper]}

An axis `field` is a dotted scalar field of the Scenario (`image_noise_std`, `camera.distance_m`,
`end_effector.light_radius`, `controller.max_updates`, ...) or an experiment field: `residual`
(= controller.residual), `camera_mode`, `noise_px`, `perturbation_deg`. Its values are a list
(`values`) or a range: `range: {start, stop, num}` (num values, evenly) or `range: {start, stop,
step}` (every step from start, stop included when on the grid). A cell whose values make a
scenario that cannot run (a resolution the camera refuses) is recorded as failed with the reason,
and the other cells run; a word-valued axis with a value that is no choice is refused.

Derived-axis rule `fixed_image_size: true`: where a cell sets `camera.distance_m` to d, the camera
keeps the base scenario's image of the object (focal length over distance constant), i.e.
tan(fov_y/2) = tan(fov_y0/2)·d0/d, and its clipping range scales with d (near0·d/d0, far0·d/d0).
Only perspective changes: the object's depth relative to its distance, hence how far the affine
camera the strategy fits is from the true projection. A cell may not set camera.fov_y_deg too.

Outputs in DIR: `results.jsonl`, one record a line appended as each trial finishes (key, grid,
cell, run, seed, settings, status ok|failed, reason, result = the accuracy run's figures,
attempts, wall_time_s, cpu_time_s, worker); `summary.json`, the per-cell table (format_table prints it);
`sweep_spec.json`, the resolved spec the sweep was started with (`--resume` refuses another one,
naming what changed). While a sweep runs it holds a lock on `results.jsonl`: a second sweep into
the same directory is refused.
"""

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import socket
import sys
import time
import typing
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..sim.files import why_missing
from ..sim.scenario import (
    Scenario,
    ScenarioError,
    check_yaml_types,
    load_scenario,
    not_utf8,
    read_yaml,
    validate,
    yaml_problem,
)
from . import outputs
from .workers import process_pool

if TYPE_CHECKING:
    import distributed

if typing.TYPE_CHECKING:
    from distributed import Client

STUDIES_DIR = Path(__file__).parent / "studies"
RESULTS_NAME = "results.jsonl"
SUMMARY_NAME = "summary.json"
# The resolved spec a sweep was started with: --resume refuses to continue it with another one.
SPEC_NAME = "sweep_spec.json"
EXPERIMENT_FIELDS = ("camera_mode", "noise_px", "perturbation_deg")
# `residual` is the paper's name for the choice; it lives in the scenario's controller section.
ALIASES = {"residual": "controller.residual"}
CAMERA_MODES = ("projected", "rendered")


# The scenario's seed range (numpy's SeedSequence takes no negative entropy).
MAX_SEED = 2**32 - 1
# A million trials of a few seconds each (benchmarks/bench_trials.py) is weeks of one core, and each
# holds its scenario: a spec beyond it is a typo (runs_per_cell, a range's num), not a study.
MAX_TRIALS = 1_000_000
# Seconds between the plain progress lines of a sweep whose stderr is not a terminal.
PROGRESS_LINE_S = 30.0


GRID_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


class SpecError(ScenarioError):
    """A sweep spec (or sweep arguments) that cannot be run; the message is one line naming the
    problem. A ScenarioError, so that `tanview` exits 2 with it."""


class CellError(SpecError):
    """One cell's settings make a scenario that cannot run (a resolution the camera refuses, a
    light too small in the image): its trials are recorded as failed with this reason and the
    other cells run. Only when no cell can run is it the spec's error."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"cell {where}: {reason}")
        self.reason = reason


@dataclass
class ValueRange:
    """Values from start to stop: `num` of them evenly (numpy.linspace), or every `step` (stop
    included when it falls on the grid). Neither given: num = 2, start and stop."""

    start: float = 0.0
    stop: float = 1.0
    num: int | None = None
    step: float | None = None


@dataclass
class Axis:
    field: str = ""
    values: list[float | str] = dataclasses.field(default_factory=list)
    range: ValueRange | None = None


@dataclass
class Grid:
    name: str = ""
    axes: list[Axis] = dataclasses.field(default_factory=list)


@dataclass
class ExperimentParams:
    camera_mode: str = "projected"
    noise_px: float = 0.05
    perturbation_deg: float = 45.0


@dataclass
class SweepSpec:
    scenario_file: str = ""
    scenario: Scenario = dataclasses.field(default_factory=Scenario)
    experiment: ExperimentParams = dataclasses.field(default_factory=ExperimentParams)
    fixed_image_size: bool = False
    runs_per_cell: int = 1
    seed: int = 0
    grids: list[Grid] = dataclasses.field(default_factory=list)


@dataclass(frozen=True)
class Trial:
    """One accuracy run. `key` identifies its content (scenario, experiment settings, seed), so a
    resumed sweep skips exactly the trials already recorded, even if the spec was reordered."""

    key: str
    grid: str
    cell: int
    run: int
    seed: int
    settings: tuple  # ((axis field, value), ...) in the grid's axis order
    scenario: Scenario
    experiment: ExperimentParams
    # Why the cell cannot run (CellError), "" when it can: recorded as failed without running.
    invalid: str = ""


# ---------------------------------------------------------------------------------------------
# Loading and expanding a spec
def _field_type(field: str) -> type:
    """The type of an axis field: an experiment field or a dotted scalar Scenario field."""
    if field in EXPERIMENT_FIELDS:
        return typing.get_type_hints(ExperimentParams)[field]
    schema = Scenario
    done: list[str] = []
    for part in ALIASES.get(field, field).split("."):
        hints = typing.get_type_hints(schema) if dataclasses.is_dataclass(schema) else {}
        if part not in hints:
            raise SpecError(f"axis field {field!r}: {_unknown_part(done, part, list(hints))}")
        schema = hints[part]
        done.append(part)
    if schema not in (int, float, str, bool):
        raise SpecError(f"axis field {field!r} is not a scalar (int, float, str or bool) field")
    return schema


def _unknown_part(done: list[str], part: str, keys: list[str]) -> str:
    """Which part of a dotted axis field is wrong, and the nearest names there (a typo in a
    nested key, `camera.distnace_m`, was reported only as "neither a scenario field nor ...")."""
    import difflib

    where = ".".join(done)
    if not done:
        keys = keys + ["residual", *EXPERIMENT_FIELDS]
    if not keys:
        return f"{where} is a value, not a section: it has no key {part!r}"
    near = difflib.get_close_matches(part, keys, n=1, cutoff=0.6)
    hint = f"did you mean {'.'.join([*done, near[0]])!r}?" if near else f"its keys are {', '.join(sorted(keys))}"
    if not done:
        return f"{part!r} is neither a scenario key nor an experiment field: {hint}"
    return f"{where} has no key {part!r}: {hint}"


def _coerce(field: str, kind: type, value: Any):
    if kind is float and isinstance(value, (int, float)):
        return float(value)
    if kind is int and isinstance(value, (int, float)) and float(value).is_integer():
        return int(value)
    if kind is bool and str(value).lower() in ("true", "false"):
        return str(value).lower() == "true"
    if kind is str and isinstance(value, str):
        return value
    raise SpecError(f"axis {field!r} takes {kind.__name__} values, got {value!r}")


def range_count(field: str, r: ValueRange) -> int:
    """How many values the range gives, without making them (a spec is counted before it is
    expanded); SpecError for a range that gives none or never ends."""
    if not (math.isfinite(r.start) and math.isfinite(r.stop)):
        raise SpecError(f"axis {field!r}: range start and stop must be finite, got {r.start} and {r.stop}")
    if r.num is not None and r.step is not None:
        raise SpecError(f"axis {field!r}: range gives both num and step: give one of them")
    if r.step is None:
        num = 2 if r.num is None else r.num
        if num < 1:
            raise SpecError(f"axis {field!r}: range num must be >= 1 (how many values from start to stop), got {num}")
        return num
    if not (math.isfinite(r.step) and r.step != 0):
        raise SpecError(f"axis {field!r}: range step must be a finite non-zero number, got {r.step}")
    if r.stop != r.start and (r.stop - r.start) * r.step < 0:
        raise SpecError(
            f"axis {field!r}: range step {r.step:g} goes from start {r.start:g} away from stop {r.stop:g}: "
            f"use step {-r.step:g}"
        )
    # The relative slack keeps a stop that is on the grid up to rounding (0 to 0.3 by 0.1).
    n = (r.stop - r.start) / r.step
    return int(math.floor(n + 1e-9 * max(1.0, abs(n)))) + 1 if n < 1e15 else MAX_TRIALS + 1


def axis_count(axis: Axis) -> int:
    """The number of values of an axis (its list, or its range counted)."""
    return range_count(axis.field, axis.range) if axis.range is not None else len(axis.values)


def axis_values(axis: Axis) -> list:
    kind = _field_type(axis.field)
    if axis.values and axis.range is not None:
        raise SpecError(f"axis {axis.field!r} gives both values and a range: give one of them")
    if not axis.values and axis.range is None:
        # An empty list made a grid of no cells: the sweep "finished" with nothing run.
        raise SpecError(f"axis {axis.field!r} has no values (an empty list and no range): give at least one value")
    if axis.range is not None:
        r = axis.range
        n = range_count(axis.field, r)
        if r.step is not None:
            raw = r.start + r.step * np.arange(n)
        else:
            raw = np.linspace(r.start, r.stop, n) if n > 1 else np.array([r.start])
        # 12 digits: 0.3, not linspace's 0.30000000000000004, in keys, tables and legends.
        vals = [float(f"{v:.12g}") for v in raw]
    else:
        vals = list(axis.values)
    return [_coerce(axis.field, kind, v) for v in vals]


def _set_field(s: Scenario, field: str, value: Any) -> None:
    *parents, leaf = ALIASES.get(field, field).split(".")
    obj = s
    for p in parents:
        obj = getattr(obj, p)
    setattr(obj, leaf, value)


def fixed_image_size_camera(base: Scenario, s: Scenario) -> None:
    """The derived-axis rule (module docstring): the camera at s's distance sees the object as
    large as the base camera does: tan(fov/2)·d = tan(fov0/2)·d0; clipping scales with d."""
    c0, c = base.camera, s.camera
    ratio = c.distance_m / c0.distance_m
    c.fov_y_deg = float(np.degrees(2.0 * np.arctan(np.tan(np.radians(c0.fov_y_deg) / 2.0) / ratio)))
    c.near_m, c.far_m = c0.near_m * ratio, c0.far_m * ratio


def cell_setup(spec: SweepSpec, settings: dict) -> tuple[Scenario, ExperimentParams]:
    """The scenario and experiment settings of one cell (validated; SpecError if impossible)."""
    s, exp = _cell_scenario(spec, settings)
    where = ", ".join(f"{k}={v}" for k, v in settings.items()) or "base"
    if spec.fixed_image_size and "camera.distance_m" in settings:
        if "camera.fov_y_deg" in settings:
            raise SpecError(f"cell {where}: fixed_image_size derives camera.fov_y_deg; do not set it too")
        fixed_image_size_camera(spec.scenario, s)
    if exp.camera_mode not in CAMERA_MODES:
        raise SpecError(f"cell {where}: camera_mode must be one of {', '.join(CAMERA_MODES)}, got {exp.camera_mode!r}")
    if not (exp.noise_px >= 0 and math.isfinite(exp.noise_px)):
        raise CellError(where, f"noise_px must be >= 0, got {exp.noise_px}")
    if not 0 < exp.perturbation_deg <= 180:
        raise CellError(where, f"perturbation_deg must be in (0, 180], got {exp.perturbation_deg}")
    from ..sim.scenario_checks import check_scenario  # Drake's geometry: not on `import sweep`

    try:
        # As `tanview accuracy` checks its scenario, before any trial runs.
        check_scenario(s)
    except ScenarioError as exc:
        raise CellError(where, str(exc)) from None
    return s, exp


def _cell_scenario(spec: SweepSpec, settings: dict) -> tuple[Scenario, ExperimentParams]:
    """The cell's scenario and settings as given, unchecked (the key of a cell that cannot run)."""
    s = copy.deepcopy(spec.scenario)
    exp = dataclasses.replace(spec.experiment)
    for field, value in settings.items():
        if field in EXPERIMENT_FIELDS:
            setattr(exp, field, value)
        else:
            _set_field(s, field, value)
    return s, exp


def _check_choices(spec: SweepSpec, axis: Axis, values: list) -> None:
    """A word-valued axis (residual, camera_mode, contour_point.mode, ...) with a value that is
    no choice is a typo in the spec, refused before anything runs, not a cell that cannot run."""
    if not values or not isinstance(values[0], str):
        return
    for v in values:
        if axis.field == "camera_mode":
            if v not in CAMERA_MODES:
                raise SpecError(f"axis 'camera_mode': {v!r} is not one of {', '.join(CAMERA_MODES)}")
            continue
        s = copy.deepcopy(spec.scenario)
        _set_field(s, axis.field, v)
        try:
            validate(s)
        except ScenarioError as exc:
            raise SpecError(f"axis {axis.field!r} value {v!r}: {exc}") from None


def trial_seed(spec_seed: int, cell: int, run: int) -> int:
    """Independent streams per trial that depend on (spec seed, cell, run) only (31 bits, so
    every seeded component downstream accepts it)."""
    return int(np.random.SeedSequence([spec_seed, cell, run]).generate_state(1, np.uint32)[0] >> 1)


def _trial_key(s: Scenario, exp: ExperimentParams, run: int, seed: int, extra: dict | None = None) -> str:
    content = {"scenario": dataclasses.asdict(s), "experiment": dataclasses.asdict(exp), "run": run, "seed": seed}
    if extra:  # other experiments' settings (tanview accuracy's); absent, a sweep's keys are as before
        content["extra"] = extra
    return hashlib.sha1(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def expand(spec: SweepSpec) -> list[Trial]:
    """Every trial of the spec, cell by cell (cells numbered across grids in spec order)."""
    if spec.runs_per_cell < 1:
        raise SpecError(f"runs_per_cell must be >= 1, got {spec.runs_per_cell}")
    if not 0 <= spec.seed <= MAX_SEED:
        raise SpecError(f"seed must be in [0, {MAX_SEED}], got {spec.seed}")
    if not spec.grids:
        raise SpecError("the spec has no grids: nothing to sweep")
    # Counted before any value is made: a range of 10^8 values takes minutes to make.
    total = spec.runs_per_cell * sum(math.prod(axis_count(a) for a in g.axes) for g in spec.grids)
    if total > MAX_TRIALS:
        raise SpecError(
            f"the spec asks for {total} trials (runs_per_cell x the cells of every grid), more than {MAX_TRIALS}: "
            "each is a whole accuracy run (seconds), and the list of them alone would not fit in memory"
        )
    trials, names, cell = [], set(), 0
    for g, grid in enumerate(spec.grids):
        name = grid.name or f"grid{g}"
        if not GRID_NAME.fullmatch(name):
            # The name is part of a file name (sweep_<name>.png): "a/b" wrote the results, then
            # failed to save the figure into a directory that does not exist.
            raise SpecError(
                f"grids[{g}].name {name!r} must be letters, digits, '_', '-' or '.' (not starting with '.'): "
                f"it names the figure sweep_<name>.png"
            )
        if name in names:
            raise SpecError(f"two grids are named {name!r}")
        names.add(name)
        fields = [a.field for a in grid.axes]
        if len(set(fields)) != len(fields):
            twice = next(f for f in fields if fields.count(f) > 1)
            raise SpecError(f"grid {name!r} has the axis {twice!r} twice")
        values = [axis_values(a) for a in grid.axes]
        for a, v in zip(grid.axes, values, strict=True):
            _check_choices(spec, a, v)
            # A value listed twice made two cells of one setting: the table showed one of them,
            # with half the runs, and the other's trials were counted in the total only.
            twice = next((x for i, x in enumerate(v) if x in v[:i]), None)
            if twice is not None:
                raise SpecError(
                    f"axis {a.field!r} lists the value {twice!r} twice: each value once "
                    "(more runs of a cell: raise runs_per_cell)"
                )
        for combo in itertools.product(*values):
            settings = dict(zip(fields, combo, strict=False))
            try:
                s, exp = cell_setup(spec, settings)
                invalid = ""
            except CellError as exc:
                # Recorded as failed with the reason when the sweep runs; the other cells run.
                s, exp = _cell_scenario(spec, settings)
                invalid = exc.reason
            for run in range(spec.runs_per_cell):
                seed = trial_seed(spec.seed, cell, run)
                key = _trial_key(s, exp, run, seed)
                trials.append(Trial(key, name, cell, run, seed, tuple(settings.items()), s, exp, invalid))
            cell += 1
    if trials and all(t.invalid for t in trials):
        first = trials[0]
        raise SpecError(f"no cell of the spec can run: cell {_settings_text(dict(first.settings))}: {first.invalid}")
    return trials


def invalid_cells(trials: list[Trial]) -> list[str]:
    """The cells that cannot run, "cell SETTINGS: reason", one per cell, in cell order."""
    seen: dict[int, str] = {}
    for t in trials:
        if t.invalid:
            seen.setdefault(t.cell, f"cell {_settings_text(dict(t.settings))}: {t.invalid}")
    return [seen[c] for c in sorted(seen)]


def find_spec(name_or_path: str) -> Path:
    """A spec file, or the name of a study shipped in the package (`noise_and_perspective`)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir():
        # Not "not found": it is there, and may be a sweep's --out given in the spec's place.
        raise SpecError(f"sweep spec {name_or_path} is a directory, not a YAML file")
    shipped = STUDIES_DIR / f"{p.stem}.yaml"
    if p.parent == Path(".") and shipped.is_file():
        return shipped
    missing = why_missing(p)
    if missing not in (None, "not found"):
        raise SpecError(f"sweep spec {name_or_path} is {missing}")
    known = ", ".join(sorted(f.stem for f in STUDIES_DIR.glob("*.yaml")))
    raise SpecError(f"sweep spec not found: {name_or_path} (shipped studies: {known})")


def load_spec(name_or_path: str) -> SweepSpec:
    """Load and check a spec; the base scenario is `scenario_file` with `scenario` applied on top."""
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    path = find_spec(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
        raw = read_yaml(text)
    except UnicodeDecodeError as exc:
        raise SpecError(f"cannot read sweep spec {path}: {not_utf8(exc)}") from None
    except OSError as exc:
        raise SpecError(f"cannot read sweep spec {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"bad sweep spec {path}: {yaml_problem(exc)}") from None
    if raw is None:  # empty, or only comments: yaml_load_typed wants a mapping
        raw, text = {}, "{}"
    check_yaml_types(raw, SweepSpec, error=SpecError, root="spec")
    base_file = raw.get("scenario_file") or None
    if base_file is not None and not Path(base_file).is_absolute():
        base_file = path.parent / base_file
    base = load_scenario(base_file)
    try:
        spec = yaml_load_typed(schema=SweepSpec, data=text, defaults=SweepSpec(scenario=base))
    except (RuntimeError, TypeError, ValueError) as exc:  # yaml_load_typed's errors are long
        raise SpecError(f"bad sweep spec {path}: {' '.join(str(exc).split())}") from None
    try:
        validate(spec.scenario)
    except ScenarioError as exc:
        raise SpecError(f"bad sweep spec {path}: scenario: {exc}") from None
    return spec


TrialFn = typing.Callable[[Trial], dict]


def _execute(trial_fn: TrialFn, trial: Trial) -> dict:
    """Runs on the worker: the trial, and where and how long (kept apart from the pure result)."""
    t0, c0 = time.perf_counter(), time.process_time()
    result = trial_fn(trial)
    # CPU next to wall time: on a shared machine, their ratio shows the contention.
    return {
        "result": result,
        "wall_time_s": time.perf_counter() - t0,
        "cpu_time_s": time.process_time() - c0,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


# ---------------------------------------------------------------------------------------------
# Results file: one JSON record a line, appended as trials finish
def read_results(path: str | Path) -> dict:
    """Records by trial key. A last line without its newline (a sweep killed while writing it)
    or any line that is not a JSON record is ignored."""
    records = {}
    p = Path(path)
    if not p.exists():
        return records
    for line in p.read_text().splitlines(keepends=True):
        if not line.endswith("\n"):
            break
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "key" in rec:
            records[rec["key"]] = rec
    return records


class ResultsFile:
    """Appends records, each one write of one whole line, flushed and fsynced: a crash loses at
    most the line being written, which read_results then ignores."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (open for the whole sweep)
        try:
            # Two sweeps appending to one file would interleave their records and each --resume
            # the other's trials: the second is refused while the first holds the lock.
            _lock(self._f, self.path)
            # Cut a partial last line, so the next record starts on a line of its own.
            data = self.path.read_bytes()
            keep = data.rfind(b"\n") + 1
            if keep < len(data):
                os.truncate(self.path, keep)
        except BaseException:
            self._f.close()
            raise

    def append(self, record: dict) -> None:
        self._f.write(json.dumps(outputs._jsonable(record), allow_nan=False) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def _lock(f: typing.IO, path: Path) -> None:
    """An exclusive advisory lock on the open results file, released when it is closed (or its
    process dies); SpecError if another process holds it."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock, as before
        return
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise SpecError(
            f"{path} is being written by another run (it holds the file's lock): wait for that one to finish, "
            "or pass another --out"
        ) from None
    except OSError:
        return  # a file system without locks (some network mounts): no lock, as before


def check_unlocked(path: str | Path) -> None:
    """SpecError if a run is appending to the results file `path` now (it holds the lock): before
    `--force` deletes it from under that run, or another run starts beside it."""
    path = Path(path)
    if not path.is_file():
        return
    try:
        f = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed below, after the lock test)
    except OSError:
        return  # not writable: the run that would write it says so
    with f:
        _lock(f, path)  # released as the file closes


def _record(trial: Trial, status: str, reason: str = "", done: dict | None = None, attempts: int = 1) -> dict:
    done = done or {}
    return {
        "key": trial.key,
        "grid": trial.grid,
        "cell": trial.cell,
        "run": trial.run,
        "seed": trial.seed,
        "settings": dict(trial.settings),
        "status": status,
        "reason": reason,
        "result": done.get("result"),
        "attempts": attempts,
        "wall_time_s": done.get("wall_time_s"),
        "cpu_time_s": done.get("cpu_time_s"),
        "worker": done.get("worker"),
    }


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500]


# ---------------------------------------------------------------------------------------------
# Executors
def _run_local(
    todo: list[Trial],
    workers: int,
    trial_fn: TrialFn,
    max_lost: int,
    emit: Callable[[dict], None],
    initializer: Callable[[], None] | None = None,
) -> None:
    """A process pool kept `workers` trials deep. A worker that dies breaks the whole pool
    (BrokenProcessPool names no trial), so the trials in flight are re-run one at a time on a new
    pool: only a trial that breaks the pool while alone in it is charged, and after `max_lost`
    resubmissions it is recorded as failed. The others lose only their unfinished work."""
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = deque((t, 0) for t in todo)
    suspects: deque = deque()
    inflight: dict = {}
    pool, broken = process_pool(workers, initializer=initializer), False
    try:
        while pending or suspects or inflight:
            # After a break, the suspects run one at a time; otherwise the pool is kept full.
            queue, depth = (suspects, 1) if suspects else (pending, workers)
            while not broken and queue and len(inflight) < depth:
                t, lost = queue[0]
                try:
                    f = pool.submit(_execute, trial_fn, t)
                except BrokenProcessPool:  # the pool broke before its futures told us
                    broken = True
                    break
                queue.popleft()
                inflight[f] = (t, lost, queue is suspects)
            if inflight:
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for f in done:
                    t, lost, alone = inflight.pop(f)
                    exc = f.exception()
                    if isinstance(exc, BrokenProcessPool):
                        broken = True
                        if not alone:
                            suspects.append((t, lost))
                        elif lost + 1 > max_lost:
                            emit(
                                _record(
                                    t, "failed", f"worker lost {lost + 1} times ({_reason(exc)})", attempts=lost + 1
                                )
                            )
                        else:
                            suspects.append((t, lost + 1))
                    elif isinstance(exc, KeyboardInterrupt):
                        # Ctrl-C on a terminal reaches the workers too: not the trial's failure.
                        raise KeyboardInterrupt
                    elif exc is not None:
                        emit(_record(t, "failed", _reason(exc), attempts=lost + 1))
                    else:
                        emit(_record(t, "ok", done=f.result(), attempts=lost + 1))
            # Every future of a broken pool fails: once they all have, start a new pool.
            if broken and not inflight:
                pool.shutdown(wait=False, cancel_futures=True)
                pool, broken = process_pool(workers, initializer=initializer), False
    except BaseException:
        # Ctrl-C: stop now rather than after the trials in flight (no public API stops a worker).
        for p in list(getattr(pool, "_processes", {}).values()):
            p.terminate()
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _run_dask(todo: list[Trial], client: "distributed.Client", trial_fn: TrialFn, emit: Callable[[dict], None]) -> None:
    """The same trials on a Dask cluster. The scheduler itself reruns a task whose worker died,
    up to its `distributed.scheduler.allowed-failures` (default 3), then reports KilledWorker:
    recorded as failed with that reason."""
    from distributed import as_completed

    futures = {client.submit(_execute, trial_fn, t, key=f"trial-{t.key}", pure=False): t for t in todo}
    try:
        for f in as_completed(futures):
            t = futures.pop(f)
            exc = f.exception()
            if exc is None:
                emit(_record(t, "ok", done=f.result()))
            else:
                emit(_record(t, "failed", _reason(exc)))
            f.release()
    except BaseException:
        client.cancel(list(futures))
        raise


def check_out_dir(out_dir: str | Path, resume: bool, results_name: str = RESULTS_NAME) -> None:
    """Refuse, before anything is written, to mix a new sweep into an earlier one's results."""
    path = Path(out_dir) / results_name
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise SpecError(f"output path exists and is not a directory: {out_dir}")
    if not resume and path.exists() and path.stat().st_size > 0:
        raise SpecError(f"{path} exists: pass --resume to continue that sweep, or another --out")
    if results_name == RESULTS_NAME and Path(out_dir).is_dir():
        check_no_other_run(Path(out_dir))


def check_no_other_run(out_dir: Path) -> None:
    """A sweep writes summary.json, as `tanview reorient` does: pointed at a reorient, render or
    accuracy run's directory it overwrote that run's summary (and left its other files beside the
    sweep's). Refused, naming what is there."""
    own = {RESULTS_NAME, SUMMARY_NAME, SPEC_NAME}
    is_sweep = (out_dir / RESULTS_NAME).exists() or (out_dir / SPEC_NAME).exists()
    names = sorted(
        p.name
        for p in out_dir.iterdir()
        if any(p.match(pattern) for pattern in outputs.RUN_FILES)
        and (p.name not in own or not is_sweep)
        and not p.match("sweep_*.png")
    )
    if names:
        raise SpecError(
            f"--out {out_dir} holds another command's run ({', '.join(names)}): a sweep would overwrite its "
            "summary.json; pass another --out"
        )


def spec_record(spec: SweepSpec) -> dict:
    """The resolved spec as JSON data (its base scenario with every key): what `SPEC_NAME` holds."""
    return {"spec": outputs._jsonable(dataclasses.asdict(spec))}


def _flatten(x: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(x, dict):
        out: dict[str, Any] = {}
        for k, v in x.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out or {prefix: {}}
    if isinstance(x, list) and any(isinstance(v, (dict, list)) for v in x):
        out = {f"{prefix}.length": len(x)}
        for i, v in enumerate(x):
            out.update(_flatten(v, f"{prefix}[{i}]"))
        return out
    return {prefix: x}


def spec_changes(old: dict, new: dict, most: int = 3) -> list[str]:
    """The dotted keys whose values differ between two spec records, as "key old -> new"."""
    a, b = _flatten(old.get("spec", {})), _flatten(new.get("spec", {}))
    changed = [k for k in sorted(set(a) | set(b)) if a.get(k, "(none)") != b.get(k, "(none)")]
    return [f"{k} {json.dumps(a.get(k, '(none)'))} -> {json.dumps(b.get(k, '(none)'))}" for k in changed[:most]] + (
        [f"and {len(changed) - most} more"] if len(changed) > most else []
    )


def check_same_spec(out_dir: Path, record: dict) -> None:
    """--resume continues the sweep `out_dir` holds only with the spec it was started with: with
    another, its finished trials would be mixed with trials of other settings (the overlap of
    two specs' keys is no guard: a changed runs_per_cell or one changed range keeps most)."""
    path = out_dir / SPEC_NAME
    if not path.is_file():
        return  # a sweep of an earlier version, or none yet: check_resume judges its records
    if not resume_keys(out_dir / RESULTS_NAME):
        return  # no trial finished: nothing would be mixed, the new spec replaces the old
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SpecError(f"--resume: cannot read {path}: {exc}") from None
    changes = spec_changes(old if isinstance(old, dict) else {}, record)
    if changes:
        raise SpecError(
            f"--resume: the spec differs from the one that started the sweep in {out_dir} ({'; '.join(changes)}): "
            "resume with that spec, or pass another --out"
        )


def resume_keys(path: Path) -> set[str]:
    """The trial keys in the results file `path` that --resume continues (empty if there is none);
    SpecError for a file that is not a results file: a line that is no record (only the last may be
    cut, by a crash)."""
    keys: set[str] = set()
    if not path.exists():
        return keys
    lines = path.read_text(errors="replace").splitlines(keepends=True)
    for n, line in enumerate(lines, 1):
        if not line.endswith("\n") or not line.strip():
            continue  # the partial last line of a crash; blank lines
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            rec = None
        if not (isinstance(rec, dict) and isinstance(rec.get("key"), str) and "status" in rec):
            raise SpecError(
                f"--resume: {path} line {n} is not a trial record ({line.strip()[:40]!r}): not a results file"
            )
        keys.add(rec["key"])
    return keys


def check_resume(path: Path, trials: list[Trial]) -> None:
    """--resume continues the sweep whose results `path` holds: refuse a file that is not a results
    file, or that holds none of these trials (another spec's or another experiment's)."""
    keys = resume_keys(path)
    if keys and not keys & {t.key for t in trials}:
        # tanview accuracy's runs file: its scenario is checked apart, so its options differ.
        who = (
            "another spec, seed or scenario wrote them"
            if path.name == RESULTS_NAME
            else "they were run with other options: --camera, --noise-px or --box"
        )
        raise SpecError(
            f"--resume: none of the {len(keys)} records in {path} is a trial of this run ({who}): "
            "resume with those, or pass another --out"
        )


def run_trials(
    trials: list[Trial],
    out_dir: str | Path,
    *,
    trial_fn: TrialFn,
    results_name: str = RESULTS_NAME,
    workers: int = 1,
    client: "Client | None" = None,
    resume: bool = False,
    max_lost: int = 2,
    progress: bool | None = None,
    inline: bool = False,
    on_record: Callable[[dict], None] | None = None,
    desc: str = "sweep",
    initializer: Callable[[], None] | None = None,
    spec_record: dict | None = None,
) -> tuple[dict[str, dict], list[Trial]]:
    """Resumable execution, shared by `tanview sweep` and `tanview accuracy --resume`: run the
    trials not yet in `out_dir/results_name` (all of them unless `resume`), appending each record
    (`_record`) as it finishes. `client`: a Dask distributed Client, else a local pool of `workers`
    processes; `inline`: in this process instead (one worker, no pool: a trial that raises is
    recorded, one that kills the process is not). `on_record(record)` is called as each finishes;
    `initializer` runs once in each worker of the local pool; `spec_record` is written to
    `out_dir/SPEC_NAME` once the results file is locked. Trials of a cell that cannot run
    (`Trial.invalid`) are recorded as failed without running. Returns (records by key, finished
    now or before; the trials run now)."""
    from tqdm import tqdm

    check_out_dir(out_dir, resume, results_name)
    if resume:
        check_resume(Path(out_dir) / results_name, trials)
    out = outputs.prepare_dir(out_dir)
    path = out / results_name
    previous = read_results(path) if resume else {}
    todo = [t for t in trials if t.key not in previous]
    records = {k: r for k, r in previous.items()}
    results = ResultsFile(path)
    if spec_record is not None:
        try:
            # After the lock: a second sweep refused above must not overwrite the first one's.
            outputs.write_json(out / SPEC_NAME, spec_record)
        except BaseException:
            results.close()
            raise
    wanted = {t.key for t in trials}
    failed = [sum(1 for k, r in previous.items() if k in wanted and r["status"] != "ok")]
    bar = tqdm(
        total=len(trials),
        initial=len(trials) - len(todo),
        unit="trial",
        desc=desc,
        disable=(not sys.stderr.isatty()) if progress is None else not progress,
        dynamic_ncols=True,
    )
    bar.set_postfix(failed=failed[0])
    # Piped to a file or `tee`, tqdm's bar is off: a plain line now and then tells a researcher
    # reading the log how far a long sweep is.
    log_lines = bar.disable and progress is None
    started, last_line, emitted, ran = time.monotonic(), [time.monotonic()], [0], [0]
    found = len(trials) - len(todo)

    def emit(rec: dict) -> None:
        results.append(rec)
        records[rec["key"]] = rec
        failed[0] += rec["status"] != "ok"
        bar.set_postfix(failed=failed[0], refresh=False)
        bar.update(1)
        emitted[0] += 1
        ran[0] += rec.get("attempts", 1) > 0  # a cell that cannot run is recorded, not run
        now = time.monotonic()
        done = found + emitted[0]
        if log_lines and (now - last_line[0] >= PROGRESS_LINE_S or done == len(trials)):
            last_line[0] = now
            line = progress_line(done, len(trials), failed[0], ran[0], now - started)
            print(line, file=sys.stderr, flush=True)
        if on_record is not None:
            on_record(rec)

    try:
        for t in todo:
            if t.invalid:
                emit(_record(t, "failed", f"not run: {t.invalid}", attempts=0))
        todo = [t for t in todo if not t.invalid]
        if todo:
            if client is not None:
                _run_dask(todo, client, trial_fn, emit)
            elif inline:
                _run_inline(todo, trial_fn, emit)
            else:
                # No more processes than trials: each spawned worker imports the package and Drake.
                _run_local(todo, max(1, min(int(workers), len(todo))), trial_fn, max_lost, emit, initializer)
    finally:
        bar.close()
        results.close()
    return records, todo


def progress_line(done: int, total: int, failed: int, run_now: int, elapsed_s: float) -> str:
    """One plain progress line (done, failed, rate, time left) for a log without a terminal;
    the rate counts only the trials run in this process, not those a --resume found."""
    rate = run_now / elapsed_s if elapsed_s > 0 else 0.0
    if done >= total:
        left = "done"
    elif rate > 0:
        left = f"{(total - done) / rate / 60.0:.1f} min left"
    else:
        left = "time left unknown"
    return f"sweep: {done}/{total} trials, {failed} failed, {rate * 60.0:.1f} trials/min, {left}"


def _run_inline(todo: list[Trial], trial_fn: TrialFn, emit: Callable[[dict], None]) -> None:
    """The trials one after another in this process (a viewer such as Meshcat lives here)."""
    for t in todo:
        try:
            done = _execute(trial_fn, t)
        except Exception as exc:  # noqa: BLE001 (a trial that raises is recorded; the others go on)
            emit(_record(t, "failed", _reason(exc)))
        else:
            emit(_record(t, "ok", done=done))


def run_sweep(
    trials: list[Trial],
    out_dir: str | Path,
    *,
    trial_fn: TrialFn,
    workers: int = 1,
    client: "Client | None" = None,
    resume: bool = False,
    max_lost: int = 2,
    progress: bool | None = None,
    spec: SweepSpec | None = None,
    initializer: Callable[[], None] | None = None,
) -> dict:
    """Run the trials not yet in `out_dir/results.jsonl` (all of them unless `resume`), appending
    each record as it finishes; then the summary of every trial in the spec (also summary.json).
    `client`: a Dask distributed Client, else a local pool of `workers` processes. With `spec`,
    --resume refuses a spec other than the one the sweep was started with (`check_same_spec`).
    `initializer` runs once in each worker of the local pool (`run_trials`)."""
    t0 = time.perf_counter()
    record = None
    if spec is not None:
        record = spec_record(spec)
        if resume:
            check_same_spec(Path(out_dir), record)
    records, todo = run_trials(
        trials,
        out_dir,
        workers=workers,
        client=client,
        resume=resume,
        trial_fn=trial_fn,
        max_lost=max_lost,
        progress=progress,
        spec_record=record,
        initializer=initializer,
    )
    summary = summarize(trials, records)
    cpu = sum(records[t.key].get("cpu_time_s") or 0.0 for t in todo if t.key in records)
    summary["sweep"] = {
        "trials_run_now": len(todo),
        "wall_time_s": time.perf_counter() - t0,
        "trial_cpu_time_s": cpu,
        "executor": "dask" if client is not None else f"local x{max(1, int(workers))}",
    }
    outputs.write_json(Path(out_dir) / SUMMARY_NAME, summary)
    return summary


# ---------------------------------------------------------------------------------------------
# Summary
def _stats(values: Sequence[float | None]) -> tuple:
    v = np.asarray([x for x in values if x is not None], float)
    if not len(v):
        return None, None
    return float(np.median(v)), float(np.percentile(v, 90))


def summarize(trials: list[Trial], records: dict[str, dict]) -> dict:
    """Per cell: n finished, failed, converged, median and 90th percentile of the joint-space and
    tangent-plane errors (every finished run, converged or not, as in accuracy.summarize), median
    control updates. Timing is left out: the table depends on the trials' results only."""
    cells, grids = {}, {}
    for t in trials:
        c = cells.setdefault(
            t.cell,
            {
                "grid": t.grid,
                "cell": t.cell,
                "settings": dict(t.settings),
                "planned": 0,
                "_ok": [],
                "failed": 0,
                "failure_reasons": [],
            },
        )
        c["planned"] += 1
        g = grids.setdefault(t.grid, {"name": t.grid, "axes": {}})
        for k, v in t.settings:
            vals = g["axes"].setdefault(k, [])
            if v not in vals:
                vals.append(v)
        r = records.get(t.key)
        if r is None:
            continue
        if r["status"] == "ok":
            c["_ok"].append(r["result"])
        else:
            c["failed"] += 1
            if r.get("reason") and r["reason"] not in c["failure_reasons"]:
                c["failure_reasons"].append(r["reason"])
    rows = []
    for c in sorted(cells.values(), key=lambda c: c["cell"]):
        ok = c.pop("_ok")
        je = _stats(r["joint_error_deg"] for r in ok)
        te = _stats(r["tangent_plane_error_deg"] for r in ok)
        conv = sum(bool(r["converged"]) for r in ok)
        c.update(
            n=len(ok),
            converged=conv,
            converged_fraction=conv / len(ok) if ok else None,
            median_joint_error_deg=je[0],
            p90_joint_error_deg=je[1],
            median_tangent_plane_error_deg=te[0],
            p90_tangent_plane_error_deg=te[1],
            median_control_updates=float(np.median([r["control_updates"] for r in ok])) if ok else None,
        )
        rows.append(c)
    done = sum(c["n"] for c in rows)
    failed = sum(c["failed"] for c in rows)
    return {
        "trials": len(trials),
        "finished": done,
        "failed": failed,
        "missing": len(trials) - done - failed,
        "grids": [
            {"name": g["name"], "axes": [{"field": k, "values": v} for k, v in g["axes"].items()]}
            for g in grids.values()
        ],
        "cells": rows,
    }


def _settings_text(settings: dict) -> str:
    return " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in settings.items())


def format_table(summary: dict) -> str:
    """The summary as a fixed-width table, one row per cell. The grid and settings columns are as
    wide as their longest entry: cut at 12 and 44 characters, two cells of a grid over
    end_effector.light_radius printed the same row text."""

    def num(v: float | None, fmt: str = "{:.3f}"):
        return "-" if v is None else fmt.format(v)

    cells = summary["cells"]
    wg = max([len("grid"), *(len(c["grid"]) for c in cells)])
    ws = max([len("settings"), *(len(_settings_text(c["settings"])) for c in cells)])
    head = (
        f"{'grid':<{wg}} {'settings':<{ws}} {'n':>3} {'fail':>4} {'conv':>4} {'joint med':>9} {'joint p90':>9} "
        f"{'tan med':>8} {'tan p90':>8} {'upd':>5}"
    )
    lines = [head, "-" * len(head)]
    for c in cells:
        lines.append(
            f"{c['grid']:<{wg}} {_settings_text(c['settings']):<{ws}} {c['n']:>3} {c['failed']:>4} {c['converged']:>4} "
            f"{num(c['median_joint_error_deg']):>9} {num(c['p90_joint_error_deg']):>9} "
            f"{num(c['median_tangent_plane_error_deg']):>8} {num(c['p90_tangent_plane_error_deg']):>8} "
            f"{num(c['median_control_updates'], '{:.0f}'):>5}"
        )
    lines.append(
        f"{summary['finished']} of {summary['trials']} trials finished, {summary['failed']} failed"
        + (f", {summary['missing']} missing" if summary["missing"] else "")
    )
    # Why, once per cell and reason: a failed count alone sent the user to results.jsonl.
    for c in cells:
        for reason in c.get("failure_reasons", [])[:2]:
            lines.append(f"failed: {c['grid']} {_settings_text(c['settings'])}: {reason}")
    return "\n".join(lines)


__all__ = [
    "Axis",
    "ExperimentParams",
    "Grid",
    "SpecError",
    "SweepSpec",
    "Trial",
    "ValueRange",
    "check_out_dir",
    "expand",
    "find_spec",
    "fixed_image_size_camera",
    "format_table",
    "load_spec",
    "read_results",
    "run_sweep",
    "summarize",
    "trial_seed",
]
