# The two commands of the README. Both do all of their own set-up on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# A local CPU build of torch; any other torch would pull a multi-GB CUDA build.
TORCH_PIN := torch==2.13.0

.PHONY: demo test venv install install-dev clean web voices

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# Install the torch pin first when no torch is present, so the range in pyproject.toml is met
# by it and nothing pulls a CUDA build.
$(VENV)/.torch: $(BIN)/python
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q $(TORCH_PIN)
	touch $@

# The synth extra (eSpeak NG) for the demo's speech and the synthetic corpus.
$(VENV)/.installed: $(VENV)/.torch pyproject.toml
	$(BIN)/python -m pip install -q -e ".[synth]"
	touch $@

$(VENV)/.installed-dev: $(VENV)/.installed
	$(BIN)/python -m pip install -q -e ".[dev]"
	@tools/install_voices.sh
	@$(BIN)/python -m pip install -q -e ".[voices]" || echo "note: pyworld did not install (it may need a C++ compiler): pitch / formant augmentation and the Festival HTS voice are skipped, their tests too"
	@if ! command -v npm >/dev/null 2>&1; then echo "npm not found: the viewer's three.js is not built (its browser tests will skip)"; \
	elif ! $(MAKE) --no-print-directory web; then echo "warning: make web failed; the viewer tests will retry it"; fi
	touch $@

# The web viewer's three.js, from the npm registry (web/package-lock.json), copied into the package.
VENDOR_STAMP := emodiffusion/serve/static/vendor/three/VERSION.json
web: $(VENDOR_STAMP)

$(VENDOR_STAMP): web/package.json web/package-lock.json web/build.mjs
	cd web && npm ci --no-audit --no-fund --loglevel=error && node build.mjs

# Festival and flite for the synthetic corpus (apt, as root; a message and no failure otherwise).
voices:
	@tools/install_voices.sh

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

demo: $(VENV)/.installed
	$(BIN)/python -m emodiffusion.demo

test: $(VENV)/.installed-dev
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) demo-out
