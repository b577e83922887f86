# Two entry points on a fresh machine: `make reorient` (the main job) and `make test`.
# Each creates .venv and installs the package (editable) on first use; later runs reuse it.
# Nothing here installs system packages except `make browser`, which says so.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
OUT ?= out
LOCK := requirements-lock.txt

.PHONY: reorient render test test-quick lint dev bench browser xvfb lock install-locked clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[test]'
	touch $(STAMP)

reorient: $(STAMP)
	$(VENV)/bin/tanview reorient --force --out $(OUT)/reorient

render: $(STAMP)
	$(VENV)/bin/tanview render --force --out $(OUT)/render

# The whole suite on two processes (pytest-xdist; PYTEST_JOBS=0 runs it in one); --dist loadfile
# keeps each file on one worker, so a module's fixture (one strategy run shared by its tests) runs
# once.
PYTEST_JOBS ?= 2
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n $(PYTEST_JOBS) --dist loadfile

# The edit-and-run loop: everything but the tests marked slow (whole strategy runs, grids).
test-quick: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Development tools (pre-commit, pre-commit-hooks, pip-tools) and the git hook of .pre-commit-config.yaml.
dev: $(STAMP)
	$(VENV)/bin/pip install --quiet -e '.[dev]'
	$(VENV)/bin/pre-commit install

# Headless chromium for tests/test_visualization.py (loads the replay HTML): a SYSTEM package,
# installed with apt-get (as root) only when it is missing; never fails (the browser test then
# skips with a reason). Run it yourself once; .ci/run calls it before `make test`.
browser:
	@if command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ]; then :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >/dev/null 2>&1 \
	  || { apt-get update >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >/dev/null 2>&1; } \
	  || echo "browser: could not install chromium; the replay browser test will skip"; \
	else echo "browser: no chromium and no apt-get; the replay browser test will skip"; fi

# A virtual X display for `--renderer gl` (Drake's RenderEngineGl needs one): Xvfb, a SYSTEM
# package, installed with apt-get (as root) only when it is missing; never fails (without it,
# `--renderer gl` says so and exits 2, and the gl tests skip with a reason). Run it yourself once;
# then start a display, e.g. `Xvfb :99 -screen 0 1024x768x24 & export DISPLAY=:99`, or prefix a
# command with `xvfb-run -a`.
xvfb:
	@if command -v Xvfb >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y xvfb xauth >/dev/null 2>&1 \
	  || { apt-get update >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y xvfb xauth >/dev/null 2>&1; } \
	  || echo "xvfb: could not install Xvfb; --renderer gl will be refused and its tests skip"; \
	else echo "xvfb: no Xvfb and no apt-get; --renderer gl will be refused and its tests skip"; fi

# The exact versions of the environment the README's figures were measured with (drake 1.51.1 on
# Python 3.11): pip-compile resolves pyproject's dependencies and the test extra, constrained to
# the versions installed in $(VENV) (build/installed-versions.txt), so the lock records what ran
# rather than what is newest today.
lock: $(STAMP)
	$(VENV)/bin/pip install --quiet pip-tools
	mkdir -p build
	$(VENV)/bin/pip freeze --exclude-editable > build/installed-versions.txt
	CUSTOM_COMPILE_COMMAND="make lock" $(VENV)/bin/pip-compile --quiet --no-emit-index-url \
	  --no-emit-find-links --strip-extras --extra test --constraint build/installed-versions.txt \
	  --output-file $(LOCK) pyproject.toml

# A venv with exactly the locked versions (use Python 3.11: the lock pins drake 1.51.1).
install-locked:
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r $(LOCK)
	$(VENV)/bin/pip install --quiet --no-deps -e .
	touch $(STAMP)

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/bench_pipeline.py

# docs/scenario.md is generated from the Scenario dataclasses' documentation (tests fail when stale).
.PHONY: docs scenario-docs
docs: scenario-docs
scenario-docs: $(STAMP)
	$(VENV)/bin/tanview scenario --describe --markdown > docs/scenario.md.tmp && mv docs/scenario.md.tmp docs/scenario.md

# The API reference, generated from the docstrings by pdoc (in the `dev` extra) into build/api/
# (not committed): open build/api/index.html. The LeafSystems' pages list their ports.
API_MODULES := tanview_drake tanview_drake.core tanview_drake.vision tanview_drake.systems tanview_drake.sim \
	tanview_drake.evaluation tanview_drake.experiments tanview_drake.viz tanview_drake.cli
.PHONY: api-docs
api-docs: $(STAMP)
	@$(VENV)/bin/python -c "import pdoc" 2>/dev/null || $(VENV)/bin/pip install --quiet -e '.[dev]'
	rm -rf build/api
	$(VENV)/bin/pdoc --docformat markdown -o build/api $(API_MODULES)

clean:
	rm -rf $(VENV) $(OUT)
