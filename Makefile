# lcla: the README's two commands (`make demo`, `make test`) plus benchmarks and lint.
VENV   ?= .venv
PY     := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export HF_HUB_OFFLINE ?= 1

# Tests run on TEST_WORKERS pytest-xdist workers (make test TEST_WORKERS=auto: one per core; 0: no workers, in one process);
# --dist loadgroup: each test is a unit of its own, except a module with a module-scoped fixture (built once) and a
# docs page (its blocks run in order), each one xdist_group (tests/conftest.py); units go out slow first, in
# collection order (--no-loadscope-reorder), so the long tests start early and the short ones balance the workers.
TEST_WORKERS ?= 2
PYTEST := $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder --durations=15 --ignore=tests/benchmarks

.PHONY: install demo demo-stock paper results results-ablations test test-fast bench lint clean

install:
	@scripts/bootstrap.sh

demo: install
	$(VENV)/bin/lcla-demo

demo-stock: install  # make demo plus a stock LeRobot ACT (lerobot-train, 300 steps: +6-17 min on 2 cores, docs/eval.md)
	$(VENV)/bin/lcla-demo --stock_policies='[act]'

paper: install  # the paper's scale on lcla-tiny; add --backbone=<snapshot> --device=cuda on a GPU (README)
	$(VENV)/bin/lcla-demo --preset=paper --output_dir=outputs/paper

results: install  # docs/results.md: the main table at the scale 2 CPU cores finish (~2 h); resumable: rerun after a kill
	$(VENV)/bin/lcla-demo --preset=results --output_dir=outputs/results --docs=true --ship=true

results-ablations: install  # docs/results_ablations.md: robustness and d_z 128/256/512 in Room B on make results' run, the paper's protocol (its Tables 3 and 4; ~45 min)
	$(VENV)/bin/lcla-demo --preset=results-ablations --output_dir=outputs/results --docs=true --protocols='[paper]'

test: install  # the whole suite (CI: .ci/run)
	$(PYTEST) tests

test-fast: install  # the developer's answer in about 2 minutes: everything but the slow and end-to-end tests
	$(PYTEST) -m "not slow and not e2e" tests

bench: install
	$(PY) -m pytest -q -s tests/benchmarks

lint: install  # ruff's linter and formatter (CI runs it before the suite: .ci/run)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) outputs .pytest_cache
