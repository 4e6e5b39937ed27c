# make serve  - install everything and run the service on http://$(HOST):$(PORT)
# make test   - install everything and run the whole test suite (core ctest + pytest)
# make bench, make bench-speed, make load - benchmarks: their reports go to build/ (OUT=docs updates the tracked ones)
PYTHON ?= python3
VENV ?= .venv
HOST ?= 127.0.0.1
PORT ?= 8000
PY := $(VENV)/bin/python
SOURCES := $(shell find core service -type f -not -path '*/__pycache__/*') CMakeLists.txt pyproject.toml

.PHONY: serve test deps core-test pytest sanitize fuzz fuzz-slice stress openapi bench bench-speed sweep cold load attack clean

serve: deps
	$(VENV)/bin/zraster serve --host $(HOST) --port $(PORT)

test: deps core-test pytest sanitize fuzz-slice

deps: $(VENV)/.installed

# Each step says what it does first: a fresh install takes a few minutes, mostly building the core.
$(VENV)/.installed: $(SOURCES)
	@echo "deps 1/4: Debian packages (compilers, CMake, GLM, Chromium; apt only installs what is missing)"
	scripts/install-system-deps.sh
	@echo "deps 2/4: the Python environment in $(VENV)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@echo "deps 3/4: zraster and its Python dependencies: compiling the C++ core takes a minute or two"
	@echo '$(PY) -m pip install ".[test]"'
	@bash -o pipefail -c '$(PY) -m pip install ".[test]" | { grep -v "^Requirement already satisfied" || true; }'
	@echo "deps 4/4: installed; zraster $$($(PY) -c 'import zraster; print(zraster.__version__)') is ready in $(VENV)"
	touch $@

core-test:
	cmake -S . -B build/core -DZR_BUILD_TESTS=ON > /dev/null
	cmake --build build/core --parallel
	ctest --test-dir build/core --output-on-failure

pytest: deps
	$(PY) -m pytest

# The core and a slice of the Python suite under AddressSanitizer + UBSan (gcc). Python is not
# linked with libstdc++, so it is preloaded too, or ASan cannot intercept C++ throws.
ASAN_ENV := LD_PRELOAD="$$(gcc -print-file-name=libasan.so) $$(gcc -print-file-name=libstdc++.so)" ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 \
	UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 ZRASTER_CORE_LIBRARY=$(CURDIR)/build/asan/core/libzraster.so
sanitize: deps
	cmake -S . -B build/asan -DZR_SANITIZE=ON -DZR_BUILD_TESTS=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	cmake --build build/asan --parallel
	ASAN_OPTIONS=abort_on_error=1 ctest --test-dir build/asan --output-on-failure
	$(ASAN_ENV) $(PY) -m pytest -q -p no:cacheprovider tests/test_render_contract.py tests/test_color.py tests/test_stress.py tests/test_one_reader.py tests/test_scene_errors.py \
		tests/test_fast_paths.py tests/test_skip_rules.py

# libFuzzer on the render path (clang): FUZZ_SECONDS of it, on a copy of the corpus.
FUZZ_SECONDS ?= 60
fuzz: deps
	CC=clang CXX=clang++ cmake -S . -B build/fuzz -DZR_FUZZ=ON -DZR_BUILD_TESTS=OFF > /dev/null
	cmake --build build/fuzz --parallel
	rm -rf build/fuzz-corpus build/fuzz-artifacts && mkdir -p build/fuzz-artifacts
	cp -r core/fuzz/corpus build/fuzz-corpus
	build/fuzz/core/zraster_fuzz -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 \
		-print_final_stats=1 -artifact_prefix=build/fuzz-artifacts/ build/fuzz-corpus > build/fuzz.log 2>&1 \
	  && tail -n 12 build/fuzz.log \
	  || { tail -n 60 build/fuzz.log; echo "fuzz: a crash is in build/fuzz-artifacts/: copy it into core/fuzz/crashes/ and fix it"; exit 1; }
fuzz-slice: fuzz

# The long stress run: thousands of random cases per property.
stress: deps
	ZRASTER_STRESS_EXAMPLES=2000 ZRASTER_STRESS_RANDOM=1 $(PY) -m pytest -q -p no:cacheprovider tests/test_stress.py

openapi: deps
	$(PY) -m zraster.openapi > openapi/openapi.json

# Benchmarks write their reports to build/; `make bench OUT=docs` updates the tracked ones in docs/.
OUT ?= build
bench: deps
	$(PY) -m bench.accuracy --out $(OUT)
	$(PY) -m bench.color_speed

load: deps
	$(PY) -m bench.load --out $(OUT)

# Hostile requests, full size, against a server under prlimit --as: a table; non-zero on a miss.
attack: deps
	$(PY) -m bench.attack

bench-speed: deps
	scripts/install-system-deps.sh speed
	$(PY) -m pip install -q ".[speed]"
	$(PY) -m bench.speed --out $(OUT)

# Scenes along one knob at a time (materials, coverage, lights, samples, ...) against llvmpipe.
sweep: deps
	scripts/install-system-deps.sh speed
	$(PY) -m pip install -q ".[speed]"
	$(PY) -m bench.sweep --out $(OUT)

# A cold first frame from a dict, step by step: import, writing and reading the dict, first render.
cold: deps
	$(PY) -m bench.cold

clean:
	rm -rf build $(VENV)
