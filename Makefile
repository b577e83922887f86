# Two entry points on a fresh machine: `make reorient` (the main job) and `make test`.
# Each creates .venv and installs the package (editable) on first use; later runs reuse it.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: reorient render test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[test]'
	touch $(STAMP)

reorient: $(STAMP)
	$(VENV)/bin/tanview reorient --out $(OUT)/reorient

render: $(STAMP)
	$(VENV)/bin/tanview render --out $(OUT)/render

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/bench_pipeline.py

clean:
	rm -rf $(VENV) $(OUT)
