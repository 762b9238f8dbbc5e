# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv and install.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: setup demo test test-ros2-time bench plan clean

$(STAMP): requirements.txt requirements-test.txt setup.py setup.cfg \
		vsa_cubebot_control/servo/_servo_kernel.c vsa_cubebot_control/sim/_torque_arm_kernel.c
	@echo "== setting up $(VENV) (first run downloads numpy, scipy, pin, cyclonedds, mcap ...)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet --progress-bar off -r requirements-test.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

# bytecode for the package, its tests and benches (a no-op when current): every node process the
# tests start imports them, and with PYTHONDONTWRITEBYTECODE set Python would compile them each time
setup: $(STAMP)
	@$(PY) -m compileall -q -j 0 vsa_cubebot_control test bench >/dev/null

demo: setup
	$(VENV)/bin/vsa-cubebot demo

# tools/with_ros2.sh sources a ROS 2 Jazzy first (a sourced shell, /opt/ros/jazzy, or the test fixture
# ../shared/ros2/activate.sh), so the ROS 2 tests run in CI; they skip, with the reason, where none is.
test: setup
	bash tools/with_ros2.sh $(PY) -m pytest

# the ROS 2 part alone (pytest -m ros2) and what it adds to CI, against issue 11's 3-minute goal
test-ros2-time: setup
	bash tools/with_ros2.sh $(PY) bench/bench_ros2_tests.py

bench: setup
	@for b in $(filter-out bench/bench_ros2_tests.py,$(wildcard bench/bench_*.py)); do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info out .pytest_cache
