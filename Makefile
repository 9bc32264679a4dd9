# The two commands of the README: `make run` (dashboard on the embedded default) and `make test`;
# `make reproduce` checks the measured figures, `make figures` / `make docs` rebuild the docs' images and
# CLI reference, `make screenshot` refreshes the dashboard screenshot.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-all bench setup reproduce screenshot train-embedded docs figures
setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)

run: $(STAMP)
	$(VENV)/bin/vlalens dashboard

test: $(STAMP)
	$(VENV)/bin/ruff check core app tests benchmarks scripts
	$(PY) -m pytest -q -n 2 --dist loadgroup

test-all: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadgroup -m ''

# Rerun the measured tables and check each claim in assets/claims.yaml against the interval measured now;
# fails where a claim the project says it meets falls outside (a target recorded as missed is reported, not
# failed). Not part of `make test` (several hours: 750 rollouts). Docs: docs/reproducibility.md.
# One table: make reproduce ONLY=fig3
reproduce: $(STAMP)
	$(VENV)/bin/vlalens reproduce $(if $(ONLY),--only $(ONLY))

# docs/cli.md from the argparse parser (tests/docs/test_cli_reference.py fails when it is stale).
docs: $(STAMP)
	$(PY) scripts/cli_docs.py

# The results pages' images (docs/img/) from assets/claims.yaml and docs/results/data/; a results dir instead:
# make figures SRC=runs/reproduce/fig3
figures: $(STAMP)
	$(VENV)/bin/vlalens figures $(SRC) --out docs/img

# The README's dashboard screenshot, refreshed on purpose (tests never write tracked files).
screenshot: $(STAMP)
	$(PY) scripts/screenshot.py

# Rebuild the embedded policy from scratch (scripted demos, prefix cache, expert), timed by phase;
# OUT defaults to a dir in the cache (OUT=assets/embedded replaces the shipped checkpoint).
train-embedded: $(STAMP)
	bash scripts/train_embedded.sh $(OUT)

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(PY) $$f || exit 1; done
