# pre-commit hooks, all run from the project's own venv (no hook repository is cloned, so this
# works offline): ruff and pre-commit-hooks come with `pip install -e '.[dev]'`.
# Install once per clone with `.venv/bin/pre-commit install`; run by hand with
# `.venv/bin/pre-commit run --all-files`. The hooks find the tools on PATH: activate the venv
# (`. .venv/bin/activate`) before committing, or the hooks fail with "executable not found".
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: trailing-whitespace
        name: trim trailing whitespace
        entry: trailing-whitespace-fixer
        language: system
        types: [text]
      - id: end-of-file-fixer
        name: fix end of files
        entry: end-of-file-fixer
        language: system
        types: [text]
      - id: check-yaml
        name: check yaml
        entry: check-yaml
        language: system
        types: [yaml]
