# The two commands of the README. Each creates or reuses .venv by itself.
VENV ?= .venv
export MUJOCO_GL ?= egl

.PHONY: setup demo lint test

setup:
	@VENV=$(VENV) scripts/setup.sh

demo: setup
	$(VENV)/bin/neupro-gym demo --out demo

lint: setup
	$(VENV)/bin/python -m ruff check .
	$(VENV)/bin/python -m ruff format --check .

test: lint
	$(VENV)/bin/python -m pytest
