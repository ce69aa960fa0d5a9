# Two commands do all the set-up: `make demo` (the main job) and `make test`.
# Both create .venv/ when missing and install into it; re-running is quick when nothing changed.

PYTHON ?= python3
VENV ?= .venv
PIP := $(VENV)/bin/pip
# Whatever build pip's configuration offers: on a stock machine PyPI's CUDA wheel. For the CPU build, install
# torch==2.13.0 from https://download.pytorch.org/whl/cpu into .venv/ first (README, Quick start); this keeps it.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
PIP_QUIET := --quiet --disable-pip-version-check

.PHONY: setup setup-test demo test lint clean

setup: $(STAMP)
setup-test: $(TEST_STAMP)

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# BlazePose (MediaPipe 0.10.14) comes without its opencv-contrib dependency so exactly one cv2 is installed;
# `make demo BLAZEPOSE=0` skips it.
BLAZEPOSE ?= 1
COMMA := ,
EXTRAS := ros$(if $(filter 1,$(BLAZEPOSE)),$(COMMA)blazepose)

$(STAMP): $(VENV)/bin/python setup.py setup.cfg package.xml Makefile
	$(PIP) install $(PIP_QUIET) "$(TORCH_SPEC)"
	$(if $(filter 1,$(BLAZEPOSE)),$(PIP) install $(PIP_QUIET) --no-deps mediapipe==0.10.14)
	$(PIP) install $(PIP_QUIET) -e ".[$(EXTRAS)]"
	# compile the RPSM's numba kernels into their on-disk cache once here, not in the first node that runs
	$(VENV)/bin/python -c "from mvpose_ros.core.pose3d import compiled; compiled.wait(600, tuple(compiled.GROUPS))"
	touch $@

$(TEST_STAMP): $(STAMP)
	$(PIP) install $(PIP_QUIET) -e ".[$(EXTRAS),test]"
	touch $@

demo: $(STAMP)
	$(VENV)/bin/mvpose demo

lint: $(TEST_STAMP)
	$(VENV)/bin/ruff check .

test: lint
	$(VENV)/bin/python -m pytest -q

clean:
	rm -rf $(VENV) build install log *.egg-info
