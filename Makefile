# Two entry points for users: `make demo` and `make test`. Both set up .venv from nothing (idempotent).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DEPS   := $(VENV)/.deps-installed
PKG    := $(VENV)/.pkg-installed
SOURCES := $(shell find crane_sc crane_sim crane_estimator config launch -type f \( -name '*.py' -o -name '*.yaml' \) 2>/dev/null) setup.py setup.cfg package.xml

# DDS traffic stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))

.PHONY: install demo test bench soak clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(DEPS): requirements.txt | $(PY)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# Non-editable install: tests and demos run the installed package, data files (config/, launch/,
# the ament index marker) included, so a green run means the install works.
$(PKG): $(DEPS) $(SOURCES)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall .
	touch $@

install: $(PKG)

demo: install
	$(VENV)/bin/crane-sc demo

# The ROS-free unit layer is CPU-bound and shares nothing: it runs on TEST_JOBS workers (pytest-xdist). The node
# and graph layers start DDS participants and real-time processes whose timing the tests judge: one at a time.
TEST_JOBS ?= 2

test: install
	cd test && CRANE_SC_REQUIRE_INSTALLED=1 ../$(VENV)/bin/python -m pytest -q -p no:cacheprovider -n $(TEST_JOBS) --durations=5 unit
	cd test && CRANE_SC_REQUIRE_INSTALLED=1 ../$(VENV)/bin/python -m pytest -q -p no:cacheprovider --durations=15 node graph

bench: install
	$(PY) bench/run.py

# 10 minutes of sim time, about 5 minutes of wall time: random goals, gusts, noise (issue 5; opt-in, not in `test`)
soak: install
	cd test && CRANE_SC_REQUIRE_INSTALLED=1 CRANE_SC_SOAK=1 ../$(VENV)/bin/python -m pytest -q -s -p no:cacheprovider -m soak graph/test_soak.py

clean:
	rm -rf $(VENV) build *.egg-info
