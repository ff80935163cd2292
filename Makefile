.PHONY: docs test slow

docs:
	python -m sphinx -W --keep-going -b html docs docs/_build/html

test:
	python -m pytest

slow:
	python -m pytest -m slow
