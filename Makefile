# genhoi: the two commands for a fresh machine are `make demo` and `make test`.
# Both run scripts/bootstrap.sh first (a no-op check when nothing changed).

VENV ?= .venv
PYTHON := $(VENV)/bin/python
DEMO_TEXT ?= lift the box and put it down
DEMO_OBJECT ?= genhoi_core/assets/objects/box.obj
DEMO_OUT ?= out/demo

export VENV

.PHONY: bootstrap test demo eval eval-quick clean

bootstrap:
	@bash scripts/bootstrap.sh

# pytest exits 5 when it collected no test: that is a failure here, not a pass.
test: bootstrap
	@$(PYTHON) -m pytest -q tests; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$rc

demo: bootstrap
	@if [ ! -f "$(DEMO_OBJECT)" ]; then \
		echo "make demo: object mesh $(DEMO_OBJECT) not found (set DEMO_OBJECT=path/to/mesh.obj)" >&2; exit 1; \
	fi; \
	$(VENV)/bin/genhoi generate "$(DEMO_TEXT)" --object "$(DEMO_OBJECT)" --out "$(DEMO_OUT)" --overwrite --seed 0

# The paper's Tables 1-5 on the synthetic test splits (docs/evaluation.md).
EVAL_OUT ?= out/eval
eval: bootstrap
	$(VENV)/bin/genhoi eval --out "$(EVAL_OUT)"

eval-quick: bootstrap
	$(VENV)/bin/genhoi eval --quick --out "$(EVAL_OUT)_quick"

# Removes CMake build outputs; keeps the venv (delete $(VENV) by hand to start from nothing).
clean:
	rm -rf build
