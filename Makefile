# Set-up and entry points. Every target creates .venv when it is missing.
PYTHON ?= python3
VENV ?= .venv
# The pinned CPU build of torch, installed before the project so pip never fetches a CUDA build.
# Override with e.g. `make test TORCH_SPEC="torch==2.5.1"` or TORCH_SPEC= to skip.
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test train train-ablations bench fuzz wheel clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	if [ -n "$(TORCH_SPEC)" ]; then $(PY) -m pip install --quiet "$(TORCH_SPEC)"; fi
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hybridplan demo --out demo_plan.png

test: $(STAMP)
	$(PY) -m pytest

train: $(STAMP)
	$(PY) scripts/train_checkpoints.py

# Table 2's dynamic-head ablations (about 25 minutes each on 2 CPU cores with the own-mode stage; reuses train's cache and features)
train-ablations: $(STAMP)
	$(PY) scripts/train_checkpoints.py --only ablations

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

# 2,500 seeded fuzzed scenes through plan(): crashes, NaN and unflagged implausible plans must be 0
fuzz: $(STAMP)
	$(PY) scripts/fuzz.py --scenes 2500

# A wheel with the shipped configs and checkpoints inside (no download: build deps from .venv)
wheel: $(STAMP)
	rm -rf build  # setuptools would ship stale modules left in build/lib
	$(PY) -m pip wheel . --no-deps --no-build-isolation -w dist

clean:
	rm -rf $(VENV)
