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

# Two pytest-xdist workers, each test file on one worker (its module fixtures made once): the
# missions and sites are one core each, the two-process and browser tests mostly wait.
# `make test PYTEST_WORKERS=0` runs it in one process.
PYTEST_WORKERS ?= 2
PYTEST_XDIST   := -n $(PYTEST_WORKERS) --dist loadfile

# Everything, the end-to-end missions and the browser tests included (what CI runs).
test: $(VENV)/.stamp-test,console
	$(PY) -m pytest $(PYTEST_XDIST)

# Without the tests marked slow (whole missions, a real browser): under a minute.
test-fast: $(VENV)/.stamp-test,console
	$(PY) -m pytest $(PYTEST_XDIST) -m "not slow"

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
