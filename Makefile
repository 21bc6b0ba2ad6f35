# Two entry points on a fresh machine: `make demo` and `make test`.
# Both create .venv when missing and install the project with its dev extras.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
DEMO   ?= demo-out
# Project-local tools (not Python): the Khronos glTF validator, run by the exchange tests.
TOOLS  ?= .tools
GLTF_VALIDATOR ?= gltf-validator@2.0.0-dev.3.10
# three.js for the registry's 3D preview (registry/web/vendor.py serves it from .tools; no CDN)
THREE ?= three@0.187.0
# mp4box.js, GPAC's JavaScript MP4Box (Debian has no gpac package): reads our ISOBMFF files in tests
MP4BOXJS ?= mp4box@2.4.1

# `make screenshots`: the browser tests' screenshots of the registry pages (home, package, request)
# and timings.json, written to $(SHOTS)
SHOTS  ?= screenshots

.PHONY: demo test test-fast lint bench bench-all clean tools bytecode screenshots

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "arfsec needs Python >= 3.11")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]' --config-settings editable_mode=compat
	$(MAKE) bytecode
	touch $(STAMP)

# Bytecode for the project's own modules, written once here: machines that set
# PYTHONDONTWRITEBYTECODE (ours do) would otherwise compile arfsec on every `arf` run, about
# 0.1 s (issue 15). pip already compiles what it installs into site-packages; an editable
# install leaves the sources here, so they are compiled here. Run again after editing.
bytecode:
	$(BIN)/python -m compileall -q -j 0 arfsec registry

# DEMO_SERVE=1 make demo: keep the registry serving at the end (its page for the demo avatar is
# printed) until interrupted
demo: $(STAMP) tools
	bash scripts/demo.sh $(DEMO)

lint: $(STAMP)
	$(BIN)/ruff check arfsec registry tests benchmarks
	$(BIN)/mypy

# Project-local node tools, pinned: the Khronos glTF validator (exchange tests), three.js (the
# registry's 3D preview) and mp4box.js (GPAC's JavaScript MP4Box: the ISOBMFF tests' independent
# parser). One npm install of all three when any is missing or at another version (npm prunes
# what a --no-save install does not name). Without node or npm (or offline) their tests skip and
# say why (under CI=true they fail), and pages show PNG previews.
tools:
	@if command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1; then \
	  test -f $(TOOLS)/node_modules/gltf-validator/package.json && \
	  grep -qs '"version": "$(THREE:three@%=%)"' $(TOOLS)/node_modules/three/package.json && \
	  grep -qs '"version": "$(MP4BOXJS:mp4box@%=%)"' $(TOOLS)/node_modules/mp4box/package.json || \
	  npm install --prefix $(TOOLS) --no-save --no-audit --no-fund --loglevel=error $(GLTF_VALIDATOR) $(THREE) $(MP4BOXJS) || \
	  echo "note: could not install $(GLTF_VALIDATOR) $(THREE) $(MP4BOXJS): their tests will skip and registry pages show PNG previews"; \
	else \
	  echo "note: node/npm not found; the glTF validator and mp4box.js tests will skip and registry pages show PNG previews"; \
	fi

test: lint tools
	$(BIN)/python -m pytest -q -n 2

# The inner loop: tests over ~2 s are marked slow and skipped, properties run a sixth of their
# examples (tests/_hypothesis.py), two workers (pytest-xdist). `make test` still runs everything.
test-fast: $(STAMP) tools
	HYPOTHESIS_PROFILE=fast $(BIN)/python -m pytest -q -m 'not slow' -n 2 $(PYTEST_ARGS)

screenshots: $(STAMP) tools
	mkdir -p $(SHOTS)
	ARFSEC_SCREENSHOTS="$(abspath $(SHOTS))" $(BIN)/python -m pytest -q tests/registry/web/test_browser.py
	@echo "screenshots and timings in $(SHOTS)/"

# `make bench`: every speed claim of the docs against this run (benchmarks/claims.py: one table,
# claim, measured, the baseline of the same run, verdict); `make bench-all`: the other benchmarks
bench: $(STAMP) bytecode
	$(BIN)/python benchmarks/claims.py

bench-all: $(STAMP) bytecode
	$(BIN)/python benchmarks/bench_startup.py
	$(BIN)/python benchmarks/bench_partial_read.py --size-mib 256
	$(BIN)/python benchmarks/bench_stream_decode.py
	$(BIN)/python benchmarks/bench_sign_verify.py --size-mib 1024 --repeat 3
	$(BIN)/python benchmarks/bench_verified_load.py
	$(BIN)/python benchmarks/bench_web_pages.py

clean:
	rm -rf $(VENV) $(DEMO) $(TOOLS) $(SHOTS) .pytest_cache .mypy_cache .ruff_cache
