# make demo / make test: both create .venv when missing, install slc with its test
# extras, make sure a libLLVM that Mitsuba's llvm backend can use is present, then run.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-fast lint setup llvm clean bench gpu-bundle

setup: $(STAMP) llvm

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

# LLVM 15 crashes Mitsuba's renderer on AVX-512 CPUs (DESIGN.md section 2); Dr.Jit picks
# the newest libLLVM it finds, so installing Debian's libllvm19 is enough.
llvm:
	@ls /usr/lib/*/libLLVM-19*.so* /usr/lib/*/libLLVM.so.19* >/dev/null 2>&1 || ls /usr/lib/llvm-19/lib/libLLVM*.so* >/dev/null 2>&1 || \
	  { echo "installing libllvm19 (Mitsuba's llvm backend needs LLVM >= 16 here)"; \
	    SUDO=$$(command -v sudo >/dev/null && [ "$$(id -u)" != 0 ] && echo sudo); \
	    $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libllvm19 >/dev/null; }

# The default built-in scene with stochastic light culling, and uniform sampling for the same time.
demo: setup
	$(BIN)/slc render building-5k --sampler slc --time 20 --res 480x270 --out out/building-5k-slc.exr
	$(BIN)/slc render building-5k --sampler uniform --time 20 --res 480x270 --out out/building-5k-uniform.exr

# Two test processes (pytest-xdist): most tests are bound by Python and kernel compilation, one core each.
TEST_WORKERS ?= 2
test: setup lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) tests

# The unit-level tests (tests/conftest.py FAST_MODULES; about a minute on 2 cores): a quick check while editing.
test-fast: setup lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) -m "not slow" tests

lint: setup
	$(BIN)/ruff check src tests benchmarks

bench: setup
	$(BIN)/python benchmarks/throughput.py --out benchmarks/results/throughput.json

# Mitsuba + Dr.Jit for a GPU device machine, within one call's size limit (benchmarks/gpu/run.sh).
gpu-bundle: setup
	$(BIN)/python benchmarks/gpu/bundle.py

clean:
	rm -rf $(VENV) out .pytest_cache
