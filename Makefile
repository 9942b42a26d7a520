# gem_occ_ros: `make demo`, `make test`, `make venv` (see README.md).
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP_DEPS := $(VENV)/.stamp-deps
STAMP_IFACE := $(VENV)/.stamp-interfaces
STAMP_PROJECT := $(VENV)/.stamp-project
IFACE_SRC := $(wildcard gem_occ_interfaces/msg/*.msg gem_occ_interfaces/srv/*.srv) gem_occ_interfaces/CMakeLists.txt \
	gem_occ_interfaces/package.xml $(wildcard tools/interfaces/tf2_msgs/msg/*.msg) tools/build_interfaces.sh \
	tools/cmake/fix_wheel_python_includes.cmake
# Keep all ROS 2 traffic of tests and the demo on this host (see config/fastdds_localhost.xml).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export FASTRTPS_DEFAULT_PROFILES_FILE := $(CURDIR)/config/fastdds_localhost.xml
export PIP_DISABLE_PIP_VERSION_CHECK := 1

.PHONY: venv test lint typecheck format demo clean bench-deps

venv: $(STAMP_PROJECT)

$(STAMP_DEPS): requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24" "setuptools>=69" wheel
	$(PY) -m pip install -q -r requirements.txt
	@touch $@

$(STAMP_IFACE): $(STAMP_DEPS) $(IFACE_SRC)
	tools/build_interfaces.sh $(VENV) gem_occ_interfaces
	@# tf2_msgs has no wheel: build TFMessage from its definition unless a real tf2_msgs is importable.
	@if $(PY) -c "import tf2_msgs.msg" 2>/dev/null && [ ! -f $(VENV)/share/tf2_msgs/.gem_occ_build_stamp ]; then \
		echo "interfaces: using the installed tf2_msgs"; else tools/build_interfaces.sh $(VENV) tools/interfaces/tf2_msgs; fi
	@touch $@

$(STAMP_PROJECT): $(STAMP_IFACE) setup.py setup.cfg package.xml
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@# Compile the numba kernels into their disk cache now, so the first node start only loads them.
	$(VENV)/bin/gem-occ warm-up
	@touch $@

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# mypy alone (its configuration, mypy.ini, names the packages it checks).
typecheck: venv
	$(VENV)/bin/mypy

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

test: venv lint
	$(VENV)/bin/pytest

demo: venv
	$(VENV)/bin/gem-occ demo

# Optional peers (Open3D TSDF) and dask for `gem-occ bench suite` / `bench quality` (requirements-bench.txt).
bench-deps: venv
	@$(PY) -c "import ctypes; ctypes.CDLL('libusb-1.0.so.0')" 2>/dev/null || \
		echo "bench-deps: libusb-1.0-0 is missing (open3d needs it): apt-get install libusb-1.0-0"
	$(PY) -m pip install -q -r requirements-bench.txt

clean:
	rm -rf build out .pytest_cache
