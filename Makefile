PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: setup test demo bench results results-drift lint clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e ".[all]"
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -n 2

demo: $(STAMP)
	$(VENV)/bin/nsb-gym demo rigid_formation --out demo_out

bench: $(STAMP)
	$(PY) benchmarks/bench_nsb.py
	$(PY) benchmarks/bench_envs.py
	$(PY) benchmarks/bench_residual.py
	$(PY) benchmarks/bench_vector.py --skip-vmas   # pip install -e .[bench] for the VMAS column

# the README's residual-learning results (about 2 h on 2 cores: six PPO runs, two at a time)
results: $(STAMP)
	PY=$(PY) bash train/reproduce.sh

# issue 14's results on the drift variants (about 2.5 h on 2 cores; train/configs/)
results-drift: $(STAMP)
	PY=$(PY) bash train/reproduce_drift.sh

lint: $(STAMP)
	$(VENV)/bin/ruff check nsb_gym

clean:
	rm -rf $(VENV) demo_out .pytest_cache runs   # results/ is tracked: the README's models
