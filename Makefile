# eqtrack_ros developer entry points.  Everything runs from a local .venv
# that is (re)built from setup.py / setup.cfg; no system ROS install needed.

PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.stamp

.PHONY: venv test test-fast demo policies bench clean

# pytest-xdist workers of `make test` (its in-process part) and `make test-fast`
TEST_WORKERS ?= auto

venv: $(STAMP)

# Re-runs pip only when the packaging metadata changes (or .venv is missing).
$(STAMP): setup.py setup.cfg package.xml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --disable-pip-version-check -q --upgrade pip setuptools wheel
	$(VPY) -m pip install --disable-pip-version-check -q -e '.[dev]'
	touch $(STAMP)

# Everything (what CI runs), in two parts: the in-process tests (no ROS processes, no DDS, no colcon: the `ros`
# marker, set by test/conftest.py) on every core (pytest-xdist, one module per worker: most of their time is XLA
# compiling, one core each), then the tests that start ROS processes one at a time (they measure a flight's
# messages, and each starts several processes of its own). Both parts always run; make fails if either does.
# Both persist XLA compilations (test/conftest.py: the nodes' cache, $EQTRACK_JAX_CACHE, safe to delete;
# `EQTRACK_JAX_CACHE= make test` runs cold, as a fresh machine does). `make test TEST_WORKERS=0`: one process.
test: $(STAMP)
	@$(VPY) -m pytest -q --durations=15 $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadscope) \
		-m "not ros" test; inproc=$$?; \
	$(VPY) -m pytest -q --durations=15 -m ros test; ros=$$?; \
	echo "make test: in-process tests exit $$inproc, ROS tests exit $$ros"; [ $$inproc -eq 0 ] && [ $$ros -eq 0 ]

# test-fast runs on every core (pytest-xdist, one module per worker: module fixtures are built once) with a
# persistent JAX compile cache of its own (.cache/jax-tests; safe to delete, `make clean` does): most of the
# in-process suite's time is XLA compilation of the same programs, run after run.
TEST_JAX_CACHE := $(CURDIR)/.cache/jax-tests
test-fast: $(STAMP)
	JAX_COMPILATION_CACHE_DIR=$(TEST_JAX_CACHE) JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0 \
	JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES=0 $(VPY) -m pytest -q -n $(TEST_WORKERS) --dist loadscope -m "not ros" test

# The product: a 30 s lockstep closed-loop flight of the quadrotor with its shipped policy (sim, reference,
# tracker and MCAP recorder as separate processes over DDS on loopback); prints a short table (RMS errors,
# latency, failsafes), draws the flight next to the bag (<bag>.png) and says where both are; --json F for scripts.
# The bag is under runs/bags/. Falls back to the core demo while no quadrotor policy is shipped.
DEMO_POLICY := policies/quadrotor/se2xr.json
demo: $(STAMP)
	@if [ -f $(DEMO_POLICY) ]; then \
		ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/closed_loop --system quadrotor --duration 30 --plot; \
	else \
		echo "$(DEMO_POLICY) not shipped yet: running the core demo"; \
		$(VENV)/bin/eqtrack verify-symmetry && $(VENV)/bin/eqtrack rollout --system particle --steps 200; \
	fi

# Regenerates the shipped policies/ (every variant, every seed, learning curves, Fig. 1 panels):
# scripts/make_policies.sh documents the seeds, budgets and overrides (SYSTEMS=..., SEEDS=..., QUADROTOR_SEEDS=...).
policies: $(STAMP)
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" bash scripts/make_policies.sh

bench: $(STAMP)
	$(VPY) bench/env_throughput.py

clean:
	rm -rf $(VENV) build install log .pytest_cache .cache *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
