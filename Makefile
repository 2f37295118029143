# Developer and CI entry points. Everything installs from environment.lock so a
# fresh clone gets exactly the versions the results were produced with.

PYTHON   ?= python3.11
VENV     := .venv
STAMP    := $(VENV)/.installed
# Rendering tests need an offscreen GL; EGL is the fastest headless backend,
# override with MUJOCO_GL=osmesa on machines without an EGL driver.
MUJOCO_GL ?= egl
# Sleeping OpenMP waiters: spinning ones stall torch badly when another process holds a core.
export OMP_WAIT_POLICY ?= PASSIVE
# ISA=avx2 caps torch's (ATen, oneDNN, MKL) and numpy's kernels at AVX2 for every stage, as on the AVX2 machines
# that made every run committed before 24 December 2026: on an AVX-512 machine that gives their bits
# (docs/reproducibility.md, `make check-reproduced ISA=avx2`; the values: densepolicy.reproduced.AVX2_CAPS).
# Empty: each picks its own (a run records torch's choice, in its timings).
ISA ?=
ifeq ($(ISA),avx2)
export ATEN_CPU_CAPABILITY := avx2
export ONEDNN_MAX_CPU_ISA := AVX2
export MKL_ENABLE_INSTRUCTIONS := AVX2
export NPY_DISABLE_CPU_FEATURES := X86_V4 AVX512_ICL AVX512_SPR
else ifneq ($(ISA),)
$(error ISA: expected avx2 or nothing, got '$(ISA)')
endif
# Empty: params.yaml as it is (the quick profile as committed); `cpu`, `paper`: params-cpu.yaml, params-paper.yaml.
PROFILE  ?=
# Prefer the venv's pinned uv so the lock does not depend on what is on PATH.
UV       ?= $(firstword $(wildcard $(VENV)/bin/uv) $(shell command -v uv 2>/dev/null) uv)

.PHONY: venv repro experiment repro-serial check-reproduced profile-check profile-params machine test test-fast test-deps lint format lock clean-venv gpu-check

venv: $(STAMP)

# The stamp makes the (slow, multi-GB) install happen only when the lock is
# newer than the last successful install, and never half-way: it is touched last.
# The lock is the whole closure, so nothing is resolved: --no-deps keeps pip from
# looking a dependency's requirement up on the index, where under --require-hashes
# a release newer than the lock's pin (urllib3 2.8.1 beside the pinned 2.8.0, asked
# for as selenium's urllib3[socks]) stops the install. The project goes in with
# --no-deps too; `pip check` then confirms that the lock meets every requirement.
$(STAMP): environment.lock
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --require-hashes --no-deps -r environment.lock
	$(VENV)/bin/pip install --no-deps -e .
	$(VENV)/bin/pip check
	touch $@

# `make repro` runs the pending train/evaluate stages JOBS at a time (default: one per core) through
# densepolicy.sweep, which records them in dvc.lock and then hands the rest to `dvc repro`;
# SWEEP='--backend slurm --partition ...' sends them to SLURM instead. `make repro-serial` is plain
# `dvc repro`, one stage at a time. Stage commands call `python -m densepolicy...`: the venv comes first on PATH.
JOBS     ?= $(shell nproc)
SWEEP    ?= --backend local -j $(JOBS)

# --allow-missing: runs committed on another machine (metrics in git, stage in dvc.lock, checkpoints
# absent) are not recomputed; demos are remade only where a pending run needs them.
repro: venv profile-check machine
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH $(VENV)/bin/python -m densepolicy.sweep --allow-missing $(PROFILE_FLAG) $(SWEEP)

# Your own experiment (docs/experiments.md): params-$(NAME).yaml, an overlay of FROM (default params.yaml) with
# scale $(NAME) and SET's overrides (Hydra's grammar), run by the sweep outside DVC (SWEEP: on JOBS cores, or
# '--backend slurm ...') into results/$(NAME)/ and compared with FROM. No committed result, params.yaml or dvc.lock changes.
#   make experiment NAME=try SET='train.epochs=3 train.eval_every=1 train.tasks=[hammer-v3]'
experiment: venv
	@test -n "$(NAME)" || { echo "error: NAME=<name> is required, e.g. make experiment NAME=try SET='train.epochs=3 train.eval_every=1'" >&2; exit 2; }
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH $(VENV)/bin/python -m densepolicy.experiment $(NAME) $(if $(FROM),--from $(FROM)) --sweep '$(SWEEP)' --set $(SET)

repro-serial: venv profile-params machine
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH $(VENV)/bin/dvc repro

# Did you reproduce us? Reruns every stage of the profile from scratch through the sweep (its runs
# JOBS at a time, or SWEEP's backend), then lists what differs from the commit: timings only means
# every result was reproduced bit for bit. It first says, per run, whether this machine's kernels can
# reproduce it bit for bit; a run that cannot is compared by its success, within the spread.
check-reproduced: venv profile-check machine
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH $(VENV)/bin/python -m densepolicy.sweep --force $(PROFILE_FLAG) $(SWEEP)
	$(VENV)/bin/python -m densepolicy.reproduced $(if $(PROFILE),--params params-$(PROFILE).yaml)

# The profile stage depends on the name of the device it would time, so its timings are redone on
# another machine (and kept on this one); rewritten only when the name changes.
machine: venv
	$(VENV)/bin/python -m densepolicy.cost.latency --which-device > .machine.new
	cmp -s .machine.new .machine && rm .machine.new || mv .machine.new .machine

# `PROFILE=cpu` first writes params-cpu.yaml over params.yaml, materialised: a profile holds only what it
# changes over the profile it `extends` (densepolicy/params/files.py), and DVC tracks the one params.yaml. Every
# stage records the `scale` key, so results say which profile made them (`git checkout params.yaml` switches back).
# The sweep writes it under the checkout's lock (`--profile`), so a second `make repro` stops before it rewrites
# the params.yaml that the first one's stages read; `repro-serial` writes it here, before `dvc repro` starts.
PROFILE_FLAG = $(if $(PROFILE),--profile params-$(PROFILE).yaml)

profile-check:
ifneq ($(PROFILE),)
	@test -f params-$(PROFILE).yaml || { echo "error: PROFILE=$(PROFILE): no params-$(PROFILE).yaml; expected one of: $(patsubst params-%.yaml,%,$(wildcard params-*.yaml))" >&2; exit 2; }
endif

profile-params: profile-check $(if $(PROFILE),venv)
ifneq ($(PROFILE),)
	$(VENV)/bin/python -m densepolicy.params params-$(PROFILE).yaml > params.yaml.new
	mv params.yaml.new params.yaml
endif

# The Debian packages the tests need (GL for MuJoCo, Chromium and its driver), installed with apt-get where
# missing when run as root; otherwise named with the command that installs them (scripts/test-deps.sh). The
# Slurm tests install and start their own one-node cluster (scripts/slurm-local.sh).
test-deps:
	@scripts/test-deps.sh

# TEST_JOBS pytest-xdist workers (default: one more than the cores, since the suite waits on Slurm, process
# start-up and disk for part of its time: on 2 cores 3 workers kept 183% of CPU busy and took 10 min 17 s where 2
# took 11 min 21 s; 0: no workers, one process). --dist loadgroup keeps each xdist_group on one worker: the local
# Slurm's tests, and those sharing a module-scoped fixture (see tests/conftest.py, which also starts the longest
# tests first: hence --no-loadscope-reorder).
TEST_JOBS ?= $(shell echo $$(( $$(nproc) + 1 )))
PYTEST = MUJOCO_GL=$(MUJOCO_GL) $(VENV)/bin/python -m pytest -q -n $(TEST_JOBS) --dist loadgroup --no-loadscope-reorder

test: venv test-deps
	$(PYTEST)

# The inner loop for a change to one module: every test but those marked slow and the Slurm ones (pytest -m),
# on TEST_JOBS workers. `make test` before a commit.
test-fast: venv
	$(PYTEST) -m "not slow and not slurm"

# The device check (densepolicy/cost/gpucheck.py): the latency stage on CUDA, training and evaluation speed of
# every Table 1 variant at the paper settings, and the GPU-hours they imply; 8 minutes at most on one H100.
# It writes results/latency/<gpu>.json and <gpu>-check.json: commit both.
gpu-check: venv
	MUJOCO_GL=$(MUJOCO_GL) timeout 480 $(VENV)/bin/python -m densepolicy.cost.gpucheck

# ruff's linter and formatter (settings in pyproject.toml); CI runs `make lint`, `make format` rewrites.
lint: venv
	$(VENV)/bin/ruff check src tests scripts
	$(VENV)/bin/ruff format --check src tests scripts

format: venv
	$(VENV)/bin/ruff check --fix src tests scripts
	$(VENV)/bin/ruff format src tests scripts

# Universal + hashed so one lock serves every platform and pip can verify
# each file; the test extra is included so CI has pytest and uv too.
lock:
	$(UV) pip compile --universal --generate-hashes --python-version 3.11 \
		--extra test --custom-compile-command 'make lock' --quiet \
		pyproject.toml -o environment.lock

clean-venv:
	rm -rf $(VENV)

# JupyterLab from the venv, with the project's kernel "densepolicy" (the notebooks ask for it by name)
# registered inside .venv (--sys-prefix, not the user's folders): it runs .venv's python, as the DVC
# notebooks stage does, and Lab starts it in notebooks/, the folder that stage passes papermill as --cwd.
KERNEL := $(VENV)/share/jupyter/kernels/densepolicy/kernel.json

.PHONY: lab
lab: venv $(KERNEL)
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH $(VENV)/bin/jupyter lab notebooks

$(KERNEL): $(STAMP)
	$(VENV)/bin/python -m ipykernel install --sys-prefix --name densepolicy --display-name "Python (densepolicy)"
