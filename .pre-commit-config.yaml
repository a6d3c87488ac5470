# pre-commit install   (then every commit runs these; `pre-commit run --all-files` runs them on the tree)
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (lint, the config in pyproject.toml)
        entry: ruff check --fix
        language: system
        types: [python]
