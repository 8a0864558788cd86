# Two-command set-up: `make run` and `make test` create .venv if missing and install
# everything from the package registries (pinned in constraints.txt).
#
# DDS stays on this machine: every target that may start rclpy exports
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID unique to this make run.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := tensegrity_msgs_py tensegrity_sim tensegrity_hw tensegrity_eval
PKG_FILES := $(foreach p,$(PACKAGES),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# A domain id unique to this invocation (1..100), unless the caller pinned one.
ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 100 + 1 )))
export ROS_DOMAIN_ID
unexport ROS_LOCALHOST_ONLY
# ... bound to 127.0.0.1 for real (LOCALHOST limits discovery, not the sockets): the
# shipped Fast DDS profile, unless the caller set one (tensegrity_msgs_py.dds, whose
# import applies the same rule in every entry point; SUBNET turns it off).
ifeq ($(origin FASTRTPS_DEFAULT_PROFILES_FILE)$(origin FASTDDS_DEFAULT_PROFILES_FILE),undefinedundefined)
export FASTRTPS_DEFAULT_PROFILES_FILE := $(abspath src/tensegrity_msgs_py/config/fastdds_loopback.xml)
endif
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv run study search search-arms f1-directions test test-fast typecheck lint bench colcon clean docs shell \
	firmware firmware-tools

venv: $(STAMP)

$(STAMP): requirements.txt constraints.txt $(PKG_FILES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check -q -c constraints.txt -r requirements.txt
	$(BIN)/pip install --disable-pip-version-check -q --no-deps --no-build-isolation \
	    $(foreach p,$(PACKAGES),-e src/$(p))
	@# setup.cfg puts console scripts in lib/<pkg> (where `ros2 run` looks); link them
	@# into the venv's bin/ so pip users have them on PATH too.
	for p in $(PACKAGES); do for s in $(VENV)/lib/$$p/*; do \
	    [ -e "$$s" ] && ln -sf "../lib/$$p/$$(basename $$s)" $(BIN)/; done; done; true
	touch $(STAMP)

## The main job: the paper's robustness evaluation (18 gaits x 50 samples) on 2 sim
## workers; resumes if interrupted. Report in out/robustness/report.md.
run: $(STAMP)
	$(BIN)/tensegrity-eval campaign robustness --out out/robustness

## The robustness study: the campaign of the 18 study gaits through the ROS graph, the
## paper's findings F1-F3 tested with statistics, robustness vs uncertainty magnitude and
## Sobol' indices; the campaign on pybullet and mujoco (PHYSICS=both, the default; or
## PHYSICS=pybullet), compared trial by trial. Trials in out/study, summary in docs/study.
## F1_DIRECTIONS: the F1-per-direction studies findings.md reads (make f1-directions
## writes them anew into out/f1/{shared,per_actuator,scales}).
PHYSICS ?= both
F1_DIRECTIONS ?= docs/study/f1_directions,docs/study/f1_scales
study: $(STAMP)
	$(BIN)/tensegrity-eval study --out out/study --docs docs/study --physics $(PHYSICS) \
	  --f1-directions $(F1_DIRECTIONS)

## The gait search (directional library + study set) into out/search; see docs/gaits.md.
search: $(STAMP)
	$(BIN)/tensegrity-eval gaits search --out-dir out/search

## The necessity rule's arms (issue 39; docs/gaits.md): each rule of RULES searched from
## each start face on its own (out/search-<rule>-<face>), merged into out/search-<rule>
## (the shipped rule-<rule> libraries; loss: searched from TO-5 only so far). About 3.7 h
## on 2 cores for the four rules (docs/gaits.md).
RULES ?= none outcome loss design
search-arms: $(STAMP)
	set -e; for r in $(RULES); do for f in TC-6 TO-5; do \
	  $(BIN)/tensegrity-eval gaits search --rule $$r --start $$f --out-dir out/search-$$r-$$f; \
	done; $(BIN)/tensegrity-eval gaits merge out/search-$$r-TC-6 out/search-$$r-TO-5 \
	  --out-dir out/search-arms/$$r; done

## F1 per rolling direction on those searches (docs/study/f1_directions.md): each
## direction set of out/search-arms/<rule> on 72 campaign samples, both engines, shared
## and per-actuator errors at scale 1 and shared at scales 1, 0.8, 0.6, into
## out/f1/{shared,per_actuator,scales}; then `make study F1_DIRECTIONS=out/f1/shared,
## out/f1/per_actuator,out/f1/scales` (no spaces). About 2 h on 2 cores.
comma := ,
empty :=
space := $(empty) $(empty)
ARMS := $(subst $(space),$(comma),$(foreach r,$(RULES),out/search-arms/$(r)))
f1-directions: $(STAMP)
	set -e; for a in shared per_actuator; do $(BIN)/python -m tests.f1_directions \
	  --search $(ARMS) --out out/f1/$$a --samples 72 --actuation $$a; done; \
	$(BIN)/python -m tests.f1_directions --search $(ARMS) --out out/f1/scales --samples 72 \
	  --scales 1,0.8,0.6

## The whole suite (the firmware-in-QEMU test included: firmware-tools installs the ARM
## toolchain and QEMU first when this runs as root and they are missing).
test: $(STAMP) firmware-tools
	$(BIN)/python -m pytest tests

## The fast part: no ROS graph, no whole campaigns (markers in pytest.ini).
test-fast: $(STAMP)
	$(BIN)/python -m pytest tests -m "not ros and not slow"

## Type checking of the four packages at mypy's default level (mypy.ini: no per-module exceptions).
typecheck: $(STAMP)
	$(BIN)/python -m mypy --config-file mypy.ini $(foreach p,$(PACKAGES),-p $(p))

## The linter (ruff, pinned; rule set in ruff.toml, why each family is in or out in
## README.md, Development). Checks only: nothing is reformatted.
lint: $(STAMP)
	$(BIN)/ruff check .

## Benchmarks (speed targets live here, never in tests): sim_rtf, campaign_wall_s,
## ros_overhead, and where a trial's time goes. `make bench BENCH=sim` for the twin alone,
## `BENCH=profile` for the shares of a trial's wall (py-spy), `BENCH=cpu` for the CPU a campaign
## spends per executor and engine against its wall, `BENCH=calibrate` for one calibration
## and a campaign's logs read cold and from their validation index.
BENCH ?= all
bench: $(STAMP)
	$(BIN)/python -m tests.bench $(BENCH)

## The robot's STM32 firmware (docs/firmware.md): the board image (.elf, .bin), the QEMU
## image with the simulated plant, their flash/RAM sizes. HSE_MHZ=<crystal MHz> (default 8).
firmware: firmware-tools
	$(MAKE) -C src/tensegrity_hw/firmware firmware $(if $(HSE_MHZ),HSE_MHZ=$(HSE_MHZ))

## apt-get the firmware toolchain and qemu-system-arm when missing (as root; quiet,
## idempotent; otherwise it prints the install command).
firmware-tools:
	@src/tensegrity_hw/firmware/install-tools.sh

## ROS-native build of the colcon workspace.
colcon: $(STAMP)
	cd ros2_ws && ../$(BIN)/colcon build --symlink-install

## For pip users: an interactive bash with the venv activated, AMENT_PREFIX_PATH holding
## the venv prefix (ament_index finds the ros-jazzy wheels' share dirs, as a sourced
## setup.bash would) and DDS on this machine (LOCALHOST, this make run's ROS_DOMAIN_ID).
## `exit` leaves it.
shell: $(STAMP)
	@# one recipe line: the banner and the shell see the same ROS_DOMAIN_ID
	@echo "make shell: venv $(abspath $(VENV)), ROS_DOMAIN_ID=$$ROS_DOMAIN_ID, discovery LOCALHOST; exit to leave"; \
	bash --rcfile <(printf '%s\n' '[ -f ~/.bashrc ] && . ~/.bashrc' \
	    ". '$(abspath $(BIN))/activate'" \
	    "export AMENT_PREFIX_PATH='$(abspath $(VENV))$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}'" \
	    "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$$ROS_DOMAIN_ID" \
	    'unset ROS_LOCALHOST_ONLY') -i

## Regenerate docs tables that are derived from code.
docs: $(STAMP)
	$(BIN)/tensegrity-describe --update README.md docs/robot.md docs/simulation.md \
		docs/hardware.md docs/campaign.md docs/navigation.md src/tensegrity_sim/config/sim.yaml \
		src/tensegrity_eval/config/campaign.yaml

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log
