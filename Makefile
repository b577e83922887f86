# Two entry points on a fresh machine: `make reorient` (the main job) and `make test`.
# Each creates .venv and installs the package (editable) on first use; later runs reuse it.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: reorient render test bench clean browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[test]'
	touch $(STAMP)

reorient: $(STAMP)
	$(VENV)/bin/tanview reorient --out $(OUT)/reorient

render: $(STAMP)
	$(VENV)/bin/tanview render --out $(OUT)/render

test: $(STAMP) browser
	$(VENV)/bin/python -m pytest -q

# Headless chromium for tests/test_visualization.py (loads the replay HTML). Installed with apt only
# when it is missing and apt is available; never fails the build (the browser test then skips).
browser:
	@if command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ]; then :; \
	elif command -v apt-get >/dev/null 2>&1; then \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >/dev/null 2>&1 \
	  || { apt-get update >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >/dev/null 2>&1; } \
	  || echo "browser: could not install chromium; the replay browser test will skip"; \
	else echo "browser: no chromium and no apt-get; the replay browser test will skip"; fi

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/bench_pipeline.py

# docs/scenario.md is generated from the Scenario dataclasses' documentation (tests fail when stale).
.PHONY: docs scenario-docs
docs: scenario-docs
scenario-docs: $(STAMP)
	$(VENV)/bin/tanview scenario --describe --markdown > docs/scenario.md.tmp && mv docs/scenario.md.tmp docs/scenario.md

clean:
	rm -rf $(VENV) $(OUT)
