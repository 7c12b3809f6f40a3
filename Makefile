# vidfluid: `make demo` and `make test` are all a new user needs (see README.md).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo
CLIPS  ?= clips
CONFIG ?= configs/example.yaml
BATCH_OUT ?= batch
PYTEST_ARGS ?=

.PHONY: install demo test batch clean help

help:
	@echo "make demo   install, make the built-in example clip, run the pipeline on it"
	@echo "make test   install, run the test suite"
	@echo "make batch CLIPS=dir [CONFIG=file]   vidfluid run over every clip in a folder"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,usd]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/vidfluid synth $(DEMO)/clip --kind waves --preset demo
	$(BIN)/vidfluid run configs/demo.yaml --input $(DEMO)/clip/clip.mkv --workdir $(DEMO)/work
	@echo; echo "demo outputs:"
	@echo "  clip and its truth:   $(DEMO)/clip/clip.mkv, $(DEMO)/clip/truth.h5"
	@echo "  stage files:          $(DEMO)/work/RECON.h5 VELOCITY.h5 VOLUME.h5 SIM.h5"
	@echo "  meshes (PLY):         $(DEMO)/work/mesh/fluid_*.ply, crate_*.ply"
	@echo "  rendered video:       $(DEMO)/work/mesh/render.mp4"
	@echo "  one USD file:         $(DEMO)/work/mesh/scene.usdc"
	@echo "  input | height | render: $(DEMO)/work/mesh/side_by_side.mp4"

# One numba thread unless the caller sets NUMBA_NUM_THREADS. The crawl that first prompted this
# (test_rigid_coupling minutes a test in one long pytest process) was numba's TBB layer on this
# machine's libtbb 2021.8, whose cost per parallel launch grew with every launch; vidfluid now
# runs on numba's workqueue layer at two or more threads (vidfluid_cli/__init__.py; its fork-safe
# order, TBB here, at one) and two threads no longer crawl.
# One thread stays the default because it is the faster suite on the shared 2-core machine the
# suite runs on: the whole suite at load 2.5-3.9 took 406 s (252 s CPU) at one thread against
# 459 s (275 s CPU) at two (docs/performance.md "`make test` at one and two numba threads").
# The layer is still checked at two threads (tests/test_threading_layer.py).
test: $(STAMP)
	NUMBA_NUM_THREADS=$${NUMBA_NUM_THREADS:-1} $(BIN)/python -m pytest $(PYTEST_ARGS)

# One target per clip, so `make -j N batch` runs N clips at once, each in its own work folder.
CLIP_FILES := $(sort $(wildcard $(CLIPS)/*.mp4 $(CLIPS)/*.avi $(CLIPS)/*.mov $(CLIPS)/*.mkv))
CLIP_DONE  := $(patsubst $(CLIPS)/%,$(BATCH_OUT)/%/.done,$(CLIP_FILES))

batch: $(CLIP_DONE)
	@echo "batch: $(words $(CLIP_DONE)) clip(s) in $(BATCH_OUT)/"

$(BATCH_OUT)/%/.done: $(CLIPS)/% $(CONFIG) | $(STAMP)
	@mkdir -p $(@D)
	$(BIN)/vidfluid run $(CONFIG) --input $< --workdir $(@D)
	@touch $@

clean:
	rm -rf $(DEMO) $(BATCH_OUT) .pytest_cache
