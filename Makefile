# The two commands of the README. Each creates or reuses .venv by itself.
VENV ?= .venv
export MUJOCO_GL ?= egl

.PHONY: setup demo lint test docs

setup:
	@VENV=$(VENV) scripts/setup.sh

demo: setup
	$(VENV)/bin/neupro-gym demo --out demo

lint: setup
	$(VENV)/bin/python -m ruff check .
	$(VENV)/bin/python -m ruff format --check .

test: lint
	$(VENV)/bin/python -m pip install -q -c constraints.txt -e '.[ray]'
	$(VENV)/bin/python -m pytest

docs: setup
	$(VENV)/bin/python -m pip install -q -e '.[docs]'
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/python -m mkdocs build --strict
