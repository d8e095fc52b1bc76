# The checks of the README's test command, run on each commit (`pre-commit install`).
# Local hooks: they use the tools `pip install -e ".[dev]"` installed, so pre-commit
# fetches nothing and checks with the same pinned versions as CI.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: python -m mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: stubtest
        name: stubtest crowdmap._core
        entry: python -m mypy.stubtest crowdmap._core
        language: system
        files: ^(python/crowdmap/_core\.pyi|src/.*\.rs)$
        pass_filenames: false
      - id: cargo-fmt
        name: cargo fmt --check
        entry: cargo fmt --check
        language: system
        types: [rust]
        pass_filenames: false
      - id: cargo-clippy
        name: cargo clippy
        entry: cargo clippy --release -q -- -D warnings
        language: system
        types: [rust]
        pass_filenames: false
      - id: mkdocs
        name: mkdocs build --strict (the API reference)
        entry: python -m mkdocs build --strict -q --site-dir build/docs
        language: system
        files: ^(python/.*\.py|docs/.*|mkdocs\.yml)$
        pass_filenames: false
