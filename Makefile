# Set-up, tests and the demo. Everything lives in .venv at the repo root.
#
#   make demo   create .venv if missing, bake the built-in Cornell box into out/
#   make test   create .venv if missing, run pytest on tests/
#
# The repo root *is* the Python package `interleaved_radiosity` (a Blender
# extension's layout). `make venv` makes it importable inside the venv with a
# symlink  <site-packages>/interleaved_radiosity -> <repo root>, so
# `.venv/bin/python -m interleaved_radiosity ...` works from any directory.

PYTHON ?= $(shell for p in python3.11 python3.13 python3; do command -v $$p >/dev/null 2>&1 && { echo $$p; break; }; done)
VENV   := .venv
VPY    := $(VENV)/bin/python
OUT    ?= out
DEMO_ARGS ?=

.PHONY: venv deps link test demo build validate clean

venv: deps link

# Creates .venv when missing; installs from PyPI only what does not import yet.
deps:
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	@$(VPY) -c 'import bpy, embreex, numba, numpy, pytest, hypothesis, matplotlib' 2>/dev/null || { set -e; ver=$$($(VPY) -c 'import sys; print("%d.%d" % sys.version_info[:2])'); \
	case $$ver in \
	  3.11) bpy='bpy==5.0.1'; numpy='numpy<2'; numba='numba==0.61.2' ;; \
	  3.13) bpy='bpy>=5.1'; numpy='numpy'; numba='numba' ;; \
	  *) echo "error: bpy wheels need Python 3.11 or 3.13, found $$ver (set PYTHON=...)" >&2; exit 2 ;; \
	esac; \
	$(VPY) -m pip install --quiet "$$bpy" embreex "$$numpy" "$$numba" pytest hypothesis matplotlib; }

link:
	@set -e; site=$$($(VPY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'); \
	if [ "$$(readlink $$site/interleaved_radiosity 2>/dev/null)" != "$(CURDIR)" ]; then \
	  rm -rf "$$site/interleaved_radiosity"; ln -s "$(CURDIR)" "$$site/interleaved_radiosity"; \
	fi

test: venv
	$(VPY) -m pytest -q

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

# Per-platform extension zips (windows-x64, macos-arm64, macos-x64, linux-x64) into
# dist/, each bundling its embreex wheels for Python 3.11 and 3.13 (downloaded
# once into wheels/, gitignored); numpy is Blender's own. scripts/build_extension.py.
.PHONY: package
package: venv
	$(VPY) scripts/build_extension.py --output-dir dist --wheel-cache wheels
