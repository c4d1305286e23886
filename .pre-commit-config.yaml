# pre-commit install: before each commit, the checks that take seconds (the full suite is make test).
# Local hooks run the project's own environment (make install), so nothing is downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (pyproject.toml [tool.ruff])
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format (pyproject.toml [tool.ruff.format]; rewrites the files it reformats)
        entry: .venv/bin/ruff format
        language: system
        types_or: [python, jupyter]
      - id: docs-tables
        name: the generated documentation tables are current (python docs/generate.py)
        entry: .venv/bin/python docs/generate.py --check
        language: system
        pass_filenames: false
        files: ^(acms_fmu/(sim/scenario|model/params|fmu/variables|control/trajectories)\.py|docs/)
      - id: import-layers
        name: the import layers (import-linter, tests/test_layers.py)
        entry: .venv/bin/python -m pytest -q -p no:xdist tests/test_layers.py
        language: system
        pass_filenames: false
        types: [python]
