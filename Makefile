# The two commands: `make test` and `make demo` (`make check`: the fast tier of `make test`). All
# create .venv when it is missing and install the pinned environment (requirements.lock; torch is
# exactly 2.13.0, CPU build).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO   := build/demo

.PHONY: test check demo bench lock clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

# `make check` (docs/environment.md): the fast tier, the tests not marked `slow` (the engine, schemas,
# readers and features; about 3 minutes on 2 cores). tests/conftest.py says which tests are `slow`.
check: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# `make demo` (docs/demo.md): the synthetic workspace (every source, Xpose included, demo-sized
# training parameters), the `all` DAG (sources -> refinement -> features -> shards -> training ->
# evaluation -> previews), the HumanML3D export and its check, and the HTML report. The exports
# and the report are redone only when the run changed something (the state digest in DEMO_DONE).
MP        := $(VENV)/bin/motionpipe
DEMO_DONE := $(DEMO)/.demo-done

demo: $(STAMP)
	@test -f $(DEMO)/pipeline.toml || $(MP) init $(DEMO) --synthetic
	$(MP) -C $(DEMO) run --dag all
	@if test -f $(DEMO)/report/index.html && $(PY) -m pipeline.stamp $(DEMO) --check $(DEMO_DONE); then \
	  echo "demo is up to date: nothing to run (report: $(DEMO)/report/index.html)"; \
	else \
	  set -ex; rm -f $(DEMO_DONE); \
	  $(MP) -C $(DEMO) export hml3d --out $(DEMO)/HumanML3D --overwrite; \
	  $(MP) validate hml3d $(DEMO)/HumanML3D; \
	  $(MP) -C $(DEMO) report -o $(DEMO)/report; \
	  $(MP) -C $(DEMO) status; \
	  $(PY) -m pipeline.stamp $(DEMO) --write $(DEMO_DONE); \
	  set +x; echo "demo report: $(DEMO)/report/index.html"; \
	fi

bench: $(STAMP)
	$(PY) bench/bench_plan_noop.py
	$(PY) bench/bench_executor_overhead.py
	$(PY) bench/bench_hml263.py --quick
	$(PY) bench/bench_xpose.py --clips 200
	$(PY) bench/bench_shard_format.py
	$(PY) bench/bench_shards.py
	$(PY) bench/bench_t2mgpt_vq_step.py --quick
	$(PY) bench/bench_dask.py --repeat 1
	$(PY) bench/bench_preview.py
	$(PY) bench/bench_ntu_parse.py --mb 10 --repeat 3 --official
	$(PY) bench/bench_synth.py --scale 0.01
	$(PY) bench/bench_scale.py --scale 0.01

# `make lock` (docs/environment.md): a fresh venv from the package registry alone (pyproject's
# dependencies with the test, dask and s3 extras, torch exactly 2.13.0), frozen to plain name==version
# pins. Never freeze an environment that holds hand-installed wheels: pip writes those as file URLs.
LOCKENV := build/lockenv
lock:
	rm -rf $(LOCKENV)
	$(PYTHON) -m venv $(LOCKENV)
	$(LOCKENV)/bin/python -m pip install --quiet --disable-pip-version-check --no-cache-dir \
	  torch==2.13.0 setuptools==84.2.1 -e '.[test,dask,s3]'
	$(LOCKENV)/bin/python -m pip freeze --all --exclude-editable | grep -v '^pip==' > $(LOCKENV)/requirements.lock
	MOTIONPIPE_LOCK_FILE=$(LOCKENV)/requirements.lock $(LOCKENV)/bin/python -m pytest -q -p no:cacheprovider tests/test_lock.py
	mv $(LOCKENV)/requirements.lock requirements.lock
	rm -rf $(LOCKENV)

clean:
	rm -rf $(VENV) build .pytest_cache
