# make serve  - install everything and run the service on http://$(HOST):$(PORT)
# make test   - install everything and run the whole test suite (core ctest + pytest)
PYTHON ?= python3
VENV ?= .venv
HOST ?= 127.0.0.1
PORT ?= 8000
PY := $(VENV)/bin/python
SOURCES := $(shell find core service -type f -not -path '*/__pycache__/*') CMakeLists.txt pyproject.toml

.PHONY: serve test deps core-test pytest openapi bench clean

serve: deps
	$(VENV)/bin/zraster serve --host $(HOST) --port $(PORT)

test: deps core-test pytest

deps: $(VENV)/.installed

$(VENV)/.installed: $(SOURCES)
	scripts/install-system-deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q ".[test]"
	touch $@

core-test:
	cmake -S . -B build/core -DZR_BUILD_TESTS=ON > /dev/null
	cmake --build build/core --parallel
	ctest --test-dir build/core --output-on-failure

pytest: deps
	$(PY) -m pytest

openapi: deps
	$(PY) -m zraster.openapi > openapi/openapi.json

bench: deps
	$(PY) -m bench.color_speed

clean:
	rm -rf build $(VENV)
