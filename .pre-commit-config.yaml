# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install` runs these
# on every commit; they are the same checks as `make lint` and `make typecheck` (CI runs those).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (the package, as make typecheck)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
