# Set-up and entry points. `make demo` and `make test` work on a fresh machine
# with only Python 3.10-3.12 and the package registry: they create .venv,
# install the pinned requirements and the four packages, then run.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := src/uam_common src/uam_perception src/uam_control src/uam_bridge src/uam_px4 src/uam_mavros \
        src/uam_bag src/uam_sim
PKG_FILES := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
INTERFACE_FILES := $(wildcard interfaces/*/package.xml interfaces/*/CMakeLists.txt \
                   interfaces/*/msg/*.msg interfaces/*/srv/*.srv)
DEMO_OUT ?= demo_out

.PHONY: all setup demo test lint bench clean

all: test

$(STAMP): requirements.txt requirements-build.txt $(PKG_FILES) $(INTERFACE_FILES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q --upgrade 'pip>=23'
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps $(foreach p,$(PKGS),-e $(p))
	# message packages without a wheel (tf2_msgs): built into .venv unless they import
	$(PY) -m pip install --disable-pip-version-check -q -r requirements-build.txt
	$(PY) tools/build_interfaces.py
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/uam-demo --out $(DEMO_OUT)

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m flake8 src test benchmarks

bench: $(STAMP)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements-bench.txt
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) build install log .pytest_cache
