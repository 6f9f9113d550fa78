# paintscan: top-level build. `make test` and `make demo` install what they need.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all test demo deps system-deps venv firmware sim native-test lint typecheck pytest bench clean

all: firmware sim venv

system-deps: .system-deps.stamp
.system-deps.stamp: tools/system-deps.sh
	sh tools/system-deps.sh
	@touch $@

venv: $(STAMP)
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $@

deps: system-deps venv

firmware: system-deps
	$(MAKE) -C firmware

sim: firmware
	$(MAKE) -C firmware/sim

native-test: system-deps
	$(MAKE) -C firmware/test

lint: venv
	$(VENV)/bin/ruff check protocol edge processing tests bench
	$(VENV)/bin/ruff format --check protocol edge processing tests bench

typecheck: venv
	$(VENV)/bin/mypy

pytest: deps firmware sim
	$(VENV)/bin/pytest -q

test: deps firmware sim native-test lint typecheck pytest

demo: deps firmware sim
	$(VENV)/bin/paintscan demo

bench: deps firmware sim
	$(PY) bench/run_all.py

clean:
	$(MAKE) -C firmware clean
	$(MAKE) -C firmware/sim clean
	$(MAKE) -C firmware/test clean
	rm -rf $(VENV) .system-deps.stamp .pytest_cache .mypy_cache .ruff_cache
	find processing -name '*.nbi' -delete -o -name '*.nbc' -delete  # Numba's kernel caches
