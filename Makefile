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

# The real-browser and desktop-viewer tests (tests/test_viewer.py) drive Debian's Chromium through
# its chromedriver (Selenium, from the test extra) and open MuJoCo's desktop viewer under Xvfb.
# Installed here when missing (apt-get; as root, else through sudo), so `make test` works on a
# fresh clone. Without them those tests fail and say so; they never skip.
.PHONY: browser
browser:
	@missing=""; \
	for pair in chromium:/usr/bin/chromium chromium-driver:/usr/bin/chromedriver xvfb:/usr/bin/xvfb-run; do \
	  test -x "$${pair#*:}" || missing="$$missing $${pair%%:*}"; \
	done; \
	if [ -n "$$missing" ]; then \
	  sudo=""; [ "$$(id -u)" = 0 ] || sudo=sudo; \
	  echo "installing$$missing (apt-get)"; \
	  $$sudo apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -qq $$missing; \
	fi

# Two test processes (pytest-xdist); tests marked xdist_group("wall_clock_timing") (real-time
# pacing, SIGKILL timing) share one of them, so that two never run at once. The 15 slowest
# tests are listed at the end. PYTEST_ARGS adds options, e.g. PYTEST_ARGS=--hypothesis-profile=ci
test: $(STAMP) browser
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --dist loadgroup --durations=15 $(PYTEST_ARGS)

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) results results.old-*
