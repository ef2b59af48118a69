# pre-commit hooks that run the project's own pinned tools from the environment (`pip install -e ".[lint]"`),
# so nothing is downloaded when they run: `pre-commit install`, then every commit is checked.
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
        name: mypy (src/)
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
