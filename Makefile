# levelk_sumo — every entry point of the project.  `make help` lists them.
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
LEVEL ?= 1
EPISODES ?= 500
ARGS ?=

.PHONY: help install system-deps net test smoke bench baseline train-level evaluate-level clean

help:
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

system-deps: ## Debian packages: Xvfb for sumo-gui screenshots, GL/X libraries sumo-gui links
	@if command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    xvfb libgl1 libglu1-mesa libxrender1 libxcursor1 libxft2 libxinerama1 libxrandr2 libxi6 libfontconfig1 >/dev/null; \
	else echo "no apt-get: install Xvfb yourself for the sumo-gui tests"; fi

install: system-deps ## install the package, SUMO (PyPI wheels) and the CPU torch
	$(PIP) install -q "torch==2.13.0"
	$(PIP) install -q -e ".[dev]"

net: ## rebuild sumo_scenarios/merge/merge.net.xml from its plain-XML sources with netconvert
	$(PYTHON) -m levelk_sumo.sumo.netbuild

test: ## the whole test suite (CI runs this)
	$(PYTHON) -m pytest -q

smoke: ## a few short episodes with few cars, through the CLI
	$(PYTHON) -m levelk_sumo.cli.app baseline --episodes 3 --set scene.n_cars=[10,10]

bench: ## decisions/s of the env with 50 level-0 cars beside the SUMO limit, and their ratio
	$(PYTHON) -m levelk_sumo.cli.app bench $(ARGS)

baseline: ## level-0 ego against level-0 traffic, 50 cars, EPISODES episodes: the matrix's first row
	$(PYTHON) -m levelk_sumo.cli.app baseline --episodes $(EPISODES) --out results/baseline_level0.json --update-readme $(ARGS)

clean:
	rm -rf .pytest_cache build *.egg-info

train-level: ## train level LEVEL of the curriculum (resumes an interrupted run from its checkpoint)
	$(PYTHON) -m levelk_sumo.cli.app train-level --level $(LEVEL) $(ARGS)

evaluate-level: ## evaluate level LEVEL in its training population, 50 cars, EPISODES episodes; writes README
	$(PYTHON) -m levelk_sumo.cli.app evaluate-level --level $(LEVEL) --episodes $(EPISODES) --update-readme $(ARGS)

.PHONY: replay
replay: ## show a recorded episode in sumo-gui: make replay RECORDING=recordings/seed_3 [ARGS="--from-moment 20"]
	@test -n "$(RECORDING)" || { echo "usage: make replay RECORDING=path/to/episode_folder [ARGS=...]"; exit 2; }
	$(PYTHON) -m levelk_sumo.cli.app replay $(RECORDING) $(ARGS)

.PHONY: evaluate plots
evaluate: ## the 6 x 6 policy-level x environment-level matrix, EPISODES per cell; results/matrix/, docs/*.png, README
	$(PYTHON) -m levelk_sumo.cli.app evaluate --episodes $(EPISODES) --update-readme $(ARGS)

plots: ## redraw docs/matrix.png and docs/training_curves.png from results/matrix/matrix.json and policies/
	$(PYTHON) -m levelk_sumo.cli.app plots $(ARGS)

.PHONY: curriculum
curriculum: ## train levels 1..5 in order, skipping trained ones and resuming an interrupted one
	$(PYTHON) -m levelk_sumo.cli.app curriculum --max-level 5 $(ARGS)

.PHONY: ablation
ABLATION_SETTINGS = --set agent.double_q=false --set agent.prioritized_replay=false --set agent.dueling=false --set agent.n_steps=1
ablation: ## vanilla DQN at level 1, the full agent's budget: train (resumes), evaluate EPISODES, README, docs/ablation_level1.png
	$(PYTHON) -m levelk_sumo.cli.app train-level --level 1 --store results/ablation/vanilla --runs runs/ablation $(ABLATION_SETTINGS) $(ARGS)
	$(PYTHON) -m levelk_sumo.cli.app evaluate-level --level 1 --episodes $(EPISODES) --store results/ablation/vanilla --readme-section ablation --update-readme
	$(PYTHON) -m levelk_sumo.cli.app plots --ablation results/ablation/vanilla

.PHONY: claims
claims: ## the paper's claims checked against results/matrix/ and policies/level<k>/evaluation.json; README claims section
	$(PYTHON) -m levelk_sumo.cli.app claims --update-readme
