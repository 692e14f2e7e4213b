# dipd: the two commands a fresh machine needs are `make run` and `make test`;
# both create the virtual environment (.venv) and install dipd into it first.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DIPD   := $(VENV)/bin/dipd
STAMP  := $(VENV)/.dipd-installed

.PHONY: run test check hil lint bench replay venv models models-int8 parity clean install \
	install-venv install-files uninstall check-prefix check-install-python

# Install locations (`sudo make install`; DESTDIR stages into a temporary root).
# The service runs with DynamicUser= and ProtectHome=, so its interpreter must live outside
# /home and /root (a pyenv or conda Python there would be invisible to it): a system Python,
# its venv made with --copies.
INSTALL_PYTHON ?= $(firstword $(wildcard /usr/bin/python3 /usr/local/bin/python3) python3)
PREFIX     ?= /opt/dipd
SYSCONFDIR ?= /etc
UNITDIR    ?= /etc/systemd/system

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else "dipd needs Python >= 3.10, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

## run: the daemon on its embedded default (simulated camera, fake thruster board), one mission
run: $(STAMP)
	$(DIPD) run --config config/sim.yaml --once

## replay: the DIP perception on the bundled sample (overlay + JSONL in out/replay/astronaut)
replay: $(STAMP)
	$(DIPD) replay tests/data/astronaut.png --out out/replay/astronaut

## test: lint, then every test (tests/ and hil_tests/: pyproject's testpaths) in three pytest
## runs (see two_stages below); any failing fails it. What CI runs (.ci/run).
TEST_WORKERS ?= 3
test: $(STAMP)
	$(PY) -m ruff check conftest.py dipd tests tools hil_tests
	$(call two_stages,$(TEST_WORKERS),)

## check: the edit loop: lint, then the tests not marked slow or sitl, the same stages.
## `make test` runs every test.
CHECK_WORKERS ?= 2
CHECK_TESTS   := not slow and not sitl
check: $(STAMP)
	$(PY) -m ruff check conftest.py dipd tests tools hil_tests
	$(call two_stages,$(CHECK_WORKERS),$(CHECK_TESTS) and )

# PYTEST_ARGS: more options for every run (`make test PYTEST_ARGS=--durations=25`).
PYTEST_ARGS ?=
# $(call two_stages,WORKERS,SELECTION and ): two stages.
# 1. Two pytest runs at once: the tests not marked cpu_bound or timing on WORKERS xdist workers
#    (a test's xdist_group keeps a shared run or a SITL on one worker), and beside them the
#    cpu_bound ones on 2 workers at the lowest CPU priority (nice 19). The first run is mostly
#    real time waited out (HIL, SITL, whole missions), a core often idle, so it takes three
#    workers; the cpu_bound tests read no clock, so they take the cycles left without delaying
#    a real-time test. (Three equal workers over every test did: ArduSub SITL's failsafe test
#    once saw "Lost manual control" beside the CPU-bound tests.) Their report follows.
# 2. The timing tests alone, so that no other test shares the cores with a verdict on a duration.
# An empty run is exit 5, a failure: the root conftest.py refuses a marker list entry naming no
# test, so that a rename cannot empty one.
define two_stages
	rc=0; bg=0; log=$$(mktemp); \
	nice -n 19 $(PYTEST) -q -n 2 --dist loadgroup -p no:cacheprovider \
	  -m "$(2)cpu_bound and not timing" \
	  $(PYTEST_ARGS) >$$log 2>&1 & pid=$$!; \
	$(PYTEST) -q -n $(1) --dist loadgroup -m "$(2)not cpu_bound and not timing" $(PYTEST_ARGS) \
	  || rc=$$?; \
	wait $$pid || bg=$$?; \
	echo "--- the cpu_bound tests, run beside the above at nice 19:"; cat $$log; rm -f $$log; \
	[ $$bg -eq 0 ] || rc=$$bg; \
	$(PYTEST) -q -m "$(2)timing" $(PYTEST_ARGS) || rc=$$?; \
	exit $$rc
endef

# The suites start some 60 Python processes (xdist workers, the HIL daemons, the CLI tests).
# Where the host sets PYTHONDONTWRITEBYTECODE, each of them compiles dipd again and pytest
# rewrites every test module's asserts again: 8.4 s of collection per pytest process instead of
# 3.5 s. The tests write bytecode (into the __pycache__ folders .gitignore names) whatever it says.
PYTEST := env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest

## hil: the hardware-in-the-loop suite alone (DIPD_HIL_PORT=/dev/ttyACM0: a real board; docs/hil.md)
hil: $(STAMP)
	$(PYTEST) hil_tests

lint: $(STAMP)
	$(PY) -m ruff check conftest.py dipd tests tools hil_tests

## bench: per-stage latency and fps on this machine
bench: $(STAMP)
	$(DIPD) bench

## models: regenerate models/*.onnx from the mediapipe 0.10.14 wheel (dev only; needs tensorflow)
models:
	$(PYTHON) -m venv .venv-export
	.venv-export/bin/pip install --quiet -r tools/requirements-export.txt
	.venv-export/bin/python tools/export_models.py
	$(MAKE) models-int8

## models-int8: models/pose_landmark_full.int8.onnx (pose.runtime.precision: int8) from the fp32
## model, calibrated on the real frames in ../shared/data/real/ (tools/quantize_models.py)
models-int8: $(STAMP)
	$(PY) tools/quantize_models.py

## parity: recompute the MediaPipe reference landmarks used by the tests (dev only)
parity:
	$(PYTHON) -m venv .venv-parity
	.venv-parity/bin/pip install --quiet -r tools/requirements-parity.txt
	.venv-parity/bin/python tools/parity.py
	.venv-parity/bin/python tools/parity.py --video ../shared/data/real/dance_pose_1.mp4 \
		--out tests/data/dance_pose_1_mediapipe_video.json
	for clip in portrait landscape mirrored half_rate upscaled_2x; do \
	  .venv-parity/bin/python tools/parity.py --video ../shared/data/real/dance_pose_1.mp4 \
	    --clip $$clip --out tests/data/dance_pose_1_$${clip}_mediapipe_video.json || exit 1; \
	done

## install: dipd in its own virtualenv under $(PREFIX), the unit, and /etc/dipd/dipd.yaml
## (the config only when none is there: tuned gains are never overwritten)
install: check-prefix check-install-python install-venv install-files
	@echo "installed. Now: sudo systemctl daemon-reload && sudo systemctl enable --now dipd"

# The two halves of install: the venv (pip: the minute), and the unit and the config (a second;
# tests/test_install.py runs this half again to show a tuned config survives a reinstall).
install-venv: check-prefix check-install-python
	$(INSTALL_PYTHON) -m venv --copies $(DESTDIR)$(PREFIX)/venv
	$(DESTDIR)$(PREFIX)/venv/bin/python -m pip install --quiet --upgrade pip
	$(DESTDIR)$(PREFIX)/venv/bin/python -m pip install --quiet .
	@# A staged venv names its staging path in its scripts: point them at the final one.
	@if [ -n "$(DESTDIR)" ]; then \
	  grep -rlI --null "$(DESTDIR)$(PREFIX)" $(DESTDIR)$(PREFIX)/venv | \
	    xargs -0 -r sed -i "s#$(DESTDIR)$(PREFIX)#$(PREFIX)#g"; \
	fi

install-files: check-prefix
	install -d -m 0755 $(DESTDIR)$(PREFIX)
	sed -e "s#/opt/dipd#$(PREFIX)#g" -e "s#/etc/dipd#$(SYSCONFDIR)/dipd#g" systemd/dipd.service \
	  > $(DESTDIR)$(PREFIX)/dipd.service.tmp
	install -D -m 0644 $(DESTDIR)$(PREFIX)/dipd.service.tmp $(DESTDIR)$(UNITDIR)/dipd.service
	rm -f $(DESTDIR)$(PREFIX)/dipd.service.tmp
	install -d -m 0755 $(DESTDIR)$(SYSCONFDIR)/dipd
	install -D -m 0644 config/dipd.yaml $(DESTDIR)$(PREFIX)/share/dipd.yaml.default
	@if [ -e $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml ]; then \
	  echo "kept the existing $(SYSCONFDIR)/dipd/dipd.yaml"; \
	else \
	  install -m 0644 config/dipd.yaml $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml; \
	fi

## uninstall: removes what install added; a config you changed stays
uninstall: check-prefix
	@if [ -z "$(DESTDIR)" ] && command -v systemctl >/dev/null && \
	    systemctl list-unit-files dipd.service >/dev/null 2>&1; then \
	  systemctl disable --now dipd 2>/dev/null || true; \
	fi
	rm -f $(DESTDIR)$(UNITDIR)/dipd.service
	@if [ -z "$(DESTDIR)" ] && command -v systemctl >/dev/null; then \
	  systemctl daemon-reload 2>/dev/null || true; \
	fi
	@if [ -e $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml ] && \
	    cmp -s $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml $(DESTDIR)$(PREFIX)/share/dipd.yaml.default; then \
	  rm -f $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml; \
	  rmdir $(DESTDIR)$(SYSCONFDIR)/dipd 2>/dev/null || true; \
	elif [ -e $(DESTDIR)$(SYSCONFDIR)/dipd/dipd.yaml ]; then \
	  echo "kept $(SYSCONFDIR)/dipd/dipd.yaml: it differs from the shipped default"; \
	fi
	rm -rf $(DESTDIR)$(PREFIX)

# Refuse an interpreter the service could not see or run.
check-install-python:
	@$(INSTALL_PYTHON) -c 'import sys; p = sys.base_prefix; bad = [d for d in ("/home", "/root") if p == d or p.startswith(d + "/")]; sys.exit("INSTALL_PYTHON=$(INSTALL_PYTHON) lives in " + p + ", which the service (ProtectHome=, DynamicUser=) cannot see: use a system Python, e.g. INSTALL_PYTHON=/usr/bin/python3" if bad else (0 if sys.version_info >= (3, 10) else "dipd needs Python >= 3.10, INSTALL_PYTHON is " + sys.version.split()[0]))'

# Refuse a PREFIX that `rm -rf` must never see.
check-prefix:
	@case "$(PREFIX)" in ""|/|/usr|/etc|/opt|/home|/root) \
	  echo "refusing PREFIX='$(PREFIX)': give dipd a folder of its own, e.g. /opt/dipd"; exit 2;; \
	esac

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis
