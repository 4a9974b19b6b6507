# teletwin: two commands on a fresh machine — `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
export MUJOCO_GL ?= egl

.PHONY: demo test test-fast bench lint console clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# One stamp per extras set, so a changed pyproject.toml reinstalls.
$(VENV)/.stamp-%: pyproject.toml | $(PY)
	$(PIP) install --quiet -e '.[$*]'
	touch $@

$(VENV)/.stamp-base: pyproject.toml | $(PY)
	$(PIP) install --quiet -e .
	touch $@

demo: $(VENV)/.stamp-base
	$(VENV)/bin/teletwin demo

# pytest-xdist workers, each test file on one worker (its module fixtures made once).
# `make test` (what CI runs) is one process by default: its two-process, browser and
# real-time tests hold 1 s liveliness leases and 1 kHz loops, and beside a second worker's
# mission on 2 cores a lease can lapse. `make test PYTEST_WORKERS=2` takes about 6 min
# instead of 11 on a quiet 2-core machine; `make test-fast` (none of those tests) uses 2.
PYTEST_WORKERS ?= 0
PYTEST_XDIST    = -n $(1) --dist loadfile

# Everything, the end-to-end missions and the browser tests included (what CI runs).
test: $(VENV)/.stamp-test,console
	$(PY) -m pytest $(call PYTEST_XDIST,$(PYTEST_WORKERS))

# Without the tests marked slow (whole missions, a real browser): under a minute.
test-fast: $(VENV)/.stamp-test,console
	$(PY) -m pytest $(call PYTEST_XDIST,2) -m "not slow"

bench: $(VENV)/.stamp-bench
	$(PY) -m bench

# The operator console in the browser; e.g. make console CONSOLE_ARGS="--mission space-ball".
console: $(VENV)/.stamp-console
	$(VENV)/bin/teletwin console $(CONSOLE_ARGS)

lint: $(VENV)/.stamp-dev
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench
	$(VENV)/bin/pyright

clean:
	rm -rf $(VENV) runs
