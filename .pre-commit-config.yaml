# `pip install pre-commit && pre-commit install`: ruff's lint and format on every commit (the same checks as `make lint`)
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
