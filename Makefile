# levelk_sumo — every entry point of the project.  `make help` lists them.
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
CLI = $(PYTHON) -m levelk_sumo.cli
LEVEL ?= 1
EPISODES ?= 500
SEEDS ?= 0
ARGS ?=

.PHONY: help install system-deps net lint test test-fast smoke bench baseline train-level curriculum evaluate-level \
        evaluate plots claims replay ablation traffic-table train-masked evaluate-masked wheel clean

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

baseline: ## level-0 ego against level-0 traffic, 50 cars, EPISODES episodes: the matrix's first row (publishes)
	$(CLI) baseline --episodes $(EPISODES) --out results/baseline_level0.json --update-readme $(ARGS)

train-level: ## train level LEVEL for training seeds SEEDS (resumes); into outputs/policies unless ARGS=--replace
	$(CLI) train-level --level $(LEVEL) --seeds $(SEEDS) $(ARGS)

curriculum: ## train levels 1..5 for training seeds SEEDS, skipping trained ones and resuming an interrupted one
	$(CLI) curriculum --max-level 5 --seeds $(SEEDS) $(ARGS)

evaluate-level: ## evaluate level LEVEL in its training population, 50 cars, EPISODES episodes (publishes)
	$(CLI) evaluate-level --level $(LEVEL) --episodes $(EPISODES) --update-readme $(ARGS)

evaluate: ## the 6 x 6 policy-level x environment-level matrix, EPISODES per cell (publishes results/matrix/, docs/)
	$(CLI) evaluate --episodes $(EPISODES) --update-readme $(ARGS)

plots: ## redraw docs/matrix.png and docs/training_curves.png from results/matrix/matrix.json and policies/
	$(CLI) plots --update-readme $(ARGS)

claims: ## the paper's claims checked against results/matrix/ and the levels' evaluations (publishes)
	$(CLI) claims --update-readme $(ARGS)

replay: ## show a recorded episode in sumo-gui: make replay RECORDING=recordings/seed_3 [ARGS="--from-moment 20"]
	@test -n "$(RECORDING)" || { echo "usage: make replay RECORDING=path/to/episode_folder [ARGS=...]"; exit 2; }
	$(CLI) replay $(RECORDING) $(ARGS)

ABLATION_SETTINGS = --set agent.double_q=false --set agent.prioritized_replay=false --set agent.dueling=false --set agent.n_steps=1
ablation: ## vanilla DQN at level 1, the full agent's budget: train (resumes), evaluate EPISODES, docs, docs/ablation_level1.png
	$(CLI) train-level --level 1 --store results/ablation/vanilla --runs runs/ablation $(ABLATION_SETTINGS) $(ARGS)
	$(CLI) evaluate-level --level 1 --episodes $(EPISODES) --store results/ablation/vanilla --readme-section ablation --update-readme
	$(CLI) plots --ablation results/ablation/vanilla --update-readme

traffic-table: ## level LEVEL trained in paper and in SUMO traffic (store policies_sumo), each in both traffics, EPISODES per cell (publishes)
	$(CLI) traffic-table --level $(LEVEL) --episodes $(EPISODES) --update-readme $(ARGS)

MASKED_STORE ?= policies_masked
DENSE = --set scene.gap=[0.4,3.0]
train-masked: ## train merging level LEVEL (1, then 3, then 5) with the safety layer into MASKED_STORE (resumes; docs/safety.md)
	$(CLI) train-level --level $(LEVEL) --seeds $(SEEDS) --store $(MASKED_STORE) --runs runs/masked \
	  --config configs/train/level$(LEVEL)_masked.yaml $(ARGS)

evaluate-masked: ## masked levels 1, 3, 5 in the shipped environments, their own populations and denser traffic, against the unmasked (publishes)
	$(CLI) evaluate --levels 1,3,5 --policy-store $(MASKED_STORE) --episodes $(EPISODES) --out results/matrix_masked $(ARGS)
	$(CLI) safety-table --masked results/matrix_masked --policy-store $(MASKED_STORE) --update-readme
	$(CLI) safety-own --policy-store $(MASKED_STORE) --episodes $(EPISODES) --update-readme
	$(CLI) safety-causes --policy-store $(MASKED_STORE) --episodes $(EPISODES) --update-readme
	$(CLI) safety-causes --policy-store $(MASKED_STORE) --episodes $(EPISODES) --set safety.neighbour_front=idm \
	  --update-readme --readme-section safety_causes_idm
	$(CLI) safety-causes --policy-store $(MASKED_STORE) --episodes $(EPISODES) --set safety.horizon=4.0 \
	  --update-readme --readme-section safety_causes_h4
	$(CLI) safety-causes --policy-store $(MASKED_STORE) --episodes $(EPISODES) --set safety.fallback=keep_plan \
	  --update-readme --readme-section safety_causes_keep_plan
	$(CLI) evaluate --levels 1,3,5 --policy-store $(MASKED_STORE) --episodes $(EPISODES) $(DENSE) --out results/matrix_masked_dense $(ARGS)
	$(CLI) evaluate --levels 1,3,5 --episodes $(EPISODES) $(DENSE) --out results/matrix_dense $(ARGS)
	$(CLI) safety-table --unmasked results/matrix_dense --masked results/matrix_masked_dense --policy-store $(MASKED_STORE) \
	  --readme-section safety_dense --update-readme

wheel: ## build the wheel (scenario and shipped policies inside) into dist/
	$(PIP) wheel -q --no-deps -w dist .

clean:
	rm -rf .pytest_cache build dist *.egg-info
