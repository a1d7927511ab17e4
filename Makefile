# levelk_sumo — every entry point of the project.  `make help` lists them.
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
CLI = $(PYTHON) -m levelk_sumo.cli
LEVEL ?= 1
EPISODES ?= 500
SEEDS ?= 0
ARGS ?=

.PHONY: help install system-deps net lint test test-fast smoke bench baseline train-level curriculum evaluate-level \
        evaluate plots claims replay experiment wheel clean

help:
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

system-deps: ## Debian packages: Xvfb for sumo-gui screenshots, GL/X libraries sumo-gui links
	@if command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    xvfb libgl1 libglu1-mesa libxrender1 libxcursor1 libxft2 libxinerama1 libxrandr2 libxi6 libfontconfig1 >/dev/null; \
	else echo "no apt-get: install Xvfb yourself for the sumo-gui tests"; fi

install: system-deps ## install the package (editable), SUMO (PyPI wheels) and the CPU torch
	$(PIP) install -q "torch==2.13.0"   # the CPU build first: an unpinned torch pulls a CUDA build
	$(PIP) install -q -e ".[dev]"

net: ## rebuild sumo_scenarios/merge/merge.net.xml from its plain-XML sources with netconvert
	$(PYTHON) -m levelk_sumo.sumo.netbuild

lint: ## ruff's lint and format checks (configured in pyproject.toml)
	$(PYTHON) -m ruff check .
	$(PYTHON) -m ruff format --check .

test: lint ## lint, then the whole test suite (CI runs this)
	$(PYTHON) -m pytest -q

test-fast: ## the pure-Python, numba and unit tests (no SUMO, no GUI, no Ray, nothing slow): under a minute
	$(PYTHON) -m pytest -q -m "not sumo and not gui and not ray and not slow"

smoke: ## a few short episodes with few cars, through the CLI
	$(CLI) baseline --episodes 3 --set scene.n_cars=[10,10]

bench: ## decisions/s of the env with 50 level-0 cars beside the SUMO limit, and their ratio
	$(CLI) bench $(ARGS)

baseline: ## level-0 ego against level-0 traffic, 50 cars, EPISODES episodes, into outputs/ (ARGS=--update-readme publishes)
	$(CLI) baseline --episodes $(EPISODES) --out outputs/baseline_level0.json $(ARGS)

train-level: ## train level LEVEL for training seeds SEEDS (resumes); into outputs/policies unless ARGS=--replace
	$(CLI) train-level --level $(LEVEL) --seeds $(SEEDS) $(ARGS)

curriculum: ## train levels 1..5 for training seeds SEEDS, skipping trained ones and resuming an interrupted one
	$(CLI) curriculum --max-level 5 --seeds $(SEEDS) $(ARGS)

evaluate-level: ## evaluate level LEVEL in its training population, 50 cars, EPISODES episodes (publishes)
	$(CLI) evaluate-level --level $(LEVEL) --episodes $(EPISODES) --update-readme $(ARGS)

evaluate: ## the 6 x 6 policy-level x environment-level matrix, EPISODES per cell (publishes experiments/curriculum/results/matrix/, docs/)
	$(CLI) evaluate --episodes $(EPISODES) --update-readme $(ARGS)

plots: ## redraw docs/matrix.png and docs/training_curves.png from experiments/curriculum/results/matrix/matrix.json and policies/
	$(CLI) plots --update-readme $(ARGS)

claims: ## the paper's claims checked against experiments/curriculum/results/matrix/ and the levels' evaluations (publishes)
	$(CLI) claims --update-readme $(ARGS)

replay: ## show a recorded episode in sumo-gui: make replay RECORDING=recordings/seed_3 [ARGS="--from-moment 20"]
	@test -n "$(RECORDING)" || { echo "usage: make replay RECORDING=path/to/episode_folder [ARGS=...]"; exit 2; }
	$(CLI) replay $(RECORDING) $(ARGS)

experiment: ## an experiment's recorded commands again, in order: make experiment NAME=masked (no NAME: the list)
	$(CLI) experiment $(NAME) $(ARGS)

wheel: ## build the wheel (scenario and shipped policies inside) into dist/
	$(PIP) wheel -q --no-deps -w dist .

clean:
	rm -rf .pytest_cache build dist *.egg-info
