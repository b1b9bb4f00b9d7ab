# SPDX-License-Identifier: BSD-3-Clause
# `make demo` and `make test` each set themselves up on a fresh machine: they create .venv
# if it is missing, install shearcast (a non-editable wheel build) with what it needs, then run.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.shearcast-installed
SOURCES := $(shell find pyproject.toml CMakeLists.txt native src io viewer -type f \
             -not -name '*.pyc' -not -path '*/__pycache__/*' 2>/dev/null)

.PHONY: demo test install native-tests sanitize lint bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(PY) $(SOURCES)
	$(PY) -m pip install --quiet ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/shearcast render sample_data/ct_head_phantom_philips/dicom -o demo.png --preset ct-bone \
	    --azimuth 30 --elevation 10 --zoom 1.5

test: $(STAMP)
	QT_QPA_PLATFORM=offscreen $(VENV)/bin/pytest $(PYTEST_ARGS)

# The C++ core and its unit tests under AddressSanitizer + UndefinedBehaviorSanitizer.
sanitize: $(PY)
	$(PY) -m pip install --quiet cmake ninja
	$(VENV)/bin/cmake -S . -B build/sanitize -G Ninja -DCMAKE_BUILD_TYPE=Debug \
	    -DSHEARCAST_SANITIZE=ON -DSHEARCAST_PYTHON=OFF -DSHEARCAST_NATIVE_TESTS=ON
	$(VENV)/bin/cmake --build build/sanitize
	cd build/sanitize && ../../$(VENV)/bin/ctest --output-on-failure

# mypy runs outside the repo root: there the io/ folder would shadow the standard library.
lint: $(STAMP)
	$(VENV)/bin/ruff check src io viewer tests bench
	mkdir -p build && cd build && ../$(VENV)/bin/mypy -p shearcast --config-file ../pyproject.toml

# The peer benchmarks; each prints ratios against peers measured in the same run.
bench: $(STAMP)
	$(PY) bench/bench_load.py
	$(PY) bench/bench_raycast.py
	$(PY) bench/bench_volpack.py
	QT_QPA_PLATFORM=offscreen $(PY) bench/bench_viewer.py
	$(PY) bench/bench_batch.py

clean:
	rm -rf build dist $(VENV) demo.png
