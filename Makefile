# Two commands do everything on a fresh machine:
#   make demo   -- the main job: the simulated graph learning the stabilisation task
#   make test   -- the test suite (CI runs exactly this, through .ci/run)
# Both bootstrap by themselves: .venv with Python 3.11, the pinned ROS 2 Jazzy wheels and
# dependencies, dexrl_msgs built with plain cmake into the venv prefix, dexrl_ros installed
# editable and laid out for `ros2 run`. A re-run with nothing changed rebuilds nothing.

PYTHON ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python
BUILD := build/msg_defs
MSG_SOURCES := $(shell find msg_defs -type f 2>/dev/null)
PYTEST_ARGS ?=

# Tests using DDS pick their own ROS_DOMAIN_IDs; no test may see another machine's nodes.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup test demo bench faults faults-short figures clean distclean

setup: $(VENV)/.stamp-layout

$(VENV)/.stamp-check: tools/check_env.sh
	@tools/check_env.sh $(PYTHON)
	@mkdir -p $(VENV) && touch $@

$(VENV)/.stamp-deps: $(VENV)/.stamp-check requirements/ros.txt requirements/python.txt
	@echo "set-up: creating $(VENV) and installing pinned wheels (about a minute)"
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	@$(VPY) -m pip install -q --disable-pip-version-check -r requirements/ros.txt -r requirements/python.txt 2>&1 \
	  | grep -v "is ignored" ; test $${PIPESTATUS[0]} -eq 0
	@touch $@

$(VENV)/.stamp-msgs: $(VENV)/.stamp-deps $(MSG_SOURCES)
	@echo "set-up: building dexrl_msgs into $(VENV)"
	@mkdir -p build
	@V=$$(cd $(VENV) && pwd); \
	AMENT_PREFIX_PATH=$$V CMAKE_PREFIX_PATH=$$V cmake -S msg_defs -B $(BUILD) \
	  -DCMAKE_INSTALL_PREFIX=$$V -DPython3_EXECUTABLE=$$V/bin/python3 -DBUILD_TESTING=OFF \
	  > $(BUILD).configure.log 2>&1 || { tail -40 $(BUILD).configure.log; exit 1; }; \
	cmake --build $(BUILD) -j2 > $(BUILD).build.log 2>&1 || { tail -40 $(BUILD).build.log; exit 1; }; \
	cmake --install $(BUILD) > $(BUILD).install.log 2>&1 || { tail -40 $(BUILD).install.log; exit 1; }
	@$(VPY) -c "import dexrl_msgs.msg, dexrl_msgs.srv"
	@touch $@

$(VENV)/.stamp-pkg: $(VENV)/.stamp-msgs setup.py setup.cfg package.xml
	@echo "set-up: installing dexrl_ros (editable)"
	@$(VPY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e . 2>&1 \
	  | grep -v "is ignored" ; test $${PIPESTATUS[0]} -eq 0
	@touch $@

# share/dexrl_ros holds one link per shipped file (ros2 launch does not look into a linked
# directory): lay out again when the set of shipped files changes (.layout-files records it).
DATA_FILES := $(sort $(wildcard config/*.yaml launch/*.launch.py))
LAYOUT_LIST := $(VENV)/.layout-files
ifneq ($(strip $(DATA_FILES)),$(strip $(shell cat $(LAYOUT_LIST) 2>/dev/null)))
.PHONY: $(LAYOUT_LIST)
endif
$(LAYOUT_LIST):
	@mkdir -p $(VENV) && echo "$(DATA_FILES)" > $@

$(VENV)/.stamp-layout: $(VENV)/.stamp-pkg tools/ament_layout.py dexrl_ros/resources.py $(LAYOUT_LIST)
	@$(VPY) tools/ament_layout.py $(VENV)
	@touch $@

SHELL := /bin/bash

test: setup
	$(VPY) -m pytest -q $(PYTEST_ARGS)

DEMO_ARGS ?=

demo: setup
	$(VENV)/bin/dexrl demo $(DEMO_ARGS)

bench: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(VPY) $$b || exit 1; done

faults: setup
	$(VENV)/bin/dexrl faults run --full
	$(VPY) -m pytest -q test/fleet/long_fleet.py

faults-short: setup
	$(VPY) -m pytest -q -m campaign test/faults/test_campaign_short.py

# figures drawn from the code (docs/img/architecture.png: the data path with the nodes' topic names)
figures: setup
	$(VPY) tools/architecture_figure.py docs/img/architecture.png

clean:
	rm -rf build

distclean: clean
	rm -rf $(VENV)
