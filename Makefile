# One machine: `make up` starts Redis (if none answers; warns if the one it finds does not persist), the API and one
# worker; `make down` stops them.
# Settings come from the environment (SHAPE_TRANSFER_*, see docs/service.md).

PYTHON3  ?= python3.11
VENV     := .venv
PY       := $(VENV)/bin/python
RUN      := .run
REDIS_URL := $(or $(SHAPE_TRANSFER_REDIS_URL),redis://127.0.0.1:6379/0)
HOST     := $(or $(SHAPE_TRANSFER_HOST),127.0.0.1)
PORT     := $(or $(SHAPE_TRANSFER_PORT),8000)
URL      := http://$(HOST):$(PORT)

.PHONY: up down test openapi venv chromium screenshots blender

venv: $(VENV)/.installed

# creates the venv if missing, (re)installs the project when pyproject.toml changed
$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON3) -m venv $(VENV)
	PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 $(PY) -m pip install -q -e '.[dev]'
	$(PY) -c "import solver"  # compiles the numba kernels once (15-20 s; cached beside them), not in the first worker
	touch $@

# Blender as a Python module, in a venv of its own (a 300 MB wheel with its own numpy): FBX in and out goes through
# it (solver/io/fbx.py, SHAPE_TRANSFER_BLENDER_PYTHON), and tests/rig checks a skeletal result with Blender's own
# glTF and FBX importers when it is there
blender: .venv-blender/.installed

.venv-blender/.installed:
	test -x .venv-blender/bin/python || $(PYTHON3) -m venv .venv-blender
	.venv-blender/bin/python -m pip install -q bpy==4.2.0 numpy==1.26.4
	touch $@

node_modules/.package-lock.json: package-lock.json
	npm ci --no-audit --no-fund

# start NAME COMMAND...: run COMMAND in the background with $(RUN)/NAME.pid and $(RUN)/NAME.log, unless running
define start
	if [ -f $(RUN)/$(1).pid ] && kill -0 $$(cat $(RUN)/$(1).pid) 2>/dev/null; then \
	  echo "$(1): already running (pid $$(cat $(RUN)/$(1).pid))"; \
	else \
	  setsid $(2) >>$(RUN)/$(1).log 2>&1 & echo $$! >$(RUN)/$(1).pid; echo "$(1): started (log $(RUN)/$(1).log)"; \
	fi
endef

# stop NAME: SIGTERM the pid in $(RUN)/NAME.pid, SIGKILL after 15 s, remove the pidfile
define stop
	if [ -f $(RUN)/$(1).pid ]; then \
	  pid=$$(cat $(RUN)/$(1).pid); kill $$pid 2>/dev/null; \
	  for i in $$(seq 150); do kill -0 $$pid 2>/dev/null || break; sleep 0.1; done; \
	  kill -9 $$pid 2>/dev/null; rm -f $(RUN)/$(1).pid; echo "$(1): stopped"; \
	fi
endef

up: venv
	mkdir -p $(RUN)
	$(PY) -m service.embedded_redis ensure --url $(REDIS_URL) --run-dir $(RUN)
	@$(call start,api,env SHAPE_TRANSFER_REDIS_URL=$(REDIS_URL) $(PY) -m uvicorn --factory service.app:create_app --host $(HOST) --port $(PORT))
	@$(call start,worker,env SHAPE_TRANSFER_REDIS_URL=$(REDIS_URL) $(PY) -m worker)
	@for i in $$(seq 120); do \
	  $(PY) -c "import httpx,sys; sys.exit(httpx.get('$(URL)/readyz').status_code != 200)" 2>/dev/null && break; \
	  sleep 0.5; done; \
	$(PY) -c "import httpx,sys; sys.exit(httpx.get('$(URL)/readyz').status_code != 200)" 2>/dev/null \
	  || { echo "not ready: see $(RUN)/api.log and $(RUN)/worker.log"; exit 1; }
	@echo "shape-transfer is up at $(URL)  (API docs: $(URL)/docs; stop with make down)"

down:
	@$(call stop,worker)
	@$(call stop,api)
	@test -x $(PY) && $(PY) -m service.embedded_redis stop --url $(REDIS_URL) --run-dir $(RUN) || true

# The tests start their own Redis on a free loopback port, their own workers and API.
test: venv node_modules/.package-lock.json
	$(PY) -m pytest -q

openapi: venv
	$(PY) -m service.openapi

# The browser the studio page tests drive (tests/page/test_studio_page.py): Debian's, never a downloaded build.
chromium:
	test -x /usr/bin/chromium || { apt-get update -qq && apt-get install -y -qq chromium; }

# Rewrites docs/screenshots/studio-*.png from a real run of the page.
screenshots: venv node_modules/.package-lock.json chromium
	STUDIO_SCREENSHOTS=docs/screenshots $(PY) -m pytest -q tests/page/test_studio_page.py -k "example or contact or tools or sequence or textured or skeletal"
