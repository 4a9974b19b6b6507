# teletwin: two commands on a fresh machine — `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
export MUJOCO_GL ?= egl

.PHONY: demo test bench lint console clean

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

test: $(VENV)/.stamp-test,console
	$(PY) -m pytest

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
