# The two commands: `make test` and `make demo`. Both create .venv when it is missing and
# install the pinned environment (requirements.lock; torch is exactly 2.13.0, CPU build).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO   := build/demo

.PHONY: test demo bench clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	test -f $(DEMO)/pipeline.toml || $(VENV)/bin/motionpipe init $(DEMO) --synthetic
	$(VENV)/bin/motionpipe -C $(DEMO) run
	$(VENV)/bin/motionpipe -C $(DEMO) run --dag humanml3d
	$(VENV)/bin/motionpipe -C $(DEMO) export hml3d --out $(DEMO)/HumanML3D --overwrite
	$(VENV)/bin/motionpipe validate hml3d $(DEMO)/HumanML3D
	$(VENV)/bin/motionpipe -C $(DEMO) status

bench: $(STAMP)
	$(PY) bench/bench_plan_noop.py
	$(PY) bench/bench_executor_overhead.py
	$(PY) bench/bench_hml263.py --quick
	$(PY) bench/bench_xpose.py --clips 200
	$(PY) bench/bench_shard_format.py
	$(PY) bench/bench_shards.py
	$(PY) bench/bench_t2mgpt_vq_step.py --quick

clean:
	rm -rf $(VENV) build .pytest_cache
