# Every target runs in a virtual environment of its own (.venv, made on first use from
# constraints.txt), so a fresh machine needs only Python 3.11+ and a C compiler and the system
# Python is never modified (it may be "externally managed").
BASE_PYTHON ?= python3
VENV ?= .venv
PYTHON := $(VENV)/bin/python
CC ?= cc

.PHONY: install test bench lint vcm

install: $(VENV)/.installed

# Reinstalled when the dependencies change; the package itself is editable.
$(VENV)/.installed: pyproject.toml constraints.txt
	$(BASE_PYTHON) -m venv $(VENV)
	$(PYTHON) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[test]'
	touch $@

# pytest-xdist: one test worker per core (the suite is CPU-bound: compilers, simulations)
test: install
	$(PYTHON) -m pytest -q -n auto

bench: install
	$(PYTHON) bench/run.py

lint: install
	$(PYTHON) -m ruff check darcgen tests bench examples
	$(PYTHON) -m mypy

vcm: install
	$(PYTHON) -m darcgen vcm --out out/vcm

include mk/emit.mk
