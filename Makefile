PYTHON ?= python3
CC ?= cc
PIP := $(PYTHON) -m pip install -q --disable-pip-version-check

.PHONY: install test bench lint vcm

install:
	$(PIP) -e '.[test]'

test: install
	$(PYTHON) -m pytest -q

bench: install
	$(PYTHON) bench/run.py

lint: install
	$(PYTHON) -m ruff check darcgen tests bench examples

vcm: install
	$(PYTHON) -m darcgen vcm --out out/vcm

include mk/emit.mk
