# isas-crawler — the two commands a newcomer needs:
#   make demo    the main job: firmware → digital twin → walk the default route over REST → FastSLAM → out/demo/
#   make test    every test suite (firmware native, firmware build + size, host, twin); .ci/run calls this
# and a few a developer wants: make build · make bench · make flash · make rig · make clean

SHELL := /bin/bash
export PLATFORMIO_CORE_DIR := $(CURDIR)/.platformio
export PLATFORMIO_SETTING_ENABLE_TELEMETRY := No
export PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL := 3650
VENV := .venv/bin
PIO := $(VENV)/pio

.PHONY: all demo test bench build rig flash bootstrap clean

all: test

bootstrap:
	@tools/bootstrap

build: bootstrap
	$(PIO) run -e yun_debian
	@$(VENV)/python tools/firmware_size.py

rig: bootstrap
	@if [ -f tools/hil/Makefile ]; then $(MAKE) -s -C tools/hil; fi

test: bootstrap
	@$(VENV)/python tools/run_suites.py

bench: build rig
	@$(VENV)/python tools/bench.py

demo: build rig
	@$(VENV)/crawler demo

flash: bootstrap
	$(PIO) run -e yun_debian -t upload

clean:
	rm -rf .pio build out
