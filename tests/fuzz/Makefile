# tests/fuzz — coverage-guided fuzzing (libFuzzer, clang) of the firmware's two input decoders, and the host
# build of the firmware's parser that the differential test (test_parsers_agree.py) loads.
#
#   make -C tests/fuzz check     every fuzzer briefly (FUZZ_SECONDS each, default 4), run by `make test`;
#                                the committed corpus is replayed first, so every input in it is a regression test
#   make -C tests/fuzz fuzz      every fuzzer longer (FUZZ_SECONDS, default 300), run by `make fuzz`; what it
#                                finds that covers new code is merged into corpus/<target>/ (commit it)
#   make -C tests/fuzz shim      build/fuzz/parser_shim.so and bridge_shim.so only (g++, no clang needed)
#
# Targets (one .cpp each, LLVMFuzzerTestOneInput):
#   fuzz_parser   firmware/lib/protocol: line_feed() + proto_parse(), with the grammar's invariants
#   fuzz_bridge   firmware/lib/bridge and rest: the Bridge reply decoder, start-up, socket commands and the REST server on
#                 the host HAL
# Every target runs under ASan + UBSan; a crash, a sanitizer report, a failed invariant (abort) or one input
# taking longer than FUZZ_TIMEOUT seconds (a hang) stops it with a non-zero status, and the input that did it is
# written to build/fuzz/artifacts/ — fix the bug, then copy that file into corpus/<target>/ so it stays tested.

ROOT      := $(abspath ../..)
FW        := $(ROOT)/firmware
OUT       := $(ROOT)/build/fuzz
CXX_FUZZ  ?= clang++
CXX_SHIM  ?= g++
FUZZ_SECONDS ?= 4
FUZZ_TIMEOUT ?= 5
FUZZ_RSS_MB  ?= 1024
INCLUDES  := -I$(FW)/include -I$(FW)/lib/protocol -I$(FW)/lib/hal -I$(FW)/lib/imu -I$(FW)/lib/gait -I$(FW)/lib/bridge -I$(FW)/lib/rest
FUZZ_FLAGS := -std=gnu++17 -g -O1 -Wall -Wextra $(INCLUDES) \
              -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

PROTOCOL_SRC := $(FW)/lib/protocol/protocol.cpp $(FW)/lib/protocol/reply.cpp
BRIDGE_SRC   := $(FW)/lib/bridge/bridge.cpp $(FW)/lib/rest/rest_server.cpp $(FW)/lib/hal/hal_host.cpp $(PROTOCOL_SRC)
HEADERS      := $(wildcard $(FW)/include/*.h $(FW)/lib/protocol/*.h $(FW)/lib/hal/*.h $(FW)/lib/imu/imu.h $(FW)/lib/gait/gait.h $(FW)/lib/bridge/*.h $(FW)/lib/rest/*.h)

TARGETS := fuzz_parser fuzz_bridge

.PHONY: all check fuzz shim clean  # check-<target> and fuzz-<target> are pattern rules (never files)
all: $(TARGETS:%=$(OUT)/%)

$(OUT)/fuzz_parser: fuzz_parser.cpp $(PROTOCOL_SRC) $(HEADERS)
	@mkdir -p $(OUT)
	$(CXX_FUZZ) $(FUZZ_FLAGS) fuzz_parser.cpp $(PROTOCOL_SRC) -o $@

$(OUT)/fuzz_bridge: fuzz_bridge.cpp $(BRIDGE_SRC) $(HEADERS)
	@mkdir -p $(OUT)
	$(CXX_FUZZ) $(FUZZ_FLAGS) fuzz_bridge.cpp $(BRIDGE_SRC) -o $@

# The firmware's line assembly and parser as a shared object for Python's ctypes (no sanitizers: it is loaded
# into the Python process; the fuzz targets above run the same sources under ASan and UBSan).
shim: $(OUT)/parser_shim.so
$(OUT)/parser_shim.so: parser_shim.cpp $(PROTOCOL_SRC) $(HEADERS)
	@mkdir -p $(OUT)
	$(CXX_SHIM) -std=gnu++17 -O1 -g -Wall -Wextra -shared -fPIC $(INCLUDES) parser_shim.cpp $(PROTOCOL_SRC) -o $@

# The native tests' fake bridge as a shared object for test_bridges_agree.py (held against twin/bridge.py).
FAKE_DIR   := $(ROOT)/tests/firmware/test_bridge
shim: $(OUT)/bridge_shim.so
$(OUT)/bridge_shim.so: bridge_shim.cpp $(FAKE_DIR)/fake_bridge.cpp $(FAKE_DIR)/fake_bridge.h $(FW)/lib/bridge/bridge.cpp $(FW)/lib/hal/hal_host.cpp $(HEADERS)
	@mkdir -p $(OUT)
	$(CXX_SHIM) -std=gnu++17 -O1 -g -Wall -Wextra -shared -fPIC $(INCLUDES) -I$(FAKE_DIR) bridge_shim.cpp \
	  $(FAKE_DIR)/fake_bridge.cpp $(FW)/lib/bridge/bridge.cpp $(FW)/lib/hal/hal_host.cpp -o $@

# One fuzzer: new finds go to a scratch corpus (first directory), the committed one is read (second). After
# `make fuzz`, -merge keeps in corpus/<target>/ the new inputs that add coverage.
RUN = rm -rf $(OUT)/new/$* && mkdir -p $(OUT)/new/$* $(OUT)/artifacts corpus/$* && \
  echo "fuzz: $* for $(FUZZ_SECONDS) s over corpus/$* ($$(ls corpus/$* | wc -l) inputs)" && \
  { $(OUT)/$* -max_total_time=$(FUZZ_SECONDS) -timeout=$(FUZZ_TIMEOUT) -rss_limit_mb=$(FUZZ_RSS_MB) \
      -print_final_stats=1 -artifact_prefix=$(OUT)/artifacts/$*- $(if $(wildcard $*.dict),-dict=$*.dict) \
      $(OUT)/new/$* corpus/$* > $(OUT)/$*.log 2>&1 \
    || { tail -n 40 $(OUT)/$*.log; echo "fuzz: $* FAILED (the input is in $(OUT)/artifacts/)"; exit 1; }; } && \
  echo "fuzz: $* ok: $$(grep -ho 'number_of_executed_units: *[0-9]*' $(OUT)/$*.log | grep -o '[0-9]*$$') runs," \
       "coverage $$(grep -ho 'cov: [0-9]*' $(OUT)/$*.log | tail -n 1 | grep -o '[0-9]*$$') edges, no crash, hang or sanitizer report"

check: $(TARGETS:%=check-%)
check-%: $(OUT)/%
	@$(RUN)

fuzz: FUZZ_SECONDS = 300
fuzz: $(TARGETS:%=fuzz-%)
fuzz-%: $(OUT)/%
	@$(RUN)
	@$(OUT)/$* -merge=1 -timeout=$(FUZZ_TIMEOUT) corpus/$* $(OUT)/new/$* > $(OUT)/$*.merge.log 2>&1 \
	  || { tail -n 20 $(OUT)/$*.merge.log; exit 1; }
	@echo "fuzz: $* corpus now $$(ls corpus/$* | wc -l) inputs (commit tests/fuzz/corpus/$*)"

clean:
	rm -rf $(OUT)
