SHELL=/bin/bash
# What ruff formats and lints (as SB3's LINT_PATHS); mypy checks the package, as SB3's `make type` does.
LINT_PATHS=sb3_frpo/ tests/ benchmarks/ examples/ docs/conf.py

.PHONY: docs test slow format check-codestyle lint type commit-checks

docs:
	python -m sphinx -W --keep-going -b html docs docs/_build/html

test:
	python -m pytest

slow:
	python -m pytest -m slow

format:
	# sort the imports, then format (ruff format, line length 127)
	ruff check --select I --fix ${LINT_PATHS}
	ruff format ${LINT_PATHS}

check-codestyle:
	ruff check --select I ${LINT_PATHS}
	ruff format --check ${LINT_PATHS}

lint:
	# SB3's selection (E, F, B, UP, C90) plus RUF and I, pyproject.toml's [tool.ruff.lint]; any finding fails
	ruff check ${LINT_PATHS}

type:
	mypy sb3_frpo/

commit-checks: format type lint
