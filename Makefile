# One entry point for set-up, the main job, the tests and the benchmarks.
# Every target creates .venv if it is missing and installs the package with its test extras.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= results

.PHONY: demo test bench install clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/liveteach demo --force --out $(OUT)

# Two test processes (pytest-xdist); tests marked xdist_group("wall_clock_timing") (real-time
# pacing, SIGKILL timing) share one of them, so that two never run at once. The 15 slowest
# tests are listed at the end. PYTEST_ARGS adds options, e.g. PYTEST_ARGS=--hypothesis-profile=ci
test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --dist loadgroup --durations=15 $(PYTEST_ARGS)

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) results results.old-*
