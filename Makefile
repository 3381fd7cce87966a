# Set-up, tests and the demo, in a venv at the repo root: .venv for Python 3.11
# (Blender 4.2 - 5.0), .venv313 for Python 3.13 (Blender 5.1+).
#
#   make demo   create the venv if missing, bake the built-in Cornell box into out/
#   make test   create the venv if missing, run pytest on tests/ (everything, as CI does)
#   make test-fast  the inner loop: skips the slow (Cycles, importers) and packaging tests
#
# The Python is the first of $(PYTHON) that runs (default: python3.11, then
# python3.13, then python3; scripts/find_python.sh, which also finds a pyenv
# version that is installed but not selected). Pick one with
# `make test PYTHON=python3.13`; the venv follows the Python (VENV=... overrides).
#
# The repo root *is* the Python package `interleaved_radiosity` (a Blender
# extension's layout). `make venv` makes it importable inside the venv with a
# symlink  <site-packages>/interleaved_radiosity -> <repo root>, so
# `.venv/bin/python -m interleaved_radiosity ...` works from any directory.

PYTHON ?= python3.11 python3.13 python3
PY     := $(shell sh scripts/find_python.sh $(PYTHON))
PYVER  := $(if $(PY),$(shell $(PY) -c 'import sys; print("%d.%d" % sys.version_info[:2])'))
VENV   ?= $(if $(filter 3.11,$(PYVER)),.venv,.venv$(subst .,,$(PYVER)))
VPY    := $(VENV)/bin/python
OUT    ?= out
DEMO_ARGS ?=

.PHONY: venv deps link test test-fast demo build validate clean

venv: deps link

# Pins per Python. numba + llvmlite are the ones scripts/build_extension.py bundles in the
# linux-x64 zip for that Python (tests/test_blender_package.py checks they agree); numpy is
# the range both bpy and that numba accept (numba 0.68.1: numpy 1.22 - 2.5; docs/packaging.md).
#   3.11: bpy 5.0.1 needs numpy>=1.26,<2 (Blender 4.2 - 5.0 ship numpy 1.26).
#   3.13: bpy 5.3.1 needs numpy>=2.2,<3; numba 0.68.1 refuses numpy 2.6+.
PINS_3.11 := bpy==5.0.1 numpy>=1.26,<2 numba==0.68.1 llvmlite==0.50.0 embreex==4.4.0.post1
PINS_3.13 := bpy==5.3.1 numpy>=2.2,<2.6 numba==0.68.1 llvmlite==0.50.0 embreex==4.4.0.post1
PINS      := $(PINS_$(PYVER))

# Creates the venv when missing; runs pip only when an exact pin (==) differs from what is
# installed, or something does not import (numba also refuses a numpy outside its range).
deps:
	@test -n "$(PY)" || { echo "error: no Python runs among: $(PYTHON) (bpy wheels need 3.11 or 3.13; set PYTHON=...)" >&2; exit 2; }
	@test -n "$(PINS)" || { echo "error: bpy wheels need Python 3.11 or 3.13, $(PY) is $(PYVER) (set PYTHON=...)" >&2; exit 2; }
	@test -x $(VPY) || { echo "make: creating $(VENV) with $(PY) (Python $(PYVER))"; $(PY) -m venv $(VENV); }
	@v=$$($(VPY) -c 'import sys; print("%d.%d" % sys.version_info[:2])'); test "$$v" = "$(PYVER)" || \
	  { echo "error: $(VENV) is Python $$v, not $(PYVER): remove it or set VENV=..." >&2; exit 2; }
	@$(VPY) -c 'import sys, importlib.metadata as m; import bpy, embreex, numba, numpy, pytest, hypothesis, matplotlib; \
	  sys.exit(any(m.version(n) != v for n, _, v in (a.partition("==") for a in sys.argv[1:]) if v))' $(foreach p,$(PINS),'$(p)') 2>/dev/null || \
	  $(VPY) -m pip install --quiet $(foreach p,$(PINS),'$(p)') pytest hypothesis matplotlib

link:
	@set -e; site=$$($(VPY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'); \
	if [ "$$(readlink $$site/interleaved_radiosity 2>/dev/null)" != "$(CURDIR)" ]; then \
	  rm -rf "$$site/interleaved_radiosity"; ln -s "$(CURDIR)" "$$site/interleaved_radiosity"; \
	fi

test: venv
	$(VPY) -m pytest -q

test-fast: venv
	$(VPY) -m pytest -q -m "not slow and not packaging"

demo: venv
	$(VPY) -m interleaved_radiosity demo --out-dir $(OUT) $(DEMO_ARGS)

# Blender's own extension tool, shipped in the bpy wheel.
BLENDER_EXT = $(shell $(VPY) -c 'import importlib.util as u, glob, os; print(glob.glob(os.path.join(os.path.dirname(u.find_spec("bpy").origin), "*", "scripts/addons_core/bl_pkg/cli/blender_ext.py"))[0])' 2>/dev/null)
validate: venv
	$(VPY) $(BLENDER_EXT) validate $(CURDIR)

build: venv
	mkdir -p dist && $(VPY) $(BLENDER_EXT) build --source-dir $(CURDIR) --output-dir dist

clean:
	rm -rf $(OUT) dist .pytest_cache

# Benchmarks (not part of `make test`): JSON, PNG and markdown tables into
# benchmarks/out/ (see benchmarks/README.md). BLAS threads fight the ray threads.
.PHONY: bench
bench: venv
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_methods --out benchmarks/out
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_paper --out benchmarks/out
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_whatif --out benchmarks/out
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_speed --out benchmarks/out
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_cycles --out benchmarks/out --cell 0.05
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_large --out benchmarks/out
	# ~50,000 elements: the float32 reference needs ~10 GB and its own process
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_large --out benchmarks/out --target 50000 --reference-out benchmarks/out/ref50000.npz
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_large --out benchmarks/out --target 50000 --reference-in benchmarks/out/ref50000.npz --configs gathering:3072 --snap 0.5
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_adaptive --out benchmarks/out
	# distance to a 2,048-sample Cycles truth on user-built scenes (truth cached in benchmarks/out/truth_cache)
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_truth --out benchmarks/out
	# issue 13: the furnished floor (build times, the OBJ round trip, the harness at 10k)
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.floor_scene --sizes 10000,50000,200000,1000000
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.floor_import --target 50000 --out benchmarks/out
	OPENBLAS_NUM_THREADS=1 $(VPY) -m benchmarks.run_hierarchy --sizes 10000 --method auto --reference tight --repeats 3 --snap 0.05 --max-seconds 280 --ref-max-seconds 280 --out benchmarks/out --tag _10k

# Per-platform extension zips (windows-x64, macos-arm64, macos-x64, linux-x64) into
# dist/, each bundling its embreex, numba and llvmlite wheels for Python 3.11 and 3.13
# (pins per platform and Python; downloaded once into wheels/, gitignored); numpy is
# Blender's own. scripts/build_extension.py; docs/packaging.md.
.PHONY: package
package: venv
	$(VPY) scripts/build_extension.py --output-dir dist --wheel-cache wheels
