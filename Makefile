# lcla: the README's two commands (`make demo`, `make test`) plus benchmarks and lint.
VENV   ?= .venv
PY     := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export HF_HUB_OFFLINE ?= 1

.PHONY: install demo test bench lint clean

install:
	@scripts/bootstrap.sh

demo: install
	$(VENV)/bin/lcla-demo

test: install
	$(PY) -m pytest -q tests --ignore=tests/benchmarks

bench: install
	$(PY) -m pytest -q -s tests/benchmarks

lint: install
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) outputs .pytest_cache
