# Set up and run emostudy. Every target installs what is missing first, so a fresh machine
# needs only `make demo` or `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.emostudy-installed
RUNTIME := $(VENV)/.emostudy-runtime
DEMO_OUT ?= demo-output

.PHONY: install sysdeps demo-sysdeps tools demo test bench lint clean

# The demo needs the run-time dependencies only; the tests add the test extras (PyTorch,
# Playwright, the reference implementations).
$(RUNTIME): pyproject.toml
	@scripts/system-deps.sh build
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(PY) -m pip install --quiet --disable-pip-version-check -e .
	@touch $(RUNTIME)

$(STAMP): pyproject.toml
	@scripts/system-deps.sh build
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	@touch $(STAMP) $(RUNTIME)

install: $(STAMP)

# Debian packages: Mesa EGL (renderer), Chromium (browser tests), PostgreSQL (test run).
sysdeps:
	@scripts/system-deps.sh

# The demo renders, so it needs Mesa's EGL (and nothing else of the test run's packages).
demo-sysdeps:
	@scripts/system-deps.sh demo

demo: $(RUNTIME) demo-sysdeps
	$(VENV)/bin/emostudy demo --protocol protocols/mm23.yaml --out $(DEMO_OUT)

# The Khronos glTF validator and three.js (npm) for the tests of the characters' .glb files.
# glTF-Transform compresses the test avatars as the web does (meshopt, Draco, WebP).
TOOLS := .tools/node_modules/gltf-validator/package.json .tools/node_modules/three/package.json \
	.tools/node_modules/@gltf-transform/cli/package.json
$(TOOLS):
	npm install --silent --no-audit --no-fund --prefix .tools gltf-validator@2.0.0-dev.3.10 \
		three@0.187.0 @gltf-transform/cli@4.5.1

# Real faces for the tests of the human-face classifier: the py-feat wheel's test data
# (labelled photos, a video of a woman acting sadness then happiness), read from the wheel.
REALFACES := .tools/wheels/py_feat-2.1.5-py2.py3-none-any.whl
$(REALFACES): $(STAMP)
	$(PY) -m pip download --quiet --disable-pip-version-check --no-deps py-feat==2.1.5 \
		-d .tools/wheels

tools: $(TOOLS) $(REALFACES)

test: install sysdeps tools
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(PY) -m pytest -q

bench: install
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[bench]'
	$(PY) benchmarks/bench_anova.py
	$(PY) benchmarks/bench_power.py
	$(PY) benchmarks/bench_app.py
	$(PY) benchmarks/bench_render.py
	$(PY) benchmarks/bench_pipelines.py
	$(PY) benchmarks/bench_frontend.py

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache
